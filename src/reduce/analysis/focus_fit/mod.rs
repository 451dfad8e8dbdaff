//! The focus-scan fit (paper Sec. 4.2, Fig. 9): the theory curve of the scanned mode from
//! the design model (diffraction-limited, and under the seeing the frames show, on the
//! static aberration the best-focused stack reads), the fitted mm-to-radian scale and focus
//! zero point, and each focus position's reading inverted through the curve with its error
//! and, for a simulated archive, the truth beside it. [`analyse`] returns what
//! `focus_fit.json` holds ([`FocusFitSummary`]) and what the pictures draw.

pub mod theory;

use crate::io::json::{nan_from_null, nans_from_nulls, opt_nans_from_nulls};
use crate::reduce::analysis::focus_fit::theory::{fit, FocusFit, ResponseCurve};
use crate::reduce::analysis::stacks::Stack;
use crate::reduce::reduction::ReducedArchive;
use crate::reduce::stages::photometry::Reading;
use crate::reduce::stages::strehl::Strehl;
use crate::reduce::stages::{check_screens, no_columns, Invalid, Kind, Params, Seeing};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FocusFitParams {
    /// The scanned mode's label (Noll index).
    #[serde(default = "default_focus_mode")]
    pub mode: String,
    /// Reach of the tabulated theory curve (rad RMS).
    #[serde(default = "default_reach")]
    pub reach_rad: f64,
    /// `"measured"`: the theory curve under the seeing the frames show (their best stack's
    /// RMS Marechal error); a number: under that residual RMS (rad, tip-tilt removed, e.g.
    /// from a seeing monitor); `"none"`: the diffraction-limited curve only.
    #[serde(default = "default_seeing")]
    pub seeing: Seeing,
    /// Phase screens averaged for the seeing curve.
    #[serde(default = "default_screens")]
    pub screens: usize,
    /// `"sensed"`: the theory curve on top of the static aberration the best-focused stack
    /// reads in the other modes (inverted through the same seeing); `"none"`: pure defocus,
    /// as the paper's curve.
    #[serde(default)]
    pub static_aberration: StaticAberration,
}

/// What the focus fit's theory curve is drawn on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum StaticAberration {
    /// The static aberration the best-focused stack reads in the other modes.
    #[default]
    Sensed,
    /// None: pure defocus, as the paper's curve.
    None,
}

pub const KIND: Kind = Kind {
    name: "focus-fit",
    parse: crate::reduce::stages::parse::<FocusFitParams>,
    columns: no_columns,
    columns_always: false,
    measures: &[],
    units: &[],
    required: false,
};

impl Params for FocusFitParams {
    fn check(&self) -> Result<(), Invalid> {
        check_screens(self.screens)?;
        if !(self.reach_rad.is_finite() && self.reach_rad > 0.1) {
            return Err(Invalid::new(
                "reach_rad",
                self.reach_rad,
                "must be more than 0.1 rad",
            ));
        }
        Ok(())
    }
}

fn default_seeing() -> Seeing {
    Seeing::Measured
}
fn default_screens() -> usize {
    256
}

fn default_focus_mode() -> String {
    "4".into()
}
fn default_reach() -> f64 {
    4.0
}

/// The residual turbulence (rad RMS, tip and tilt removed) the seeing curve is drawn under:
/// the one whose modelled Strehl estimates, with the best-focused stack's own sensed
/// aberration, give that stack's RMS Marechal error. The stage's peak-pixel Strehl of a
/// speckled core reads high, so the Marechal error itself would understate the seeing.
fn measured_turbulence(
    a: &ReducedArchive,
    table: &crate::reduce::stages::strehl::reference::ReferenceTable,
    best: &crate::reduce::analysis::stacks::Stack,
    unit: &[ndarray::Array2<f64>],
) -> f64 {
    let sensor = &a.setup.sensor;
    let model = crate::reduce::stages::strehl::reference::ModelledStrehl::new(sensor, table);
    let static_opd = sensor.modal_phase(&readings(best));
    // the stars' sub-pixel positions spread evenly over the pixel (the R2 sequence)
    let sub = |i: usize| {
        let f = |g: f64| (0.5 + i as f64 * g).fract();
        (f(0.754_877_666_2), f(0.569_840_291_0))
    };
    crate::reduce::analysis::seeing::turbulence_for_marechal(
        unit,
        &static_opd,
        best.sigma_s_rms,
        |opd, i| model.estimate(opd, sub(i)).1,
    )
}

/// Each stack's true mean of mode `k` over its accepted frames, in the stacks' order, when
/// the archive holds simulation truth for every one of them.
fn true_means(a: &ReducedArchive, n_modes: usize, k: usize) -> Option<Vec<f64>> {
    let truth = a.truth.as_ref()?;
    let by = a.setup.stack_by.as_ref()?;
    // (key, sum, count) per stack: frames stack while their key stays the same
    let mut runs: Vec<(f64, f64, usize)> = Vec::new();
    for r in &a.rows {
        let Some(key) = by.key(r) else { continue };
        if runs.last().is_none_or(|run| run.0 != key) {
            runs.push((key, 0.0, 0));
        }
        if r.rejection.is_some() || r.get::<Reading>().is_none_or(|x| x.coeffs.len() != n_modes) {
            continue;
        }
        let t = truth.get(&(r.origin.file.clone(), r.origin.frame as i64))?;
        let run = runs.last_mut()?;
        run.1 += t.coeffs[k];
        run.2 += 1;
    }
    (runs.len() == a.stacks.len()).then(|| runs.iter().map(|r| r.1 / r.2 as f64).collect())
}

/// A stack's mean reading of every mode, zero where it has none.
fn readings(stack: &crate::reduce::analysis::stacks::Stack) -> Vec<f64> {
    stack
        .mean
        .iter()
        .map(|c| if c.is_finite() { *c } else { 0.0 })
        .collect()
}

/// The curves a focus scan is fitted with.
struct TheoryCurves {
    /// The paper's (its Fig. 2c): pure defocus, diffraction-limited.
    clean: ResponseCurve,
    /// The one fitted: on the sensed static aberration, under the seeing when there is one.
    curve: ResponseCurve,
    /// The seeing curve's turbulence (rad RMS, tip-tilt removed); NaN without one.
    sigma: f64,
    /// The static aberration it is drawn on (rad RMS per mode, the scanned one zero).
    static_c: Vec<f64>,
}

/// The theory curves of mode `k` for the reduction, with the best-focused stack `best`.
fn theory_curves(
    a: &ReducedArchive,
    p: &FocusFitParams,
    k: usize,
    best: Option<&crate::reduce::analysis::stacks::Stack>,
) -> TheoryCurves {
    let sensor = &a.setup.sensor;
    let rm = &a.setup.model.rm;
    let n = sensor.basis.len();
    let reading_on = |base: &[f64], a: f64| {
        let mut c = base.to_vec();
        c[k] = a;
        rm.reconstruct(&sensor.metric_for_modes(&c))[k]
    };
    // the paper's curve (its Fig. 2c): pure defocus, diffraction-limited
    let clean = ResponseCurve::tabulate(p.reach_rad, 201, |a| reading_on(&vec![0.0; n], a));
    let unit = match p.seeing {
        Seeing::None => Vec::new(),
        _ => crate::reduce::analysis::seeing::unit_screens(sensor, p.screens, 20_161_013),
    };
    let sigma = match p.seeing {
        Seeing::None => None,
        Seeing::Rms(v) => Some(v),
        Seeing::Measured => best
            .zip(a.stage::<Strehl>())
            .map(|(b, strehl)| measured_turbulence(a, &strehl.table, b, &unit)),
    };
    if p.seeing == Seeing::Measured && sigma.is_none() {
        log::warn!("focus-fit: no Strehl stage ran, so the diffraction-limited curve is used");
    }
    // the ensemble is rescaled and then offset in place, never copied: a few hundred pupils
    // of screens are most of a reduction's memory
    let screens: Vec<_> = match sigma {
        Some(s) => unit.into_iter().map(|u| u * s).collect(),
        None => Vec::new(),
    };
    // the instrument's static aberration in the other modes, from what the best-focused
    // stack reads (through the same seeing): the scanned mode mixes with it, so the theory
    // curve is drawn on top of it
    let sensed = best.filter(|_| p.static_aberration == StaticAberration::Sensed);
    let static_c = sensed.map_or(vec![0.0; n], |b| {
        let mut c = crate::reduce::analysis::seeing::static_for_readings(
            sensor,
            rm,
            &readings(b),
            &screens,
        );
        c[k] = 0.0;
        c
    });
    let curve = match sigma {
        Some(_) => {
            let static_opd = sensor.modal_phase(&static_c);
            let on_static: Vec<_> = screens.into_iter().map(|s| s + &static_opd).collect();
            let ensemble = crate::reduce::analysis::seeing::PairedEnsemble::new(sensor, on_static);
            ResponseCurve::tabulate_with_errors(p.reach_rad, 81, |a| {
                ensemble.reading_and_error(sensor, rm, k, a)
            })
        }
        None => ResponseCurve::tabulate(p.reach_rad, 201, |a| reading_on(&static_c, a)),
    };
    TheoryCurves {
        clean,
        curve,
        sigma: sigma.unwrap_or(f64::NAN),
        static_c,
    }
}

/// A focus position's recovered amplitude with its 1-sigma error (none beyond the curve's
/// turnover), and the simulation's true mean there if the archive has one.
pub struct Recovered {
    pub key: f64,
    pub value: Option<(f64, f64)>,
    pub truth: Option<f64>,
}

/// One focus position of `focus_fit.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FocusPosition {
    #[serde(deserialize_with = "nan_from_null")]
    pub focus_mm: f64,
    pub frames: usize,
    pub rejected: usize,
    #[serde(deserialize_with = "nan_from_null")]
    pub measured_rad: f64,
    #[serde(deserialize_with = "nan_from_null")]
    pub sem_rad: f64,
    #[serde(deserialize_with = "nan_from_null")]
    pub jitter_rad: f64,
    #[serde(deserialize_with = "nan_from_null")]
    pub sigma_s_rms_rad: f64,
    pub recovered_rad: Option<f64>,
    pub recovered_error_rad: Option<f64>,
    pub true_rad: Option<f64>,
    pub recovered_minus_true_rad: Option<f64>,
    pub recovered_diffraction_limited_rad: Option<f64>,
    pub theory_rad: Option<f64>,
    /// Where the fit puts the position past the curve's turnover, its reading is inverted
    /// onto the wrong side of it.
    pub beyond_turnover: Option<bool>,
}

/// A tabulated theory curve as `focus_fit.json` holds it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CurveTable {
    #[serde(deserialize_with = "nans_from_nulls")]
    pub input_rad: Vec<f64>,
    #[serde(deserialize_with = "nans_from_nulls")]
    pub reading_rad: Vec<f64>,
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "opt_nans_from_nulls"
    )]
    pub reading_error_rad: Option<Vec<f64>>,
}

/// `focus_fit.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FocusFitSummary {
    pub mode: String,
    /// `"seeing"` or `"diffraction-limited"`.
    pub curve_used: String,
    pub static_rad: BTreeMap<String, Option<f64>>,
    pub seeing_sigma_rad: Option<f64>,
    pub best_stack_marechal_rad: Option<f64>,
    pub fit: Option<FocusFit>,
    pub fit_diffraction_limited_curve: Option<FocusFit>,
    pub note: String,
    pub positions: Vec<FocusPosition>,
    pub curve: CurveTable,
    pub curve_diffraction_limited: CurveTable,
}

/// The fit and what its pictures draw.
pub struct FocusFitAnalysis {
    pub summary: FocusFitSummary,
    /// The scanned mode's index in the basis.
    pub mode_index: usize,
    /// The stacks that read the scanned mode, in archive order.
    pub stacks: Vec<Stack>,
    pub recovered: Vec<Recovered>,
    /// The curve fitted, and its turbulence (NaN without seeing).
    pub curve: ResponseCurve,
    pub seeing_sigma_rad: f64,
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// Fits the focus scan of `a` (its stacks keyed by focus position).
pub fn analyse(a: &ReducedArchive, p: &FocusFitParams) -> Result<FocusFitAnalysis, String> {
    let ids = a.labels();
    let k = ids.iter().position(|l| *l == p.mode).ok_or_else(|| {
        format!(
            "mode `{}` is not sensed by the design ({})",
            p.mode,
            ids.join(", ")
        )
    })?;
    let stacks: Vec<Stack> = a
        .stacks
        .iter()
        .filter(|s| s.mean[k].is_finite())
        .cloned()
        .collect();
    let points: Vec<(f64, f64)> = stacks.iter().map(|s| (s.key, s.mean[k])).collect();
    let best = stacks
        .iter()
        .filter(|s| s.sigma_s_rms.is_finite())
        .min_by(|a, b| a.sigma_s_rms.total_cmp(&b.sigma_s_rms));
    let TheoryCurves {
        clean,
        curve,
        sigma,
        static_c,
    } = theory_curves(a, p, k, best);
    let seeing = sigma.is_finite();
    let static_rad = ids
        .iter()
        .cloned()
        .zip(static_c.iter().map(|c| finite(*c)))
        .collect();
    let fitted = fit(&curve, &points);
    let fitted_clean = fit(&clean, &points);
    let truth = true_means(a, ids.len(), k);
    let recovered: Vec<Recovered> = stacks
        .iter()
        .map(|s| Recovered {
            key: s.key,
            value: curve.invert_with_error(s.mean[k], s.sem[k]),
            truth: truth.as_ref().map(|t| t[s.index]),
        })
        .collect();
    let positions = stacks
        .iter()
        .zip(&recovered)
        .map(|(s, r)| {
            let (recovered, true_rad) = (r.value, r.truth);
            let theory = fitted.as_ref().map(|f| f.rad_per_mm * (s.key - f.zero_mm));
            FocusPosition {
                focus_mm: s.key,
                frames: s.frames,
                rejected: s.rejected,
                measured_rad: s.mean[k],
                sem_rad: s.sem[k],
                jitter_rad: s.jitter[k],
                sigma_s_rms_rad: s.sigma_s_rms,
                recovered_rad: recovered.map(|r| r.0),
                recovered_error_rad: recovered.map(|r| r.1),
                true_rad,
                recovered_minus_true_rad: recovered.zip(true_rad).map(|(r, t)| r.0 - t),
                recovered_diffraction_limited_rad: clean.invert(s.mean[k]),
                theory_rad: theory,
                beyond_turnover: theory.map(|a| !curve.covers(a)),
            }
        })
        .collect();
    let summary = FocusFitSummary {
        mode: p.mode.clone(),
        curve_used: if seeing {
            "seeing"
        } else {
            "diffraction-limited"
        }
        .into(),
        static_rad,
        seeing_sigma_rad: seeing.then_some(sigma),
        best_stack_marechal_rad: best.map(|b| b.sigma_s_rms),
        note: if fitted.is_none() {
            "fewer than three usable focus positions"
        } else {
            ""
        }
        .into(),
        fit: fitted,
        fit_diffraction_limited_curve: fitted_clean,
        positions,
        curve: CurveTable {
            input_rad: curve.inputs.clone(),
            reading_rad: curve.readings.clone(),
            reading_error_rad: Some(curve.errors.clone()),
        },
        curve_diffraction_limited: CurveTable {
            input_rad: clean.inputs,
            reading_rad: clean.readings,
            reading_error_rad: None,
        },
    };
    Ok(FocusFitAnalysis {
        summary,
        mode_index: k,
        stacks,
        recovered,
        curve,
        seeing_sigma_rad: sigma,
    })
}
