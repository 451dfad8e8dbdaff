//! The atmospheric statistics of a seeing run: the correlation of `sigma_cMWS` with
//! `sigma_S`, its line and interval, the ratio of their means next to the Kolmogorov share
//! of the sensed modes, the modal spectrum's Noll fit with the implied D/r0, r0 and seeing
//! (through the sensor model, and directly), the modes' temporal spectra, and, when the
//! archive holds simulation truth, the correlation with the true errors. [`analyse`]
//! returns what `atmosphere.json` holds ([`AtmosphereSummary`]) and the tables and
//! pictures' data.

pub mod sensed_kolmogorov;
pub mod statistics;

use crate::io::json::{nan_from_null, nans_from_nulls};
use crate::optics::aperture::Telescope;
use crate::optics::modes::ModeId;
use crate::optics::propagate::Band;
use crate::reduce::analysis::atmosphere::sensed_kolmogorov::SensedKolmogorov;
use crate::reduce::analysis::atmosphere::statistics::{
    correlation, noll_variances, sample_variance, sensed_share, spectrum_scale, welch, Correlation,
};
use crate::reduce::analysis::spectral::model::band_of;
use crate::reduce::analysis::spectral::Spectrum;
use crate::reduce::reduction::{ReducedArchive, TrueFrame};
use crate::reduce::stage::Origin;
use crate::reduce::stages::strehl::StrehlReading;
use crate::reduce::stages::{no_columns, Invalid, Kind, Params};
use crate::sensing::Sensor;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct AtmosphereParams {
    /// For r0 and the seeing (default: the design's pupil or sub-aperture stop).
    pub pupil_diameter_m: Option<f64>,
    /// Welch segment length (frames).
    #[serde(default = "default_welch")]
    pub welch_frames: usize,
    /// Kolmogorov screens of the sensor-modelled spectrum the D/r0 fit goes through.
    #[serde(default = "default_atmosphere_screens")]
    pub screens: usize,
}

/// Independent screens: the modelled variances' sampling noise moved the fitted D/r0 by
/// +-15 % across seeds at 48 (in antithetic pairs from adjacent patches); at 256 independent
/// ones, by +-1 % (3.81-3.89 on the demo archive).
fn default_atmosphere_screens() -> usize {
    256
}

fn default_welch() -> usize {
    256
}

pub const KIND: Kind = Kind {
    name: "atmosphere",
    parse: crate::reduce::stages::parse::<AtmosphereParams>,
    columns: no_columns,
    columns_always: false,
    measures: &[],
    units: &[],
    required: false,
};

impl Params for AtmosphereParams {
    fn check(&self) -> Result<(), Invalid> {
        if self.screens < 4 {
            return Err(Invalid::new("screens", self.screens, "must be at least 4"));
        }
        if self.welch_frames < 8 {
            return Err(Invalid::new(
                "welch_frames",
                self.welch_frames,
                "must be at least 8",
            ));
        }
        if let Some(d) = self.pupil_diameter_m {
            Invalid::unless_positive("pupil_diameter_m", d)?;
        }
        Ok(())
    }
}

fn pupil_diameter(a: &ReducedArchive, p: &AtmosphereParams) -> Option<f64> {
    use crate::design::config::ApertureSpec;
    p.pupil_diameter_m
        .or(match &a.setup.sensor.design.aperture {
            ApertureSpec::SubAperture(_, stop) => Some(stop.diameter_m),
            ApertureSpec::Telescope(Telescope { diameter_m, .. }) => Some(*diameter_m),
            ApertureSpec::Circular => None,
        })
}

/// `lambda_eff / lambda0`: the wavelength the pipeline observes at (the design's unless
/// `wavelength_nm` is set), times the solved pixel scale over the nominal one (the copies of
/// a broadband run land where its effective wavelength puts them).
fn effective_ratio(a: &ReducedArchive) -> f64 {
    a.setup.sensor.observed_ratio() * solved_scale_ratio(a)
}

/// The solved pixel scale over the nominal one.
fn solved_scale_ratio(a: &ReducedArchive) -> f64 {
    a.setup.geometry.scale_px_per_lod / a.setup.nominal_scale_px_per_lod
}

/// The design's sensor as the frames saw it, and its band: through the spectral stage's
/// T(lambda) (or at the effective wavelength alone), with the discs where the solved
/// geometry put them.
fn observed_sensor(a: &ReducedArchive, spectrum: Option<&Spectrum>) -> (Sensor, Band) {
    let sensor = a.setup.sensor.as_ref().clone();
    let lambda0 = sensor.design.wavelength_nm;
    let lambda_eff = lambda0 * effective_ratio(a);
    let band = match spectrum {
        Some(s) => band_of(&s.centres_nm, &s.transmission, lambda0),
        None => band_of(&[lambda_eff], &[1.0], lambda0),
    };
    (sensor.observed_in_bins(band.clone(), &[lambda_eff]), band)
}

/// The static aberration under the turbulence (rad RMS at lambda0 per sensed mode): the
/// spectral fit's where there is one, else the frames' mean readings.
fn static_coefficients(spectrum: Option<&Spectrum>, means: &[f64], lambda0: f64) -> Vec<f64> {
    let from_w = spectrum.map(|s| {
        s.w_nm
            .iter()
            .map(|(w, _)| w * std::f64::consts::TAU / lambda0)
            .collect::<Vec<f64>>()
    });
    match from_w {
        Some(c) if c.len() == means.len() && c.iter().all(|v| v.is_finite()) => c,
        _ => means.to_vec(),
    }
}

/// `atmosphere.json`'s sensor-modelled Kolmogorov fit.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SensedModel {
    #[serde(deserialize_with = "nans_from_nulls")]
    pub variances_rad2: Vec<f64>,
    #[serde(deserialize_with = "nan_from_null")]
    pub log_rms_residual: f64,
    pub screens: usize,
    #[serde(deserialize_with = "nans_from_nulls")]
    pub static_rad: Vec<f64>,
}

/// `atmosphere.json`'s Noll spectrum fitted directly.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct LinearNoll {
    #[serde(deserialize_with = "nan_from_null")]
    pub d_over_r0_5_3: f64,
    #[serde(deserialize_with = "nan_from_null")]
    pub d_over_r0: f64,
    #[serde(deserialize_with = "nan_from_null")]
    pub log_rms_residual: f64,
    pub definition: String,
    pub seeing_arcsec_500nm: Option<f64>,
}

/// `atmosphere.json`'s modal spectrum (sensed modes that are Noll modes only).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ModalSpectrum {
    pub d_over_r0: Option<f64>,
    pub d_over_r0_definition: String,
    pub sensed_model: Option<SensedModel>,
    pub r0_m_at_lambda0: Option<f64>,
    pub seeing_arcsec_500nm: Option<f64>,
    pub linear_noll: LinearNoll,
    #[serde(deserialize_with = "nan_from_null")]
    pub flat_variance_rad2: f64,
    #[serde(deserialize_with = "nan_from_null")]
    pub flat_log_rms_residual: f64,
    pub pupil_diameter_m: Option<f64>,
    pub lambda0_nm: f64,
}

/// `atmosphere.json`'s comparison with a simulated archive's truth.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct AgainstTruth {
    pub correlation_sigma_cmws_true_sensed: Option<Correlation>,
    pub correlation_sigma_cmws_true_residual: Option<Correlation>,
    #[serde(deserialize_with = "nan_from_null")]
    pub mean_true_sensed_rad: f64,
    pub d_over_r0_of_true_coefficients: Option<f64>,
    pub d_over_r0_of_true_coefficients_definition: String,
}

/// `atmosphere.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct AtmosphereSummary {
    pub frames_used: usize,
    pub sigma_cmws_definition: String,
    pub sigma_s_definition: String,
    pub correlation_sigma_cmws_sigma_s: Option<Correlation>,
    #[serde(deserialize_with = "nan_from_null")]
    pub mean_sigma_cmws_rad: f64,
    #[serde(deserialize_with = "nan_from_null")]
    pub mean_sigma_s_rad: f64,
    #[serde(deserialize_with = "nan_from_null")]
    pub ratio_of_means: f64,
    pub kolmogorov_share_of_sensed_modes: Option<f64>,
    pub kolmogorov_share_definition: String,
    pub modal_spectrum: Option<ModalSpectrum>,
    pub truth: Option<AgainstTruth>,
}

/// The modes' variances against Noll's spectrum, for `modal_power.parquet` and its picture.
pub struct ModalPower {
    pub labels: Vec<String>,
    /// Measured reading variance per mode (rad^2).
    pub variance: Vec<f64>,
    /// Its 1-sigma error (rad^2): `var sqrt(2 / (N / tau - 1))` for Gaussian readings, `tau`
    /// the readings' integrated autocorrelation time (an upper bound for their squares').
    pub variance_error: Vec<f64>,
    /// Noll's variance per `(D/r0)^(5/3)`, NaN where the mode is not a Noll mode.
    pub noll_per_d_r0_5_3: Vec<f64>,
    /// The direct fit's `(D/r0)^(5/3)` (NaN without one).
    pub scale: f64,
    pub flat: Option<f64>,
    /// The sensed model's variances at its fitted D/r0.
    pub sensed: Option<(f64, Vec<f64>)>,
    /// The Noll index of every mode, when all are Noll modes.
    pub noll_modes: Option<Vec<usize>>,
}

/// One mode's Welch spectrum: `(frequency Hz, PSD rad^2/Hz)`.
pub struct TemporalPsd {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// Everything the atmosphere products show.
pub struct AtmosphereAnalysis {
    pub summary: AtmosphereSummary,
    pub power: ModalPower,
    pub psd: Vec<TemporalPsd>,
    pub rate_hz: f64,
    pub welch_frames: usize,
    /// `(sigma_cMWS, sigma_S)` of every accepted frame (rad).
    pub sigma_pairs: Vec<(f64, f64)>,
}

/// An accepted frame's reading.
struct Used<'a> {
    origin: &'a Origin,
    coeffs: &'a [f64],
    /// NaN without a Strehl stage.
    sigma_s: f64,
}

/// Each mode's variance error over the accepted readings `used` (see [`ModalPower`]).
fn variance_errors(used: &[Used], var: &[f64]) -> Vec<f64> {
    let mut m = crate::reduce::analysis::stacks::autocorr::LaggedMoments::new(var.len());
    for u in used {
        m.push(u.coeffs);
    }
    let n = used.len() as f64;
    var.iter()
        .enumerate()
        .map(|(k, v)| {
            let independent = n / m.integrated_time(k);
            if independent > 1.0 {
                v * (2.0 / (independent - 1.0)).sqrt()
            } else {
                f64::NAN
            }
        })
        .collect()
}

/// The statistics of `a`'s accepted frames; `spectrum` is the spectral stage's fit (for the
/// sensor model's band and static aberration), `window_lod` the register stage's centroid
/// window (lambda0/D).
pub fn analyse(
    a: &ReducedArchive,
    p: &AtmosphereParams,
    spectrum: Option<&Spectrum>,
    window_lod: Option<f64>,
) -> AtmosphereAnalysis {
    let sensor = &a.setup.sensor;
    let ids = sensor.basis.ids();
    let labels = a.labels();
    let used: Vec<Used> = a
        .readings()
        .map(|(r, x)| Used {
            origin: &r.origin,
            coeffs: &x.coeffs,
            sigma_s: r.get::<StrehlReading>().map_or(f64::NAN, |s| s.sigma_s),
        })
        .collect();
    let wfs: Vec<f64> = used
        .iter()
        .map(|r| r.coeffs.iter().map(|a| a * a).sum::<f64>().sqrt())
        .collect();
    let s: Vec<f64> = used.iter().map(|r| r.sigma_s).collect();
    let corr = correlation(&wfs, &s);
    let mean = |v: &[f64]| {
        let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        f.iter().sum::<f64>() / f.len().max(1) as f64
    };
    let noll_modes: Option<Vec<usize>> = ids
        .iter()
        .map(|i| match i {
            ModeId::Zernike(j) if *j >= 2 => Some(*j),
            _ => None,
        })
        .collect();
    // modal variances against Noll's spectrum
    let var: Vec<f64> = (0..ids.len())
        .map(|k| sample_variance(&used.iter().map(|r| r.coeffs[k]).collect::<Vec<_>>()))
        .collect();
    let lambda_nm = sensor.design.wavelength_nm;
    let diameter = pupil_diameter(a, p);
    // D/r0 through the sensor: Noll's Kolmogorov spectrum as the reduction reads it
    let means: Vec<f64> = (0..ids.len())
        .map(|k| mean(&used.iter().map(|r| r.coeffs[k]).collect::<Vec<_>>()))
        .collect();
    let sensed = match &noll_modes {
        Some(_) if used.len() > 2 => {
            let (observed, band) = observed_sensor(a, spectrum);
            let statics = static_coefficients(spectrum, &means, lambda_nm);
            // the register stage's window is in units of the solved scale
            let window = window_lod.map(|r| r * solved_scale_ratio(a));
            let rm = &a.setup.model.rm;
            SensedKolmogorov::new(&observed, band, rm, &statics, window, p.screens)
                .fit(&var)
                .map(|f| (f, statics))
        }
        _ => None,
    };
    // r0 scales as lambda^(6/5); seeing = 0.98 lambda / r0 at 500 nm
    let r0_and_seeing = |d_over_r0: f64| {
        let r0 = diameter.map(|d| d / d_over_r0);
        let seeing = r0.map(|r| {
            let r500 = r * (500.0 / lambda_nm).powf(1.2);
            0.98 * 500e-9 / r500 * 206_264.806
        });
        (r0, seeing)
    };
    let noll_fit = noll_modes.as_ref().map(|modes| {
        let model = noll_variances(modes);
        let (c, log_rms) = spectrum_scale(&var, &model);
        let flat = var.iter().sum::<f64>() / var.len() as f64;
        let flat_log_rms =
            (var.iter().map(|v| (v / flat).ln().powi(2)).sum::<f64>() / var.len() as f64).sqrt();
        (model, c, log_rms, flat, flat_log_rms)
    });
    let truth = a.truth.as_ref();
    let true_frames: Vec<Option<&TrueFrame>> = match truth {
        Some(t) => used
            .iter()
            .map(|r| t.get(&(r.origin.file.clone(), r.origin.frame as i64)))
            .collect(),
        None => Vec::new(),
    };
    let true_of = |f: &dyn Fn(&TrueFrame) -> f64| -> Vec<f64> {
        true_frames.iter().map(|t| t.map_or(f64::NAN, f)).collect()
    };
    let (true_sensed, true_resid) = (true_of(&|t| t.sensed_rms), true_of(&|t| t.residual_rms));
    // the archive's own Kolmogorov strength: Noll fitted to the true coefficients' variances
    let true_d_over_r0 = noll_modes
        .as_ref()
        .filter(|_| truth.is_some())
        .map(|modes| {
            let var: Vec<f64> = (0..labels.len())
                .map(|k| {
                    let v: Vec<f64> = true_of(&|t| t.coeffs[k])
                        .into_iter()
                        .filter(|x| x.is_finite())
                        .collect();
                    sample_variance(&v)
                })
                .collect();
            spectrum_scale(&var, &noll_variances(modes))
                .0
                .max(0.0)
                .powf(0.6)
        });
    let summary = AtmosphereSummary {
        frames_used: used.len(),
        sigma_cmws_definition: "sqrt(sum_k a_k^2) over the sensed modes, per accepted frame (rad RMS)".into(),
        sigma_s_definition: "sqrt(-ln S), S the peak-over-total Strehl against the design's reference".into(),
        correlation_sigma_cmws_sigma_s: corr,
        mean_sigma_cmws_rad: mean(&wfs),
        mean_sigma_s_rad: mean(&s),
        ratio_of_means: mean(&wfs) / mean(&s),
        kolmogorov_share_of_sensed_modes: noll_modes.as_ref().map(|m| sensed_share(m)),
        kolmogorov_share_definition: "sqrt(sum over the sensed Noll modes of Noll_j / Delta_3): the fraction of the tip-tilt-removed Kolmogorov RMS a perfect sensor of these modes reads".into(),
        modal_spectrum: noll_fit.as_ref().map(|(_, c, lr, flat, flr)| {
            let linear = c.max(0.0).powf(0.6);
            let (r0, seeing) = sensed.as_ref().map_or((None, None), |(f, _)| r0_and_seeing(f.d_over_r0));
            ModalSpectrum {
                d_over_r0: sensed.as_ref().map(|(f, _)| f.d_over_r0),
                d_over_r0_definition: "the D/r0 whose tip-tilt-free Kolmogorov screens, added to the static aberration and propagated through the band onto the reduction's discs and response, give the measured reading variances (least squares in log over the modes)".into(),
                sensed_model: sensed.as_ref().map(|(f, statics)| SensedModel {
                    variances_rad2: f.variances.clone(),
                    log_rms_residual: f.log_rms_residual,
                    screens: f.screens,
                    static_rad: statics.clone(),
                }),
                r0_m_at_lambda0: r0,
                seeing_arcsec_500nm: seeing,
                linear_noll: LinearNoll {
                    d_over_r0_5_3: *c,
                    d_over_r0: linear,
                    log_rms_residual: *lr,
                    definition: "var_j = (D/r0)^(5/3) Noll_j fitted directly: ignores the sensor's nonlinearity, halo dilution and band averaging, so it reads low".into(),
                    seeing_arcsec_500nm: r0_and_seeing(linear).1,
                },
                flat_variance_rad2: *flat,
                flat_log_rms_residual: *flr,
                pupil_diameter_m: diameter,
                lambda0_nm: lambda_nm,
            }
        }),
        truth: truth.map(|_| AgainstTruth {
            correlation_sigma_cmws_true_sensed: correlation(&wfs, &true_sensed),
            correlation_sigma_cmws_true_residual: correlation(&wfs, &true_resid),
            mean_true_sensed_rad: mean(&true_sensed),
            d_over_r0_of_true_coefficients: true_d_over_r0,
            d_over_r0_of_true_coefficients_definition: "Noll's spectrum fitted (as linear_noll) to the variances of the sensed modes' true coefficients over the accepted frames: the archive's own Kolmogorov strength, realisation included".into(),
        }),
    };
    // temporal spectra at the frames' median cadence
    let times: Vec<f64> = used.iter().map(|r| r.origin.time_s).collect();
    let mut steps: Vec<f64> = times
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    steps.sort_by(f64::total_cmp);
    let rate_hz = steps.get(steps.len() / 2).map_or(1.0, |d| 1.0 / d);
    let psd = labels
        .iter()
        .enumerate()
        .map(|(k, l)| {
            let x: Vec<f64> = used.iter().map(|r| r.coeffs[k]).collect();
            TemporalPsd {
                label: l.clone(),
                points: welch(&x, p.welch_frames, rate_hz),
            }
        })
        .collect();
    let variance_error = variance_errors(&used, &var);
    let power = ModalPower {
        variance_error,
        noll_per_d_r0_5_3: noll_fit
            .as_ref()
            .map(|s| s.0.clone())
            .unwrap_or_else(|| vec![f64::NAN; var.len()]),
        scale: noll_fit.as_ref().map_or(f64::NAN, |s| s.1),
        flat: noll_fit.as_ref().map(|s| s.3),
        sensed: sensed.map(|(f, _)| (f.d_over_r0, f.variances)),
        noll_modes,
        labels,
        variance: var,
    };
    AtmosphereAnalysis {
        summary,
        power,
        psd,
        rate_hz,
        welch_frames: p.welch_frames,
        sigma_pairs: wfs.into_iter().zip(s).collect(),
    }
}
