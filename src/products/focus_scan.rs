//! The focus-scan product (paper Sec. 4.2, Fig. 9): the theory curve of the scanned mode
//! from the design model, the fitted mm-to-radian scale and focus zero point, each focus
//! position's reading inverted through the curve, as `focus_fit.json`; and the picture:
//! the sensed mode against focus with the theory curve, the other modes with their
//! mask-jitter error bars.

use crate::io::atomic::{self, StagedDir};
use crate::io::IoError;
use crate::pipeline::config::FocusFitParams;
use crate::pipeline::runner::Reduction;
use crate::pipeline::PipelineError;
use crate::reduce::focus::{fit, ResponseCurve};
use crate::report::plots::{line_plot, LinePlot, Markers, Series};
use plotters::style::RGBColor;

/// Distinct colours for the modes.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(200, 30, 30),
    RGBColor(30, 90, 200),
    RGBColor(20, 150, 60),
    RGBColor(230, 130, 0),
    RGBColor(140, 50, 170),
    RGBColor(0, 160, 170),
    RGBColor(120, 90, 40),
    RGBColor(90, 90, 90),
];

/// The residual turbulence (rad RMS, tip and tilt removed) the seeing curve is drawn under:
/// the one whose modelled Strehl estimates, with the best-focused stack's own sensed
/// aberration, give that stack's RMS Marechal error. The stage's peak-pixel Strehl of a
/// speckled core reads high, so the Marechal error itself would understate the seeing.
fn measured_turbulence(
    red: &Reduction,
    table: &crate::reduce::strehl::ReferenceTable,
    best: &crate::reduce::stacks::Stack,
    unit: &[ndarray::Array2<f64>],
) -> f64 {
    let sensor = &red.prepared.sensor;
    let model = crate::reduce::strehl::ModelledStrehl::new(sensor, table);
    let static_opd = sensor.modal_phase(&readings(best));
    // the stars' sub-pixel positions spread evenly over the pixel (the R2 sequence)
    let sub = |i: usize| {
        let f = |g: f64| (0.5 + i as f64 * g).fract();
        (f(0.754_877_666_2), f(0.569_840_291_0))
    };
    crate::reduce::seeing::turbulence_for_marechal(unit, &static_opd, best.sigma_s_rms, |opd, i| {
        model.estimate(opd, sub(i)).1
    })
}

/// Each stack's true mean of mode `k` over its accepted frames, in the stacks' order, when
/// the archive holds simulation truth for every one of them.
fn true_means(red: &Reduction, labels: &[String], k: usize) -> Option<Vec<f64>> {
    let truth = crate::products::truth::truth(red, labels)?;
    let by = red.prepared.stack_by.as_ref()?;
    // (key, sum, count) per stack: frames stack while their key stays the same
    let mut runs: Vec<(f64, f64, usize)> = Vec::new();
    for r in &red.rows {
        let Some(key) = by.key(r) else { continue };
        if runs.last().is_none_or(|run| run.0 != key) {
            runs.push((key, 0.0, 0));
        }
        if r.rejection.is_some() || r.coeffs.len() != labels.len() {
            continue;
        }
        let t = truth.get(&(r.origin.file.clone(), r.origin.frame as i64))?;
        let run = runs.last_mut()?;
        run.1 += t.coeffs[k];
        run.2 += 1;
    }
    (runs.len() == red.stacks.len()).then(|| runs.iter().map(|r| r.1 / r.2 as f64).collect())
}

/// A stack's mean reading of every mode, zero where it has none.
fn readings(stack: &crate::reduce::stacks::Stack) -> Vec<f64> {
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
    red: &Reduction,
    p: &FocusFitParams,
    k: usize,
    best: Option<&crate::reduce::stacks::Stack>,
) -> TheoryCurves {
    let sensor = &red.prepared.sensor;
    let rm = &red.prepared.model.rm;
    let n = sensor.basis.len();
    let reading_on = |base: &[f64], a: f64| {
        let mut c = base.to_vec();
        c[k] = a;
        rm.reconstruct(&sensor.metric_for_modes(&c))[k]
    };
    // the paper's curve (its Fig. 2c): pure defocus, diffraction-limited
    let clean = ResponseCurve::tabulate(p.reach_rad, 201, |a| reading_on(&vec![0.0; n], a));
    let unit = match p.seeing.as_str() {
        "none" => Vec::new(),
        _ => crate::reduce::seeing::unit_screens(sensor, p.screens, 20_161_013),
    };
    // "none", a turbulence in rad, or "measured"
    let sigma = match p.seeing.as_str() {
        "none" => None,
        v => v.parse::<f64>().ok().or_else(|| {
            best.zip(red.prepared.strehl.as_deref())
                .map(|(b, table)| measured_turbulence(red, table, b, &unit))
        }),
    };
    if p.seeing == "measured" && sigma.is_none() {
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
    let sensed = best.filter(|_| p.static_aberration == "sensed");
    let static_c = sensed.map_or(vec![0.0; n], |b| {
        let mut c = crate::reduce::seeing::static_for_readings(sensor, rm, &readings(b), &screens);
        c[k] = 0.0;
        c
    });
    let curve = match sigma {
        Some(_) => {
            let static_opd = sensor.modal_phase(&static_c);
            let on_static: Vec<_> = screens.into_iter().map(|s| s + &static_opd).collect();
            let ensemble = crate::reduce::seeing::PairedEnsemble::new(sensor, on_static);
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

/// The range of `values` with a tenth of it (at least 0.01) spare at either end; (-1, 1)
/// when there are none.
fn padded_span(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
        (a.min(y), b.max(y))
    });
    if lo > hi {
        return (-1.0, 1.0);
    }
    let pad = 0.1 * (hi - lo).max(0.1);
    (lo - pad, hi + pad)
}

/// A focus position's recovered amplitude with its 1-sigma error (none beyond the curve's
/// turnover), and the simulation's true mean there if the archive has one.
struct Recovered {
    key: f64,
    value: Option<(f64, f64)>,
    truth: Option<f64>,
}

/// `focus_recovered.png`: each position's recovered amplitude with its 1-sigma error against
/// focus, the fitted line `s (x - x0)` through them, and the simulation's truth when the
/// archive holds one.
fn recovered_picture(
    path: &std::path::Path,
    title: &str,
    recovered: &[Recovered],
    fitted: Option<&crate::reduce::focus::FocusFit>,
    x_range: (f64, f64),
) -> Result<(), IoError> {
    let mut markers = vec![Markers {
        name: Some("recovered (1-sigma: the stack's and the curve's errors)".into()),
        points: recovered
            .iter()
            .filter_map(|r| r.value.map(|(a, e)| (r.key, a, e)))
            .collect(),
        color: PALETTE[0],
    }];
    if recovered.iter().any(|r| r.truth.is_some()) {
        markers.push(Markers {
            name: Some("simulation truth (the frames' mean)".into()),
            points: recovered
                .iter()
                .filter_map(|r| r.truth.map(|t| (r.key, t, 0.0)))
                .collect(),
            color: PALETTE[2],
        });
    }
    let series = fitted
        .map(|f| Series {
            name: Some(format!(
                "fit: {:.3} rad/mm (x {} {:.3} mm)",
                f.rad_per_mm,
                if f.zero_mm < 0.0 { "+" } else { "-" },
                f.zero_mm.abs()
            )),
            points: [x_range.0, x_range.1]
                .iter()
                .map(|&x| (x, f.rad_per_mm * (x - f.zero_mm)))
                .collect(),
            color: RGBColor(120, 120, 120),
            width: 1,
            dashed: true,
        })
        .into_iter()
        .collect();
    let y_range = padded_span(
        markers
            .iter()
            .flat_map(|m| m.points.iter().flat_map(|p| [p.1 - p.2, p.1 + p.2]))
            .filter(|v| v.is_finite()),
    );
    line_plot(
        path,
        &LinePlot {
            title: title.into(),
            x_label: "focus position (mm)".into(),
            y_label: "recovered amplitude (rad RMS)".into(),
            x_range,
            y_range,
            series,
            markers,
        },
    )
}

/// Writes `focus_fit.json`, `focus_scan.png`/`.svg`, `focus_recovered.png` and
/// `focus_scan_modes.png`.
pub fn write(red: &Reduction, p: &FocusFitParams, stage: &StagedDir) -> Result<(), PipelineError> {
    let sensor = &red.prepared.sensor;
    let ids: Vec<String> = sensor.basis.ids().iter().map(|i| i.label()).collect();
    let k = ids
        .iter()
        .position(|l| *l == p.mode)
        .ok_or_else(|| PipelineError::Input {
            path: "focus-fit".into(),
            message: format!(
                "mode `{}` is not sensed by the design ({})",
                p.mode,
                ids.join(", ")
            ),
        })?;
    let n = ids.len();
    let stacks: Vec<_> = red
        .stacks
        .iter()
        .filter(|s| s.mean[k].is_finite())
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
    } = theory_curves(red, p, k, best.copied());
    let seeing = sigma.is_finite();
    let static_rad: serde_json::Map<_, _> = ids
        .iter()
        .cloned()
        .zip(static_c.iter().map(|c| serde_json::json!(c)))
        .collect();
    let fitted = fit(&curve, &points);
    let fitted_clean = fit(&clean, &points);
    let truth = true_means(red, &ids, k);
    let recovered: Vec<Recovered> = stacks
        .iter()
        .map(|s| Recovered {
            key: s.key,
            value: curve.invert_with_error(s.mean[k], s.sem[k]),
            truth: truth.as_ref().map(|t| t[s.index]),
        })
        .collect();
    let rows: Vec<serde_json::Value> = stacks
        .iter()
        .zip(&recovered)
        .map(|(s, r)| {
            let (recovered, true_rad) = (r.value, r.truth);
            let theory = fitted.as_ref().map(|f| f.rad_per_mm * (s.key - f.zero_mm));
            serde_json::json!({
                "focus_mm": s.key,
                "frames": s.frames,
                "rejected": s.rejected,
                "measured_rad": s.mean[k],
                "sem_rad": s.sem[k],
                "jitter_rad": s.jitter[k],
                "sigma_s_rms_rad": s.sigma_s_rms,
                "recovered_rad": recovered.map(|r| r.0),
                "recovered_error_rad": recovered.map(|r| r.1),
                "true_rad": true_rad,
                "recovered_minus_true_rad": recovered.zip(true_rad).map(|(r, t)| r.0 - t),
                "recovered_diffraction_limited_rad": clean.invert(s.mean[k]),
                "theory_rad": theory,
                // where the fit puts the position past the curve's turnover, its reading is
                // inverted onto the wrong side of it
                "beyond_turnover": theory.map(|a| !curve.covers(a)),
            })
        })
        .collect();
    let json = serde_json::json!({
        "mode": p.mode,
        "curve_used": if seeing { "seeing" } else { "diffraction-limited" },
        "static_rad": static_rad,
        "seeing_sigma_rad": seeing.then_some(sigma),
        "best_stack_marechal_rad": best.map(|b| b.sigma_s_rms),
        "fit": fitted,
        "fit_diffraction_limited_curve": fitted_clean,
        "note": if fitted.is_none() { "fewer than three usable focus positions" } else { "" },
        "positions": rows,
        "curve": {
            "input_rad": curve.inputs,
            "reading_rad": curve.readings,
            "reading_error_rad": curve.errors,
        },
        "curve_diffraction_limited": {"input_rad": clean.inputs, "reading_rad": clean.readings},
    });
    let text = serde_json::to_string_pretty(&json).expect("JSON values serialise");
    atomic::write_file(&stage.path("focus_fit.json"), text.as_bytes())?;
    if stacks.is_empty() {
        return Ok(());
    }
    let (x0, x1) = stacks
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| {
            (a.min(s.key), b.max(s.key))
        });
    let pad = 0.08 * (x1 - x0).max(0.1);
    let (x0, x1) = (x0 - pad, x1 + pad);
    let mut series = Vec::new();
    if let Some(f) = &fitted {
        let xs: Vec<f64> = (0..=200)
            .map(|i| x0 + (x1 - x0) * i as f64 / 200.0)
            .collect();
        series.push(Series {
            name: Some(format!(
                "theory ({}), s = {:.3} rad/mm",
                if seeing {
                    format!("seeing, {sigma:.2} rad")
                } else {
                    "no seeing".into()
                },
                f.rad_per_mm
            )),
            points: xs
                .iter()
                .filter_map(|&x| {
                    curve
                        .reading(f.rad_per_mm * (x - f.zero_mm))
                        .map(|y| (x, y))
                })
                .collect(),
            color: RGBColor(30, 30, 30),
            width: 2,
            dashed: false,
        });
        series.push(Series {
            name: Some("applied s (x - x0)".into()),
            points: vec![
                (x0, f.rad_per_mm * (x0 - f.zero_mm)),
                (x1, f.rad_per_mm * (x1 - f.zero_mm)),
            ],
            color: RGBColor(150, 150, 150),
            width: 1,
            dashed: true,
        });
    }
    let sensed = Markers {
        name: Some(format!("measured a_{} (mask-jitter 1-sigma)", p.mode)),
        points: stacks
            .iter()
            .map(|s| (s.key, s.mean[k], s.jitter[k]))
            .collect(),
        color: PALETTE[0],
    };
    let y_range = padded_span(
        sensed
            .points
            .iter()
            .flat_map(|p| [p.1 - p.2.max(0.0), p.1 + p.2.max(0.0)])
            .chain(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)))
            .filter(|v| v.is_finite()),
    );
    let title = format!(
        "{}: focus scan, sensed mode Z{}",
        sensor.design.name, p.mode
    );
    let sensed_plot = LinePlot {
        title: title.clone(),
        x_label: "focus position (mm)".into(),
        y_label: format!("a_{} (rad RMS)", p.mode),
        x_range: (x0, x1),
        y_range,
        series,
        markers: vec![sensed],
    };
    for name in ["focus_scan.png", "focus_scan.svg"] {
        line_plot(&stage.path(name), &sensed_plot)?;
    }
    recovered_picture(
        &stage.path("focus_recovered.png"),
        &format!(
            "{}: recovered Z{} per focus position",
            sensor.design.name, p.mode
        ),
        &recovered,
        fitted.as_ref(),
        (x0, x1),
    )?;
    let others: Vec<Markers> = (0..n)
        .filter(|&j| j != k)
        .enumerate()
        .map(|(c, j)| Markers {
            name: Some(format!("a_{}", ids[j])),
            points: stacks
                .iter()
                .map(|s| (s.key, s.mean[j], s.jitter[j]))
                .collect(),
            color: PALETTE[(c + 1) % PALETTE.len()],
        })
        .collect();
    let y_range = padded_span(
        others
            .iter()
            .flat_map(|m| {
                m.points
                    .iter()
                    .flat_map(|p| [p.1 - p.2.max(0.0), p.1 + p.2.max(0.0)])
            })
            .filter(|v| v.is_finite()),
    );
    line_plot(
        &stage.path("focus_scan_modes.png"),
        &LinePlot {
            title: format!("{}: focus scan, other modes", sensor.design.name),
            x_label: "focus position (mm)".into(),
            y_label: "a_j (rad RMS)".into(),
            x_range: (x0, x1),
            y_range,
            series: Vec::new(),
            markers: others,
        },
    )
    .map_err(|e: IoError| e.into())
}
