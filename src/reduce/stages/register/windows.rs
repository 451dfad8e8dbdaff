//! The centroid window kept per sub-pixel position, as [`crate::reduce::stages::photometry::masks`] keeps the
//! photometric discs. Each re-centring places the [`Window`] at its last estimate rounded to
//! `register.window_step_px` (default 1/16 px); the window's weights at each sub-pixel
//! position are built once (the very coverage the window gives there) and moved by whole
//! pixels, and a row's sums are taken four columns at a time. Re-centring stops once the
//! rounded position repeats: the next pass would use the same weights and return the same
//! centroid. A step of 0 keeps the exact window of [`crate::reduce::stages::register::geometry::frame_shift_in`].
//!
//! Rounding moves the window by at most half a step (1/32 px); the centroid moves by that
//! times the share of the light on the window's rim, a few 1e-4 px for a window of 4
//! lambda0/D (reports/VALIDATION.md, "The frame loop's fast paths").

use crate::io::pixels::Pixel;
use crate::optics::focal::weighted_spans;
use crate::reduce::stages::register::geometry::{frame_shift_in, Geometry, Window, RECENTRINGS};
use crate::vectorise::vectorised;
use ndarray::ArrayRef2;
use std::sync::OnceLock;

/// A window placed at one sub-pixel position: weights over a square of `side` pixels whose
/// corner is `reach` pixels left of and above the whole pixel the position rounds down to.
struct Weights {
    side: usize,
    /// Row by row. The coverage is a share of sub-samples (a sixteenth) times the holes'
    /// shares left: few binary digits, exact in `f32`.
    weights: Vec<f32>,
    /// Per row, the columns from its first to its last non-zero weight (`start..end`).
    spans: Vec<(usize, usize)>,
}

/// Centroid windows by sub-pixel position (see the module's docs).
pub struct WindowCache {
    window: Window,
    /// Steps per pixel (0: exact placement, nothing kept).
    steps: usize,
    reach: i64,
    slots: Vec<OnceLock<Weights>>,
}

/// A window position: the whole pixel and the step within it, per axis.
type Placement = (i64, i64, i64, i64);

impl WindowCache {
    /// A cache of `window` placed to `step_px` (0: exact).
    pub fn new(window: Window, step_px: f64) -> Self {
        let steps = if step_px > 0.0 {
            (1.0 / step_px).round().max(1.0) as usize
        } else {
            0
        };
        Self {
            reach: window.radius_px.ceil() as i64 + 1,
            window,
            steps,
            slots: (0..steps * steps).map(|_| OnceLock::new()).collect(),
        }
    }

    /// The window.
    pub fn window(&self) -> &Window {
        &self.window
    }

    /// [`crate::reduce::stages::register::geometry::frame_shift_in`] with the window placed by this cache.
    pub fn frame_shift<P: Pixel>(
        &self,
        frame: &ArrayRef2<P>,
        geometry: &Geometry,
        background: f64,
    ) -> Option<(f64, f64)> {
        if self.steps == 0 {
            return frame_shift_in(frame, geometry, &self.window, background);
        }
        let start = geometry.offset_px;
        let mut c = start;
        let mut last: Option<Placement> = None;
        for _ in 0..RECENTRINGS {
            let at = self.placement(c);
            if last == Some(at) {
                break;
            }
            c = self.centroid(frame, at, background)?;
            last = Some(at);
        }
        Some((c.0 - start.0, c.1 - start.1))
    }

    /// Where a window centred on `c` is placed.
    fn placement(&self, c: (f64, f64)) -> Placement {
        let n = self.steps as i64;
        let (qx, qy) = (
            (c.0 * n as f64).round() as i64,
            (c.1 * n as f64).round() as i64,
        );
        (
            qx.div_euclid(n),
            qy.div_euclid(n),
            qx.rem_euclid(n),
            qy.rem_euclid(n),
        )
    }

    fn weights(&self, kx: i64, ky: i64) -> &Weights {
        let n = self.steps as i64;
        self.slots[(ky * n + kx) as usize].get_or_init(|| {
            let (fx, fy) = (kx as f64 / n as f64, ky as f64 / n as f64);
            let side = 2 * self.reach as usize + 2;
            let mut weights = Vec::with_capacity(side * side);
            for j in 0..side {
                let row = self.window.row((j as i64 - self.reach) as f64 - fy);
                if row.holes.is_empty() {
                    // a plain disc: only the rim's pixels need their sub-samples counted
                    let (last, centre) = (side as i64 - 1, self.reach as f64 + fx);
                    weights.extend(row.disc.along(centre, 0, last).map(|w| w as f32));
                } else {
                    weights.extend(
                        (0..side).map(|i| row.coverage((i as i64 - self.reach) as f64 - fx) as f32),
                    );
                }
            }
            let spans = weighted_spans(&weights, side);
            Weights {
                side,
                weights,
                spans,
            }
        })
    }

    /// The centroid of the positive, background-subtracted light under the window placed at
    /// `at`; `None` if it holds no light.
    fn centroid<P: Pixel>(
        &self,
        img: &ArrayRef2<P>,
        (ix, iy, kx, ky): Placement,
        background: f64,
    ) -> Option<(f64, f64)> {
        vectorised(
            #[inline(always)]
            || {
                const LANES: usize = 4;
                let (ny, nx) = img.dim();
                let w = self.weights(kx, ky);
                let (x0, y0) = (ix - self.reach, iy - self.reach);
                let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
                let rows = w.weights.chunks_exact(w.side).zip(&w.spans);
                for (j, (weights, &(a, b))) in rows.enumerate() {
                    let y = y0 + j as i64;
                    if y < 0 || y >= ny as i64 || a >= b {
                        continue;
                    }
                    // the row's weighted columns that fall on the frame
                    let a = (a as i64).max(-x0) as usize;
                    let b = (b as i64).min(nx as i64 - x0).max(a as i64) as usize;
                    let line = img.row(y as usize);
                    let (mut lw, mut lx) = ([0.0f64; LANES], [0.0f64; LANES]);
                    let mut add = |k: usize, col: usize| {
                        let x = (x0 + col as i64) as usize;
                        let light = (line[x].adu() - background).max(0.0) * f64::from(weights[col]);
                        lw[k] += light;
                        lx[k] += light * x as f64;
                    };
                    let mut col = a;
                    while col + LANES <= b {
                        for k in 0..LANES {
                            add(k, col + k);
                        }
                        col += LANES;
                    }
                    for (k, c) in (col..b).enumerate() {
                        add(k, c);
                    }
                    let row_w: f64 = lw.iter().sum();
                    sw += row_w;
                    sx += lx.iter().sum::<f64>();
                    sy += row_w * y as f64;
                }
                (sw > 0.0).then(|| (sx / sw, sy / sw))
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    fn star(cx: f64, cy: f64) -> Array2<f32> {
        // a Gaussian core and a faint halo reaching past the window's rim
        Array2::from_shape_fn((96, 96), |(y, x)| {
            let r2 = (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2);
            (100.0 + 4000.0 * (-r2 / 18.0).exp() + 40.0 * (-r2 / 400.0).exp()).round() as f32
        })
    }

    fn star_expected_at(x: f64, y: f64) -> Geometry {
        Geometry {
            scale_px_per_lod: 4.0,
            rotation_rad: 0.0,
            offset_px: (x, y),
        }
    }

    #[test]
    fn the_placed_window_moves_the_centroid_by_no_more_than_its_rim_light_allows() {
        let geometry = star_expected_at(47.0, 48.0);
        let window = Window::disc(16.0);
        let exact = WindowCache::new(window.clone(), 0.0);
        let placed = WindowCache::new(window, 1.0 / 16.0);
        // moving a window of radius R by d moves the centroid by about d pi R^2 I(R) / F,
        // I(R) the light per pixel on its rim and F the light inside: here the halo puts
        // 21 ADU per pixel on the rim, F is 2.5e5 ADU, and d is at most half a step
        let (r, rim, flux) = (16.0f64, 40.0 * (-256.0f64 / 400.0).exp(), 2.5e5);
        let bound = 1.5 * (0.5 / 16.0) * std::f64::consts::PI * r * r * rim / flux;
        for (cx, cy) in [(47.3, 48.9), (45.81, 49.02), (48.5, 47.5), (47.0, 48.0)] {
            let img = star(cx, cy);
            let e = exact.frame_shift(&img, &geometry, 100.0).unwrap();
            let p = placed.frame_shift(&img, &geometry, 100.0).unwrap();
            assert!(
                (e.0 - p.0).abs() < bound && (e.1 - p.1).abs() < bound,
                "({cx}, {cy}): exact {e:?}, placed {p:?}, bound {bound:.1e}"
            );
            // and both find the star
            assert!((p.0 - (cx - 47.0)).abs() < 0.01 && (p.1 - (cy - 48.0)).abs() < 0.01);
        }
        // a window holding no light gives no centroid
        let dark = Array2::from_elem((96, 96), 100.0f32);
        assert!(placed.frame_shift(&dark, &geometry, 100.0).is_none());
    }

    #[test]
    fn a_window_over_the_frames_edge_counts_only_the_pixels_on_it() {
        let geometry = star_expected_at(4.0, 90.0);
        let img = star(3.2, 91.4);
        let exact = WindowCache::new(Window::disc(12.0), 0.0);
        let placed = WindowCache::new(Window::disc(12.0), 1.0 / 16.0);
        let e = exact.frame_shift(&img, &geometry, 100.0).unwrap();
        let p = placed.frame_shift(&img, &geometry, 100.0).unwrap();
        // the clipped window pulls both the same way; rounding its position moves the
        // result by the estimate above, d pi R^2 I(R) / F: 28 ADU per pixel on a rim of
        // 12 px, a third of the star's 2.5e5 ADU cut off by the corner
        let bound = 1.5 * (0.5 / 16.0) * std::f64::consts::PI * 144.0 * 28.0 / 1.7e5;
        assert!(
            (e.0 - p.0).abs() < bound && (e.1 - p.1).abs() < bound,
            "{e:?} {p:?} {bound:.1e}"
        );
    }
}
