//! `cmws stream PIPELINE.toml --from shm:NAME --to shm:NAME --out DIR [--frames N]`.

use super::{Context, UsageError};
use crate::io::atomic::{ProductKind, StagedDir};
use crate::pipeline::stream::{run as run_stream, StreamSpec};
use crate::pipeline::{Overrides, PipelineConfig};
use crate::products::stream_log;
use clap::Args;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

#[derive(Debug, Args)]
pub struct StreamArgs {
    /// The pipeline file (TOML); its register stage must give the geometry.
    pipeline: PathBuf,
    /// The frames' stream, `shm:NAME` (uint16 or float32 images).
    #[arg(long)]
    from: String,
    /// The coefficients' stream, `shm:NAME` (float32, one element per sensed mode; created
    /// or replaced).
    #[arg(long)]
    to: String,
    /// Output directory for `latency.parquet` and `stream.json` (appears when the run ends).
    #[arg(long)]
    out: PathBuf,
    /// Stop after this many frames (default: at Ctrl-C).
    #[arg(long)]
    frames: Option<u64>,
}

/// The stream name of a `shm:NAME` argument.
pub fn stream_name(flag: &str, value: &str) -> Result<String, UsageError> {
    match value.strip_prefix("shm:") {
        Some(name) if !name.is_empty() => Ok(name.to_string()),
        _ => Err(UsageError(format!(
            "{flag} {value:?}: a stream is given as shm:NAME"
        ))),
    }
}

/// A flag Ctrl-C (SIGINT) and SIGTERM set, for a loop to end cleanly on.
pub fn stop_on_signals() -> std::io::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone())?;
    }
    Ok(stop)
}

pub fn run(args: StreamArgs, _ctx: &Context) -> anyhow::Result<()> {
    let from = stream_name("--from", &args.from)?;
    let to = stream_name("--to", &args.to)?;
    if from == to {
        return Err(UsageError(format!("--from and --to are both shm:{from}")).into());
    }
    if args.frames == Some(0) {
        return Err(UsageError("--frames 0: at least one frame".into()).into());
    }
    let cfg = PipelineConfig::from_file(&args.pipeline, &Overrides::default())?;
    let stage = StagedDir::new(&args.out, ProductKind::Stream, &[args.pipeline.as_path()])?;
    let stop = stop_on_signals()?;
    let spec = StreamSpec {
        from: &from,
        to: &to,
        frames: args.frames,
        stop: &stop,
    };
    let (design, log) = run_stream(&cfg, &spec)?;
    stream_log::write(&log, &design, (&args.from, &args.to), &stage)?;
    let dir = stage.commit()?;
    let q = |p: f64| {
        log.latency_quantile_us(p)
            .map_or("-".into(), |v| format!("{v:.0}"))
    };
    println!(
        "{design}: {} frames from {} -> {}, {} missed, {} flagged; latency p50 {} us, p99 {} us, \
         max {} us -> {}",
        log.frames.len(),
        args.from,
        args.to,
        log.missed,
        log.frames.iter().filter(|f| f.posted_ns.is_none()).count(),
        q(0.5),
        q(0.99),
        q(1.0),
        dir.display()
    );
    Ok(())
}
