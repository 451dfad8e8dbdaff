//! The aperture-mask jitter error (paper Sec. 4.2, PHYSICS.md Sec. 8): for each mode, the
//! 1-sigma spread of the estimate over the complete set of 1-pixel translations of the mask
//! (dx, dy in {-1, 0, 1}) and the two rotations that move the outermost aperture by one pixel.

use super::photometry::{copy_discs, disc_fluxes, metric, Disc};
use super::register::Geometry;
use crate::design::Sensor;
use crate::sensing::ResponseMatrix;
use ndarray::Array2;

/// The 11 perturbed mask placements: 9 translations and 2 rotations.
pub fn perturbations(sensor: &Sensor, geometry: &Geometry) -> Vec<(Geometry, (f64, f64))> {
    let reach_px = sensor
        .aperture_centres_lod()
        .iter()
        .map(|c| c.0.hypot(c.1))
        .fold(0.0, f64::max)
        * geometry.scale_px_per_lod;
    let dtheta = 1.0 / reach_px;
    let mut out: Vec<(Geometry, (f64, f64))> = (-1..=1)
        .flat_map(|dy| (-1..=1).map(move |dx| (dx as f64, dy as f64)))
        .map(|shift| (*geometry, shift))
        .collect();
    for sign in [-1.0, 1.0] {
        out.push((
            Geometry {
                rotation_rad: geometry.rotation_rad + sign * dtheta,
                ..*geometry
            },
            (0.0, 0.0),
        ));
    }
    out
}

/// Per-mode 1-sigma spread (rad RMS) of the estimate of `img` over [`perturbations`]. The
/// nine translations reuse one set of disc masks moved by whole pixels; only the two
/// rotations need masks of their own.
pub fn spread(
    img: &Array2<f64>,
    sensor: &Sensor,
    rm: &ResponseMatrix,
    geometry: &Geometry,
    shift_px: (f64, f64),
    background: f64,
) -> Vec<f64> {
    let base = copy_discs(
        &sensor.aperture_centres_lod(),
        geometry,
        shift_px,
        sensor.aperture_radius_lod(),
    );
    spread_from(img, &base, sensor, rm, geometry, shift_px, background)
}

/// [`spread`] with the unperturbed mask's discs already made (by the photometry).
pub fn spread_from(
    img: &Array2<f64>,
    base: &[Disc],
    sensor: &Sensor,
    rm: &ResponseMatrix,
    geometry: &Geometry,
    shift_px: (f64, f64),
    background: f64,
) -> Vec<f64> {
    let positions = sensor.aperture_centres_lod();
    let r = sensor.aperture_radius_lod();
    let estimate = |discs: &[Disc], dx: i64, dy: i64| {
        rm.reconstruct(&metric(&disc_fluxes(img, discs, dx, dy, background)))
    };
    let mut estimates: Vec<Vec<f64>> = Vec::with_capacity(11);
    for (g, d) in perturbations(sensor, geometry) {
        if g == *geometry {
            estimates.push(estimate(base, d.0 as i64, d.1 as i64));
        } else {
            let rotated = copy_discs(&positions, &g, (shift_px.0 + d.0, shift_px.1 + d.1), r);
            estimates.push(estimate(&rotated, 0, 0));
        }
    }
    let n = estimates.len() as f64;
    (0..sensor.basis.len())
        .map(|k| {
            let mean = estimates.iter().map(|e| e[k]).sum::<f64>() / n;
            (estimates.iter().map(|e| (e[k] - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        })
        .collect()
}
