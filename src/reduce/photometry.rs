//! Aperture photometry on detector frames: the flux in a disc of radius `r lambda0/D` at every
//! copy, placed by the geometry and moved with the frame's shift (the mask moves, the frame is
//! not resampled), then the sensor's metric and reconstruction.

use super::register::Geometry;
use crate::io::pixels::Pixel;
use crate::optics::focal::RowCoverage;
use ndarray::Array2;

/// Sub-samples per pixel side for the fractional disc weights.
const SUB: usize = 8;

/// A photometric disc on the pixel grid: the fractional weight of every pixel it touches.
/// Moving the disc by whole pixels leaves the weights unchanged, so one mask serves every
/// integer translation (the jitter analysis's nine).
#[derive(Debug, Clone)]
pub struct Disc {
    x0: i64,
    y0: i64,
    side: usize,
    weights: Vec<f64>,
    /// Per row, the columns from its first to its last non-zero weight (`start..end`).
    spans: Vec<(usize, usize)>,
}

impl Disc {
    /// The disc of `radius_px` centred on pixel position `centre`.
    pub fn new(centre: (f64, f64), radius_px: f64) -> Self {
        let r = radius_px.ceil() as i64 + 1;
        let (cx, cy) = (centre.0.round() as i64, centre.1.round() as i64);
        let side = (2 * r + 1) as usize;
        let mut weights = Vec::with_capacity(side * side);
        for y in cy - r..=cy + r {
            let row = RowCoverage::new(y as f64 - centre.1, radius_px, SUB);
            weights.extend((cx - r..=cx + r).map(|x| row.at(x as f64 - centre.0)));
        }
        let spans = weights
            .chunks_exact(side)
            .map(|w| match w.iter().position(|&v| v > 0.0) {
                Some(a) => (a, side - w.iter().rev().position(|&v| v > 0.0).unwrap_or(0)),
                None => (0, 0),
            })
            .collect();
        Self {
            x0: cx - r,
            y0: cy - r,
            side,
            weights,
            spans,
        }
    }

    /// Flux above `background` per pixel with the disc moved by `(dx, dy)` whole pixels;
    /// pixels off the image count nothing.
    pub fn flux<P: Pixel>(&self, img: &Array2<P>, dx: i64, dy: i64, background: f64) -> f64 {
        let (ny, nx) = img.dim();
        let mut sum = 0.0;
        let rows = self.weights.chunks_exact(self.side).zip(&self.spans);
        for (row, (w, &(a, b))) in rows.enumerate() {
            let y = self.y0 + dy + row as i64;
            if y < 0 || y >= ny as i64 {
                continue;
            }
            let line = img.row(y as usize);
            // the non-zero weights' columns that fall on the image, in order
            let left = self.x0 + dx;
            let a = (a as i64).max(-left).max(0) as usize;
            let b = (b as i64).min(nx as i64 - left).max(a as i64) as usize;
            let from = (left + a as i64).max(0) as usize;
            match line.as_slice() {
                Some(line) => {
                    for (&wt, v) in w[a..b].iter().zip(&line[from..from + (b - a)]) {
                        if wt > 0.0 {
                            sum += (v.adu() - background) * wt;
                        }
                    }
                }
                None => {
                    for (k, &wt) in w[a..b].iter().enumerate() {
                        if wt > 0.0 {
                            sum += (line[from + k].adu() - background) * wt;
                        }
                    }
                }
            }
        }
        sum
    }
}

/// Flux in a disc of `radius_px` at pixel `centre` above `background` per pixel, with
/// fractional edge weights.
pub fn disc_flux<P: Pixel>(
    img: &Array2<P>,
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
    img: &Array2<P>,
    discs: &[Disc],
    dx: i64,
    dy: i64,
    background: f64,
) -> Vec<(f64, f64)> {
    discs
        .chunks(2)
        .map(|pair| {
            (
                pair[0].flux(img, dx, dy, background),
                pair[1].flux(img, dx, dy, background),
            )
        })
        .collect()
}

/// `(I_k+, I_k-)` per mode for copies ordered `[mode 0 +, mode 0 -, ...]` at `positions`
/// (lambda0/D), the mask shifted by `shift_px`.
pub fn copy_fluxes<P: Pixel>(
    img: &Array2<P>,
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
    img: &Array2<P>,
    sensor: &crate::design::Sensor,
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
