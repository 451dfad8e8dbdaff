//! The forward model of broadband spectral bins. A bin's disc at `u_k lambda_b / lambda0`
//! collects the copy's light of every wavelength whose core reaches it (about +-70 nm in
//! Bessel R at 14 lambda0/D), and a + and a - copy spread that light differently (their
//! biases differ), so where the spectrum slopes the bin's metric is biased and the design's
//! lambda0 response misreads it. The model propagates the sensor through the band, with the
//! measured spectral weights, onto every bin's discs at once:
//! - the weights come from the copies' summed flux per bin, deconvolved (Richardson-Lucy)
//!   with the bins' monochromatic kernel;
//! - a static OPD `c` (rad RMS at lambda0 per mode, so `a_k(lambda) = c_k lambda0 / lambda`
//!   and `W_k = c_k lambda0 / 2 pi`) is fitted to all bins' metrics (Gauss-Newton, chord
//!   Jacobian at zero, bins weighted by their flux: photon noise);
//! - each bin's own `a_k(lambda)` is the fit moved by that bin's residual through its rows of
//!   the Jacobian: the Newton step of the bin alone, so a bin that disagrees with `1/lambda`
//!   shows it;
//! - under seeing every aperture's flux is summed over an ensemble of tip-tilt-free
//!   Kolmogorov screens ([`crate::reduce::analysis::seeing::screens`]), as the frames' fluxes are summed.

use crate::optics::propagate::{Band, Wavelength};
use crate::reduce::stages::photometry::fluxes::metric;
use crate::sensing::Sensor;
use nalgebra::{DMatrix, DVector};
use ndarray::Array2;
use rayon::prelude::*;

/// Richardson-Lucy iterations for the spectral weights: the kernel is banded and positive;
/// by this many the estimate has stopped moving at the per-cent level.
const DECONVOLUTION_ITERATIONS: usize = 2000;
/// Finite-difference step (rad RMS at lambda0) of the Jacobian: the design's calibration
/// amplitude scale, in the linear part of the response.
const JACOBIAN_STEP_RAD: f64 = 0.1;
/// Gauss-Newton iterations and the step (rad) below which the fit has converged: far below
/// the photon-noise error of a night's spectrum.
const MAX_ITERATIONS: usize = 12;
const CONVERGED_RAD: f64 = 1e-5;

/// The band of photon weights `weights` at `centres_nm` (negligible ones left out).
pub fn band_of(centres_nm: &[f64], weights: &[f64], lambda0_nm: f64) -> Band {
    Band {
        wavelengths: centres_nm
            .iter()
            .zip(weights)
            .filter(|(_, &w)| w > 1e-4)
            .map(|(&l, &w)| Wavelength {
                ratio: l / lambda0_nm,
                weight: w,
            })
            .collect(),
    }
}

/// The sensor through `band` with every bin's discs.
fn binned(sensor: &Sensor, band: Band, discs_nm: &[f64]) -> Sensor {
    sensor.clone().observed_in_bins(band, discs_nm)
}

/// Per-aperture fluxes `(I+, I-)`, bin-major, summed over `screens` (none: no seeing).
fn fluxes(sensor: &Sensor, opd: Option<&Array2<f64>>, screens: &[Array2<f64>]) -> Vec<(f64, f64)> {
    if screens.is_empty() {
        return sensor.fluxes(opd).pairs();
    }
    let each: Vec<Vec<(f64, f64)>> = screens
        .par_iter()
        .map(|s| {
            let phase = match opd {
                Some(o) => s + o,
                None => s.clone(),
            };
            sensor.fluxes(Some(&phase)).pairs()
        })
        .collect();
    // summed serially in screen order: the same bytes whatever the thread count
    let mut sum = vec![(0.0, 0.0); each[0].len()];
    for e in &each {
        for (s, (p, m)) in sum.iter_mut().zip(e) {
            s.0 += p;
            s.1 += m;
        }
    }
    sum
}

/// Copies' summed flux in the discs of bin `b` per unit photon weight at `lambda_j`, seen
/// through `screens`: `k[b][j]`. A one-wavelength band is normalised to a PSF peak of 1, so
/// its total flux goes as `(lambda/lambda0)^2`; dividing by that puts every wavelength on one
/// photon scale.
fn kernel(sensor: &Sensor, centres_nm: &[f64], screens: &[Array2<f64>]) -> Vec<Vec<f64>> {
    let lambda0 = sensor.design.wavelength_nm;
    let per_bin = sensor.basis.len();
    let columns: Vec<Vec<f64>> = centres_nm
        .par_iter()
        .map(|&l| {
            let ratio = l / lambda0;
            let band = Band {
                wavelengths: vec![Wavelength { ratio, weight: 1.0 }],
            };
            let f = fluxes(&binned(sensor, band, centres_nm), None, screens);
            f.chunks(per_bin)
                .map(|bin| bin.iter().map(|(p, m)| p + m).sum::<f64>() / (ratio * ratio))
                .collect()
        })
        .collect();
    (0..centres_nm.len())
        .map(|b| columns.iter().map(|c| c[b]).collect())
        .collect()
}

/// Relative photon weights at the bin centres whose light, spread over the bins as the
/// sensor spreads it through `screens`, gives the measured per-bin copy flux `flux`
/// (negative noise is read as zero). Normalised to a peak of 1.
pub fn spectral_weights(
    sensor: &Sensor,
    centres_nm: &[f64],
    flux: &[f64],
    screens: &[Array2<f64>],
) -> Vec<f64> {
    let k = kernel(sensor, centres_nm, screens);
    let f: Vec<f64> = flux.iter().map(|v| v.max(0.0)).collect();
    let n = f.len();
    let column: Vec<f64> = (0..n).map(|j| (0..n).map(|b| k[b][j]).sum()).collect();
    let mut w: Vec<f64> = (0..n).map(|j| f[j] / column[j].max(1e-300)).collect();
    for _ in 0..DECONVOLUTION_ITERATIONS {
        let model: Vec<f64> = (0..n)
            .map(|b| (0..n).map(|j| k[b][j] * w[j]).sum())
            .collect();
        w = (0..n)
            .map(|j| {
                let back: f64 = (0..n)
                    .filter(|&b| model[b] > 0.0)
                    .map(|b| k[b][j] * f[b] / model[b])
                    .sum();
                w[j] * back / column[j].max(1e-300)
            })
            .collect();
    }
    let peak = w.iter().copied().fold(0.0, f64::max);
    if peak > 0.0 {
        w.iter_mut().for_each(|v| *v /= peak);
    }
    w
}

/// The fitted static OPD.
#[derive(Debug, Clone)]
pub struct BandFit {
    /// `c_k`, rad RMS at lambda0.
    pub c: Vec<f64>,
    /// 1-sigma errors of `c_k` (from the fit's residual scatter).
    pub error: Vec<f64>,
    /// `a[bin][mode]` (rad RMS at the bin's wavelength); NaN in bins not used.
    pub a: Vec<Vec<f64>>,
}

/// The bins' forward model under measured spectral weights and seeing screens.
pub struct BandModel<'a> {
    sensor: Sensor,
    centres_nm: Vec<f64>,
    screens: &'a [Array2<f64>],
    /// `d I_(b,i) / d c_k` at zero, bin-major rows.
    jacobian: DMatrix<f64>,
    zero: Vec<f64>,
}

impl<'a> BandModel<'a> {
    /// The model for spectral weights `weights` at `centres_nm`, seen through `screens`
    /// (OPD, rad at lambda0; none: diffraction-limited).
    pub fn new(
        sensor: &Sensor,
        centres_nm: &[f64],
        weights: &[f64],
        screens: &'a [Array2<f64>],
    ) -> Self {
        let band = band_of(centres_nm, weights, sensor.design.wavelength_nm);
        let mut model = Self {
            sensor: binned(sensor, band, centres_nm),
            centres_nm: centres_nm.to_vec(),
            screens,
            jacobian: DMatrix::zeros(0, 0),
            zero: Vec::new(),
        };
        let n = sensor.basis.len();
        model.zero = model.metrics(&vec![0.0; n]);
        let columns: Vec<Vec<f64>> = (0..n)
            .into_par_iter()
            .map(|k| {
                let mut c = vec![0.0; n];
                c[k] = JACOBIAN_STEP_RAD;
                let p = model.metrics(&c);
                p.iter()
                    .zip(&model.zero)
                    .map(|(p, z)| (p - z) / JACOBIAN_STEP_RAD)
                    .collect()
            })
            .collect();
        model.jacobian = DMatrix::from_fn(model.zero.len(), n, |i, k| columns[k][i]);
        model
    }

    /// Every bin's modelled metric (bin-major) for the static OPD `c` (rad RMS at lambda0).
    pub fn metrics(&self, c: &[f64]) -> Vec<f64> {
        let phase = self.sensor.modal_phase(c);
        metric(&fluxes(&self.sensor, Some(&phase), self.screens))
    }

    /// Fits `c` to `measured` (bin-major metrics) over the bins with `weight > 0`; `None`
    /// when the weighted Jacobian is singular or the fit does not settle.
    pub fn fit(&self, measured: &[f64], weight: &[f64]) -> Option<BandFit> {
        let n = self.sensor.basis.len();
        let nb = self.centres_nm.len();
        let w: Vec<f64> = (0..nb * n).map(|i| weight[i / n].max(0.0)).collect();
        let jw = DMatrix::from_fn(nb * n, n, |i, k| self.jacobian[(i, k)] * w[i].sqrt());
        let normal = jw.transpose() * &jw;
        let inverse = normal.clone().try_inverse()?;
        let mut c = vec![0.0; n];
        let mut model = self.zero.clone();
        let residual = |model: &[f64]| -> DVector<f64> {
            DVector::from_fn(nb * n, |i, _| (measured[i] - model[i]) * w[i].sqrt())
        };
        let mut settled = false;
        for _ in 0..MAX_ITERATIONS {
            let step = &inverse * (jw.transpose() * residual(&model));
            c.iter_mut().zip(step.iter()).for_each(|(c, s)| *c += s);
            model = self.metrics(&c);
            if step.iter().all(|s| s.abs() < CONVERGED_RAD) {
                settled = true;
                break;
            }
        }
        if !settled || c.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let r = residual(&model);
        let used = w.iter().filter(|v| **v > 0.0).count();
        let scatter = r.norm_squared() / (used.saturating_sub(n).max(1)) as f64;
        let error = (0..n).map(|k| (inverse[(k, k)] * scatter).sqrt()).collect();
        let a = (0..nb)
            .map(|b| {
                let rows = self.jacobian.rows(b * n, n).clone_owned();
                let scale = self.sensor.design.wavelength_nm / self.centres_nm[b];
                match (weight[b] > 0.0, rows.try_inverse()) {
                    (true, Some(inv)) => {
                        let d = DVector::from_fn(n, |i, _| measured[b * n + i] - model[b * n + i]);
                        let own = inv * d;
                        (0..n).map(|k| (c[k] + own[k]) * scale).collect()
                    }
                    _ => vec![f64::NAN; n],
                }
            })
            .collect();
        Some(BandFit { c, error, a })
    }
}
