//! `cmws reduce PIPELINE.toml [--input PATH...] --out DIR [--force] [--set L.K=V] [--skip L]
//! [--csv] [--shard I/N]`, `cmws calibrate PIPELINE.toml [--input PATH...] --out DIR` and
//! `cmws merge SHARD_DIR... --out DIR`.

use super::CliResult;
use super::{progress, Context, UsageError};
use crate::io::atomic::{ProductKind, StagedDir};
use crate::pipeline::calibrate::empirical;
use crate::pipeline::inputs::resolve;
use crate::pipeline::runner::{input_paths, run_frames};
use crate::pipeline::{reduce, Outcome, Overrides, PipelineConfig, RunOptions};
use crate::products::schema::ResponseJson;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ReduceArgs {
    /// The pipeline file (TOML).
    pipeline: PathBuf,
    /// Inputs replacing the pipeline file's: FITS files, MCAP files, directories or globs.
    #[arg(long, num_args = 1..)]
    input: Vec<PathBuf>,
    /// Output directory (appears only once every product is complete).
    #[arg(long)]
    out: PathBuf,
    /// Reduce again even if the products are complete for these inputs and settings, and
    /// replace an earlier reduction at --out that holds products this run does not write.
    #[arg(long)]
    force: bool,
    /// Change a stage parameter: LABEL.KEY=VALUE (VALUE read as TOML; a bare word is text).
    #[arg(long, value_name = "LABEL.KEY=VALUE")]
    set: Vec<String>,
    /// Do not run the stage with this label.
    #[arg(long, value_name = "LABEL")]
    skip: Vec<String>,
    /// Also write CSV copies of the tables.
    #[arg(long)]
    csv: bool,
    /// Reduce inputs whose DESIGN, FILTER or SAMPLING header disagrees with the pipeline.
    #[arg(long)]
    ignore_headers: bool,
    /// Reduce only part i of n (1-based), cut between stacks; combine with `cmws merge`.
    #[arg(long, value_name = "I/N")]
    shard: Option<crate::pipeline::shard::Shard>,
}

fn load(a: &ReduceArgs) -> CliResult<PipelineConfig> {
    let mut o = Overrides {
        skip: a.skip.clone(),
        ..Overrides::default()
    };
    for s in &a.set {
        let (lk, v) = s.split_once('=').ok_or_else(|| {
            UsageError(format!(
                "--set {s}: expected LABEL.KEY=VALUE (the value joined with `=`: --set {s}=VALUE)"
            ))
        })?;
        let (l, k) = lk
            .split_once('.')
            .ok_or_else(|| UsageError(format!("--set {s}: expected LABEL.KEY=VALUE")))?;
        o.set.push((l.to_string(), k.to_string(), v.to_string()));
    }
    let mut cfg = PipelineConfig::from_file(&a.pipeline, &o)?;
    cfg.csv |= a.csv;
    cfg.ignore_headers = a.ignore_headers;
    Ok(cfg)
}

pub fn run(a: ReduceArgs, ctx: &Context) -> CliResult {
    let cfg = load(&a)?;
    let pb = progress::bar(0, "frames", ctx.progress);
    let on_start = |n: Option<usize>| pb.set_length(n.unwrap_or(0) as u64);
    let on_chunk = |n: usize| pb.inc(n as u64);
    let opts = RunOptions {
        inputs: (!a.input.is_empty()).then(|| a.input.clone()),
        out: a.out.clone(),
        force: a.force,
        shard: a.shard,
        on_start: &on_start,
        on_chunk: &on_chunk,
    };
    let outcome = reduce(&cfg, &opts)?;
    pb.finish_and_clear();
    match outcome {
        Outcome::UpToDate(dir) => println!(
            "{}: products in {} are complete for these inputs and settings (use --force to redo)",
            cfg.name,
            dir.display()
        ),
        Outcome::Reduced {
            dir,
            frames,
            rejected,
            stacks,
            ..
        } => println!(
            "{}: {frames} frames ({rejected} rejected), {stacks} stacks -> {}",
            cfg.name,
            dir.display()
        ),
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct CalibrateArgs {
    #[command(flatten)]
    reduce: ReduceArgs,
    /// Leave out SLM settings larger than this (rad RMS).
    #[arg(long, default_value_t = 0.5)]
    max_amplitude: f64,
}

/// Reduces a lab-calibration archive and writes the empirical `response.json` (loadable as
/// `photometry.response`) with the simulated G at the same amplitudes, plus the reduction.
pub fn calibrate(a: CalibrateArgs, ctx: &Context) -> CliResult {
    if !(a.max_amplitude.is_finite() && a.max_amplitude > 0.0) {
        return Err(UsageError(format!(
            "--max-amplitude {}: must be positive",
            a.max_amplitude
        ))
        .into());
    }
    let cfg = load(&a.reduce)?;
    let inputs = if a.reduce.input.is_empty() {
        cfg.inputs.clone()
    } else {
        a.reduce.input.clone()
    };
    let sources = resolve(&inputs)?;
    let stage = StagedDir::new(
        &a.reduce.out,
        ProductKind::Reduction,
        &input_paths(&cfg, &sources),
    )?
    .with_force(a.reduce.force);
    let pb = progress::bar(0, "frames", ctx.progress);
    let red = run_frames(&cfg, sources, &|n| pb.inc(n as u64))?;
    pb.finish_and_clear();
    let e = empirical(&red, a.max_amplitude)?;
    let response = ResponseJson {
        cmws_version: crate::VERSION.into(),
        design: red.archive.setup.sensor.design.name.clone(),
        modes: e.modes.clone(),
        g: e.g.clone(),
        reference_metric: e.reference_metric.clone(),
        condition_number: e.condition_number,
        settings: e.settings.clone(),
        simulated_g_same_amplitudes: e.simulated_g.clone(),
        diagonal_difference: e.diagonal_difference.clone(),
        design_g: e.design_g.clone(),
        diagonal_difference_design: e.diagonal_difference_design.clone(),
    };
    let text = crate::io::json::to_text(&response);
    crate::io::atomic::write_file(&stage.path("response.json"), text.as_bytes())?;
    crate::pipeline::products::write_all(&cfg, &red, "calibration", &stage)?;
    let dir = stage.commit()?;
    println!(
        "empirical G of {} modes -> {}/response.json",
        e.modes.len(),
        dir.display()
    );
    println!(
        "  G_jj empirical / simulated - 1, at the same amplitudes | with the design's amplitudes:"
    );
    for ((m, d), dd) in e
        .modes
        .iter()
        .zip(&e.diagonal_difference)
        .zip(&e.diagonal_difference_design)
    {
        println!("  Z{m}: {d:+.3} | {dd:+.3}");
    }
    Ok(())
}

#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The shard directories (`cmws reduce --shard i/n` for every i).
    #[arg(required = true)]
    shards: Vec<PathBuf>,
    /// Output directory for the combined tables.
    #[arg(long)]
    out: PathBuf,
    /// Replace an earlier reduction at --out even if it holds products the merge does not
    /// write (a single run's analyses and pictures), which are then removed.
    #[arg(long)]
    force: bool,
}

pub fn merge(a: MergeArgs) -> CliResult {
    let n = crate::pipeline::merge::merge(&a.shards, &a.out, a.force)?;
    println!(
        "{} shards, {n} frames -> {}",
        a.shards.len(),
        a.out.display()
    );
    Ok(())
}

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A reduction's output directory (`cmws reduce --out`).
    dir: PathBuf,
}

pub fn report(a: ReportArgs) -> CliResult {
    use crate::io::atomic::product_kind;
    match product_kind(&a.dir) {
        Some(ProductKind::Reduction) => {}
        Some(other) => {
            return Err(UsageError(format!(
                "{}: a cmws {} product, not a reduction; `cmws report` reads the folder of \
                 `cmws reduce --out`",
                a.dir.display(),
                other.name()
            ))
            .into())
        }
        None => {
            return Err(UsageError(format!(
                "{}: not a finished reduction (no manifest.json naming one); `cmws report` \
                 reads the folder of `cmws reduce --out`",
                a.dir.display()
            ))
            .into())
        }
    }
    let html = crate::products::report::write(&a.dir)?;
    println!("report -> {} (and report.md)", html.display());
    Ok(())
}
