//! The photometric masks of a frame: the copies' discs at the frame's shift, and the two
//! rotated placements of the mask-jitter analysis ([`super::jitter`]), whose nine
//! translations reuse the unrotated discs moved by whole pixels.
//!
//! Building a disc's fractional pixel weights costs more than measuring with it, and a frame's
//! shift is continuous, so [`MaskCache`] places the masks at the shift rounded to a step
//! (`photometry.mask_step_px`, default 1/16 px) and keeps the masks of each sub-pixel
//! position, built once on first use and moved by whole pixels to where a frame needs them.
//! A step of 0 builds every frame's masks at its exact shift. The rounding moves an aperture
//! by at most half a step (1/32 px, 1/128 lambda0/D at 4 px per lambda0/D); the jitter
//! analysis's own perturbations are 1 px.

use super::jitter::perturbations;
use super::photometry::{copy_discs, Disc};
use super::reduction::Model;
use super::register::Geometry;
use crate::design::Sensor;
use std::sync::{Arc, OnceLock};

/// The discs a frame is measured with, before any whole-pixel move.
#[derive(Debug, Clone)]
pub struct MaskSet {
    /// The copies' discs, `[mode 0 +, mode 0 -, ...]`.
    pub base: Vec<Disc>,
    /// The discs of the jitter analysis's two rotated placements.
    pub rotated: Vec<Vec<Disc>>,
}

impl MaskSet {
    /// The masks of `sensor`'s copies placed by `geometry`, the frame shifted by `shift_px`.
    pub fn build(sensor: &Sensor, geometry: &Geometry, shift_px: (f64, f64)) -> Self {
        let (positions, r) = (sensor.aperture_centres_lod(), sensor.aperture_radius_lod());
        let base = copy_discs(&positions, geometry, shift_px, r);
        let rotated = perturbations(sensor, geometry)
            .into_iter()
            .filter(|(g, _)| g != geometry)
            .map(|(g, d)| copy_discs(&positions, &g, (shift_px.0 + d.0, shift_px.1 + d.1), r))
            .collect();
        Self { base, rotated }
    }
}

/// A frame's masks: a set of discs and the whole pixels to move them by.
#[derive(Debug, Clone)]
pub struct PlacedMasks {
    pub set: Arc<MaskSet>,
    /// `(columns, rows)`.
    pub offset: (i64, i64),
}

impl PlacedMasks {
    /// The masks built at exactly `shift_px`, not moved.
    pub fn exact(sensor: &Sensor, geometry: &Geometry, shift_px: (f64, f64)) -> Self {
        Self {
            set: Arc::new(MaskSet::build(sensor, geometry, shift_px)),
            offset: (0, 0),
        }
    }
}

/// Masks by sub-pixel position (see the module's docs).
pub struct MaskCache {
    /// Steps per pixel (0: exact placement, nothing kept).
    steps: usize,
    slots: Vec<OnceLock<Arc<MaskSet>>>,
}

impl MaskCache {
    /// A cache for masks placed to `step_px` (0: exact).
    pub fn new(step_px: f64) -> Self {
        let steps = if step_px > 0.0 {
            (1.0 / step_px).round().max(1.0) as usize
        } else {
            0
        };
        Self {
            steps,
            slots: (0..steps * steps).map(|_| OnceLock::new()).collect(),
        }
    }

    /// The masks of `model` for a frame shifted by `shift_px`.
    pub fn place(&self, model: &Model, shift_px: (f64, f64)) -> PlacedMasks {
        if self.steps == 0 {
            return PlacedMasks::exact(&model.sensor, &model.geometry, shift_px);
        }
        let n = self.steps as i64;
        let (qx, qy) = (
            (shift_px.0 * n as f64).round() as i64,
            (shift_px.1 * n as f64).round() as i64,
        );
        let (ix, fx) = (qx.div_euclid(n), qx.rem_euclid(n));
        let (iy, fy) = (qy.div_euclid(n), qy.rem_euclid(n));
        let slot = &self.slots[(fy * n + fx) as usize];
        let set = slot.get_or_init(|| {
            let step = 1.0 / n as f64;
            let at = (fx as f64 * step, fy as f64 * step);
            Arc::new(MaskSet::build(&model.sensor, &model.geometry, at))
        });
        PlacedMasks {
            set: set.clone(),
            offset: (ix, iy),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reduce::photometry::disc_fluxes;
    use ndarray::Array2;

    #[test]
    fn cached_masks_measure_what_masks_built_at_the_rounded_shift_do() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("data/designs/hmws-zernike6.toml");
        let sensor =
            crate::design::Sensor::build(&crate::design::Design::from_file(&path).unwrap())
                .unwrap();
        let rm = sensor.calibrate();
        let geometry = crate::reduce::register::Geometry {
            scale_px_per_lod: 4.0,
            rotation_rad: 0.01,
            offset_px: (128.0, 127.5),
        };
        let model = Model::new(Arc::new(sensor), Arc::new(rm), geometry);
        let img = Array2::from_shape_fn((256, 256), |(y, x)| ((x * 31 + y * 17) % 97) as f64);
        let cache = MaskCache::new(1.0 / 16.0);
        for shift in [(0.3, -1.61), (2.03, 0.97), (-0.52, 0.0)] {
            let placed = cache.place(&model, shift);
            let rounded = (
                (shift.0 * 16.0).round() / 16.0,
                (shift.1 * 16.0).round() / 16.0,
            );
            let direct = MaskSet::build(&model.sensor, &model.geometry, rounded);
            let (dx, dy) = placed.offset;
            let cached = disc_fluxes(&img, &placed.set.base, dx, dy, 0.0);
            let built = disc_fluxes(&img, &direct.base, 0, 0, 0.0);
            for (c, b) in cached.iter().zip(&built) {
                // the same weights moved by whole pixels: equal to rounding of the sums
                assert!(
                    (c.0 - b.0).abs() < 1e-9 * b.0.abs().max(1.0),
                    "{shift:?}: {c:?} {b:?}"
                );
                assert!(
                    (c.1 - b.1).abs() < 1e-9 * b.1.abs().max(1.0),
                    "{shift:?}: {c:?} {b:?}"
                );
            }
            assert_eq!(placed.set.rotated.len(), 2, "two rotated placements");
        }
        // the same sub-pixel position is built once
        let a = cache.place(&model, (0.25, 0.5));
        let b = cache.place(&model, (3.25, -1.5));
        assert!(Arc::ptr_eq(&a.set, &b.set));
        assert_eq!(b.offset.0 - a.offset.0, 3);
        assert_eq!(b.offset.1 - a.offset.1, -2);
        // a step of 0 places exactly
        let exact = MaskCache::new(0.0).place(&model, (0.3, -1.61));
        assert_eq!(exact.offset, (0, 0));
    }
}
