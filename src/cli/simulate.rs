//! `cmws simulate SCENARIO.toml --out DIR [--frames N] [--seed S] [--format fits|mcap|both] [--full]`,
//! or `--to shm:NAME [--rate HZ] [--seconds S]` to play the frames into a stream, or
//! `--to shm:NAME --dm shm:DM [--iterations N] [--delay D] --out DIR` to close a loop through
//! the streams.

use super::CliResult;
use super::{progress, Context, UsageError};
use crate::products::archive::{self, Format};
use crate::products::stream_loop;
use crate::sim::live::lock_step::LoopSpec;
use crate::sim::live::player;
use crate::sim::scenario::Scenario;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// The scenario file (TOML).
    scenario: PathBuf,
    /// Output directory (appears only once the archive, or the loop, is complete).
    #[arg(long, required_unless_present = "to")]
    out: Option<PathBuf>,
    /// Play the frames into an ImageStreamIO stream instead, `shm:NAME` (created or
    /// replaced in `$MILK_SHM_DIR`).
    #[arg(long)]
    to: Option<String>,
    /// Frames per second played into `--to` (50 to 2000; default: the scenario's cadence).
    #[arg(long)]
    rate: Option<f64>,
    /// Play for this many seconds, cycling through the frames (default: each frame once).
    #[arg(long)]
    seconds: Option<f64>,
    /// Close a loop: each frame is made behind this mirror stream's command (`shm:NAME`, as
    /// `cmws dm` posts it) and the next waits for the mirror's answer (needs --to and --out).
    #[arg(long, requires_all = ["to", "out"], conflicts_with_all = ["rate", "seconds"])]
    dm: Option<String>,
    /// Corrections in a loop (--dm).
    #[arg(long, requires = "dm", default_value_t = 20)]
    iterations: usize,
    /// Frames of delay in a loop (--dm): frame k is made behind the mirror's answer to frame
    /// k - 1 - DELAY (as `[loop] delay_frames` in `cmws ncpa`).
    #[arg(long, requires = "dm", default_value_t = 0)]
    delay: usize,
    /// At most this many frames per file.
    #[arg(long)]
    frames: Option<usize>,
    /// Override the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    #[arg(long, value_enum, default_value_t = Format::Fits)]
    format: Format,
    /// Paper-sized frame counts (3,000 per focus position; 20,790 broadband frames).
    #[arg(long)]
    full: bool,
}

pub fn run(args: SimulateArgs, ctx: &Context) -> CliResult {
    if args.out.is_some() && args.to.is_some() && args.dm.is_none() {
        return Err(UsageError("--out goes with --to only for a loop (--dm)".into()).into());
    }
    if args.out.is_some() && (args.rate.is_some() || args.seconds.is_some()) {
        return Err(UsageError("--rate and --seconds go with --to shm:NAME".into()).into());
    }
    let mut scenario = Scenario::from_file(&args.scenario, args.full)?;
    if let Some(n) = args.frames {
        if n == 0 {
            return Err(UsageError("--frames 0: at least one frame per file".into()).into());
        }
        scenario.limit_frames(n);
    }
    if let Some(s) = args.seed {
        scenario.seed = s;
    }
    let name = scenario.name.clone();
    if let (Some(dm), Some(to), Some(out)) = (&args.dm, &args.to, &args.out) {
        return play_loop(scenario, (to, dm), (args.iterations, args.delay), out, ctx);
    }
    let total = scenario.total_frames();
    let pb = progress::bar(total as u64, "frames", ctx.progress);
    let Some(out) = args.out else {
        let stream = super::stream::stream_name("--to", args.to.as_deref().unwrap_or_default())?;
        let rate = args.rate.unwrap_or(scenario.cadence_hz);
        let (lo, hi) = player::RATES_HZ;
        if !(lo..=hi).contains(&rate) {
            return Err(UsageError(format!("--rate {rate}: between {lo} and {hi} Hz")).into());
        }
        if let Some(s) = args.seconds.filter(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(UsageError(format!("--seconds {s}: a positive duration")).into());
        }
        let played = player::play(scenario, &stream, rate, args.seconds, &|k| pb.inc(k as u64))?;
        pb.finish_and_clear();
        println!(
            "{name}: {} frames played into shm:{stream} at {rate} Hz; {} late by more than a \
             period (worst {:.3} ms)",
            played.frames,
            played.late,
            played.worst_late_s * 1e3
        );
        return Ok(());
    };
    let (dir, n) = archive::simulate(scenario, &out, args.format, &|k| pb.inc(k as u64))?;
    pb.finish_and_clear();
    println!("{name}: {n} frames -> {}", dir.display());
    Ok(())
}

/// `--to shm:FRAMES --dm shm:DM --out DIR`: the loop through the streams.
fn play_loop(
    scenario: crate::sim::scenario::Scenario,
    (to, dm): (&str, &str),
    (iterations, delay): (usize, usize),
    out: &std::path::Path,
    ctx: &Context,
) -> CliResult {
    let frames = super::stream::stream_name("--to", to)?;
    let dm = super::stream::stream_name("--dm", dm)?;
    if frames == dm {
        return Err(UsageError(format!("--to and --dm are both shm:{dm}")).into());
    }
    if iterations == 0 || iterations > 10_000 {
        return Err(UsageError(format!(
            "--iterations {iterations}: must be between 1 and 10000"
        ))
        .into());
    }
    let name = scenario.name.clone();
    let stop = super::stream::stop_on_signals()?;
    let spec = LoopSpec {
        frames: &frames,
        dm: &dm,
        iterations,
        delay,
        stop: &stop,
    };
    let pb = progress::bar(iterations as u64 + 1, "frames", ctx.progress);
    let (played, dir) = stream_loop::play_loop(scenario, &spec, out, &|| pb.inc(1))?;
    pb.finish_and_clear();
    let run = &played.run;
    let mut latency = played.loop_latency_us.clone();
    latency.sort_by(f64::total_cmp);
    println!(
        "{name}: loop through shm:{frames} and shm:{dm} at gain {}: {}; residual {:.3} -> {:.2e} \
         rad; frame to mirror {:.0} us median -> {}",
        played.gain,
        run.converged_at.map_or(
            format!("not converged in {iterations} iterations"),
            |i| format!("converged at iteration {i}")
        ),
        run.steps[0].residual_rms,
        run.final_residual(),
        latency[latency.len() / 2],
        dir.display()
    );
    Ok(())
}
