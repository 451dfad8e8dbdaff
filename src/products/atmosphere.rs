//! The atmospheric-statistics products of a seeing run, from
//! [`crate::reduce::analysis::atmosphere`]'s analysis: `atmosphere.json`, `modal_power.parquet`,
//! `temporal_psd.parquet`, and their pictures (temporal spectra, the modal power spectrum
//! against Noll's, the density of `(sigma_cMWS, sigma_S)`).

use crate::io::atomic::{self, StagedDir};
use crate::io::json::to_text;
use crate::io::table::{write_parquet, Table};
use crate::io::IoError;
use crate::products::focus_scan::PALETTE;
use crate::reduce::analysis::atmosphere::AtmosphereAnalysis;
use crate::report::colormap::Colormap;
use crate::report::plots::{image_map, line_plot, ImageMap, LinePlot, Markers, Series};
use ndarray::Array2;
use plotters::style::RGBColor;

/// Writes the products of `an` for the design named `design`.
pub fn write(an: &AtmosphereAnalysis, design: &str, stage: &StagedDir) -> Result<(), IoError> {
    atomic::write_file(
        &stage.path("atmosphere.json"),
        to_text(&an.summary).as_bytes(),
    )?;
    let power = &an.power;
    let (labels, var) = (&power.labels, &power.variance);
    let mut mp = Table::new()
        .str("mode", labels.clone())
        .f64("variance_rad2", var.clone())
        .f64("variance_error_rad2", power.variance_error.clone())
        .f64("noll_per_d_r0_5_3", power.noll_per_d_r0_5_3.clone())
        .f64(
            "noll_fitted_rad2",
            power
                .noll_per_d_r0_5_3
                .iter()
                .map(|m| m * power.scale)
                .collect(),
        )
        .frame();
    write_parquet(&mut mp, &stage.path("modal_power.parquet"))?;
    let (mut pm, mut pf, mut pp) = (Vec::new(), Vec::new(), Vec::new());
    let mut psd_series = Vec::new();
    for (k, w) in an.psd.iter().enumerate() {
        for (f, v) in &w.points {
            pm.push(w.label.clone());
            pf.push(*f);
            pp.push(*v);
        }
        psd_series.push(Series {
            name: Some(format!("a_{}", w.label)),
            points: w
                .points
                .iter()
                .filter(|(f, v)| *f > 0.0 && *v > 0.0)
                .map(|(f, v)| (f.log10(), v.log10()))
                .collect(),
            color: PALETTE[k % PALETTE.len()],
            width: 2,
            dashed: false,
        });
    }
    let mut tp = Table::new()
        .str("mode", pm)
        .f64("frequency_hz", pf)
        .f64("psd_rad2_per_hz", pp)
        .frame();
    write_parquet(&mut tp, &stage.path("temporal_psd.parquet"))?;
    let (rate, welch_frames) = (an.rate_hz, an.welch_frames);
    let noll_modes = &power.noll_modes;
    let wfs: Vec<f64> = an.sigma_pairs.iter().map(|p| p.0).collect();
    let s: Vec<f64> = an.sigma_pairs.iter().map(|p| p.1).collect();
    let corr = &an.summary.correlation_sigma_cmws_sigma_s;

    // pictures
    let span = |pts: &mut dyn Iterator<Item = f64>| {
        let (lo, hi) = pts
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
        if lo.is_finite() {
            (
                lo - 0.05 * (hi - lo).max(0.1),
                hi + 0.05 * (hi - lo).max(0.1),
            )
        } else {
            (0.0, 1.0)
        }
    };
    if !psd_series.is_empty() && psd_series.iter().any(|s| !s.points.is_empty()) {
        let xr = span(&mut psd_series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
        let yr = span(&mut psd_series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
        line_plot(
            &stage.path("temporal_psd.png"),
            &LinePlot {
                title: format!(
                    "{}: temporal power spectra (Welch, {} frames, {rate:.0} Hz)",
                    design, welch_frames
                ),
                x_label: "log10 frequency (Hz)".into(),
                y_label: "log10 PSD (rad^2 / Hz)".into(),
                x_range: xr,
                y_range: yr,
                series: psd_series,
                markers: Vec::new(),
            },
        )?;
    }
    // the Noll index where there is one, else the mode's place in the basis
    let idx: Vec<f64> = match &noll_modes {
        Some(m) => m.iter().map(|&j| j as f64).collect(),
        None => (0..var.len()).map(|k| k as f64).collect(),
    };
    let (x_lo, x_hi) = (idx[0] - 0.5, idx[idx.len() - 1] + 0.5);
    let mut series = Vec::new();
    if let Some(flat) = power.flat {
        let (model, c) = (&power.noll_per_d_r0_5_3, power.scale);
        series.push(Series {
            name: Some(format!("Noll directly, (D/r0)^(5/3) = {c:.2}")),
            points: idx
                .iter()
                .zip(model)
                .map(|(x, m)| (*x, (m * c).log10()))
                .collect(),
            color: RGBColor(30, 30, 30),
            width: 2,
            dashed: false,
        });
        if let Some((d_over_r0, variances)) = &power.sensed {
            series.push(Series {
                name: Some(format!(
                    "Kolmogorov through the sensor, D/r0 = {d_over_r0:.2}"
                )),
                points: idx
                    .iter()
                    .zip(variances)
                    .map(|(x, v)| (*x, v.log10()))
                    .collect(),
                color: RGBColor(200, 60, 40),
                width: 2,
                dashed: false,
            });
        }
        series.push(Series {
            name: Some("flat".into()),
            points: vec![(x_lo + 0.3, flat.log10()), (x_hi - 0.3, flat.log10())],
            color: RGBColor(150, 150, 150),
            width: 1,
            dashed: true,
        });
    }
    let marks = Markers {
        name: Some("measured variance (1-sigma)".into()),
        points: idx
            .iter()
            .zip(var)
            .zip(&power.variance_error)
            .map(|((x, v), e)| (*x, v.log10(), e / (v * std::f64::consts::LN_10)))
            .collect(),
        color: RGBColor(20, 60, 160),
    };
    let yr = span(
        &mut marks
            .points
            .iter()
            .map(|p| p.1)
            .chain(series.iter().flat_map(|s| s.points.iter().map(|p| p.1))),
    );
    // headroom above the highest point for the legend
    let yr = (yr.0, yr.1 + 0.35 * (yr.1 - yr.0));
    line_plot(
        &stage.path("modal_power.png"),
        &LinePlot {
            title: format!(
                "{}: modal power spectrum (modes {})",
                design,
                labels.join(", ")
            ),
            x_label: if noll_modes.is_some() {
                "Noll j"
            } else {
                "sensed mode (index)"
            }
            .into(),
            y_label: "log10 variance (rad^2)".into(),
            x_range: (x_lo, x_hi),
            y_range: yr,
            series,
            markers: vec![marks],
        },
    )?;
    // density of (sigma_cMWS, sigma_S)
    let (xr, yr) = (span(&mut wfs.iter().copied()), span(&mut s.iter().copied()));
    let bins = 60;
    let mut h = Array2::<f64>::zeros((bins, bins));
    for (x, y) in wfs.iter().zip(&s) {
        if !(x.is_finite() && y.is_finite()) {
            continue;
        }
        let i = (((x - xr.0) / (xr.1 - xr.0)) * bins as f64)
            .floor()
            .clamp(0.0, bins as f64 - 1.0) as usize;
        let j = (((y - yr.0) / (yr.1 - yr.0)) * bins as f64)
            .floor()
            .clamp(0.0, bins as f64 - 1.0) as usize;
        h[[j, i]] += 1.0;
    }
    let peak = h.iter().copied().fold(1.0, f64::max);
    let shown = h.mapv(|v| if v > 0.0 { v.log10() } else { f64::NAN });
    let title = match &corr {
        Some(c) => format!(
            "rho = {:.3} [{:.3}, {:.3}]; sigma_S = {:.3} + {:.3} sigma_cMWS",
            c.rho, c.low, c.high, c.intercept, c.slope
        ),
        None => "sigma_S vs sigma_cMWS".into(),
    };
    image_map(
        &stage.path("atmosphere_density.png"),
        &ImageMap {
            data: &shown,
            extent: (xr.0, xr.1, yr.0, yr.1),
            range: (0.0, peak.log10().max(0.1)),
            colormap: Colormap::Viridis,
            title,
            x_label: "sigma_cMWS (rad)".into(),
            y_label: "sigma_S (rad)".into(),
            bar_label: "log10 frames".into(),
            annotations: Vec::new(),
        },
    )?;
    Ok(())
}
