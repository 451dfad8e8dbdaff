//! Broadband radial spectral binning (paper Sec. 4.3, PHYSICS.md Sec. 8). In broadband light
//! every copy is a radial spectrum: the light of wavelength `lambda` lands at
//! `u_k lambda / lambda0` with a core of `1.22 lambda / D`. For each wavelength bin the
//! photometric discs follow it there, so one frame gives `I_k+-(lambda)` per bin. A disc also
//! collects the neighbouring wavelengths, so the bins are read through their forward model
//! ([`crate::reduce::analysis::spectral::model`]) under the measured spectrum: `a_k(lambda)` in radians at the
//! bin's wavelength. A physical wavefront error of `W_k` nm reads `a_k(lambda) = 2 pi W_k /
//! lambda`.

pub mod model;

use crate::io::json::{nan_pairs_from_nulls, nan_rows_from_nulls, nans_from_nulls};
use crate::reduce::analysis::seeing::screens;
use crate::reduce::analysis::spectral::model::{spectral_weights, BandModel};
use crate::reduce::reduction::{Model, ReducedArchive};
use crate::reduce::stage::FrameRecord;
use crate::reduce::stages::photometry::fluxes::metric;
use crate::reduce::stages::spectral::BinFluxes;
pub use crate::reduce::stages::spectral::SpectralParams;
use crate::reduce::stages::strehl::StrehlReading;
use crate::reduce::stages::Seeing;
use serde::{Deserialize, Serialize};

/// Bin centres (nm) of width `step` across `[from, to]`.
pub fn bin_centres(from: f64, to: f64, step: f64) -> Vec<f64> {
    let n = ((to - from) / step).floor().max(0.0) as usize;
    (0..n).map(|i| from + (i as f64 + 0.5) * step).collect()
}

/// The binned result of many frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Spectrum {
    #[serde(deserialize_with = "nans_from_nulls")]
    pub centres_nm: Vec<f64>,
    /// The copies' summed flux per bin over its largest value.
    #[serde(deserialize_with = "nans_from_nulls")]
    pub bin_flux: Vec<f64>,
    /// Relative transmission (photon weight) at the bin centres: `bin_flux` deconvolved
    /// with the bins' spread of monochromatic light, peak 1.
    #[serde(deserialize_with = "nans_from_nulls")]
    pub transmission: Vec<f64>,
    /// `a[bin][mode]`, radians RMS at the bin's wavelength (NaN in bins where the transmission is
    /// under 5 % of its peak, or where the fit fails).
    #[serde(deserialize_with = "nan_rows_from_nulls")]
    pub a: Vec<Vec<f64>>,
    /// The turbulent residual (rad RMS at lambda0) the bins' model was seen through.
    pub seeing_rad: Option<f64>,
    /// Per mode, `W_k` (nm) of the fit `a_k(lambda) = 2 pi W_k / lambda` to every lit bin's
    /// metric, and its 1-sigma error.
    #[serde(deserialize_with = "nan_pairs_from_nulls")]
    pub w_nm: Vec<(f64, f64)>,
}

/// One mode's static OPD in `spectral.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeOpd {
    pub mode: String,
    #[serde(deserialize_with = "crate::io::json::nan_from_null")]
    pub w_nm: f64,
    #[serde(deserialize_with = "crate::io::json::nan_from_null")]
    pub error_nm: f64,
}

/// `spectral.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpectralSummary {
    pub bin_nm: f64,
    pub lambda0_nm: f64,
    pub fit: String,
    pub seeing_rad: Option<f64>,
    pub w_nm: Vec<ModeOpd>,
    pub spectrum: Spectrum,
}

impl SpectralSummary {
    /// The summary of `s`, binned as `p` says, for a design of `lambda0` and modes `labels`.
    pub fn new(s: &Spectrum, p: &SpectralParams, lambda0: f64, labels: &[String]) -> Self {
        Self {
            bin_nm: p.bin_nm,
            lambda0_nm: lambda0,
            fit: "static OPD W_k (a_k(lambda) = 2 pi W_k / lambda) fitted to every bin's metric through the bins' forward model under the deconvolved transmission, bins weighted by their transmission, those under 5 % of its peak left out".into(),
            seeing_rad: s.seeing_rad,
            w_nm: labels
                .iter()
                .zip(&s.w_nm)
                .map(|(id, (w, e))| ModeOpd {
                    mode: id.clone(),
                    w_nm: *w,
                    error_nm: *e,
                })
                .collect(),
            spectrum: s.clone(),
        }
    }
}

/// RMS of the accepted frames' Marechal error (rad), if the Strehl stage ran.
fn rms_marechal(frames: &[&FrameRecord]) -> Option<f64> {
    let v: Vec<f64> = frames
        .iter()
        .filter(|f| f.rejection.is_none())
        .filter_map(|f| f.get::<StrehlReading>().map(|s| s.sigma_s))
        .filter(|s| s.is_finite())
        .map(|s| s * s)
        .collect();
    (!v.is_empty()).then(|| (v.iter().sum::<f64>() / v.len() as f64).sqrt())
}

/// The spectrum of `a`'s frames binned as `p` says, its model seen through the seeing `p`
/// names; `None` when no frame has spectral bins.
pub fn analyse(a: &ReducedArchive, p: &SpectralParams) -> Option<Spectrum> {
    let centres = bin_centres(p.from_nm, p.to_nm, p.bin_nm);
    let frames: Vec<_> = a.rows.iter().collect();
    let seeing = match p.seeing {
        Seeing::None => None,
        Seeing::Measured => rms_marechal(&frames),
        Seeing::Rms(v) => Some(v),
    }
    .map(|sigma| (sigma, p.screens));
    spectrum(&frames, &a.setup.model, &centres, seeing)
}

/// Bins where the band's transmission is under this fraction of its peak are not fitted.
const MIN_TRANSMISSION: f64 = 0.05;

/// The seeing ensemble's seed: fixed, so the same frames give the same spectrum.
const SEEING_SEED: u64 = 0x5eed_b1b5;
/// Turbulence below this (rad RMS) is left out of the bins' model: it moves a bin's metric
/// by about sigma^2 / 10, under the photon noise of a night.
const MIN_SEEING_RAD: f64 = 0.1;
/// Passes refining the turbulent share of the Marechal error, and the change (rad) at which
/// it has settled: a 0.02 rad change moves the fitted W by well under a per cent.
const SEEING_PASSES: usize = 3;
const SEEING_SETTLED_RAD: f64 = 0.02;

/// Sums the bins of `frames` (accepted ones) and reconstructs every bin, through a model
/// seen through `seeing = (the frames' Marechal error, rad RMS at lambda0; screens)`, less
/// the fitted static part (`None`: diffraction-limited).
pub fn spectrum(
    frames: &[&FrameRecord],
    model: &Model,
    centres_nm: &[f64],
    seeing: Option<(f64, usize)>,
) -> Option<Spectrum> {
    let nb = centres_nm.len();
    let nm = model.sensor.basis.len();
    let mut sum = vec![vec![(0.0, 0.0); nm]; nb];
    let mut used = 0usize;
    let binned = frames
        .iter()
        .filter(|f| f.rejection.is_none())
        .filter_map(|f| f.get::<BinFluxes>())
        .filter(|b| b.0.len() == nb);
    for f in binned {
        for (b, bins) in f.0.iter().enumerate() {
            for (k, &(p, q)) in bins.iter().enumerate() {
                sum[b][k].0 += p;
                sum[b][k].1 += q;
            }
        }
        used += 1;
    }
    if used == 0 || nb == 0 {
        return None;
    }
    let flux: Vec<f64> = sum
        .iter()
        .map(|b| b.iter().map(|(p, q)| p + q).sum())
        .collect();
    let peak = flux.iter().copied().fold(f64::MIN, f64::max);
    let measured: Vec<f64> = sum.iter().flat_map(|b| metric(b)).collect();
    let fit_under = |sigma: f64| {
        let screens = match seeing {
            Some((_, count)) if sigma > 0.0 => screens(&model.sensor, sigma, count, SEEING_SEED),
            _ => Vec::new(),
        };
        let transmission = spectral_weights(&model.sensor, centres_nm, &flux, &screens);
        let band = BandModel::new(&model.sensor, centres_nm, &transmission, &screens);
        // bins weighted by their own wavelength's light; a bin where the band is under 5 %
        // of its peak holds mostly its neighbours' light and is left out
        let weight: Vec<f64> = transmission
            .iter()
            .map(|t| if *t > MIN_TRANSMISSION { *t } else { 0.0 })
            .collect();
        let fit = band.fit(&measured, &weight);
        (transmission, fit)
    };
    // The frames' Marechal error counts the static aberration too: the screens carry the
    // rest, sigma_turb^2 = sigma_S^2 - |c|^2 with `c` the fitted static OPD, refined until it
    // settles.
    let mut turbulence = 0.0;
    let (mut transmission, mut fit) = fit_under(0.0);
    if let Some((sigma, _)) = seeing {
        for _ in 0..SEEING_PASSES {
            let static_sq: f64 = fit
                .as_ref()
                .map_or(0.0, |f| f.c.iter().map(|c| c * c).sum());
            let next = (sigma * sigma - static_sq).max(0.0).sqrt();
            if next < MIN_SEEING_RAD || (next - turbulence).abs() < SEEING_SETTLED_RAD {
                break;
            }
            turbulence = next;
            (transmission, fit) = fit_under(turbulence);
        }
    }
    let to_nm = model.sensor.design.wavelength_nm / (2.0 * std::f64::consts::PI);
    let (a, w_nm) = match fit {
        Some(f) => (
            f.a,
            f.c.iter()
                .zip(&f.error)
                .map(|(c, e)| (c * to_nm, e * to_nm))
                .collect(),
        ),
        None => (vec![vec![f64::NAN; nm]; nb], vec![(f64::NAN, f64::NAN); nm]),
    };
    Some(Spectrum {
        centres_nm: centres_nm.to_vec(),
        bin_flux: flux.iter().map(|f| f / peak).collect(),
        transmission,
        seeing_rad: (turbulence > 0.0).then_some(turbulence),
        a,
        w_nm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twenty_nanometre_bins_tile_the_bessel_r_band() {
        let c = bin_centres(550.0, 900.0, 20.0);
        assert_eq!(c.len(), 17);
        assert_eq!((c[0], c[16]), (560.0, 880.0));
    }
}
