//! The broadband spectral-binning products (paper Fig. 10): `spectral.parquet` (per bin the
//! wavelength, the deconvolved transmission, the raw bin flux and `a_k(lambda)`),
//! `spectral.json` (the fitted `W_k` in nm with errors) and `spectral.png`: T(lambda) above
//! the chromatic response of every mode with its `2 pi W_k / lambda` fit and the
//! calibration wavelength.

use crate::io::atomic::{self, StagedDir};
use crate::io::json::to_text;
use crate::io::table::{write_parquet, Table};
use crate::io::IoError;
use crate::products::focus_scan::PALETTE;
use crate::reduce::analysis::spectral::{SpectralParams, SpectralSummary, Spectrum};
use crate::reduce::reduction::ReducedArchive;
use crate::report::plots::{stacked_line_plots, LinePlot, Markers, Series};
use plotters::style::RGBColor;

/// Writes the products of the spectrum `s` binned as `p` says.
pub fn write(
    a: &ReducedArchive,
    p: &SpectralParams,
    s: &Spectrum,
    stage: &StagedDir,
) -> Result<(), IoError> {
    let model = &a.setup.model;
    let labels = model
        .labels
        .chunks(2)
        .map(|c| c[0].trim_end_matches('+').to_string())
        .collect::<Vec<_>>();
    let ids = a.labels();
    let mut t = Table::new()
        .f64("lambda_nm", s.centres_nm.clone())
        .f64("bin_flux", s.bin_flux.clone())
        .f64("transmission", s.transmission.clone());
    for (k, id) in ids.iter().enumerate() {
        t = t.f64(&format!("a_{id}"), s.a.iter().map(|b| b[k]).collect());
    }
    write_parquet(&mut t.frame(), &stage.path("spectral.parquet"))?;
    let lambda0 = a.setup.sensor.design.wavelength_nm;
    let summary = SpectralSummary::new(s, p, lambda0, &ids);
    atomic::write_file(&stage.path("spectral.json"), to_text(&summary).as_bytes())?;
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
            a.setup.sensor.design.name, p.bin_nm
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
    )
}
