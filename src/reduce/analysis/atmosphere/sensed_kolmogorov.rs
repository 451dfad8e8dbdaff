//! Noll's Kolmogorov spectrum as the sensor reads it. A seeing-limited frame carries about
//! 1 rad of residual phase at D/r0 ~ 4: the response is far from linear there, the unsensed
//! modes' halo dilutes every pair, and in broadband each disc averages the copy's spectrum,
//! so the variance of a mode's reading is well below Noll's variance of the mode. The fit
//! of `(D/r0)` therefore goes through the sensor: Kolmogorov screens of a trial `D/r0`, added
//! to the static aberration, are propagated through the band onto the discs the reduction
//! used, reconstructed with its response, and the variance of each mode's reading across the
//! screens is compared with the frames'. The reduction's mask follows the centroid of the
//! zeroth order in a window (iterated, as the register stage does), which is neither the
//! Zernike nor the gradient tilt of the phase: the difference is mostly coma, and it moves
//! the mask against the copies. So every modelled frame is registered the same way: its
//! zeroth order is propagated, its windowed centroid found, and that tilt taken out.

use crate::optics::focal::FocalGrid;
use crate::optics::propagate::{Band, Propagator, PupilPhase};
use crate::reduce::analysis::atmosphere::statistics::sample_variance;
use crate::reduce::analysis::seeing::independent_kolmogorov_screens;
use crate::reduce::stages::photometry::fluxes::metric;
use crate::sensing::ResponseMatrix;
use crate::sensing::Sensor;
use ndarray::Array2;
use rayon::prelude::*;

/// The screens' seed: fixed, so the same frames give the same fit.
const SEED: u64 = 0xd0_5e_e1;
/// The searched range of `D/r0`, the coarse log grid over it (a factor 1.93 a step), and the
/// fine grid across the two coarse steps around the best point (a factor 1.18 a step).
const D_OVER_R0_RANGE: (f64, f64) = (0.3, 30.0);
const COARSE_POINTS: usize = 8;
const FINE_PER_COARSE: usize = 4;
/// Samples of the interpolated misfit across the fine grid.
const DENSE_SAMPLES: usize = 801;

/// Windowed-centroid registration of a modelled frame's zeroth order.
struct Registration {
    propagator: Propagator,
    patch: FocalGrid,
    radius_lod: f64,
}

/// Centroid iterations, as the register stage's, and the centroid patch's samples per
/// lambda0/D.
const CENTROID_ITERATIONS: usize = 5;
const CENTROID_SAMPLING: f64 = 2.0;

impl Registration {
    fn new(sensor: &Sensor, band: Band, radius_lod: f64) -> Self {
        // room for the window to follow a centroid up to 2 lambda0/D off axis, at 2 samples
        // per lambda0/D: a seeing-limited core's centroid needs no finer
        let patch = FocalGrid::patch(CENTROID_SAMPLING, (0.0, 0.0), radius_lod + 2.0);
        let propagator = Propagator::new(
            sensor.grid,
            sensor.aperture.clone(),
            std::slice::from_ref(&patch),
            band,
        );
        Self {
            propagator,
            patch,
            radius_lod,
        }
    }

    /// The windowed centroid (lambda0/D) of the zeroth order through `geometric` and `opd`.
    fn centroid(&self, geometric: &Array2<f64>, opd: &Array2<f64>) -> (f64, f64) {
        let img = self
            .propagator
            .intensity(PupilPhase {
                geometric: Some(geometric),
                opd_rad: Some(opd),
            })
            .remove(0);
        let mut c = (0.0, 0.0);
        for _ in 0..CENTROID_ITERATIONS {
            let (mut w, mut su, mut sv) = (0.0, 0.0, 0.0);
            for ((j, i), v) in img.indexed_iter() {
                let (u, vv) = (self.patch.u(i), self.patch.v(j));
                if (u - c.0).powi(2) + (vv - c.1).powi(2) <= self.radius_lod * self.radius_lod {
                    w += v;
                    su += v * u;
                    sv += v * vv;
                }
            }
            if w <= 0.0 {
                break;
            }
            c = (su / w, sv / w);
        }
        c
    }
}

/// The sensor, as the reduction observed through it, and an ensemble of unit screens.
pub struct SensedKolmogorov<'a> {
    sensor: &'a Sensor,
    /// `None`: the mask stayed put (no register stage).
    registration: Option<Registration>,
    rm: &'a ResponseMatrix,
    /// Screens at `D/r0 = 1` (rad at lambda0).
    unit: Vec<Array2<f64>>,
    static_phase: Array2<f64>,
}

/// The fitted `D/r0` and the modelled variances there.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SensedFit {
    pub d_over_r0: f64,
    /// The modelled reading variance per mode (rad^2) at the fitted `D/r0`.
    pub variances: Vec<f64>,
    /// RMS of `ln(measured / modelled)` over the modes.
    pub log_rms_residual: f64,
    pub screens: usize,
}

impl<'a> SensedKolmogorov<'a> {
    /// `sensor` observed as the frames were (disc placement) through `band`, `rm` the
    /// reduction's response, `static_coeffs` the static aberration (rad RMS at lambda0 per
    /// sensed mode), `window_lod` the register stage's centroid window radius (lambda0/D;
    /// `None` without one).
    pub fn new(
        sensor: &'a Sensor,
        band: Band,
        rm: &'a ResponseMatrix,
        static_coeffs: &[f64],
        window_lod: Option<f64>,
        count: usize,
    ) -> Self {
        Self {
            sensor,
            registration: window_lod.map(|r| Registration::new(sensor, band, r)),
            rm,
            unit: independent_kolmogorov_screens(sensor, 1.0, count, SEED),
            static_phase: sensor.modal_phase(static_coeffs),
        }
    }

    /// The variance of every mode's reading across the screens scaled to `d_over_r0`.
    pub fn variances(&self, d_over_r0: f64) -> Vec<f64> {
        let k = d_over_r0.powf(5.0 / 6.0);
        let readings: Vec<Vec<f64>> = self
            .unit
            .par_iter()
            .map(|s| {
                let mut phase = s * k + &self.static_phase;
                // the mask follows the zeroth order's centroid: take out its tilt
                if let Some(r) = &self.registration {
                    let (cu, cv) = r.centroid(self.sensor.pupil_phase(), &phase);
                    let tau = std::f64::consts::TAU;
                    phase -= &self.sensor.grid.map(|x, y| tau * (cu * x + cv * y));
                }
                let f = self.sensor.fluxes(Some(&phase));
                self.rm.reconstruct(&metric(&f.pairs()))
            })
            .collect();
        (0..self.sensor.basis.len())
            .map(|m| sample_variance(&readings.iter().map(|r| r[m]).collect::<Vec<_>>()))
            .collect()
    }

    /// The `D/r0` whose modelled variances best match `measured` (least squares in log over
    /// the modes). Every modelled point costs a pass over the screens, so the search is a
    /// coarse log grid over the range, then a fine one across the two coarse steps around its
    /// best point, where each mode's `ln var` is interpolated (cubic in `ln D/r0`, through the
    /// four nearest fine points) and the misfit minimised densely. The fine steps of 18 % keep
    /// the interpolation's error far below the screens' sampling noise.
    pub fn fit(&self, measured: &[f64]) -> Option<SensedFit> {
        if measured.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return None;
        }
        let log_var =
            |x: f64| -> Vec<f64> { self.variances(x.exp()).iter().map(|v| v.ln()).collect() };
        let log_measured: Vec<f64> = measured.iter().map(|v| v.ln()).collect();
        let misfit = |model: &[f64]| -> f64 {
            let n = model.len() as f64;
            (log_measured
                .iter()
                .zip(model)
                .map(|(m, v)| (m - v).powi(2))
                .sum::<f64>()
                / n)
                .sqrt()
        };
        let (lo, hi) = (D_OVER_R0_RANGE.0.ln(), D_OVER_R0_RANGE.1.ln());
        let step = (hi - lo) / (COARSE_POINTS - 1) as f64;
        let coarse: Vec<Vec<f64>> = (0..COARSE_POINTS)
            .map(|i| log_var(lo + step * i as f64))
            .collect();
        let best = (0..COARSE_POINTS)
            .min_by(|&a, &b| misfit(&coarse[a]).total_cmp(&misfit(&coarse[b])))?;
        let (first, last) = (best.saturating_sub(1), (best + 1).min(COARSE_POINTS - 1));
        let fine_step = step / FINE_PER_COARSE as f64;
        let nodes: Vec<(f64, Vec<f64>)> = (0..=(last - first) * FINE_PER_COARSE)
            .map(|i| {
                let x = lo + step * first as f64 + fine_step * i as f64;
                let v = if i % FINE_PER_COARSE == 0 {
                    coarse[first + i / FINE_PER_COARSE].clone()
                } else {
                    log_var(x)
                };
                (x, v)
            })
            .collect();
        let (x0, x1) = (nodes[0].0, nodes[nodes.len() - 1].0);
        let (x, model) = (0..DENSE_SAMPLES)
            .map(|i| {
                let x = x0 + (x1 - x0) * i as f64 / (DENSE_SAMPLES - 1) as f64;
                (x, cubic_through_nearest(&nodes, x))
            })
            .min_by(|a, b| misfit(&a.1).total_cmp(&misfit(&b.1)))?;
        Some(SensedFit {
            d_over_r0: x.exp(),
            log_rms_residual: misfit(&model),
            variances: model.iter().map(|v| v.exp()).collect(),
            screens: self.unit.len(),
        })
    }
}

/// Lagrange's cubic through the four nodes nearest `x` (fewer where there are fewer), per
/// component.
fn cubic_through_nearest(nodes: &[(f64, Vec<f64>)], x: f64) -> Vec<f64> {
    let k = nodes.len().min(4);
    let near = nodes
        .iter()
        .position(|n| n.0 >= x)
        .unwrap_or(nodes.len())
        .saturating_sub(k / 2)
        .min(nodes.len() - k);
    let used = &nodes[near..near + k];
    let mut out = vec![0.0; used[0].1.len()];
    for (i, (xi, vi)) in used.iter().enumerate() {
        let w: f64 = used
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, (xj, _))| (x - xj) / (xi - xj))
            .product();
        out.iter_mut().zip(vi).for_each(|(o, v)| *o += w * v);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::Design;
    use std::path::PathBuf;

    #[test]
    fn modelled_variances_grow_with_d_over_r0_and_the_fit_inverts_them() {
        // the WHT design (b = 1.5 rad) of the broadband seeing run
        let p =
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/designs/wht-hmws-zernike6.toml");
        let s = Sensor::build(&Design::from_file(&p).unwrap()).unwrap();
        let rm = s.calibrate();
        let model = SensedKolmogorov::new(&s, Band::monochromatic(), &rm, &[0.0; 6], Some(4.0), 16);
        let (v2, v4) = (model.variances(2.0), model.variances(4.0));
        for k in 0..6 {
            // more turbulence, more variance in every mode's reading; not as Noll's 3.2x
            // from D/r0 2 to 4 but 1.3-4x (saturation, and cross-talk of unsensed modes)
            assert!(v4[k] > 1.1 * v2[k], "mode {k}: {} -> {}", v2[k], v4[k]);
        }
        // the search: the model's own variances at D/r0 = 3 come back as 3 (the golden
        // sections close to 0.2 %)
        let fit = model.fit(&model.variances(3.0)).unwrap();
        assert!(
            (fit.d_over_r0 / 3.0 - 1.0).abs() < 0.01,
            "{}",
            fit.d_over_r0
        );
        assert!(fit.log_rms_residual < 0.01, "{}", fit.log_rms_residual);
    }
}
