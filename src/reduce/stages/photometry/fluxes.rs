//! Aperture photometry on detector frames: the flux in a disc of radius `r lambda0/D` at every
//! copy, placed by the geometry and moved with the frame's shift (the mask moves, the frame is
//! not resampled), then the sensor's metric and reconstruction.

use crate::io::pixels::Pixel;
use crate::optics::focal::RowCoverage;
use crate::reduce::stages::register::geometry::Geometry;
use ndarray::ArrayRef2;
use std::sync::Arc;

/// Sub-samples per pixel side for the fractional disc weights.
const SUB: usize = 8;

/// A pixel's weight per sub-sample inside the disc: weights are kept as counts of
/// sub-samples (a byte each, so that the many masks of [`crate::reduce::stages::photometry::masks::MaskCache`] stay in
/// cache), and a count times this power of two is the coverage's own value to the bit.
const PER_COUNT: f64 = 1.0 / (SUB * SUB) as f64;

/// A disc's fractional pixel weights, whatever whole pixel it sits on: the weights depend
/// only on the radius and on where the centre falls within its pixel, so many discs share
/// one ([`crate::reduce::stages::photometry::masks::MaskCache`]).
#[derive(Debug)]
pub struct DiscShape {
    /// The top-left pixel of the weights' square relative to the pixel of the centre's
    /// whole part.
    x0: i64,
    y0: i64,
    side: usize,
    /// The non-zero weights of the square, row by row and left to right: the order every
    /// sum of a disc takes its terms in, so that its ways of summing agree to the bit.
    taps: Vec<Tap>,
}

/// A pixel with a non-zero weight in a [`DiscShape`]: its row and column in the shape's
/// square and its weight (a count times [`PER_COUNT`], exact in `f32`).
#[derive(Debug, Clone, Copy)]
struct Tap {
    row: u16,
    col: u16,
    weight: f32,
}

impl DiscShape {
    /// The weights of a disc of `radius_px` centred on pixel position `centre`.
    pub fn new(centre: (f64, f64), radius_px: f64) -> Self {
        let r = radius_px.ceil() as i64 + 1;
        let (cx, cy) = (centre.0.round() as i64, centre.1.round() as i64);
        let side = (2 * r + 1) as usize;
        let mut counts = Vec::with_capacity(side * side);
        for y in cy - r..=cy + r {
            let row = RowCoverage::new(y as f64 - centre.1, radius_px, SUB);
            // a share of SUB^2 sub-samples, times SUB^2: a whole number, exactly
            counts.extend(
                row.along(centre.0, cx - r, cx + r)
                    .map(|w| (w / PER_COUNT) as u8),
            );
        }
        let taps = (0..side * side)
            .filter(|&i| counts[i] > 0)
            .map(|i| Tap {
                row: (i / side) as u16,
                col: (i % side) as u16,
                weight: (f64::from(counts[i]) * PER_COUNT) as f32,
            })
            .collect();
        Self {
            x0: cx - r,
            y0: cy - r,
            side,
            taps,
        }
    }
}

/// A photometric disc on the pixel grid: the fractional weight of every pixel it touches.
/// Moving the disc by whole pixels leaves the weights unchanged, so one mask serves every
/// integer translation (the jitter analysis's nine).
#[derive(Debug, Clone)]
pub struct Disc {
    x0: i64,
    y0: i64,
    shape: Arc<DiscShape>,
}

impl std::ops::Deref for Disc {
    type Target = DiscShape;
    fn deref(&self) -> &DiscShape {
        &self.shape
    }
}

impl Disc {
    /// The disc of `radius_px` centred on pixel position `centre`.
    pub fn new(centre: (f64, f64), radius_px: f64) -> Self {
        let shape = DiscShape::new(centre, radius_px);
        Self {
            x0: shape.x0,
            y0: shape.y0,
            shape: Arc::new(shape),
        }
    }

    /// Whether the two discs have the same weights (one [`DiscShape`]).
    pub fn shares_weights(&self, other: &Disc) -> bool {
        Arc::ptr_eq(&self.shape, &other.shape)
    }

    /// `shape` (built for a centre whose whole part is `(0, 0)`) moved by `whole` pixels.
    pub fn placed(shape: Arc<DiscShape>, whole: (i64, i64)) -> Self {
        Self {
            x0: shape.x0 + whole.0,
            y0: shape.y0 + whole.1,
            shape,
        }
    }

    /// Flux above `background` per pixel with the disc moved by `(dx, dy)` whole pixels;
    /// pixels off the image count nothing.
    pub fn flux<P: Pixel>(&self, img: &ArrayRef2<P>, dx: i64, dy: i64, background: f64) -> f64 {
        let (ny, nx) = img.dim();
        let (left, top) = (self.x0 + dx, self.y0 + dy);
        let mut sum = 0.0;
        for t in &self.taps {
            let (y, x) = (top + i64::from(t.row), left + i64::from(t.col));
            if (0..ny as i64).contains(&y) && (0..nx as i64).contains(&x) {
                let v = img[[y as usize, x as usize]];
                sum += (v.adu() - background) * f64::from(t.weight);
            }
        }
        sum
    }

    /// [`Self::flux`] with the disc moved by `(dx + ox, dy + oy)` for each of the nine
    /// `ox, oy` in -1..=1, ordered `(oy + 1) * 3 + ox + 1`: the mask-jitter analysis's
    /// translations. Each of the nine sums takes its terms in the order `flux` does, so the
    /// values are `flux`'s to the bit; they are only kept side by side, so that one pixel
    /// read serves three of them and the nine additions do not wait on each other.
    pub fn flux_around<P: Pixel>(
        &self,
        img: &ArrayRef2<P>,
        dx: i64,
        dy: i64,
        background: f64,
    ) -> [f64; 9] {
        let (ny, nx) = img.dim();
        let (left, top) = (self.x0 + dx - 1, self.y0 + dy - 1);
        let fits = left >= 0
            && top >= 0
            && left + self.side as i64 + 2 <= nx as i64
            && top + self.side as i64 + 2 <= ny as i64;
        let data = img.as_slice().filter(|_| fits);
        let Some(data) = data else {
            // near the frame's edge: each placement clipped on its own
            return std::array::from_fn(|k| {
                let (ox, oy) = ((k % 3) as i64 - 1, (k / 3) as i64 - 1);
                self.flux(img, dx + ox, dy + oy, background)
            });
        };
        let (left, top) = (left as usize, top as usize);
        // the light above the background under the nine placements, each pixel read once
        let wide = self.side + 2;
        LIGHT.with_borrow_mut(|light| {
            light.clear();
            for r in 0..wide {
                let start = (top + r) * nx + left;
                light.extend(
                    data[start..start + wide]
                        .iter()
                        .map(|v| v.adu() - background),
                );
            }
            let mut sums = [0.0; 9];
            for t in &self.taps {
                let wt = f64::from(t.weight);
                let at = usize::from(t.row) * wide + usize::from(t.col);
                for (oy, s) in sums.chunks_exact_mut(3).enumerate() {
                    let line = &light[at + oy * wide..at + oy * wide + 3];
                    for (acc, v) in s.iter_mut().zip(line) {
                        *acc += v * wt;
                    }
                }
            }
            sums
        })
    }
}

thread_local! {
    /// Each thread's buffer for the light under a disc's nine placements.
    static LIGHT: std::cell::RefCell<Vec<f64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Flux in a disc of `radius_px` at pixel `centre` above `background` per pixel, with
/// fractional edge weights.
pub fn disc_flux<P: Pixel>(
    img: &ArrayRef2<P>,
    centre: (f64, f64),
    radius_px: f64,
    background: f64,
) -> f64 {
    Disc::new(centre, radius_px).flux(img, 0, 0, background)
}

/// The discs of copies ordered `[mode 0 +, mode 0 -, ...]` at `positions` (lambda0/D),
/// placed by `geometry` and moved by `shift_px`.
pub fn copy_discs(
    positions: &[(f64, f64)],
    geometry: &Geometry,
    shift_px: (f64, f64),
    radius_lod: f64,
) -> Vec<Disc> {
    let r = radius_lod * geometry.scale_px_per_lod;
    positions
        .iter()
        .map(|&u| {
            let p = geometry.to_pixel(u);
            Disc::new((p.0 + shift_px.0, p.1 + shift_px.1), r)
        })
        .collect()
}

/// `(I_k+, I_k-)` per mode measured with `discs` moved by whole pixels `(dx, dy)`.
pub fn disc_fluxes<P: Pixel>(
    img: &ArrayRef2<P>,
    discs: &[Disc],
    dx: i64,
    dy: i64,
    background: f64,
) -> Vec<(f64, f64)> {
    let f = fluxes_together(img, discs, dx, dy, background);
    f.chunks(2).map(|p| (p[0], p[1])).collect()
}

/// Discs measured side by side by [`fluxes_together`].
const TOGETHER: usize = 4;

/// [`Disc::flux`] of each of `discs` moved by `(dx, dy)`, to the bit. Discs that lie wholly
/// on the frame are measured [`TOGETHER`] at a time, their taps in step: each sum still takes
/// its own terms in `flux`'s order, but the sums no longer wait on each other.
pub fn fluxes_together<P: Pixel>(
    img: &ArrayRef2<P>,
    discs: &[Disc],
    dx: i64,
    dy: i64,
    background: f64,
) -> Vec<f64> {
    let (ny, nx) = img.dim();
    let mut out = vec![0.0; discs.len()];
    for (group, sums) in discs.chunks(TOGETHER).zip(out.chunks_mut(TOGETHER)) {
        let on_frame = |d: &Disc| {
            let (left, top) = (d.x0 + dx, d.y0 + dy);
            left >= 0
                && top >= 0
                && left + d.side as i64 <= nx as i64
                && top + d.side as i64 <= ny as i64
        };
        let data = img.as_slice().filter(|_| group.iter().all(on_frame));
        let (Some(data), [a0, a1, a2, a3]) = (data, group) else {
            for (s, d) in sums.iter_mut().zip(group) {
                *s = d.flux(img, dx, dy, background);
            }
            continue;
        };
        let group = [a0, a1, a2, a3];
        let start = group.map(|d| ((d.y0 + dy) as usize) * nx + (d.x0 + dx) as usize);
        let at = |k: usize, t: &Tap| start[k] + usize::from(t.row) * nx + usize::from(t.col);
        let term = |k: usize, t: &Tap| (data[at(k, t)].adu() - background) * f64::from(t.weight);
        let mut acc = [0.0f64; TOGETHER];
        // the four walk their taps in step as far as the shortest list goes, then each its own
        let common = group.iter().map(|d| d.taps.len()).min().unwrap_or(0);
        for i in 0..common {
            for k in 0..TOGETHER {
                acc[k] += term(k, &group[k].taps[i]);
            }
        }
        for k in 0..TOGETHER {
            for t in &group[k].taps[common..] {
                acc[k] += term(k, t);
            }
        }
        sums.copy_from_slice(&acc);
    }
    out
}

/// `(I_k+, I_k-)` per mode for copies ordered `[mode 0 +, mode 0 -, ...]` at `positions`
/// (lambda0/D), the mask shifted by `shift_px`.
pub fn copy_fluxes<P: Pixel>(
    img: &ArrayRef2<P>,
    positions: &[(f64, f64)],
    geometry: &Geometry,
    shift_px: (f64, f64),
    radius_lod: f64,
    background: f64,
) -> Vec<(f64, f64)> {
    let discs = copy_discs(positions, geometry, shift_px, radius_lod);
    disc_fluxes(img, &discs, 0, 0, background)
}

/// Type-B metric `(I+ - I-)/(I+ + I-)` of measured copy fluxes.
pub fn metric(fluxes: &[(f64, f64)]) -> Vec<f64> {
    fluxes.iter().map(|&(p, m)| (p - m) / (p + m)).collect()
}

/// Coefficients (rad RMS at lambda0) of one detector frame with the design's simulated
/// response: photometry at the sensor's copies placed by `geometry` and moved by `shift_px`.
pub fn reconstruct<P: Pixel>(
    img: &ArrayRef2<P>,
    sensor: &crate::sensing::Sensor,
    rm: &crate::sensing::ResponseMatrix,
    geometry: &Geometry,
    shift_px: (f64, f64),
    background: f64,
) -> Vec<f64> {
    let f = copy_fluxes(
        img,
        &sensor.aperture_centres_lod(),
        geometry,
        shift_px,
        sensor.aperture_radius_lod(),
        background,
    );
    rm.reconstruct(&metric(&f))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    #[test]
    fn a_disc_moved_by_whole_pixels_measures_what_a_disc_placed_there_does() {
        let img = Array2::from_shape_fn((40, 40), |(y, x)| ((x * 7 + y * 13) % 11) as f64);
        let d = Disc::new((17.3, 21.8), 4.88);
        let moved = d.flux(&img, 2, -3, 1.0);
        let placed = disc_flux(&img, (19.3, 18.8), 4.88, 1.0);
        assert!((moved - placed).abs() < 1e-9, "{moved} vs {placed}");
        // off the edge: only the pixels on the image count (a quarter disc plus the half-pixel
        // margins of the first row and column: 10.3 of 28.3 px^2)
        let corner = Disc::new((0.0, 0.0), 3.0).flux(&Array2::from_elem((10, 10), 1.0), 0, 0, 0.0);
        let full = std::f64::consts::PI * 9.0;
        assert!(corner > 0.3 * full && corner < 0.4 * full, "{corner}");
    }

    #[test]
    fn the_nine_translations_side_by_side_are_the_single_fluxes_to_the_bit() {
        let img = Array2::from_shape_fn((48, 40), |(y, x)| ((x * 7919 + y * 104_729) % 97) as f32);
        for (centre, (dx, dy)) in [
            ((17.3, 21.8), (0, 0)),
            ((20.0, 24.5), (2, -3)),
            ((1.2, 46.0), (0, 1)),
        ] {
            let d = Disc::new(centre, 4.88);
            let nine = d.flux_around(&img, dx, dy, 3.5);
            for (k, v) in nine.iter().enumerate() {
                let (ox, oy) = ((k % 3) as i64 - 1, (k / 3) as i64 - 1);
                let one = d.flux(&img, dx + ox, dy + oy, 3.5);
                assert_eq!(v.to_bits(), one.to_bits(), "{centre:?} k {k}: {v} vs {one}");
            }
        }
    }

    #[test]
    fn discs_measured_together_are_the_single_fluxes_to_the_bit() {
        let img = Array2::from_shape_fn((64, 60), |(y, x)| ((x * 7919 + y * 104_729) % 97) as f64);
        // nine discs: two groups of four on the frame, and one left over; then a set with
        // one disc off the edge, measured one by one
        let centres: Vec<(f64, f64)> = (0..9)
            .map(|k| (8.3 + 5.1 * k as f64, 10.7 + 4.6 * (k % 4) as f64))
            .collect();
        let discs: Vec<Disc> = centres.iter().map(|&c| Disc::new(c, 4.88)).collect();
        for (dx, dy) in [(0, 0), (1, -2), (-9, 30)] {
            let together = fluxes_together(&img, &discs, dx, dy, 2.5);
            for (d, t) in discs.iter().zip(&together) {
                let one = d.flux(&img, dx, dy, 2.5);
                assert_eq!(t.to_bits(), one.to_bits(), "({dx}, {dy}): {t} vs {one}");
            }
        }
    }

    #[test]
    fn a_uniform_image_gives_the_disc_area() {
        let img = Array2::from_elem((40, 40), 3.0);
        let f = disc_flux(&img, (20.3, 19.6), 4.88, 1.0);
        let area = std::f64::consts::PI * 4.88 * 4.88;
        // 8 x 8 sub-samples per edge pixel: area error well under 1 %
        assert!(
            (f / (2.0 * area) - 1.0).abs() < 0.01,
            "{f} vs {}",
            2.0 * area
        );
    }
}
