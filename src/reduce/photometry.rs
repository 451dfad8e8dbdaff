//! Aperture photometry on detector frames: the flux in a disc of radius `r lambda0/D` at every
//! copy, placed by the geometry and moved with the frame's shift (the mask moves, the frame is
//! not resampled), then the sensor's metric and reconstruction.

use super::register::Geometry;
use crate::optics::focal::pixel_coverage;
use ndarray::Array2;

/// Sub-samples per pixel side for the fractional disc weights.
const SUB: usize = 8;

/// Flux in a disc of `radius_px` at pixel `centre` above `background` per pixel, with
/// fractional edge weights.
pub fn disc_flux(img: &Array2<f64>, centre: (f64, f64), radius_px: f64, background: f64) -> f64 {
    let (ny, nx) = img.dim();
    let r = radius_px.ceil() as i64 + 1;
    let (cx, cy) = (centre.0.round() as i64, centre.1.round() as i64);
    let mut sum = 0.0;
    for y in (cy - r).max(0)..=(cy + r).min(ny as i64 - 1) {
        for x in (cx - r).max(0)..=(cx + r).min(nx as i64 - 1) {
            let w = pixel_coverage(x as f64 - centre.0, y as f64 - centre.1, radius_px, SUB);
            if w > 0.0 {
                sum += (img[[y as usize, x as usize]] - background) * w;
            }
        }
    }
    sum
}

/// `(I_k+, I_k-)` per mode for copies ordered `[mode 0 +, mode 0 -, ...]` at `positions`
/// (lambda0/D), the mask shifted by `shift_px`.
pub fn copy_fluxes(
    img: &Array2<f64>,
    positions: &[(f64, f64)],
    geometry: &Geometry,
    shift_px: (f64, f64),
    radius_lod: f64,
    background: f64,
) -> Vec<(f64, f64)> {
    let r = radius_lod * geometry.scale_px_per_lod;
    let flux = |u: (f64, f64)| {
        let p = geometry.to_pixel(u);
        disc_flux(img, (p.0 + shift_px.0, p.1 + shift_px.1), r, background)
    };
    positions
        .chunks(2)
        .map(|pair| (flux(pair[0]), flux(pair[1])))
        .collect()
}

/// Type-B metric `(I+ - I-)/(I+ + I-)` of measured copy fluxes.
pub fn metric(fluxes: &[(f64, f64)]) -> Vec<f64> {
    fluxes.iter().map(|&(p, m)| (p - m) / (p + m)).collect()
}

/// Coefficients (rad RMS at lambda0) of one detector frame with the design's simulated
/// response: photometry at the sensor's copies placed by `geometry` and moved by `shift_px`.
pub fn reconstruct(
    img: &Array2<f64>,
    sensor: &crate::design::Sensor,
    rm: &crate::sensing::ResponseMatrix,
    geometry: &Geometry,
    shift_px: (f64, f64),
    background: f64,
) -> Vec<f64> {
    let positions: Vec<(f64, f64)> = sensor.copies.iter().map(|c| c.position_lod).collect();
    let f = copy_fluxes(
        img,
        &positions,
        geometry,
        shift_px,
        sensor.design.aperture_radius_lod,
        background,
    );
    rm.reconstruct(&metric(&f))
}

#[cfg(test)]
mod tests {
    use super::*;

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
