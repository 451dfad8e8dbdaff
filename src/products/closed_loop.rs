//! Products of `cmws closed-loop` (paper Fig. 5) and `cmws convergence-map` (Fig. 6).

use crate::io::atomic;
use crate::io::atomic::{ProductKind, StagedDir};
use crate::io::json::to_text;
use crate::io::table::{write_csv, Table};
use crate::io::IoError;
use crate::optics::focal::FocalGrid;
use crate::optics::metrics::radial_profile;
use crate::products::pictures::psf_picture;
use crate::products::schema::{LoopJson, MapJson};
use crate::report::colormap::Colormap;
use crate::report::plots::{image_map, line_plot, ImageMap, LinePlot, Series};
use crate::sensing::ResponseMatrix;
use crate::sensing::{Optics, Sensor};
use crate::sim::closed_loop::{self as sim, LoopRun, CONVERGED_RAD};
use crate::sim::convergence::{self, failure_amplitude, Cell};
use ndarray::Array2;
use plotters::style::RGBColor;
use std::path::{Path, PathBuf};

/// Runs a closed loop and writes `loop.csv`, `loop.json` and its pictures into `out`.
pub fn loop_product(
    sensor: &Sensor,
    rm: &ResponseMatrix,
    setup: &LoopSetup,
    out: &Path,
) -> Result<(LoopRun, PathBuf), IoError> {
    let design_file = Path::new(&sensor.design.source);
    let stage = StagedDir::new(out, ProductKind::ClosedLoop, &[design_file])?;
    let run = sim::run(
        sensor,
        rm,
        &sim::equal_amplitudes(setup.amplitude, &setup.signs),
        setup.gain,
        setup.iterations,
    );
    write_loop_table(sensor, &run, &stage)?;
    write_loop_pictures(sensor, &run, &stage)?;
    let summary = LoopJson {
        cmws_version: crate::VERSION.into(),
        design: sensor.design.name.clone(),
        amplitude_per_mode_rad: setup.amplitude,
        gain: setup.gain,
        iterations: setup.iterations,
        signs: setup.signs.clone(),
        seed: setup.seed,
        initial_residual_rms: run.steps[0].residual_rms,
        converged_at: run.converged_at,
        final_residual_rms: run.final_residual(),
        final_strehl: run.steps.last().map(|s| s.strehl),
        reconstruction_reference: rm.reference,
    };
    atomic::write_file(&stage.path("loop.json"), to_text(&summary).as_bytes())?;
    Ok((run, stage.commit()?))
}

/// What a closed loop starts from and how it is driven.
#[derive(Debug, Clone)]
pub struct LoopSetup {
    pub amplitude: f64,
    pub gain: f64,
    pub iterations: usize,
    pub signs: Vec<f64>,
    pub seed: Option<u64>,
}

/// The amplitude x gain grid of a convergence map.
#[derive(Debug, Clone)]
pub struct MapSetup {
    pub amplitudes: Vec<f64>,
    pub gains: Vec<f64>,
    pub iterations: usize,
    pub signs: Vec<f64>,
    pub seed: Option<u64>,
}

/// Runs a convergence map and writes `map.csv`, `map.json` and the two heat maps into `out`.
pub fn map_product(
    sensor: &Sensor,
    rm: &ResponseMatrix,
    setup: &MapSetup,
    out: &Path,
    tick: &(dyn Fn() + Sync),
) -> Result<(Vec<Cell>, PathBuf), IoError> {
    let design_file = Path::new(&sensor.design.source);
    let stage = StagedDir::new(out, ProductKind::ConvergenceMap, &[design_file])?;
    let cells = convergence::map(
        sensor,
        rm,
        &setup.amplitudes,
        &setup.gains,
        &setup.signs,
        setup.iterations,
        tick,
    );
    write_map_table(&cells, &stage)?;
    write_map_pictures(
        &sensor.design.name,
        &setup.amplitudes,
        &setup.gains,
        &cells,
        setup.iterations,
        &stage,
    )?;
    let summary = MapJson {
        cmws_version: crate::VERSION.into(),
        design: sensor.design.name.clone(),
        iterations: setup.iterations,
        signs: setup.signs.clone(),
        seed: setup.seed,
        cells: cells.len(),
        converged_cells: cells.iter().filter(|c| c.converged).count(),
        smallest_amplitude_failing_at_every_gain: failure_amplitude(&setup.amplitudes, &cells),
    };
    atomic::write_file(&stage.path("map.json"), to_text(&summary).as_bytes())?;
    Ok((cells, stage.commit()?))
}

/// `loop.csv`: `iteration`, `residual_rms`, `strehl`, then the estimates `a_<j>`.
pub fn write_loop_table(sensor: &Sensor, run: &LoopRun, stage: &StagedDir) -> Result<(), IoError> {
    let s = &run.steps;
    let mut t = Table::new()
        .i64("iteration", s.iter().map(|s| s.iteration as i64).collect())
        .f64("residual_rms", s.iter().map(|s| s.residual_rms).collect())
        .f64("strehl", s.iter().map(|s| s.strehl).collect());
    for (k, id) in sensor.basis.ids().iter().enumerate() {
        t = t.f64(
            &format!("a_{}", id.label()),
            s.iter().map(|s| s.estimates[k]).collect(),
        );
    }
    write_csv(&mut t.frame(), &stage.path("loop.csv"))
}

/// Aberrated and corrected PSFs, their radial profiles, Strehl and residual per iteration.
pub fn write_loop_pictures(
    sensor: &Sensor,
    run: &LoopRun,
    stage: &StagedDir,
) -> Result<(), IoError> {
    let grid = sensor.picture_grid();
    let first = &run.steps[0];
    let last = run.steps.last().expect("initial state");
    let psf_of = |c: &[f64]| sensor.psf(Some(&sensor.modal_phase(c)), &grid, Optics::Full);
    let (aberrated, corrected) = rayon::join(|| psf_of(&first.residual), || psf_of(&last.residual));
    let name = &sensor.design.name;
    psf_picture(
        sensor,
        &aberrated,
        &grid,
        &format!("{name}: aberrated, {:.2} rad RMS", first.residual_rms),
        &stage.path("psf_aberrated.png"),
    )?;
    psf_picture(
        sensor,
        &corrected,
        &grid,
        &format!(
            "{name}: after {} iterations, {:.1e} rad RMS",
            last.iteration, last.residual_rms
        ),
        &stage.path("psf_corrected.png"),
    )?;
    write_profiles(sensor, &grid, &aberrated, &corrected, stage)?;
    let its: Vec<f64> = run.steps.iter().map(|s| s.iteration as f64).collect();
    let x_range = (0.0, its.last().copied().unwrap_or(1.0).max(1.0));
    line_plot(
        &stage.path("strehl.png"),
        &LinePlot {
            markers: Vec::new(),
            title: format!("{name}: science-PSF Strehl"),
            x_label: "iteration".into(),
            y_label: "Strehl (relative to the unaberrated sensor)".into(),
            x_range,
            y_range: (0.0, 1.05),
            series: vec![series(
                "Strehl",
                &its,
                run.steps.iter().map(|s| s.strehl),
                RGBColor(20, 20, 20),
            )],
        },
    )?;
    let lg: Vec<f64> = run
        .steps
        .iter()
        .map(|s| s.residual_rms.max(1e-12).log10())
        .collect();
    let lo = lg
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
        .floor()
        .min(-2.5);
    let hi = lg
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil()
        .max(0.5);
    line_plot(
        &stage.path("residual.png"),
        &LinePlot {
            markers: Vec::new(),
            title: format!("{name}: residual wavefront error"),
            x_label: "iteration".into(),
            y_label: "log10 residual RMS (rad)".into(),
            x_range,
            y_range: (lo, hi),
            series: vec![
                series("residual", &its, lg.iter().copied(), RGBColor(200, 30, 30)),
                Series {
                    name: Some(format!("convergence ({CONVERGED_RAD} rad)")),
                    points: vec![
                        (x_range.0, CONVERGED_RAD.log10()),
                        (x_range.1, CONVERGED_RAD.log10()),
                    ],
                    color: RGBColor(120, 120, 120),
                    width: 1,
                    dashed: true,
                },
            ],
        },
    )
}

fn series(name: &str, x: &[f64], y: impl Iterator<Item = f64>, color: RGBColor) -> Series {
    Series {
        name: Some(name.into()),
        points: x.iter().copied().zip(y).collect(),
        color,
        width: 2,
        dashed: false,
    }
}

/// Azimuthal mean (log10, Strehl units) of both PSFs: over the dark-hole sector for an APP
/// design, all azimuths otherwise.
fn write_profiles(
    sensor: &Sensor,
    grid: &FocalGrid,
    aberrated: &Array2<f64>,
    corrected: &Array2<f64>,
    stage: &StagedDir,
) -> Result<(), IoError> {
    let app = sensor.design.app.clone();
    let sector = move |t: f64| {
        app.as_ref()
            .is_none_or(|a| a.in_inner_sector(t, crate::sensing::dark_hole::EDGE_MARGIN_DEG))
    };
    let reach = sensor
        .design
        .app
        .as_ref()
        .map_or(8.0, |a| a.outer_lod + 2.0);
    let prof = |psf: &Array2<f64>| -> Vec<(f64, f64)> {
        radial_profile(psf, grid, (0.0, 0.0), 0.25, Some(&sector))
            .into_iter()
            .filter(|b| b.radius_lod <= reach)
            .map(|b| (b.radius_lod, b.mean.max(1e-12).log10()))
            .collect()
    };
    let (a, c) = (prof(aberrated), prof(corrected));
    let lo = a.iter().chain(&c).map(|p| p.1).fold(0.0, f64::min).floor();
    line_plot(
        &stage.path("radial_profiles.png"),
        &LinePlot {
            markers: Vec::new(),
            title: format!("{}: azimuthal mean intensity", sensor.design.name),
            x_label: "radius (lambda/D)".into(),
            y_label: "log10 intensity (Strehl units)".into(),
            x_range: (0.0, reach),
            y_range: (lo, 0.2),
            series: vec![
                Series {
                    name: Some("aberrated".into()),
                    points: a,
                    color: RGBColor(40, 160, 60),
                    width: 2,
                    dashed: false,
                },
                Series {
                    name: Some("corrected".into()),
                    points: c,
                    color: RGBColor(30, 90, 200),
                    width: 2,
                    dashed: false,
                },
            ],
        },
    )
}

/// `map.csv`: `amplitude`, `gain`, `iterations`, `converged`, `final_residual`.
pub fn write_map_table(cells: &[Cell], stage: &StagedDir) -> Result<(), IoError> {
    let mut df = Table::new()
        .f64("amplitude", cells.iter().map(|c| c.amplitude).collect())
        .f64("gain", cells.iter().map(|c| c.gain).collect())
        .i64(
            "iterations",
            cells.iter().map(|c| c.iterations as i64).collect(),
        )
        .i64(
            "converged",
            cells.iter().map(|c| i64::from(c.converged)).collect(),
        )
        .f64(
            "final_residual",
            cells.iter().map(|c| c.final_residual).collect(),
        )
        .frame();
    write_csv(&mut df, &stage.path("map.csv"))
}

/// The two heat maps of Fig. 6: iterations to converge, and log10 final residual.
pub fn write_map_pictures(
    name: &str,
    amplitudes: &[f64],
    gains: &[f64],
    cells: &[Cell],
    iterations: usize,
    stage: &StagedDir,
) -> Result<(), IoError> {
    let (na, ng) = (amplitudes.len(), gains.len());
    // cells are amplitude-major; rows of the picture are gains
    let at =
        |f: &dyn Fn(&Cell) -> f64| Array2::from_shape_fn((ng, na), |(g, a)| f(&cells[a * ng + g]));
    let edges = |v: &[f64]| {
        let step = if v.len() > 1 { v[1] - v[0] } else { 1.0 };
        (v[0] - 0.5 * step, v[v.len() - 1] + 0.5 * step)
    };
    let (a0, a1) = edges(amplitudes);
    let (g0, g1) = edges(gains);
    let its = at(&|c| c.iterations as f64);
    image_map(
        &stage.path("iterations.png"),
        &ImageMap {
            data: &its,
            extent: (a0, a1, g0, g1),
            range: (0.0, iterations as f64),
            colormap: Colormap::Viridis,
            title: format!("{name}: iterations to converge ({iterations} = not converged)"),
            x_label: "initial a_k per mode (rad RMS)".into(),
            y_label: "loop gain".into(),
            bar_label: "iterations".into(),
            annotations: Vec::new(),
        },
    )?;
    let res = at(&|c| c.final_residual.max(1e-16).log10());
    let lo = res.iter().copied().fold(f64::INFINITY, f64::min).floor();
    let hi = res
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil()
        .max(lo + 1.0);
    image_map(
        &stage.path("residual.png"),
        &ImageMap {
            data: &res,
            extent: (a0, a1, g0, g1),
            range: (lo, hi),
            colormap: Colormap::Viridis,
            title: format!("{name}: residual after {iterations} iterations"),
            x_label: "initial a_k per mode (rad RMS)".into(),
            y_label: "loop gain".into(),
            bar_label: "log10 residual RMS (rad)".into(),
            annotations: Vec::new(),
        },
    )
}
