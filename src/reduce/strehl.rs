//! Strehl and Marechal (paper Sec. 4.4): the science PSF's peak over its flux near the zeroth
//! order, divided by the same ratio of the design's diffraction-limited reference at the same
//! sampling and the same sub-pixel position (peak-pixel Strehl depends on where the peak falls
//! in its pixel, so the reference is shifted to the frame's measured position);
//! `sigma_S = sqrt(-ln S)`.

use crate::design::{Optics, Sensor};
use crate::optics::focal::FocalGrid;
use crate::optics::modes::ModeBasis;
use ndarray::Array2;

/// Peak over flux within `radius_px` of `centre` (background-subtracted).
pub fn peak_ratio(img: &Array2<f64>, centre: (f64, f64), radius_px: f64, background: f64) -> f64 {
    let (ny, nx) = img.dim();
    let (mut peak, mut flux) = (f64::MIN, 0.0);
    let r = radius_px.ceil() as i64;
    let (cx, cy) = (centre.0.round() as i64, centre.1.round() as i64);
    for y in (cy - r).max(0)..=(cy + r).min(ny as i64 - 1) {
        for x in (cx - r).max(0)..=(cx + r).min(nx as i64 - 1) {
            if (x as f64 - centre.0).hypot(y as f64 - centre.1) > radius_px {
                continue;
            }
            let v = img[[y as usize, x as usize]] - background;
            peak = peak.max(v);
            flux += v;
        }
    }
    peak / flux
}

/// The sensor's unaberrated PSF on `grid`, moved by `shift_px` (through a pupil tilt, so the
/// reference falls on the pixels exactly as a shifted star would).
pub fn reference_psf(sensor: &Sensor, grid: &FocalGrid, shift_px: (f64, f64)) -> Array2<f64> {
    let tilt = ModeBasis::zernike(&sensor.grid, &[2, 3]).orthonormalised(&sensor.aperture);
    // Noll tip of 1 rad RMS moves the image by 2/pi lambda/D
    let k = std::f64::consts::FRAC_PI_2 / grid.q;
    let phase = tilt.phase(&[shift_px.0 * k, shift_px.1 * k]);
    sensor.psf(Some(&phase), grid, Optics::Full)
}

/// Strehl of `frame` against `reference` (same grid and position), both measured within
/// `radius_px` of `centre`; and the Marechal error `sqrt(-ln S)` (rad).
pub fn strehl(
    frame: &Array2<f64>,
    reference: &Array2<f64>,
    centre: (f64, f64),
    radius_px: f64,
    background: f64,
) -> (f64, f64) {
    let s = peak_ratio(frame, centre, radius_px, background)
        / peak_ratio(reference, centre, radius_px, 0.0);
    (s, (-s.ln()).max(0.0).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::Design;
    use num_complex::Complex64;
    use std::path::PathBuf;

    #[test]
    fn strehl_of_the_science_psf_follows_the_pupil_strehl() {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/designs/hmws-zernike6.toml");
        let s = Sensor::build(&Design::from_file(&p).unwrap()).unwrap();
        let q = 4.0;
        let grid = FocalGrid {
            q,
            x0: -64,
            y0: -64,
            nx: 129,
            ny: 129,
        };
        let reference = reference_psf(&s, &grid, (0.0, 0.0));
        for (k, a) in [(0usize, 0.2), (0, 0.4), (2, 0.3), (3, -0.35)] {
            let mut c = vec![0.0; 6];
            c[k] = a;
            let phase = s.modal_phase(&c);
            let frame = s.psf(Some(&phase), &grid, Optics::Full);
            let (est, sigma) = strehl(&frame, &reference, (64.0, 64.0), 4.0 * q, 0.0);
            let mut field = Complex64::new(0.0, 0.0);
            for (&p, &w) in phase.iter().zip(s.aperture.iter()) {
                field += w * Complex64::from_polar(1.0, p);
            }
            let truth = (field / s.aperture.sum()).norm_sqr();
            // the 4 lambda/D window misses the halo beyond it and holds some hologram scatter:
            // measured within 0.011 of the pupil Strehl
            assert!(
                (est - truth).abs() < 0.02,
                "mode {k}, a = {a}: {est} vs {truth}"
            );
            // Marechal: sqrt(-ln S) ~ the RMS phase for small errors (measured within 0.015)
            assert!(
                (sigma - a.abs()).abs() < 0.03,
                "mode {k}, a = {a}: sigma {sigma}"
            );
        }
    }
}
