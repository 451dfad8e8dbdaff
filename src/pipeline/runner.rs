//! The frame loop: every input is read a chunk at a time; the workers (rayon) reduce two
//! chunks at a time, each frame independently and collected in order, so the result does not
//! depend on the thread count; the reading thread files the reduced chunks in archive order
//! ([`super::filing`]: the flux-outlier test per block, the stacker, the row list). Only a
//! few chunks of images are in memory at a time. Products are written to a
//! staging directory that replaces `out` only when complete; a run whose manifest matches
//! the inputs and configuration is skipped unless forced.

use super::config::PipelineConfig;
use super::filing::{Filing, SourceRef};
use super::inputs::{resolve, RawFrame, Reader, Source};
use super::prepare::prepare;
use super::products;
use super::shard::{plan, Shard};
use super::PipelineError;
use crate::io::atomic::{ProductKind, StagedDir};
use crate::reduce::analysis::stacks::Stacker;
use crate::reduce::reduction::ReducedArchive;
use crate::reduce::stage::{run_all, FrameRecord, Origin};
use crate::reduce::stages::detrend::DetrendParams;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Chunks reduced at a time while one is filed: the workers move from one chunk's last
/// frames to the next one's first without waiting.
const IN_FLIGHT: usize = 2;

/// A chunk's frames read, reduced by the stages side by side and collected in order; a
/// frame that cannot be read ends the chunk with its message (as does a stage's panic,
/// which is a defect, reported rather than left to hang the reading thread). With `shed`
/// (nothing after the stages reads the pixels: no stacker) each frame's buffer stays with
/// the thread that reduced it, for the next frame it reads.
fn reduce_chunk(
    chunk: Vec<(RawFrame, Origin)>,
    stages: &[Box<dyn crate::reduce::stage::Stage>],
    group_key: Option<&str>,
    info: &super::inputs::SourceInfo,
    shed: bool,
) -> Result<Vec<FrameRecord>, String> {
    let work = || {
        chunk
            .into_par_iter()
            .map(|(r, origin)| {
                let bad_group = r.bad_group.clone().or(info.bad_group.clone());
                let mut record = r.into_record(origin)?;
                // a frame without the key joins no stack (a lab's unaberrated reference
                // has no SLM setting); one whose key is not a number is flagged
                if let (Some(k), Some(text)) = (group_key, bad_group) {
                    record.flag(format!("{k} = {text} is not a finite number: in no stack"));
                }
                run_all(stages, &mut record);
                if shed {
                    crate::io::raw::reuse_here(record.shed());
                }
                Ok(record)
            })
            .collect()
    };
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(work)).unwrap_or_else(|_| {
        Err("a stage panicked while reducing this chunk (a defect in cmws)".into())
    })
}

/// How to run.
pub struct RunOptions<'a> {
    /// Inputs replacing the pipeline file's.
    pub inputs: Option<Vec<PathBuf>>,
    pub out: PathBuf,
    pub force: bool,
    /// Reduce only this part of the archive (see [`super::shard`]).
    pub shard: Option<Shard>,
    /// Told the number of frames expected (when known), then of every chunk reduced.
    pub on_start: &'a dyn Fn(Option<usize>),
    pub on_chunk: &'a (dyn Fn(usize) + Sync),
}

/// What a run did.
pub enum Outcome {
    /// The products were already complete for these inputs and this configuration.
    UpToDate(PathBuf),
    Reduced {
        dir: PathBuf,
        frames: usize,
        rejected: usize,
        stacks: usize,
        /// Threads the frame loop ran on.
        workers: usize,
    },
}

/// A reduced archive and where it came from.
pub struct Reduction {
    pub archive: ReducedArchive,
    /// The part of the archive reduced, if not all of it.
    pub shard: Option<Shard>,
    pub sources: Vec<Source>,
    /// Threads the frame loop's stages ran on.
    pub workers: usize,
}

/// Streams `sources` through the prepared stages.
pub fn run_frames(
    cfg: &PipelineConfig,
    sources: Vec<Source>,
    on_chunk: &(dyn Fn(usize) + Sync),
) -> Result<Reduction, PipelineError> {
    run_shard(cfg, sources, None, on_chunk)
}

/// A run that rejected every frame measured nothing: bad input (most often an archive that
/// is not the pipeline's), said with the most frequent reason; nothing is written.
fn refuse_all_rejected(
    rows: &[crate::reduce::stage::FrameRecord],
    sources: &[Source],
) -> Result<(), PipelineError> {
    if rows.is_empty() || rows.iter().any(|r| r.rejection.is_none()) {
        return Ok(());
    }
    // by the stage that rejected them (a reason is `label: why`), with its first example
    let mut by_stage = std::collections::BTreeMap::<&str, (usize, &str)>::new();
    for r in rows {
        let reason = r.rejection.as_deref().unwrap_or_default();
        let first = reason.split("; ").next().unwrap_or(reason);
        let (stage, why) = first.split_once(": ").unwrap_or(("", first));
        by_stage.entry(stage).or_insert((0, why)).0 += 1;
    }
    let (stage, (n, example)) = by_stage
        .into_iter()
        .max_by_key(|&(stage, (n, _))| (n, std::cmp::Reverse(stage)))
        .expect("rows");
    // a stage's flag names no stage (`label: ` is a rejection's)
    let by = if stage.is_empty() {
        format!("{n} flagged")
    } else {
        format!("{n} by `{stage}`")
    };
    Err(PipelineError::Input {
        path: sources
            .first()
            .map_or(String::new(), |s| s.path.display().to_string()),
        message: format!(
            "every one of the inputs' {} frames was rejected ({by}, e.g. \"{example}\"): \
             nothing was measured and nothing was written; is this the archive the pipeline is for?",
            rows.len()
        ),
    })
}

/// [`run_frames`] over one shard's frames only (the set-up is the whole archive's, so every
/// shard uses the same geometry and calibration).
pub fn run_shard(
    cfg: &PipelineConfig,
    sources: Vec<Source>,
    shard: Option<Shard>,
    on_chunk: &(dyn Fn(usize) + Sync),
) -> Result<Reduction, PipelineError> {
    let started = std::time::Instant::now();
    let prepared = prepare(cfg, &sources)?;
    let plan = match shard {
        Some(s) => Some(plan(
            s,
            &sources,
            &prepared.infos,
            prepared.night_start_s,
            prepared.setup.stack_by.as_ref(),
            cfg.params::<DetrendParams>()
                .and_then(|d| d.flux_outliers())
                .as_ref(),
        )?),
        None => None,
    };
    log::info!(
        "prepared in {:.3} s: geometry {:.3} px per lambda/D, rotation {:.2} deg",
        started.elapsed().as_secs_f64(),
        prepared.setup.geometry.scale_px_per_lod,
        prepared.setup.geometry.rotation_rad.to_degrees()
    );
    let started = std::time::Instant::now();
    // the stages run on a scoped thread (this one reads and files meanwhile), outside any
    // pool the caller installed: give them a pool of the caller's size
    let workers = rayon::ThreadPoolBuilder::new()
        .num_threads(rayon::current_num_threads())
        .thread_name(|i| format!("cmws-frames-{i}"))
        .build()
        .map_err(|e| PipelineError::Io(crate::io::IoError::Threads(e.to_string())))?;
    let group_key = match &prepared.setup.stack_by {
        Some(crate::reduce::analysis::stacks::StackBy::Key(k)) => Some(k.clone()),
        _ => None,
    };
    let stacker = prepared
        .setup
        .stack_by
        .clone()
        .map(|by| Stacker::new(by, prepared.setup.sensor.basis.len(), cfg.measures()));
    let outliers = cfg
        .params::<DetrendParams>()
        .and_then(|d| d.flux_outliers());
    let mut filing = Filing::new(outliers, stacker, &prepared.setup.model);
    let mut mcap_zero: Option<f64> = None;
    for (si, (source, info)) in sources.iter().zip(&prepared.infos).enumerate() {
        let range = plan.as_ref().map(|p| p[si].clone());
        if range.as_ref().is_some_and(|r| r.is_empty()) {
            continue;
        }
        let (mut reader, _) = Reader::open(source, group_key.as_deref())?;
        // IN_FLIGHT chunks are reduced while one is filed, and a flux-outlier block is held
        // until it is complete
        let held = outliers.map_or(0, |o| o.frames.div_ceil(cfg.chunk_frames.max(1)) + 1);
        reader.check_memory(cfg.chunk_frames, IN_FLIGHT + 1 + held, "chunk_frames")?;
        let here = SourceRef {
            index: si,
            planes: reader.frames(),
        };
        let start = info.start_s.map_or(0.0, |s| s - prepared.night_start_s);
        let step = info.frame_s.unwrap_or(0.0);
        let end = range.as_ref().map_or(usize::MAX, |r| r.end);
        if let Some(r) = &range {
            reader.seek(r.start);
        }
        let path = source.path.display().to_string();
        // the next chunk: its frames checked against the reduction's size and timed
        let mut read = |reader: &mut Reader| -> Result<Vec<(RawFrame, Origin)>, PipelineError> {
            let mut raw = reader.chunk(cfg.chunk_frames)?;
            raw.retain(|f| f.frame < end);
            raw.into_iter()
                .map(|r| {
                    if r.plane.dim() != prepared.setup.dims {
                        let (ny, nx) = r.plane.dim();
                        return Err(PipelineError::Input {
                            path: path.clone(),
                            message: format!(
                                "frame {} is {nx} x {ny} px, the reduction's frames are {} x {}",
                                r.frame, prepared.setup.dims.1, prepared.setup.dims.0
                            ),
                        });
                    }
                    let time_s = if r.time_s.is_finite() {
                        r.time_s - *mcap_zero.get_or_insert(r.time_s)
                    } else {
                        start + r.frame as f64 * step
                    };
                    let origin = Origin {
                        file: reader.name().to_string(),
                        frame: r.frame,
                        time_s,
                        group: r.group.or(info.group),
                    };
                    Ok((r, origin))
                })
                .collect()
        };
        let shed = prepared.setup.stack_by.is_none();
        let reduce = |chunk: Vec<(RawFrame, Origin)>| {
            reduce_chunk(chunk, &prepared.stages, group_key.as_deref(), info, shed)
        };
        // this thread reads the chunks and files them in archive order; the workers reduce
        // IN_FLIGHT chunks at a time, a chunk's frames side by side (each frame read on the
        // thread that reduces it, so it is still in that core's cache), one chunk's last
        // frames beside the next one's first
        workers.in_place_scope_fifo(|scope| -> Result<(), PipelineError> {
            let (done, arrived) = std::sync::mpsc::channel();
            let mut ready = std::collections::BTreeMap::new();
            let (mut sent, mut filed, mut exhausted) = (0usize, 0usize, false);
            loop {
                while !exhausted && sent - filed < IN_FLIGHT {
                    let chunk = read(&mut reader)?;
                    exhausted = chunk.is_empty();
                    if !exhausted {
                        let (done, reduce, k) = (done.clone(), &reduce, sent);
                        scope.spawn_fifo(move |_| {
                            // a receiver gone has met an error and drops the results
                            let _ = done.send((k, reduce(chunk)));
                        });
                        sent += 1;
                    }
                }
                if filed == sent {
                    return Ok(());
                }
                while !ready.contains_key(&filed) {
                    let (k, r) = arrived.recv().expect("every chunk sent is reduced");
                    ready.insert(k, r);
                }
                let reduced = ready.remove(&filed).expect("arrived").map_err(|message| {
                    PipelineError::Input {
                        path: path.clone(),
                        message,
                    }
                })?;
                let n = reduced.len();
                filing.file(here, reduced);
                filing
                    .take_spare()
                    .into_iter()
                    .for_each(|p| reader.recycle(p));
                on_chunk(n);
                filed += 1;
            }
        })?;
    }
    let (rows, stacks, coadd) = filing.finish();
    refuse_all_rejected(&rows, &sources)?;
    log::info!(
        "{} frames reduced in {:.3} s",
        rows.len(),
        started.elapsed().as_secs_f64()
    );
    let truth = super::truth::truth(
        &sources,
        &crate::reduce::reduction::labels_of(&prepared.setup.sensor),
    );
    Ok(Reduction {
        archive: ReducedArchive {
            setup: prepared.setup,
            stages: prepared.stages,
            measures: cfg.measures(),
            rows,
            stacks,
            coadd,
            truth,
        },
        shard,
        sources,
        workers: workers.current_num_threads(),
    })
}

/// Reduces the inputs with `cfg` into `opts.out`.
pub fn reduce(cfg: &PipelineConfig, opts: &RunOptions) -> Result<Outcome, PipelineError> {
    let inputs = opts.inputs.clone().unwrap_or_else(|| cfg.inputs.clone());
    let sources = resolve(&inputs)?;
    let fingerprint = products::fingerprint(cfg, &sources)?;
    let fingerprint = match opts.shard {
        Some(s) => format!("{fingerprint}-shard-{}-of-{}", s.index, s.count),
        None => fingerprint,
    };
    if !opts.force && products::is_complete(&opts.out, &fingerprint) {
        return Ok(Outcome::UpToDate(opts.out.clone()));
    }
    let expected = expected_frames(&sources).filter(|_| opts.shard.is_none());
    (opts.on_start)(expected);
    let stage = StagedDir::new(
        &opts.out,
        ProductKind::Reduction,
        &input_paths(cfg, &sources),
    )?
    .with_force(opts.force);
    let red = run_shard(cfg, sources, opts.shard, opts.on_chunk)?;
    let started = std::time::Instant::now();
    products::write_all(cfg, &red, &fingerprint, &stage)?;
    log::info!(
        "products written in {:.3} s",
        started.elapsed().as_secs_f64()
    );
    let rejected = red.archive.rejected();
    let (frames, stacks, workers) = (
        red.archive.rows.len(),
        red.archive.stacks.len(),
        red.workers,
    );
    let dir = stage.commit()?;
    Ok(Outcome::Reduced {
        dir,
        frames,
        rejected,
        stacks,
        workers,
    })
}

/// Every file a reduction reads: the pipeline file, its design and the frame sources
/// (an output folder must hold none of them).
pub fn input_paths<'a>(cfg: &'a PipelineConfig, sources: &'a [Source]) -> Vec<&'a Path> {
    let mut paths = vec![Path::new(&cfg.file), cfg.design.as_path()];
    paths.extend(cfg.auxiliary_files());
    paths.extend(sources.iter().map(|s| s.path.as_path()));
    paths
}

/// Frames in the FITS inputs (MCAP streams do not say up front).
fn expected_frames(sources: &[Source]) -> Option<usize> {
    let mut total = 0;
    for s in sources {
        let (r, _) = Reader::open(s, None).ok()?;
        total += r.frames()?;
    }
    Some(total)
}
