//! The aperture-mask jitter error (paper Sec. 4.2, PHYSICS.md Sec. 8): for each mode, the
//! 1-sigma spread of the estimate over the complete set of 1-pixel translations of the mask
//! (dx, dy in {-1, 0, 1}) and the two rotations that move the outermost aperture by one pixel.

use crate::io::pixels::Pixel;
use crate::reduce::stages::photometry::fluxes::{disc_fluxes, metric};
use crate::reduce::stages::photometry::masks::PlacedMasks;
use crate::reduce::stages::register::geometry::Geometry;
use crate::sensing::ResponseMatrix;
use crate::sensing::Sensor;
use ndarray::ArrayRef2;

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

/// Per-mode 1-sigma spread (rad RMS) of the estimate of `img` over [`perturbations`], the
/// masks built at `shift_px`.
pub fn spread<P: Pixel>(
    img: &ArrayRef2<P>,
    sensor: &Sensor,
    rm: &ResponseMatrix,
    geometry: &Geometry,
    shift_px: (f64, f64),
    background: f64,
) -> Vec<f64> {
    let masks = PlacedMasks::exact(sensor, geometry, shift_px);
    spread_placed(img, &masks, sensor, rm, background)
}

/// [`spread`] with the frame's masks already placed (by the photometry). The nine
/// translations move the unrotated discs by whole pixels; the two rotations have their own.
pub fn spread_placed<P: Pixel>(
    img: &ArrayRef2<P>,
    masks: &PlacedMasks,
    sensor: &Sensor,
    rm: &ResponseMatrix,
    background: f64,
) -> Vec<f64> {
    let (ox, oy) = masks.offset;
    let reading = |fluxes: Vec<(f64, f64)>| rm.reconstruct(&metric(&fluxes));
    // the nine translations (perturbations' first nine, in its order), measured together
    let around: Vec<[f64; 9]> = masks
        .set
        .base
        .iter()
        .map(|d| d.flux_around(img, ox, oy, background))
        .collect();
    let mut estimates: Vec<Vec<f64>> = (0..9)
        .map(|k| reading(around.chunks(2).map(|p| (p[0][k], p[1][k])).collect()))
        .collect();
    // then the rotations, with their own discs
    estimates.extend(
        masks
            .set
            .rotated
            .iter()
            .map(|discs| reading(disc_fluxes(img, discs, ox, oy, background))),
    );
    let n = estimates.len() as f64;
    (0..sensor.basis.len())
        .map(|k| {
            let mean = estimates.iter().map(|e| e[k]).sum::<f64>() / n;
            (estimates.iter().map(|e| (e[k] - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        })
        .collect()
}
