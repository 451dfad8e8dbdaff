//! The focus-scan products (paper Sec. 4.2, Fig. 9) of [`crate::reduce::analysis::focus_fit`]'s
//! fit: `focus_fit.json`, and the pictures: the sensed mode against focus with the theory
//! curve, each position's recovered amplitude, the other modes with their mask-jitter
//! error bars.

use crate::io::atomic::{self, StagedDir};
use crate::io::json::to_text;
use crate::io::IoError;
use crate::reduce::analysis::focus_fit::{FocusFitAnalysis, Recovered};
use crate::reduce::reduction::ReducedArchive;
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

/// `focus_recovered.png`: each position's recovered amplitude with its 1-sigma error against
/// focus, the fitted line `s (x - x0)` through them, and the simulation's truth when the
/// archive holds one.
fn recovered_picture(
    path: &std::path::Path,
    title: &str,
    recovered: &[Recovered],
    fitted: Option<&crate::reduce::analysis::focus_fit::theory::FocusFit>,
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
/// `focus_scan_modes.png` for the fit of `a`'s scan.
pub fn write(
    a: &ReducedArchive,
    fitted: &FocusFitAnalysis,
    stage: &StagedDir,
) -> Result<(), IoError> {
    let sensor = &a.setup.sensor;
    let ids = a.labels();
    let n = ids.len();
    let summary = &fitted.summary;
    atomic::write_file(&stage.path("focus_fit.json"), to_text(summary).as_bytes())?;
    let (stacks, k, curve) = (&fitted.stacks, fitted.mode_index, &fitted.curve);
    let (sigma, seeing) = (fitted.seeing_sigma_rad, fitted.seeing_sigma_rad.is_finite());
    let p_mode = &summary.mode;
    let fitted_line = summary.fit.as_ref();
    let recovered = &fitted.recovered;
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
    if let Some(f) = fitted_line {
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
        name: Some(format!("measured a_{} (mask-jitter 1-sigma)", p_mode)),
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
        sensor.design.name, p_mode
    );
    let sensed_plot = LinePlot {
        title: title.clone(),
        x_label: "focus position (mm)".into(),
        y_label: format!("a_{} (rad RMS)", p_mode),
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
            sensor.design.name, p_mode
        ),
        recovered,
        fitted_line,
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
}
