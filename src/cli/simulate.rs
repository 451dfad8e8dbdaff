//! `cmws simulate SCENARIO.toml --out DIR [--frames N] [--seed S] [--format fits|mcap|both] [--full]`,
//! or `--to shm:NAME [--rate HZ] [--seconds S]` to play the frames into a stream.

use super::{progress, Context, UsageError};
use crate::products::archive::{self, Format};
use crate::products::player;
use crate::sim::scenario::Scenario;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// The scenario file (TOML).
    scenario: PathBuf,
    /// Output directory (appears only once the archive is complete).
    #[arg(long, required_unless_present = "to", conflicts_with = "to")]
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

pub fn run(args: SimulateArgs, ctx: &Context) -> anyhow::Result<()> {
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
    let total = scenario.total_frames();
    let name = scenario.name.clone();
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
