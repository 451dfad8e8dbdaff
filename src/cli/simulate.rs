//! `cmws simulate SCENARIO.toml --out DIR [--frames N] [--seed S] [--format fits|mcap|both] [--full]`.

use super::{progress, Context, UsageError};
use crate::products::archive::{self, Format};
use crate::sim::scenario::Scenario;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// The scenario file (TOML).
    scenario: PathBuf,
    /// Output directory (appears only once the archive is complete).
    #[arg(long)]
    out: PathBuf,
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
    let (dir, n) = archive::simulate(scenario, &args.out, args.format, &|k| pb.inc(k as u64))?;
    pb.finish_and_clear();
    println!("{name}: {n} frames -> {}", dir.display());
    Ok(())
}
