//! Registration: the detector geometry (scale in pixels per lambda0/D, rotation, offset)
//! that maps the design's copy positions onto a (stacked) image, from the copies'
//! centroids; and a frame's tip-tilt shift from its zeroth-order centroid.
//!
//! Pixel coordinates are `(x, y) = (column, row)` of the array, pixel centres at integers.

use crate::io::pixels::Pixel;
use crate::optics::focal::RowCoverage;
use ndarray::{Array2, ArrayRef2};

/// `pixel = offset + scale R(rotation) u` for a focal position `u` in lambda0/D.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    pub scale_px_per_lod: f64,
    pub rotation_rad: f64,
    pub offset_px: (f64, f64),
}

impl Geometry {
    /// Detector pixel of focal position `u` (lambda0/D).
    pub fn to_pixel(&self, u: (f64, f64)) -> (f64, f64) {
        let (s, c) = self.rotation_rad.sin_cos();
        let k = self.scale_px_per_lod;
        (
            self.offset_px.0 + k * (c * u.0 - s * u.1),
            self.offset_px.1 + k * (s * u.0 + c * u.1),
        )
    }
}

/// Intensity-weighted centroid of the positive, background-subtracted pixels within
/// `radius_px` of `guess`; `None` if there is no signal there.
pub fn centroid(
    img: &Array2<f64>,
    guess: (f64, f64),
    radius_px: f64,
    background: f64,
) -> Option<(f64, f64)> {
    let (ny, nx) = img.dim();
    let r = radius_px.ceil() as i64;
    let (gx, gy) = (guess.0.round() as i64, guess.1.round() as i64);
    let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for y in (gy - r).max(0)..=(gy + r).min(ny as i64 - 1) {
        for x in (gx - r).max(0)..=(gx + r).min(nx as i64 - 1) {
            let (dx, dy) = (x as f64 - guess.0, y as f64 - guess.1);
            if dx * dx + dy * dy > radius_px * radius_px {
                continue;
            }
            let w = img[[y as usize, x as usize]] - background;
            if w > 0.0 {
                sw += w;
                sx += w * x as f64;
                sy += w * y as f64;
            }
        }
    }
    (sw > 0.0).then(|| (sx / sw, sy / sw))
}

/// Median of an image (the background level of a sparse PSF image).
pub fn median(img: &Array2<f64>) -> f64 {
    let mut v: Vec<f64> = img.iter().copied().collect();
    let mid = v.len() / 2;
    v.select_nth_unstable_by(mid, f64::total_cmp);
    v[mid]
}

/// Least-squares similarity transform from focal positions `u` to measured pixels `p`:
/// `p = t + [a -b; b a] u`, linear in `(a, b, t)`.
pub fn fit_similarity(u: &[(f64, f64)], p: &[(f64, f64)]) -> Option<Geometry> {
    if u.len() < 2 || u.len() != p.len() {
        return None;
    }
    // normal equations of the 4-parameter linear model
    let mut m = nalgebra::Matrix4::<f64>::zeros();
    let mut rhs = nalgebra::Vector4::<f64>::zeros();
    for (&(ux, uy), &(px, py)) in u.iter().zip(p) {
        for (row, target) in [([ux, -uy, 1.0, 0.0], px), ([uy, ux, 0.0, 1.0], py)] {
            let r = nalgebra::Vector4::from(row);
            m += r * r.transpose();
            rhs += r * target;
        }
    }
    let sol = m.lu().solve(&rhs)?;
    Some(Geometry {
        scale_px_per_lod: sol[0].hypot(sol[1]),
        rotation_rad: sol[1].atan2(sol[0]),
        offset_px: (sol[2], sol[3]),
    })
}

/// Window radius (lambda0/D) of the centroids the geometry is fitted to.
pub const CENTROID_RADIUS_LOD: f64 = 1.5;

/// A copy (or the zeroth order) as the geometry is fitted to it, in lambda0/D: where its
/// carrier puts it, and where its centroid falls in the design's own simulated PSF when
/// re-centred from there with the sky's window. A biased copy's centroid is not its carrier
/// position (a coma bias moves it, and five re-centrings do not converge on a copy whose
/// light is spread), so the sky's copies are re-centred from their carriers too, by the same
/// steps, and compared with these centroids.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceCopy {
    pub carrier_lod: (f64, f64),
    pub centroid_lod: (f64, f64),
}

/// The design's copies, then the zeroth order (last), as [`ReferenceCopy`]s at `q` pixels
/// per lambda0/D.
pub fn reference_centroids(sensor: &crate::sensing::Sensor, q: f64) -> Vec<ReferenceCopy> {
    let grid = sensor.picture_grid();
    let grid = crate::optics::focal::FocalGrid::centred(q, grid.u(grid.nx - 1));
    let psf = sensor.psf(None, &grid, crate::sensing::Optics::Full);
    let pix = Geometry {
        scale_px_per_lod: q,
        rotation_rad: 0.0,
        offset_px: (-grid.x0 as f64, -grid.y0 as f64),
    };
    let mut carriers = sensor.aperture_centres_lod();
    carriers.push((0.0, 0.0));
    carriers
        .iter()
        .map(|&u| {
            let start = pix.to_pixel(u);
            let window = Window::disc(CENTROID_RADIUS_LOD * q);
            let c = recentred(&psf, start, &window, 0.0).unwrap_or(start);
            ReferenceCopy {
                carrier_lod: u,
                centroid_lod: ((c.0 - pix.offset_px.0) / q, (c.1 - pix.offset_px.1) / q),
            }
        })
        .collect()
}

/// Where the zeroth order probably is: the brightest pixel within `radius_px` of the image's
/// light-weighted centroid. The copies come in pairs placed symmetrically about the zeroth
/// order, so the centroid lands near it even when a biased copy outshines it (a copy whose
/// bias cancels a large aberration collapses to an Airy core brighter than the aberrated
/// zeroth order).
fn zeroth_order_guess(img: &Array2<f64>, background: f64, radius_px: f64) -> (f64, f64) {
    let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for ((y, x), &v) in img.indexed_iter() {
        let w = (v - background).max(0.0);
        sw += w;
        sx += w * x as f64;
        sy += w * y as f64;
    }
    let (ny, nx) = img.dim();
    let c = if sw > 0.0 {
        (sx / sw, sy / sw)
    } else {
        ((nx / 2) as f64, (ny / 2) as f64)
    };
    let mut best = (c.0.round(), c.1.round());
    let mut peak = f64::MIN;
    for ((y, x), &v) in img.indexed_iter() {
        if (x as f64 - c.0).hypot(y as f64 - c.1) <= radius_px && v > peak {
            peak = v;
            best = (x as f64, y as f64);
        }
    }
    best
}

/// Solves the geometry from a stacked image: starts from `guess` (nominal scale, no
/// rotation, [`zeroth_order_guess`] when `guess` is `None`), then
/// alternates centroiding every copy near its predicted place and refitting, the zeroth
/// order included (last of `copies`, from [`reference_centroids`]).
pub fn solve_geometry(
    img: &Array2<f64>,
    copies: &[ReferenceCopy],
    nominal_scale: f64,
    guess: Option<Geometry>,
) -> Option<Geometry> {
    let bg = median(img);
    let mut g = guess.unwrap_or_else(|| Geometry {
        scale_px_per_lod: nominal_scale,
        rotation_rad: 0.0,
        offset_px: zeroth_order_guess(img, bg, 3.0 * nominal_scale),
    });
    for capture in [true, false, false, false] {
        let radius_px = if capture { 2.5 } else { CENTROID_RADIUS_LOD } * g.scale_px_per_lod;
        let (us, ps): (Vec<_>, Vec<_>) = copies
            .iter()
            .filter_map(|r| {
                let p = if capture {
                    centroid(img, g.to_pixel(r.centroid_lod), radius_px, bg)
                } else {
                    // from the carrier, by the reference centroids' own steps
                    recentred(img, g.to_pixel(r.carrier_lod), &Window::disc(radius_px), bg)
                };
                p.map(|p| (r.centroid_lod, p))
            })
            .unzip();
        g = fit_similarity(&us, &ps)?;
    }
    Some(anchored_on_zeroth_order(img, g, copies, bg))
}

/// A geometry of known scale and rotation placed on `img`: its offset is where the zeroth
/// order (the last of `copies`) is found, as [`solve_geometry`] anchors its own.
pub fn placed_on_zeroth_order(
    img: &Array2<f64>,
    scale_px_per_lod: f64,
    rotation_rad: f64,
    copies: &[ReferenceCopy],
) -> Geometry {
    let bg = median(img);
    let g = Geometry {
        scale_px_per_lod,
        rotation_rad,
        offset_px: zeroth_order_guess(img, bg, 3.0 * scale_px_per_lod),
    };
    anchored_on_zeroth_order(img, g, copies, bg)
}

/// `g` with its offset moved so that the zeroth order's centroid in `img` (the last of
/// `copies`, measured with the same window and re-centring) falls where the design puts
/// it. The copies' fit sets the scale and rotation, but its offset is the mean of the
/// copies' centroids, which a static aberration moves away from their design places by
/// reshaping the biased copies (0.08 px on the broadband scenario's 0.3 rad of defocus and
/// 0.2 rad of astigmatism); the zeroth order is the star itself, and the reference that
/// the response model's apertures are placed about. Unchanged if the zeroth order is not
/// found.
fn anchored_on_zeroth_order(
    img: &Array2<f64>,
    g: Geometry,
    copies: &[ReferenceCopy],
    bg: f64,
) -> Geometry {
    let Some(zeroth) = copies.last() else {
        return g;
    };
    let expected = g.to_pixel(zeroth.centroid_lod);
    let window = Window::disc(CENTROID_RADIUS_LOD * g.scale_px_per_lod);
    let Some(c) = recentred(img, g.to_pixel(zeroth.carrier_lod), &window, bg) else {
        return g;
    };
    Geometry {
        offset_px: (
            g.offset_px.0 + c.0 - expected.0,
            g.offset_px.1 + c.1 - expected.1,
        ),
        ..g
    }
}

/// A centroid window about the star: a disc of `radius_px`, less discs of `hole_radius_px` at
/// the offsets `holes_px` from its centre and at their mirror images. Light that sits at a
/// fixed place beside the star (the SLM cover-plate reflection at 3 lambda/D) is left out,
/// and the window stays point-symmetric, so a symmetric PSF's centroid is still its centre.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    pub radius_px: f64,
    pub holes_px: Vec<(f64, f64)>,
    pub hole_radius_px: f64,
}

impl Window {
    /// A plain disc.
    pub fn disc(radius_px: f64) -> Self {
        Self {
            radius_px,
            holes_px: Vec::new(),
            hole_radius_px: 0.0,
        }
    }

    /// A disc of `radius_lod` with holes of `hole_radius_lod` at the focal offsets
    /// `holes_lod` (lambda0/D), placed on the detector by `geometry`.
    pub fn about_star(
        geometry: &Geometry,
        radius_lod: f64,
        holes_lod: &[(f64, f64)],
        hole_radius_lod: f64,
    ) -> Self {
        let origin = geometry.to_pixel((0.0, 0.0));
        let q = geometry.scale_px_per_lod;
        Self {
            radius_px: radius_lod * q,
            holes_px: holes_lod
                .iter()
                .map(|&h| {
                    let p = geometry.to_pixel(h);
                    (p.0 - origin.0, p.1 - origin.1)
                })
                .collect(),
            hole_radius_px: hole_radius_lod * q,
        }
    }

    /// The window along the row of pixels `dy` from its centre.
    pub(super) fn row(&self, dy: f64) -> WindowRow {
        const SUB: usize = 4;
        WindowRow {
            disc: RowCoverage::new(dy, self.radius_px, SUB),
            holes: self
                .holes_px
                .iter()
                .flat_map(|&(hx, hy)| {
                    [1.0, -1.0].map(|s| {
                        (
                            s * hx,
                            RowCoverage::new(dy - s * hy, self.hole_radius_px, SUB),
                        )
                    })
                })
                .collect(),
        }
    }
}

/// A [`Window`] along one row of pixels: its disc's and its holes' coverage there.
pub(super) struct WindowRow {
    pub(super) disc: RowCoverage,
    /// Each hole (and mirror image) as its x offset and its coverage along the row.
    pub(super) holes: Vec<(f64, RowCoverage)>,
}

impl WindowRow {
    /// The share of the pixel `dx` from the centre along this row that the window holds.
    pub(super) fn coverage(&self, dx: f64) -> f64 {
        let mut w = self.disc.at(dx);
        for (hx, hole) in &self.holes {
            if w > 0.0 {
                w *= 1.0 - hole.at(dx - hx);
            }
        }
        w
    }
}

/// A frame's tip-tilt shift (pixels) from its zeroth-order centroid relative to `geometry`,
/// above `background` per pixel, in a disc of `radius_lod`.
pub fn frame_shift<P: Pixel>(
    frame: &ArrayRef2<P>,
    geometry: &Geometry,
    radius_lod: f64,
    background: f64,
) -> Option<(f64, f64)> {
    let window = Window::disc(radius_lod * geometry.scale_px_per_lod);
    frame_shift_in(frame, geometry, &window, background)
}

/// [`frame_shift`] in any [`Window`].
pub fn frame_shift_in<P: Pixel>(
    frame: &ArrayRef2<P>,
    geometry: &Geometry,
    window: &Window,
    background: f64,
) -> Option<(f64, f64)> {
    let centre = geometry.offset_px;
    let c = recentred(frame, centre, window, background)?;
    Some((c.0 - centre.0, c.1 - centre.1))
}

/// Re-centrings of a centroid window on its own estimate: enough that truncating the PSF's
/// wings does not pull the centroid back towards where the window started.
pub(super) const RECENTRINGS: usize = 5;

/// The centroid of `window` re-centred [`RECENTRINGS`] times from `start`; `None` if the
/// window holds no light.
fn recentred<P: Pixel>(
    img: &ArrayRef2<P>,
    start: (f64, f64),
    window: &Window,
    background: f64,
) -> Option<(f64, f64)> {
    let mut c = start;
    for _ in 0..RECENTRINGS {
        let next = centroid_in(img, c, window, background)?;
        // the window's weights count sub-samples, so the centroid is a step function of
        // where the window sits: once it gives back its own centre it always will, and the
        // remaining re-centrings would return this very value
        if next == c {
            break;
        }
        c = next;
    }
    Some(c)
}

/// Sub-pixel shift of `frame` against `reference` (same pixel grid) by cross-correlating the
/// `(2 half + 1)^2` patch around `centre`: the correlation is evaluated at integer shifts
/// within `reach` pixels of `guess` and its peak refined by a parabola through its
/// neighbours on each axis. Unlike the zeroth-order centroid it follows the whole PSF's
/// shape, so aberrations that move the centroid (coma) pull it far less.
pub fn xcorr_shift<P: Pixel>(
    frame: &ArrayRef2<P>,
    reference: &Array2<f64>,
    centre: (f64, f64),
    half: usize,
    guess: (f64, f64),
    reach: i64,
    background: f64,
) -> Option<(f64, f64)> {
    let (ny, nx) = frame.dim();
    let (cx, cy) = (centre.0.round() as i64, centre.1.round() as i64);
    let h = half as i64;
    let (gx, gy) = (guess.0.round() as i64, guess.1.round() as i64);
    let corr = |dx: i64, dy: i64| -> Option<f64> {
        let mut sum = 0.0;
        for y in cy - h..=cy + h {
            for x in cx - h..=cx + h {
                let (fy, fx) = (y + dy, x + dx);
                if y < 0 || x < 0 || fy < 0 || fx < 0 {
                    return None;
                }
                let (y, x, fy, fx) = (y as usize, x as usize, fy as usize, fx as usize);
                if y >= ny || x >= nx || fy >= ny || fx >= nx {
                    return None;
                }
                sum += (frame[[fy, fx]].adu() - background) * reference[[y, x]];
            }
        }
        Some(sum)
    };
    let side = (2 * (reach + 1) + 1) as usize;
    let mut table = vec![f64::NAN; side * side];
    let at =
        |dx: i64, dy: i64| ((dy - gy + reach + 1) as usize) * side + (dx - gx + reach + 1) as usize;
    for dy in gy - reach - 1..=gy + reach + 1 {
        for dx in gx - reach - 1..=gx + reach + 1 {
            table[at(dx, dy)] = corr(dx, dy)?;
        }
    }
    let mut best = (gx, gy);
    for dy in gy - reach..=gy + reach {
        for dx in gx - reach..=gx + reach {
            if table[at(dx, dy)] > table[at(best.0, best.1)] {
                best = (dx, dy);
            }
        }
    }
    let vertex = |m: f64, c: f64, p: f64| {
        let d = m - 2.0 * c + p;
        if d < 0.0 {
            (0.5 * (m - p) / d).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    let (bx, by) = best;
    let c = table[at(bx, by)];
    Some((
        bx as f64 + vertex(table[at(bx - 1, by)], c, table[at(bx + 1, by)]),
        by as f64 + vertex(table[at(bx, by - 1)], c, table[at(bx, by + 1)]),
    ))
}

/// Light-weighted sums over pixels: the weight, and the weight times the column and row.
#[derive(Default)]
struct Moments {
    w: f64,
    x: f64,
    y: f64,
}

impl Moments {
    #[inline]
    fn add(&mut self, w: f64, x: i64, y: i64) {
        self.w += w;
        self.x += w * x as f64;
        self.y += w * y as f64;
    }
}

/// Centroid of the positive, background-subtracted light in `window` centred exactly on
/// `guess` (fractional pixel weights at the edges), so that re-centring converges smoothly.
fn centroid_in<P: Pixel>(
    img: &ArrayRef2<P>,
    guess: (f64, f64),
    window: &Window,
    background: f64,
) -> Option<(f64, f64)> {
    let (ny, nx) = img.dim();
    let r = window.radius_px.ceil() as i64 + 1;
    let (gx, gy) = (guess.0.round() as i64, guess.1.round() as i64);
    let mut m = Moments::default();
    let (x_lo, x_hi) = ((gx - r).max(0), (gx + r).min(nx as i64 - 1));
    for y in (gy - r).max(0)..=(gy + r).min(ny as i64 - 1) {
        let row = window.row(y as f64 - guess.1);
        let line = img.row(y as usize);
        let light = |x: i64| (line[x as usize].adu() - background).max(0.0);
        // a pixel outside the window adds +0 to every sum: leaving it out changes no bit
        let edge = |m: &mut Moments, x: i64| {
            let cover = row.coverage(x as f64 - guess.0);
            if cover != 0.0 {
                m.add(light(x) * cover, x, y);
            }
        };
        if !row.holes.is_empty() {
            (x_lo..=x_hi).for_each(|x| edge(&mut m, x));
            continue;
        }
        // a plain disc: the pixels wholly inside weigh exactly 1, so only the edge pixels
        // need their coverage, and the sums take the same terms in the same order
        let spans = row.disc.spans(guess.0, x_lo, x_hi);
        let Some((a, b)) = spans.outer else {
            continue;
        };
        let rim = |m: &mut Moments, x: i64| {
            let cover = row.disc.at_edge(x as f64 - guess.0);
            if cover != 0.0 {
                m.add(light(x) * cover, x, y);
            }
        };
        let (i, j) = spans.inner.unwrap_or((b + 1, b));
        (a..i).for_each(|x| rim(&mut m, x));
        (i..=j).for_each(|x| m.add(light(x), x, y));
        (j + 1..=b).for_each(|x| rim(&mut m, x));
    }
    let Moments {
        w: sw,
        x: sx,
        y: sy,
    } = m;
    (sw > 0.0).then(|| (sx / sw, sy / sw))
}

#[cfg(test)]
mod tests;
