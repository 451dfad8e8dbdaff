//! The broadband spectral-binning products (paper Fig. 10): `spectral.parquet` (per bin the
//! wavelength, the deconvolved transmission, the raw bin flux and `a_k(lambda)`),
//! `spectral.json` (the fitted `W_k` in nm with errors) and `spectral.png`: T(lambda) above
//! the chromatic response of every mode with its `2 pi W_k / lambda` fit and the
//! calibration wavelength.

use super::focus_scan::PALETTE;
use crate::io::atomic::{self, StagedDir};
use crate::io::table::{write_parquet, Table};
use crate::pipeline::config::SpectralParams;
use crate::pipeline::runner::Reduction;
use crate::pipeline::PipelineError;
use crate::reduce::spectral::{bin_centres, spectrum, Spectrum};
use crate::reduce::stage::FrameRecord;
use crate::report::plots::{stacked_line_plots, LinePlot, Markers, Series};
use plotters::style::RGBColor;

/// RMS of the accepted frames' Marechal error (rad), if the Strehl stage ran.
fn rms_marechal(frames: &[&FrameRecord]) -> Option<f64> {
    let v: Vec<f64> = frames
        .iter()
        .filter(|f| f.rejection.is_none() && f.sigma_s.is_finite())
        .map(|f| f.sigma_s * f.sigma_s)
        .collect();
    (!v.is_empty()).then(|| (v.iter().sum::<f64>() / v.len() as f64).sqrt())
}

/// Writes the products; returns the spectrum (for the atmospheric stage's sensor model).
pub fn write(
    red: &Reduction,
    p: &SpectralParams,
    stage: &StagedDir,
) -> Result<Option<Spectrum>, PipelineError> {
    let model = &red.prepared.model;
    let centres = bin_centres(p.from_nm, p.to_nm, p.bin_nm);
    let frames: Vec<_> = red.rows.iter().collect();
    let seeing = match p.seeing.as_str() {
        "none" => None,
        "measured" => rms_marechal(&frames),
        v => v.parse::<f64>().ok(),
    }
    .map(|sigma| (sigma, p.screens));
    let Some(s) = spectrum(&frames, model, &centres, seeing) else {
        return Ok(None);
    };
    let labels = model
        .labels
        .chunks(2)
        .map(|c| c[0].trim_end_matches('+').to_string())
        .collect::<Vec<_>>();
    let ids: Vec<String> = red
        .prepared
        .sensor
        .basis
        .ids()
        .iter()
        .map(|i| i.label())
        .collect();
    let mut t = Table::new()
        .f64("lambda_nm", s.centres_nm.clone())
        .f64("bin_flux", s.bin_flux.clone())
        .f64("transmission", s.transmission.clone());
    for (k, id) in ids.iter().enumerate() {
        t = t.f64(&format!("a_{id}"), s.a.iter().map(|b| b[k]).collect());
    }
    write_parquet(&mut t.frame(), &stage.path("spectral.parquet"))?;
    let lambda0 = red.prepared.sensor.design.wavelength_nm;
    let json = serde_json::json!({
        "bin_nm": p.bin_nm,
        "lambda0_nm": lambda0,
        "fit": "static OPD W_k (a_k(lambda) = 2 pi W_k / lambda) fitted to every bin's metric through the bins' forward model under the deconvolved transmission, bins weighted by their transmission, those under 5 % of its peak left out",
        "seeing_rad": s.seeing_rad,
        "w_nm": ids.iter().zip(&s.w_nm).map(|(id, (w, e))| serde_json::json!({"mode": id, "w_nm": w, "error_nm": e})).collect::<Vec<_>>(),
        "spectrum": s,
    });
    let text = serde_json::to_string_pretty(&json).expect("JSON values serialise");
    atomic::write_file(&stage.path("spectral.json"), text.as_bytes())?;
    let (x0, x1) = (p.from_nm, p.to_nm);
    let mut series: Vec<Series> = Vec::new();
    let mut markers = Vec::new();
    for (k, id) in ids.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        markers.push(Markers {
            name: Some(format!(
                "a_{id} ({}), W = {:.1} +- {:.1} nm",
                labels[k], s.w_nm[k].0, s.w_nm[k].1
            )),
            points: s
                .centres_nm
                .iter()
                .zip(&s.a)
                .map(|(l, b)| (*l, b[k], f64::NAN))
                .collect(),
            color: c,
        });
        let w = s.w_nm[k].0;
        series.push(Series {
            name: None,
            points: (0..=50)
                .map(|i| x0 + (x1 - x0) * i as f64 / 50.0)
                .map(|l| (l, 2.0 * std::f64::consts::PI * w / l))
                .collect(),
            color: c,
            width: 1,
            dashed: true,
        });
    }
    let ys: Vec<f64> =
        s.a.iter()
            .flatten()
            .copied()
            .filter(|v| v.is_finite())
            .collect();
    let (lo, hi) = ys
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(*v), b.max(*v))
        });
    let pad = 0.1 * (hi - lo).max(0.1);
    series.push(Series {
        name: Some(format!("calibration wavelength {lambda0:.0} nm")),
        points: vec![(lambda0, lo - pad), (lambda0, hi + pad)],
        color: RGBColor(120, 120, 120),
        width: 1,
        dashed: true,
    });
    let modes_plot = LinePlot {
        title: format!(
            "{}: chromatic response, {:.0} nm bins",
            red.prepared.sensor.design.name, p.bin_nm
        ),
        x_label: "wavelength (nm)".into(),
        y_label: "a_k (rad RMS at lambda)".into(),
        x_range: (x0, x1),
        y_range: (lo - pad, hi + pad),
        series,
        markers,
    };
    let curve = |v: &[f64]| -> Vec<(f64, f64)> {
        s.centres_nm
            .iter()
            .copied()
            .zip(v.iter().copied())
            .collect()
    };
    let transmission_plot = LinePlot {
        title: "relative spectral transmission T(lambda)".into(),
        x_label: "wavelength (nm)".into(),
        y_label: "T (peak = 1)".into(),
        x_range: (x0, x1),
        y_range: (0.0, 1.05),
        series: vec![
            Series {
                name: Some("T: photon weight, deconvolved".into()),
                points: curve(&s.transmission),
                color: RGBColor(30, 30, 30),
                width: 2,
                dashed: false,
            },
            Series {
                name: Some("copies' flux per bin".into()),
                points: curve(&s.bin_flux),
                color: RGBColor(120, 120, 120),
                width: 1,
                dashed: true,
            },
        ],
        markers: Vec::new(),
    };
    // Fig. 10: T(lambda) above the chromatic response of every mode
    stacked_line_plots(
        &stage.path("spectral.png"),
        &[(&transmission_plot, 300), (&modes_plot, 600)],
    )?;
    Ok(Some(s))
}
