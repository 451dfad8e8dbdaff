//! `cmws stream PIPELINE.toml --from SOURCE --to SINK... --out DIR [--frames N]`.

use super::realtime::RealTimeArgs;
use super::CliResult;
use super::{Context, UsageError};
use crate::io::atomic::{check_file_out, OutFile, ProductKind, StagedDir};
use crate::pipeline::stream::sink::SinkSpec;
use crate::pipeline::stream::source::SourceSpec;
use crate::pipeline::stream::{run as run_stream, StreamSpec};
use crate::pipeline::{Overrides, PipelineConfig};
use crate::products::stream_log;
use clap::Args;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

#[derive(Debug, Args)]
pub struct StreamArgs {
    /// The pipeline file (TOML); its register stage must give the geometry.
    pipeline: PathBuf,
    /// Where frames come from: `shm:NAME` (an ImageStreamIO stream of uint16 or float32
    /// images), `mcap:PATH` (an MCAP frame stream, followed as it is written) or `dir:PATH`
    /// (a directory FITS files arrive in).
    #[arg(long)]
    from: String,
    /// Where each frame's coefficients go, one or more: `shm:NAME` (float32, one element per
    /// sensed mode; created or replaced) or `mcap:PATH` (a new MCAP log, `/cmws/modes`).
    #[arg(long, num_args = 1.., required = true)]
    to: Vec<String>,
    /// Output directory for `frames/`, `latency.png` and `stream.json`
    /// (appears when the run ends).
    #[arg(long)]
    out: PathBuf,
    /// Stop after this many frames (default: at Ctrl-C).
    #[arg(long)]
    frames: Option<u64>,
    /// End the run when no frame has come for this many seconds (a stream or directory
    /// source; while waiting for a stream to be created or its producer to restart too):
    /// the frames so far are written, and the exit code is 3 (default: wait for ever).
    #[arg(long, value_name = "SECONDS")]
    timeout: Option<f64>,
    #[command(flatten)]
    realtime: RealTimeArgs,
}

/// A `--to mcap:` log: always a new file.
const MODES_LOG: OutFile = OutFile {
    what: "MCAP log",
    earlier: None,
};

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

/// A `--from` value.
fn source_of(value: &str) -> Result<SourceSpec, UsageError> {
    let path = |p: &str| (!p.is_empty()).then(|| PathBuf::from(p));
    match value.split_once(':') {
        Some(("shm", _)) => stream_name("--from", value).ok().map(SourceSpec::Shm),
        Some(("mcap", p)) => path(p).map(SourceSpec::Mcap),
        Some(("dir", p)) => path(p).map(SourceSpec::Dir),
        _ => None,
    }
    .ok_or_else(|| {
        UsageError(format!(
            "--from {value:?}: a source is shm:NAME, mcap:PATH or dir:PATH"
        ))
    })
}

/// A `--to` value.
fn sink_of(value: &str) -> Result<SinkSpec, UsageError> {
    match value.split_once(':') {
        Some(("shm", _)) => stream_name("--to", value).map(SinkSpec::Shm),
        Some(("mcap", p)) if !p.is_empty() => Ok(SinkSpec::Mcap(PathBuf::from(p))),
        _ => Err(UsageError(format!(
            "--to {value:?}: a sink is shm:NAME or mcap:PATH"
        ))),
    }
}

pub fn run(args: StreamArgs, _ctx: &Context) -> CliResult {
    let from = source_of(&args.from)?;
    let to = args
        .to
        .iter()
        .map(|v| sink_of(v))
        .collect::<Result<Vec<_>, _>>()?;
    if let SourceSpec::Shm(name) = &from {
        if to.contains(&SinkSpec::Shm(name.clone())) {
            return Err(UsageError(format!("--from and --to are both shm:{name}")).into());
        }
    }
    for sink in &to {
        if let SinkSpec::Mcap(path) = sink {
            check_file_out(path, "--to", MODES_LOG)?;
        }
    }
    if args.frames == Some(0) {
        return Err(UsageError("--frames 0: at least one frame".into()).into());
    }
    let timeout = match args.timeout {
        Some(t) if t.is_finite() && t > 0.0 && t < 1e9 => Some(Duration::from_secs_f64(t)),
        Some(t) => {
            return Err(UsageError(format!("--timeout {t}: a positive number of seconds")).into())
        }
        None => None,
    };
    let cfg = PipelineConfig::from_file(&args.pipeline, &Overrides::default())?;
    if let Some(applied) = args.realtime.apply()? {
        log::info!("real time: {applied}");
    }
    let stage = StagedDir::new(&args.out, ProductKind::Stream, &[args.pipeline.as_path()])?;
    let stop = stop_on_signals()?;
    let spec = StreamSpec {
        from,
        to,
        frames_dir: stage.path("frames"),
        frames: args.frames,
        timeout,
        stop,
    };
    println!(
        "reading {}; each frame's results in {} until the run ends",
        args.from,
        spec.frames_dir.display()
    );
    let (design, log) = run_stream(&cfg, &spec)?;
    let to = args.to.join(" ");
    stream_log::write(&log, &design, (&args.from, &to), &stage)?;
    let dir = stage.commit()?;
    let q = |p: f64| {
        log.latency_quantile_us(p)
            .map_or("-".into(), |v| format!("{v:.0}"))
    };
    println!(
        "{design}: {} frames from {} -> {}, {} missed, {} flagged; latency p50 {} us, p99 {} us, \
         max {} us -> {}",
        log.frames,
        args.from,
        to,
        log.missed,
        log.flagged,
        q(0.5),
        q(0.99),
        q(1.0),
        dir.display()
    );
    if let Some((waited_s, why)) = log.silent_s.zip(log.silent_because) {
        return Err(crate::pipeline::PipelineError::Silent {
            from: args.from,
            waited_s,
            why,
            after: format!(
                "the run ended; its {} frames are in {}",
                log.frames,
                dir.display()
            ),
        }
        .into());
    }
    Ok(())
}
