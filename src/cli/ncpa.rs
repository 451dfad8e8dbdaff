//! `cmws ncpa SCENARIO.toml --pipeline PIPELINE.toml --out DIR [--frames N] [--seed S]
//! [--gain G] [--update-frames N] [--settled-after S] [--format fits|mcap|both]`: the loop closed on the science frames, open, closed
//! and with an oracle, on one seed (`pipeline::science_loop`); the scenario's `[loop]` table
//! gives the loop.

use super::{progress, CliResult, Context, UsageError};
use crate::pipeline::science_loop::experiment;
use crate::pipeline::{Overrides, PipelineConfig};
use crate::products::archive::Format;
use crate::sim::scenario::Scenario;
use crate::sim::science_loop::RunKind;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct NcpaArgs {
    /// The scenario (TOML), with a `[loop]` table.
    scenario: PathBuf,
    /// The pipeline whose per-frame stages read each frame (it must give the detector
    /// geometry, and have `photometry` and `contrast` stages).
    #[arg(long)]
    pipeline: PathBuf,
    /// Output directory (appears only once every run is complete).
    #[arg(long)]
    out: PathBuf,
    /// Frames per run (default: the scenario's).
    #[arg(long)]
    frames: Option<usize>,
    /// Override the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Override the `[loop]` table's gain.
    #[arg(long)]
    gain: Option<f64>,
    /// Override the `[loop]` table's frames per update.
    #[arg(long)]
    update_frames: Option<usize>,
    /// Override the `[loop]` table's start of the settled part (s).
    #[arg(long, value_name = "S")]
    settled_after: Option<f64>,
    /// The runs to make, of `open`, `closed` and `oracle` (a gain scan needs only `closed`).
    #[arg(long, value_delimiter = ',', default_values_t = RunKind::ALL)]
    runs: Vec<RunKind>,
    /// Containers of each run's archive.
    #[arg(long, value_enum, default_value_t = Format::Fits)]
    format: Format,
}

pub fn run(args: NcpaArgs, ctx: &Context) -> CliResult {
    let mut scenario = Scenario::from_file(&args.scenario, false)?;
    if let Some(n) = args.frames {
        if n < 2 {
            return Err(UsageError(format!("--frames {n}: a loop needs at least 2 frames")).into());
        }
        scenario.limit_frames(n);
    }
    if let Some(s) = args.seed {
        scenario.seed = s;
    }
    let total = scenario.total_frames();
    if let Some(c) = scenario.control.as_mut() {
        if let Some(g) = args.gain {
            if !(g > 0.0 && g < 2.0) {
                return Err(UsageError(format!("--gain {g}: must lie between 0 and 2")).into());
            }
            c.gain = g;
        }
        if let Some(n) = args.update_frames {
            if n < 1 {
                return Err(UsageError(format!("--update-frames {n}: at least 1")).into());
            }
            c.update_frames = n;
        }
        if let Some(t) = args.settled_after {
            let run_s = total as f64 / scenario.cadence_hz;
            if !(t >= 0.0 && t < run_s) {
                return Err(UsageError(format!(
                    "--settled-after {t}: must lie in [0, {run_s}) s, within the run"
                ))
                .into());
            }
            c.settled_after_s = t;
        }
    }
    let cfg = PipelineConfig::from_file(&args.pipeline, &Overrides::default())?;
    let name = scenario.name.clone();
    let frames = scenario.total_frames() as u64;
    let pb = progress::bar(args.runs.len() as u64 * frames, "frames", ctx.progress);
    let (dir, exp) = experiment(
        scenario,
        &cfg,
        &args.out,
        (args.format, &args.runs),
        &|| pb.inc(1),
    )?;
    pb.finish_and_clear();
    let line = |n: &str| {
        exp.run(n).map_or(String::new(), |r| {
            format!("{n} {:.3e} +/- {:.1e}", r.settled.mean, r.settled.error)
        })
    };
    let (closed, oracle) = exp.improvements();
    println!(
        "{name}: settled dark hole {}, {}, {} (design floor {:.2e}); improvement {:.3} +/- {:.3} \
         (oracle {:.3} +/- {:.3}); {:.0} frames/s -> {}",
        line("open"),
        line("closed"),
        line("oracle"),
        exp.floor.mean_cmws,
        closed.0,
        closed.1,
        oracle.0,
        oracle.1,
        exp.frames_per_s,
        dir.display()
    );
    Ok(())
}
