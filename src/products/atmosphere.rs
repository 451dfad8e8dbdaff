//! The atmospheric-statistics products of a seeing run: `atmosphere.json` (the correlation
//! of `sigma_cMWS` with `sigma_S`, its line and interval, the ratio of their means next to the
//! Kolmogorov share of the sensed modes, the modal spectrum's Noll fit with the implied D/r0,
//! r0 and seeing, and, when the archive holds simulation truth, the correlation with the true
//! errors), `modal_power.parquet`, `temporal_psd.parquet`, and their pictures.

use super::focus_scan::PALETTE;
use super::truth::{truth, TrueFrame};
use crate::design::Sensor;
use crate::io::atomic::{self, StagedDir};
use crate::io::table::{write_parquet, Table};
use crate::optics::aperture::Telescope;
use crate::optics::modes::ModeId;
use crate::optics::propagate::Band;
use crate::pipeline::config::AtmosphereParams;
use crate::pipeline::runner::Reduction;
use crate::pipeline::PipelineError;
use crate::reduce::atmos::{
    correlation, noll_variances, sample_variance, sensed_share, spectrum_scale, welch,
};
use crate::reduce::sensed_kolmogorov::SensedKolmogorov;
use crate::reduce::spectral::Spectrum;
use crate::reduce::spectral_model::band_of;
use crate::report::colormap::Colormap;
use crate::report::plots::{image_map, line_plot, ImageMap, LinePlot, Markers, Series};
use ndarray::Array2;
use plotters::style::RGBColor;

fn pupil_diameter(red: &Reduction, p: &AtmosphereParams) -> Option<f64> {
    use crate::design::config::ApertureSpec;
    p.pupil_diameter_m
        .or(match &red.prepared.sensor.design.aperture {
            ApertureSpec::SubAperture(_, stop) => Some(stop.diameter_m),
            ApertureSpec::Telescope(Telescope { diameter_m, .. }) => Some(*diameter_m),
            ApertureSpec::Circular => None,
        })
}

/// `lambda_eff / lambda0`: the wavelength the pipeline observes at (the design's unless
/// `wavelength_nm` is set), times the solved pixel scale over the nominal one (the copies of
/// a broadband run land where its effective wavelength puts them).
fn effective_ratio(red: &Reduction) -> f64 {
    red.prepared.sensor.observed_ratio() * solved_scale_ratio(red)
}

/// The solved pixel scale over the nominal one.
fn solved_scale_ratio(red: &Reduction) -> f64 {
    red.prepared.geometry.scale_px_per_lod / red.prepared.nominal_scale_px_per_lod
}

/// The design's sensor as the frames saw it, and its band: through the spectral stage's
/// T(lambda) (or at the effective wavelength alone), with the discs where the solved
/// geometry put them.
fn observed_sensor(red: &Reduction, spectrum: Option<&Spectrum>) -> (Sensor, Band) {
    let sensor = red.prepared.sensor.as_ref().clone();
    let lambda0 = sensor.design.wavelength_nm;
    let lambda_eff = lambda0 * effective_ratio(red);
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

pub fn write(
    red: &Reduction,
    p: &AtmosphereParams,
    spectrum: Option<&Spectrum>,
    window_lod: Option<f64>,
    stage: &StagedDir,
) -> Result<(), PipelineError> {
    let sensor = &red.prepared.sensor;
    let ids = sensor.basis.ids();
    let labels: Vec<String> = ids.iter().map(|i| i.label()).collect();
    let used: Vec<_> = red
        .rows
        .iter()
        .filter(|r| r.rejection.is_none() && r.coeffs.len() == ids.len())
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
    let lambda_nm = red.prepared.sensor.design.wavelength_nm;
    let diameter = pupil_diameter(red, p);
    // D/r0 through the sensor: Noll's Kolmogorov spectrum as the reduction reads it
    let means: Vec<f64> = (0..ids.len())
        .map(|k| mean(&used.iter().map(|r| r.coeffs[k]).collect::<Vec<_>>()))
        .collect();
    let sensed = match &noll_modes {
        Some(_) if used.len() > 2 => {
            let (observed, band) = observed_sensor(red, spectrum);
            let statics = static_coefficients(spectrum, &means, lambda_nm);
            // the register stage's window is in units of the solved scale
            let window = window_lod.map(|r| r * solved_scale_ratio(red));
            let rm = &red.prepared.model.rm;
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
    let spectrum = noll_modes.as_ref().map(|modes| {
        let model = noll_variances(modes);
        let (c, log_rms) = spectrum_scale(&var, &model);
        let flat = var.iter().sum::<f64>() / var.len() as f64;
        let flat_log_rms =
            (var.iter().map(|v| (v / flat).ln().powi(2)).sum::<f64>() / var.len() as f64).sqrt();
        (model, c, log_rms, flat, flat_log_rms)
    });
    let truth = truth(red, &labels);
    let true_frames: Vec<Option<&TrueFrame>> = match &truth {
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
    let json = serde_json::json!({
        "frames_used": used.len(),
        "sigma_cmws_definition": "sqrt(sum_k a_k^2) over the sensed modes, per accepted frame (rad RMS)",
        "sigma_s_definition": "sqrt(-ln S), S the peak-over-total Strehl against the design's reference",
        "correlation_sigma_cmws_sigma_s": corr,
        "mean_sigma_cmws_rad": mean(&wfs),
        "mean_sigma_s_rad": mean(&s),
        "ratio_of_means": mean(&wfs) / mean(&s),
        "kolmogorov_share_of_sensed_modes": noll_modes.as_ref().map(|m| sensed_share(m)),
        "kolmogorov_share_definition": "sqrt(sum over the sensed Noll modes of Noll_j / Delta_3): the fraction of the tip-tilt-removed Kolmogorov RMS a perfect sensor of these modes reads",
        "modal_spectrum": spectrum.as_ref().map(|(_, c, lr, flat, flr)| {
            let linear = c.max(0.0).powf(0.6);
            let (r0, seeing) = sensed.as_ref().map_or((None, None), |(f, _)| r0_and_seeing(f.d_over_r0));
            serde_json::json!({
                "d_over_r0": sensed.as_ref().map(|(f, _)| f.d_over_r0),
                "d_over_r0_definition": "the D/r0 whose tip-tilt-free Kolmogorov screens, added to the static aberration and propagated through the band onto the reduction's discs and response, give the measured reading variances (least squares in log over the modes)",
                "sensed_model": sensed.as_ref().map(|(f, statics)| serde_json::json!({
                    "variances_rad2": f.variances, "log_rms_residual": f.log_rms_residual,
                    "screens": f.screens, "static_rad": statics,
                })),
                "r0_m_at_lambda0": r0, "seeing_arcsec_500nm": seeing,
                "linear_noll": {
                    "d_over_r0_5_3": c, "d_over_r0": linear, "log_rms_residual": lr,
                    "definition": "var_j = (D/r0)^(5/3) Noll_j fitted directly: ignores the sensor's nonlinearity, halo dilution and band averaging, so it reads low",
                    "seeing_arcsec_500nm": r0_and_seeing(linear).1,
                },
                "flat_variance_rad2": flat, "flat_log_rms_residual": flr,
                "pupil_diameter_m": diameter, "lambda0_nm": lambda_nm,
            })
        }),
        "truth": truth.as_ref().map(|_| serde_json::json!({
            "correlation_sigma_cmws_true_sensed": correlation(&wfs, &true_sensed),
            "correlation_sigma_cmws_true_residual": correlation(&wfs, &true_resid),
            "mean_true_sensed_rad": mean(&true_sensed),
            "d_over_r0_of_true_coefficients": true_d_over_r0,
            "d_over_r0_of_true_coefficients_definition": "Noll's spectrum fitted (as linear_noll) to the variances of the sensed modes' true coefficients over the accepted frames: the archive's own Kolmogorov strength, realisation included",
        })),
    });
    let text = serde_json::to_string_pretty(&json).expect("JSON values serialise");
    atomic::write_file(&stage.path("atmosphere.json"), text.as_bytes())?;

    // tables: modal power and temporal spectra
    let model = spectrum
        .as_ref()
        .map(|s| s.0.clone())
        .unwrap_or_else(|| vec![f64::NAN; var.len()]);
    let scale = spectrum.as_ref().map_or(f64::NAN, |s| s.1);
    let mut mp = Table::new()
        .str("mode", labels.clone())
        .f64("variance_rad2", var.clone())
        .f64("noll_per_d_r0_5_3", model.clone())
        .f64(
            "noll_fitted_rad2",
            model.iter().map(|m| m * scale).collect(),
        )
        .frame();
    write_parquet(&mut mp, &stage.path("modal_power.parquet"))?;
    let times: Vec<f64> = used.iter().map(|r| r.origin.time_s).collect();
    let mut steps: Vec<f64> = times
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    steps.sort_by(f64::total_cmp);
    let rate = steps.get(steps.len() / 2).map_or(1.0, |d| 1.0 / d);
    let (mut pm, mut pf, mut pp) = (Vec::new(), Vec::new(), Vec::new());
    let mut psd_series = Vec::new();
    for (k, l) in labels.iter().enumerate() {
        let x: Vec<f64> = used.iter().map(|r| r.coeffs[k]).collect();
        let w = welch(&x, p.welch_frames, rate);
        for (f, v) in &w {
            pm.push(l.clone());
            pf.push(*f);
            pp.push(*v);
        }
        psd_series.push(Series {
            name: Some(format!("a_{l}")),
            points: w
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
                    sensor.design.name, p.welch_frames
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
    if let Some((model, c, ..)) = &spectrum {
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
        if let Some((f, _)) = &sensed {
            series.push(Series {
                name: Some(format!(
                    "Kolmogorov through the sensor, D/r0 = {:.2}",
                    f.d_over_r0
                )),
                points: idx
                    .iter()
                    .zip(&f.variances)
                    .map(|(x, v)| (*x, v.log10()))
                    .collect(),
                color: RGBColor(200, 60, 40),
                width: 2,
                dashed: false,
            });
        }
        let flat = spectrum.as_ref().map_or(f64::NAN, |s| s.3);
        series.push(Series {
            name: Some("flat".into()),
            points: vec![(x_lo + 0.3, flat.log10()), (x_hi - 0.3, flat.log10())],
            color: RGBColor(150, 150, 150),
            width: 1,
            dashed: true,
        });
    }
    let marks = Markers {
        name: Some("measured variance".into()),
        points: idx
            .iter()
            .zip(&var)
            .map(|(x, v)| (*x, v.log10(), f64::NAN))
            .collect(),
        color: PALETTE[0],
    };
    let yr = span(
        &mut marks
            .points
            .iter()
            .map(|p| p.1)
            .chain(series.iter().flat_map(|s| s.points.iter().map(|p| p.1))),
    );
    line_plot(
        &stage.path("modal_power.png"),
        &LinePlot {
            title: format!(
                "{}: modal power spectrum (modes {})",
                sensor.design.name,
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
