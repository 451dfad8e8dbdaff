//! The products of `cmws ncpa` beside its three archives (`open/`, `closed/`, `oracle/`):
//! each run's telemetry (`<run>/loop.parquet`), the radial contrast curves
//! (`radial.parquet`), the summary (`experiment.json`), three pictures (the dark hole
//! against time, the radial curves beside the design's floors as the paper's Fig. 3c, the
//! residual wavefront in and outside the sensed modes against time) and a page gathering them
//! (`report.html`, `report.md`).

use super::report::format::{sig, with_error};
use super::schema::{NcpaJson, NcpaNoiseJson, NcpaRunJson, NcpaZoneJson};
use crate::io::atomic::{self, StagedDir};
use crate::io::json::to_text;
use crate::io::table::{write_parquet, Table};
use crate::io::IoError;
use crate::optics::metrics::RadialBin;
use crate::report::plots::{line_plot, LinePlot, Series};
use crate::sim::science_loop::{Experiment, LoopRun};
use askama::Template;
use base64::Engine;
use plotters::style::RGBColor;

/// Each run's colour in the pictures.
fn colour(c: &crate::sim::science_loop::Correction) -> RGBColor {
    match c.name() {
        "open" => RGBColor(200, 60, 30),
        "closed" => RGBColor(30, 90, 200),
        _ => RGBColor(40, 160, 60),
    }
}
const FLOOR: RGBColor = RGBColor(90, 90, 90);

/// Writes every product of `exp` into `stage` (its archives are there already).
pub fn write(exp: &Experiment, stage: &StagedDir) -> Result<(), IoError> {
    for run in &exp.runs {
        let path = stage.path(run.correction.name()).join("loop.parquet");
        write_telemetry(run, &exp.modes, &path)?;
    }
    write_radial(exp, &stage.path("radial.parquet"))?;
    let summary = summary(exp);
    atomic::write_file(&stage.path("experiment.json"), to_text(&summary).as_bytes())?;
    contrast_picture(exp, &stage.path("contrast_time.png"))?;
    radial_picture(exp, &stage.path("radial_contrast.png"))?;
    residual_picture(exp, &stage.path("residual_time.png"))?;
    page(&summary, stage)
}

/// `time_s`, `command_<mode>`, `estimate_<mode>`, `residual_<mode>` (rad RMS; `modes` the
/// labels, `4` for Noll 4), `sensed_rms`, `outside_rms` (rad), `strehl`,
/// `dark_hole_contrast` and, with a zone, `zone_contrast` (of the peak), `flag`.
fn write_telemetry(run: &LoopRun, modes: &[String], path: &std::path::Path) -> Result<(), IoError> {
    let f = &run.frames;
    let col = |g: &dyn Fn(&crate::sim::science_loop::LoopFrame) -> f64| f.iter().map(g).collect();
    let mut t = Table::new().f64("time_s", col(&|x| x.time_s));
    for (m, label) in modes.iter().enumerate() {
        t = t
            .f64(&format!("command_{label}"), col(&|x| x.command[m]))
            .f64(
                &format!("estimate_{label}"),
                col(&|x| x.estimate.as_ref().map_or(f64::NAN, |e| e[m])),
            )
            .f64(&format!("residual_{label}"), col(&|x| x.sensed[m]));
    }
    t = t
        .f64("sensed_rms", col(&|x| x.sensed_rms))
        .f64("outside_rms", col(&|x| x.outside_rms))
        .f64("strehl", col(&|x| x.strehl))
        .f64("dark_hole_contrast", col(&|x| x.contrast));
    if run.zone.is_some() {
        t = t.f64("zone_contrast", col(&|x| x.zone_contrast));
    }
    let mut df = t
        .str(
            "flag",
            f.iter()
                .map(|x| x.flag.clone().unwrap_or_default())
                .collect(),
        )
        .frame();
    write_parquet(&mut df, path)
}

/// Long format: `curve` (`open`, `closed`, `oracle`, `design_app`, `design_cmws`),
/// `radius_lod`, `mean`, `std` (of the peak), `pixels`.
fn write_radial(exp: &Experiment, path: &std::path::Path) -> Result<(), IoError> {
    let mut rows: Vec<(String, &RadialBin)> = Vec::new();
    for r in &exp.runs {
        rows.extend(
            r.radial
                .iter()
                .map(|b| (r.correction.name().to_string(), b)),
        );
    }
    rows.extend(exp.floor.app.iter().map(|b| ("design_app".to_string(), b)));
    rows.extend(
        exp.floor
            .cmws
            .iter()
            .map(|b| ("design_cmws".to_string(), b)),
    );
    let mut df = Table::new()
        .str("curve", rows.iter().map(|r| r.0.clone()).collect())
        .f64("radius_lod", rows.iter().map(|r| r.1.radius_lod).collect())
        .f64("mean", rows.iter().map(|r| r.1.mean).collect())
        .f64("std", rows.iter().map(|r| r.1.std).collect())
        .i64("pixels", rows.iter().map(|r| r.1.count as i64).collect())
        .frame();
    write_parquet(&mut df, path)
}

fn summary(exp: &Experiment) -> NcpaJson {
    let (closed, oracle) = exp.improvements();
    let s = &exp.settings;
    NcpaJson {
        cmws_version: crate::VERSION.into(),
        scenario: exp.scenario.clone(),
        design: exp.design.clone(),
        gain: s.gain,
        leak: s.leak,
        update_frames: s.update_frames,
        delay_frames: s.delay_frames,
        settled_after_s: s.settled_after_s,
        runs: exp
            .runs
            .iter()
            .map(|r| NcpaRunJson {
                run: r.correction.name().into(),
                frames: r.frames.len(),
                flagged: r.frames.iter().filter(|f| f.flag.is_some()).count(),
                settled_contrast: r.settled.mean,
                settled_contrast_error: r.settled.error,
                settled_frames: r.settled.frames,
                settled_sensed_rms: r.settled.sensed_rms,
                settled_outside_rms: r.settled.outside_rms,
                settled_zone_contrast: r.zone.map(|z| z.mean),
                settled_zone_contrast_error: r.zone.map(|z| z.error),
            })
            .collect(),
        improvement: closed.0,
        improvement_error: closed.1,
        improvement_lower_limit: exp.lower_limit(),
        oracle_improvement: oracle.0,
        oracle_improvement_error: oracle.1,
        design_floor: exp.floor.mean_cmws,
        design_floor_app: exp.floor.mean_app,
        frames_per_s: exp.frames_per_s,
        noise: exp
            .noise
            .iter()
            .map(|m| NcpaNoiseJson {
                mode: m.mode.clone(),
                predicted_sigma: m.predicted_sigma,
                measured_sigma: m.measured_sigma,
                predicted_residual: m.predicted_residual,
                measured_residual: m.measured_residual,
            })
            .collect(),
        zone: exp.zone.map(|z| {
            let (closed, oracle) = exp.zone_improvements();
            NcpaZoneJson {
                centre_lod: z.centre_lod,
                radius_lod: z.radius_lod,
                design_floor: z.floor,
                improvement: closed.0,
                improvement_error: closed.1,
                oracle_improvement: oracle.0,
                oracle_improvement_error: oracle.1,
            }
        }),
    }
}

fn lg(v: f64) -> f64 {
    v.max(1e-12).log10()
}

/// The range of `values` widened to whole half-decades, `(lo, hi)` in log10.
fn log_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if lo > hi {
        return (-8.0, -2.0);
    }
    ((2.0 * lg(lo)).floor() / 2.0, (2.0 * lg(hi)).ceil() / 2.0)
}

fn duration(exp: &Experiment) -> f64 {
    exp.runs
        .iter()
        .filter_map(|r| r.frames.last())
        .map(|f| f.time_s)
        .fold(0.0, f64::max)
        .max(1e-3)
}

fn floor_line(exp: &Experiment, name: &str) -> Series {
    Series {
        name: Some(name.into()),
        points: vec![
            (0.0, lg(exp.floor.mean_cmws)),
            (duration(exp), lg(exp.floor.mean_cmws)),
        ],
        color: FLOOR,
        width: 1,
        dashed: true,
    }
}

/// Points per run in the contrast picture: each the mean of consecutive frames, so that the
/// photon and read noise of single frames near the floor (often below zero there) does not
/// hide the trend.
const CONTRAST_POINTS: usize = 50;

/// `(time, mean of measure)` of consecutive groups of `per` frames where it is finite.
fn binned(
    frames: &[crate::sim::science_loop::LoopFrame],
    per: usize,
    measure: fn(&crate::sim::science_loop::LoopFrame) -> f64,
) -> Vec<(f64, f64)> {
    let used: Vec<_> = frames.iter().filter(|f| measure(f).is_finite()).collect();
    used.chunks(per.max(1))
        .map(|c| {
            let n = c.len() as f64;
            (
                c.iter().map(|f| f.time_s).sum::<f64>() / n,
                c.iter().map(|f| measure(f)).sum::<f64>() / n,
            )
        })
        .collect()
}

fn contrast_picture(exp: &Experiment, path: &std::path::Path) -> Result<(), IoError> {
    let frames = exp.runs.iter().map(|r| r.frames.len()).max().unwrap_or(1);
    let per = frames.div_ceil(CONTRAST_POINTS);
    let points: Vec<Vec<(f64, f64)>> = exp
        .runs
        .iter()
        .map(|r| binned(&r.frames, per, |f| f.contrast))
        .collect();
    let zone_points: Vec<Vec<(f64, f64)>> = exp
        .runs
        .iter()
        .filter(|_| exp.zone.is_some())
        .map(|r| binned(&r.frames, per, |f| f.zone_contrast))
        .collect();
    let mut series: Vec<Series> = exp
        .runs
        .iter()
        .zip(&points)
        .map(|(r, p)| Series {
            name: Some(format!(
                "{}: settled {}",
                r.correction.name(),
                sig(r.settled.mean, 3)
            )),
            points: p.iter().map(|&(t, c)| (t, lg(c))).collect(),
            color: colour(&r.correction),
            width: 2,
            dashed: false,
        })
        .collect();
    series.extend(exp.runs.iter().zip(&zone_points).map(|(r, p)| Series {
        name: Some(format!(
            "{}: zone, settled {}",
            r.correction.name(),
            sig(r.zone.map_or(f64::NAN, |z| z.mean), 3)
        )),
        points: p.iter().map(|&(t, c)| (t, lg(c))).collect(),
        color: colour(&r.correction),
        width: 1,
        dashed: true,
    }));
    series.push(floor_line(exp, "design floor (noise-free)"));
    let values = points
        .iter()
        .chain(&zone_points)
        .flatten()
        .map(|p| p.1)
        .chain([exp.floor.mean_cmws]);
    line_plot(
        path,
        &LinePlot {
            title: format!("{}: dark-hole contrast, open and closed loop", exp.scenario),
            x_label: "time (s)".into(),
            y_label: format!(
                "log10 dark-hole contrast (of the unaberrated peak), mean of {per} frames"
            ),
            x_range: (0.0, duration(exp)),
            y_range: log_range(values),
            series,
            markers: Vec::new(),
        },
    )
}

fn radial_picture(exp: &Experiment, path: &std::path::Path) -> Result<(), IoError> {
    let mut series = Vec::new();
    let mut curve = |bins: &[RadialBin], name: String, color: RGBColor, width: u32| {
        series.extend(super::contrast::radial_series(bins, &name, color, width));
    };
    for r in &exp.runs {
        let color = colour(&r.correction);
        curve(
            &r.radial,
            format!("{} loop, settled", r.correction.name()),
            color,
            3,
        );
    }
    curve(
        &exp.floor.app,
        "design: APP alone".into(),
        RGBColor(150, 150, 150),
        2,
    );
    curve(&exp.floor.cmws, "design: APP + hologram".into(), FLOOR, 2);
    let bins = || {
        exp.runs
            .iter()
            .flat_map(|r| r.radial.iter())
            .chain(&exp.floor.app)
            .chain(&exp.floor.cmws)
    };
    let (r0, r1) = bins().fold((f64::INFINITY, 0.0f64), |(a, b), x| {
        (a.min(x.radius_lod), b.max(x.radius_lod))
    });
    line_plot(
        path,
        &LinePlot {
            title: format!("{}: radial contrast over the dark hole", exp.scenario),
            x_label: "separation (lambda/D)".into(),
            y_label: "log10 contrast (dashed: mean + 1 sigma)".into(),
            x_range: (r0.min(r1), r1.max(r0 + 1.0)),
            y_range: log_range(bins().flat_map(|b| [b.mean, b.mean + b.std])),
            series,
            markers: Vec::new(),
        },
    )
}

fn residual_picture(exp: &Experiment, path: &std::path::Path) -> Result<(), IoError> {
    let mut series = Vec::new();
    for r in &exp.runs {
        let (name, color) = (r.correction.name(), colour(&r.correction));
        series.push(Series {
            name: Some(format!("{name}: in the sensed modes")),
            points: r.frames.iter().map(|f| (f.time_s, f.sensed_rms)).collect(),
            color,
            width: 2,
            dashed: false,
        });
        series.push(Series {
            name: Some(format!("{name}: outside them")),
            points: r.frames.iter().map(|f| (f.time_s, f.outside_rms)).collect(),
            color,
            width: 1,
            dashed: true,
        });
    }
    let top = exp
        .runs
        .iter()
        .flat_map(|r| r.frames.iter().flat_map(|f| [f.sensed_rms, f.outside_rms]))
        .fold(0.0f64, f64::max);
    line_plot(
        path,
        &LinePlot {
            title: format!("{}: true residual wavefront", exp.scenario),
            x_label: "time (s)".into(),
            y_label: "residual (rad RMS at lambda0)".into(),
            x_range: (0.0, duration(exp)),
            y_range: (0.0, (1.1 * top).max(1e-3)),
            series,
            markers: Vec::new(),
        },
    )
}

/// `n frame` or `n frames`.
fn frames(n: usize) -> String {
    format!("{n} frame{}", if n == 1 { "" } else { "s" })
}

/// What the page shows, formatted.
struct Page {
    name: String,
    version: String,
    design: String,
    loop_text: String,
    improvement: String,
    lower_limit: String,
    oracle: String,
    floor: String,
    /// The zone's improvements and floor, one sentence (empty without a zone).
    zone: String,
    head: Vec<String>,
    rows: Vec<Vec<String>>,
    noise_head: Vec<String>,
    noise_rows: Vec<Vec<String>>,
    figures: Vec<(String, String, String)>,
}

#[derive(Template)]
#[template(path = "ncpa.html")]
struct Html<'a> {
    page: &'a Page,
}

#[derive(Template)]
#[template(path = "ncpa.md")]
struct Markdown<'a> {
    page: &'a Page,
}

fn page(s: &NcpaJson, stage: &StagedDir) -> Result<(), IoError> {
    let mut figures = Vec::new();
    for (file, caption) in [
        (
            "contrast_time.png",
            "the mean dark-hole contrast of every frame (the contrast stage), each run, against time (thin dashed: in the stage's zone, where it has one); grey dashed: the design's noise-free floor",
        ),
        (
            "radial_contrast.png",
            "the settled frames' azimuthal mean over the dark hole's span against separation (dashed: mean + 1 sigma), beside the design's own floors (cf. the paper's Fig. 3c)",
        ),
        (
            "residual_time.png",
            "the true residual wavefront of every frame, in the sensed modes (solid) and outside them (dashed)",
        ),
    ] {
        let path = stage.path(file);
        let bytes = std::fs::read(&path).map_err(|e| IoError::file(&path, e))?;
        figures.push((
            file.to_string(),
            caption.to_string(),
            base64::engine::general_purpose::STANDARD.encode(&bytes),
        ));
    }
    let p = Page {
        name: s.scenario.clone(),
        version: s.cmws_version.clone(),
        design: s.design.clone(),
        loop_text: format!(
            "gain {}, leak {}, one update from the mean estimate of every {} (update_frames), applied {} after the last of them ends (delay_frames); contrast averaged from {} s on",
            s.gain,
            s.leak,
            frames(s.update_frames),
            frames(s.delay_frames),
            s.settled_after_s
        ),
        improvement: with_error(s.improvement, s.improvement_error),
        lower_limit: sig(s.improvement_lower_limit, 3),
        oracle: with_error(s.oracle_improvement, s.oracle_improvement_error),
        floor: sig(s.design_floor, 3),
        zone: s.zone.as_ref().map_or_else(String::new, |z| {
            format!(
                "in the zone of radius {} lambda/D about ({}, {}) lambda/D: improvement {}, oracle {}, design floor {}",
                z.radius_lod,
                z.centre_lod[0],
                z.centre_lod[1],
                with_error(z.improvement, z.improvement_error),
                with_error(z.oracle_improvement, z.oracle_improvement_error),
                sig(z.design_floor, 3)
            )
        }),
        head: [
            "run",
            "frames",
            "flagged",
            "settled contrast",
            "settled frames",
            "sensed residual (rad)",
            "outside (rad)",
        ]
        .into_iter()
        .chain(s.zone.as_ref().map(|_| "settled zone contrast"))
        .map(String::from)
        .collect(),
        rows: s
            .runs
            .iter()
            .map(|r| {
                let zone = r
                    .settled_zone_contrast
                    .zip(r.settled_zone_contrast_error)
                    .map(|(m, e)| with_error(m, e));
                [
                    r.run.clone(),
                    r.frames.to_string(),
                    r.flagged.to_string(),
                    with_error(r.settled_contrast, r.settled_contrast_error),
                    r.settled_frames.to_string(),
                    sig(r.settled_sensed_rms, 3),
                    sig(r.settled_outside_rms, 3),
                ]
                .into_iter()
                .chain(zone)
                .collect()
            })
            .collect(),
        noise_head: [
            "mode",
            "estimate noise per frame, predicted (rad)",
            "measured (rad)",
            "settled residual, predicted (rad)",
            "measured (rad)",
        ]
        .map(String::from)
        .to_vec(),
        noise_rows: s
            .noise
            .iter()
            .map(|m| {
                vec![
                    m.mode.clone(),
                    sig(m.predicted_sigma, 3),
                    sig(m.measured_sigma, 3),
                    sig(m.predicted_residual, 3),
                    sig(m.measured_residual, 3),
                ]
            })
            .collect(),
        figures,
    };
    let render = |r: Result<String, askama::Error>| {
        r.map_err(|e| {
            IoError::file(
                &stage.path("report.html"),
                std::io::Error::other(e.to_string()),
            )
        })
    };
    atomic::write_file(
        &stage.path("report.html"),
        render(Html { page: &p }.render())?.as_bytes(),
    )?;
    atomic::write_file(
        &stage.path("report.md"),
        render(Markdown { page: &p }.render())?.as_bytes(),
    )
}
