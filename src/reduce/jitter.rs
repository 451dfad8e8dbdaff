//! The aperture-mask jitter error (paper Sec. 4.2, PHYSICS.md Sec. 8): for each mode, the
//! 1-sigma spread of the estimate over the complete set of 1-pixel translations of the mask
//! (dx, dy in {-1, 0, 1}) and the two rotations that move the outermost aperture by one pixel.

use super::photometry::reconstruct;
use super::register::Geometry;
use crate::design::Sensor;
use crate::sensing::ResponseMatrix;
use ndarray::Array2;

/// The 11 perturbed mask placements: 9 translations and 2 rotations.
pub fn perturbations(sensor: &Sensor, geometry: &Geometry) -> Vec<(Geometry, (f64, f64))> {
    let reach_px = sensor
        .copies
        .iter()
        .map(|c| c.position_lod.0.hypot(c.position_lod.1))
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

/// Per-mode 1-sigma spread (rad RMS) of the estimate of `img` over [`perturbations`].
pub fn spread(
    img: &Array2<f64>,
    sensor: &Sensor,
    rm: &ResponseMatrix,
    geometry: &Geometry,
    shift_px: (f64, f64),
    background: f64,
) -> Vec<f64> {
    let estimates: Vec<Vec<f64>> = perturbations(sensor, geometry)
        .iter()
        .map(|(g, d)| {
            reconstruct(
                img,
                sensor,
                rm,
                g,
                (shift_px.0 + d.0, shift_px.1 + d.1),
                background,
            )
        })
        .collect();
    let n = estimates.len() as f64;
    (0..sensor.basis.len())
        .map(|k| {
            let mean = estimates.iter().map(|e| e[k]).sum::<f64>() / n;
            (estimates.iter().map(|e| (e[k] - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        })
        .collect()
}
