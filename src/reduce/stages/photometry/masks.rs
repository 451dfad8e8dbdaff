//! The photometric masks of a frame: the copies' discs at the frame's shift, and the two
//! rotated placements of the mask-jitter analysis ([`crate::reduce::stages::jitter::errors`]), whose nine
//! translations reuse the unrotated discs moved by whole pixels.
//!
//! Building a disc's fractional pixel weights costs more than measuring with it, and a disc's
//! weights depend only on where its centre falls within its pixel, so [`MaskCache`] rounds
//! every disc's centre to a step (`photometry.mask_step_px`, default 1/16 px) and keeps the
//! weights of each sub-pixel position ([`DiscShape`]: 256 at the default step, about 43 KB
//! for the shipped radius), built once on first use and shared by every disc of every frame
//! that falls there, moved by whole pixels to its place. A step of 0 builds every frame's
//! discs at their exact centres. The rounding moves an aperture by at most half a step in
//! each axis (1/32 px, 1/128 lambda0/D at 4 px per lambda0/D); the jitter analysis's own
//! perturbations are 1 px.

use crate::reduce::reduction::Model;
use crate::reduce::stages::jitter::errors::perturbations;
use crate::reduce::stages::photometry::fluxes::{copy_discs, Disc, DiscShape};
use crate::reduce::stages::register::geometry::Geometry;
use crate::sensing::Sensor;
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
    /// The weights of a disc centred at `(fx, fy) / steps` px, at `fy * steps + fx`.
    shapes: Vec<OnceLock<Arc<DiscShape>>>,
    /// The discs' centres for a frame without shift (px): the copies', then each rotated
    /// placement's; found on first use.
    centres: OnceLock<Centres>,
}

/// Disc centres of the unshifted frame, and the discs' radius (px).
struct Centres {
    base: Vec<(f64, f64)>,
    rotated: Vec<Vec<(f64, f64)>>,
    radius_px: f64,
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
            shapes: (0..steps * steps).map(|_| OnceLock::new()).collect(),
            centres: OnceLock::new(),
        }
    }

    /// The masks of `model` for a frame shifted by `shift_px`.
    pub fn place(&self, model: &Model, shift_px: (f64, f64)) -> PlacedMasks {
        if self.steps == 0 {
            return PlacedMasks::exact(&model.sensor, &model.geometry, shift_px);
        }
        let c = self.centres.get_or_init(|| {
            let (sensor, geometry) = (&model.sensor, &model.geometry);
            let positions = sensor.aperture_centres_lod();
            let centres = |g: &Geometry, d: (f64, f64)| {
                positions
                    .iter()
                    .map(|&u| {
                        let p = g.to_pixel(u);
                        (p.0 + d.0, p.1 + d.1)
                    })
                    .collect()
            };
            Centres {
                base: centres(geometry, (0.0, 0.0)),
                // the rotations keep the scale, so every disc has the copies' radius
                rotated: perturbations(sensor, geometry)
                    .into_iter()
                    .filter(|(g, _)| g != geometry)
                    .map(|(g, d)| centres(&g, d))
                    .collect(),
                radius_px: sensor.aperture_radius_lod() * geometry.scale_px_per_lod,
            }
        });
        let discs = |at: &[(f64, f64)]| -> Vec<Disc> {
            at.iter()
                .map(|p| self.disc((p.0 + shift_px.0, p.1 + shift_px.1), c.radius_px))
                .collect()
        };
        PlacedMasks {
            set: Arc::new(MaskSet {
                base: discs(&c.base),
                rotated: c.rotated.iter().map(|r| discs(r)).collect(),
            }),
            offset: (0, 0),
        }
    }

    /// The disc of `radius_px` centred at `centre` rounded to the step.
    fn disc(&self, centre: (f64, f64), radius_px: f64) -> Disc {
        let n = self.steps as i64;
        let split = |v: f64| {
            let q = (v * n as f64).round() as i64;
            (q.div_euclid(n), q.rem_euclid(n))
        };
        let ((ix, fx), (iy, fy)) = (split(centre.0), split(centre.1));
        let shape = self.shapes[(fy * n + fx) as usize].get_or_init(|| {
            let step = 1.0 / n as f64;
            Arc::new(DiscShape::new(
                (fx as f64 * step, fy as f64 * step),
                radius_px,
            ))
        });
        Disc::placed(shape.clone(), (ix, iy))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reduce::stages::photometry::fluxes::disc_fluxes;
    use ndarray::Array2;

    fn sensor_radius_px(model: &Model) -> f64 {
        model.sensor.aperture_radius_lod() * model.geometry.scale_px_per_lod
    }

    #[test]
    fn cached_masks_measure_what_discs_built_at_their_rounded_centres_do() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("data/designs/hmws-zernike6.toml");
        let sensor =
            crate::sensing::Sensor::build(&crate::design::Design::from_file(&path).unwrap())
                .unwrap();
        let rm = sensor.calibrate();
        let geometry = crate::reduce::stages::register::geometry::Geometry {
            scale_px_per_lod: 4.0,
            rotation_rad: 0.01,
            offset_px: (128.0, 127.5),
        };
        let model = Model::new(Arc::new(sensor), Arc::new(rm), geometry);
        let img = Array2::from_shape_fn((256, 256), |(y, x)| ((x * 31 + y * 17) % 97) as f64);
        let cache = MaskCache::new(1.0 / 16.0);
        let radius = sensor_radius_px(&model);
        for shift in [(0.3, -1.61), (2.03, 0.97), (-0.52, 0.0)] {
            let placed = cache.place(&model, shift);
            assert_eq!(placed.offset, (0, 0));
            // each disc is the disc built at its own centre rounded to 1/16 px
            let built: Vec<Disc> = model
                .sensor
                .aperture_centres_lod()
                .iter()
                .map(|&u| {
                    let p = model.geometry.to_pixel(u);
                    let round = |v: f64| (v * 16.0).round() / 16.0;
                    Disc::new((round(p.0 + shift.0), round(p.1 + shift.1)), radius)
                })
                .collect();
            let cached = disc_fluxes(&img, &placed.set.base, 0, 0, 0.0);
            let direct = disc_fluxes(&img, &built, 0, 0, 0.0);
            for (c, b) in cached.iter().zip(&direct) {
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
        // frames a whole number of pixels apart share every disc's weights
        let a = cache.place(&model, (0.25, 0.5));
        let b = cache.place(&model, (3.25, -1.5));
        for (da, db) in a.set.base.iter().zip(&b.set.base) {
            assert!(da.shares_weights(db));
        }
        // a step of 0 places exactly
        let exact = MaskCache::new(0.0).place(&model, (0.3, -1.61));
        assert_eq!(exact.offset, (0, 0));
    }
}
