//! The empirical response matrix from a lab-calibration archive (`cmws calibrate`): every
//! file names its SLM setting in the header (SLMNOLL, SLMAMP; files without them are the
//! unaberrated reference), the frames' metrics are averaged per file, and `G` is the
//! least-squares slope per mode, exactly as the simulated calibration fits its pokes. The
//! simulated `G` is refitted at the same amplitudes, so the two compare like with like
//! (a strongly biased sensor is not linear over +-0.5 rad).

use super::inputs::Container;
use super::runner::Reduction;
use super::PipelineError;
use crate::io::frames::FitsCube;
use crate::sensing::{Calibrator, ResponseMatrix};
use serde::Serialize;

/// An empirical calibration next to the simulated one at the same amplitudes.
#[derive(Debug, Clone, Serialize)]
pub struct Empirical {
    pub modes: Vec<String>,
    pub g: Vec<Vec<f64>>,
    pub reference_metric: Vec<f64>,
    pub condition_number: f64,
    /// `(noll label, amplitude, frames)` of every setting used.
    pub settings: Vec<(String, f64, usize)>,
    pub simulated_g: Vec<Vec<f64>>,
    /// `G_jj(empirical) / G_jj(simulated) - 1` per mode.
    pub diagonal_difference: Vec<f64>,
    /// The design's own simulated G (its calibration amplitudes) and the same ratio to it.
    pub design_g: Vec<Vec<f64>>,
    pub diagonal_difference_design: Vec<f64>,
}

/// Fits `G` from the reduced lab archive; settings with `|amplitude| > max_amplitude` are
/// left out.
pub fn empirical(red: &Reduction, max_amplitude: f64) -> Result<Empirical, PipelineError> {
    let sensor = &red.archive.setup.sensor;
    let modes: Vec<String> = sensor.basis.ids().iter().map(|i| i.label()).collect();
    let n = modes.len();
    let mut reference: Vec<Vec<f64>> = Vec::new();
    let mut points: Vec<(usize, f64, Vec<f64>)> = Vec::new();
    let mut settings = Vec::new();
    for s in red
        .sources
        .iter()
        .filter(|s| s.container == Container::Fits)
    {
        let mut cube = FitsCube::open(&s.path).map_err(|e| PipelineError::Input {
            path: s.path.display().to_string(),
            message: e.to_string(),
        })?;
        let setting = cube.key_f64("SLMNOLL").zip(cube.key_f64("SLMAMP"));
        let metrics: Vec<&Vec<f64>> = red
            .archive
            .readings()
            .filter(|(r, _)| r.origin.file == s.name)
            .map(|(_, x)| &x.metric)
            .collect();
        if metrics.is_empty() {
            continue;
        }
        let mean: Vec<f64> = (0..n)
            .map(|i| metrics.iter().map(|m| m[i]).sum::<f64>() / metrics.len() as f64)
            .collect();
        match setting {
            None => reference.push(mean),
            Some((_, 0.0)) => reference.push(mean),
            Some((j, a)) => {
                let label = format!("{}", j as i64);
                let Some(k) = modes.iter().position(|m| *m == label) else {
                    log::warn!(
                        "{}: SLMNOLL = {label} is not a sensed mode; left out",
                        s.name
                    );
                    continue;
                };
                if a.abs() > max_amplitude {
                    continue;
                }
                settings.push((label, a, metrics.len()));
                points.push((k, a, mean));
            }
        }
    }
    let missing: Vec<&String> = (0..n)
        .filter(|k| !points.iter().any(|p| p.0 == *k))
        .map(|k| &modes[k])
        .collect();
    if reference.is_empty() || !missing.is_empty() {
        return Err(PipelineError::Input {
            path: red.sources.first().map(|s| s.path.display().to_string()).unwrap_or_default(),
            message: format!(
                "a calibration needs an unaberrated file (no SLMNOLL/SLMAMP) and settings of every \
                 mode within {max_amplitude} rad; missing: {}",
                if reference.is_empty() { "the reference".to_string() } else { format!("{missing:?}") }
            ),
        });
    }
    let reference_metric: Vec<f64> = (0..n)
        .map(|i| reference.iter().map(|m| m[i]).sum::<f64>() / reference.len() as f64)
        .collect();
    let cal = Calibrator {
        n_modes: n,
        amplitudes_rad: &[],
        condition_limit: sensor.design.condition_limit,
        reference: sensor.design.reference,
        a_c: vec![0.0; n],
    };
    let measured: ResponseMatrix = cal.fit(reference_metric.clone(), &points);
    // the design model at exactly the settings measured
    use rayon::prelude::*;
    let model_points: Vec<(usize, f64, Vec<f64>)> = points
        .par_iter()
        .map(|(k, a, _)| {
            let mut c = vec![0.0; n];
            c[*k] = *a;
            (*k, *a, sensor.metric_for_modes(&c))
        })
        .collect();
    let simulated = cal.fit(sensor.metric_for_modes(&vec![0.0; n]), &model_points);
    let diagonal_difference = (0..n)
        .map(|j| measured.g[j][j] / simulated.g[j][j] - 1.0)
        .collect();
    let design_g = red.archive.setup.model.rm.g.clone();
    let diagonal_difference_design = (0..n)
        .map(|j| measured.g[j][j] / design_g[j][j] - 1.0)
        .collect();
    Ok(Empirical {
        modes,
        g: measured.g.clone(),
        reference_metric,
        condition_number: measured.condition_number,
        settings,
        simulated_g: simulated.g,
        diagonal_difference,
        design_g,
        diagonal_difference_design,
    })
}
