//! `cmws merge`: the shards of one reduction (`--shard i/n` for every i) combined into the
//! tables a single run writes. Shards are cut between stacks, so the tables concatenate:
//! frame rows in archive order, stacks renumbered, the jitter table's frame rows before its
//! stack rows. The shards must share configuration, inputs and shard count, and all be there.

use super::products::write_table;
use super::PipelineError;
use crate::io::atomic::{self, ProductKind, StagedDir};
use crate::io::json::{from_text, to_text};
use crate::io::table::{read_parquet, true_count};
use crate::io::IoError;
use crate::products::schema::ReductionManifest;
use polars::prelude::*;
use std::path::{Path, PathBuf};

fn bad(path: &Path, message: impl Into<String>) -> PipelineError {
    PipelineError::Input {
        path: path.display().to_string(),
        message: message.into(),
    }
}

struct ShardDir {
    dir: PathBuf,
    index: usize,
    count: usize,
    base: String,
}

fn read_manifest(dir: &Path) -> Result<ShardDir, PipelineError> {
    let path = dir.join("manifest.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| bad(&path, format!("not a finished reduction: {e}")))?;
    let m: ReductionManifest =
        from_text(&text).map_err(|e| bad(&path, format!("not a reduction's manifest: {e}")))?;
    let shard = m
        .shard
        .as_deref()
        .ok_or_else(|| bad(&path, "not a shard (reduced without --shard)"))?;
    let s: super::shard::Shard = shard.parse().map_err(|e: String| bad(&path, e))?;
    let base = m
        .fingerprint
        .split("-shard-")
        .next()
        .unwrap_or_default()
        .to_string();
    Ok(ShardDir {
        dir: dir.to_path_buf(),
        index: s.index,
        count: s.count,
        base,
    })
}

fn table_err(path: &Path, e: impl std::fmt::Display) -> PipelineError {
    PipelineError::Io(IoError::Table {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

fn concat(parts: Vec<DataFrame>, path: &Path) -> Result<DataFrame, PipelineError> {
    let mut it = parts.into_iter();
    let mut out = it.next().unwrap_or_default();
    for p in it {
        out.vstack_mut(&p).map_err(|e| table_err(path, e))?;
    }
    out.rechunk_mut();
    Ok(out)
}

fn renumber(df: &mut DataFrame, column: &str, path: &Path) -> Result<(), PipelineError> {
    let n = df.height() as i64;
    df.with_column(Column::new(column.into(), (0..n).collect::<Vec<i64>>()))
        .map_err(|e| table_err(path, e))?;
    Ok(())
}

/// Merges the shard directories `dirs` into `out`; returns the number of frames. `force`
/// lets it replace a reduction holding products a merge does not write.
pub fn merge(dirs: &[PathBuf], out: &Path, force: bool) -> Result<usize, PipelineError> {
    let mut shards: Vec<ShardDir> = dirs
        .iter()
        .map(|d| read_manifest(d))
        .collect::<Result<_, _>>()?;
    shards.sort_by_key(|s| s.index);
    let first = shards
        .first()
        .ok_or_else(|| bad(Path::new("(none)"), "no shard directories"))?;
    let (count, base) = (first.count, first.base.clone());
    for (i, s) in shards.iter().enumerate() {
        if s.count != count || s.base != base {
            return Err(bad(
                &s.dir,
                "a shard of a different reduction (configuration, inputs or shard count)",
            ));
        }
        if s.index != i + 1 {
            return Err(bad(
                &s.dir,
                format!(
                    "shards {}..{count} are not all here (shard {} is missing or repeated)",
                    1,
                    i + 1
                ),
            ));
        }
    }
    if shards.len() != count {
        return Err(bad(
            &shards[0].dir,
            format!("{} of {count} shards given", shards.len()),
        ));
    }
    let shard_dirs: Vec<&Path> = shards.iter().map(|s| s.dir.as_path()).collect();
    let stage = StagedDir::new(out, ProductKind::Reduction, &shard_dirs)?.with_force(force);
    let read = |name: &str| -> Result<Option<Vec<DataFrame>>, PipelineError> {
        let paths: Vec<PathBuf> = shards.iter().map(|s| s.dir.join(name)).collect();
        if !paths.iter().any(|p| p.exists()) {
            return Ok(None);
        }
        Ok(Some(
            paths
                .iter()
                .map(|p| read_parquet(p))
                .collect::<Result<_, _>>()?,
        ))
    };
    let frames = concat(read("frames.parquet")?.unwrap_or_default(), out)?;
    let n_frames = frames.height();
    // the frames marked rejected (flagged or refused by a stage)
    let rejected = true_count(&frames, "rejected").map_err(|e| table_err(out, e))?;
    let mut n_stacks = 0;
    write_table(&mut frames.clone(), &stage.path("frames.parquet"))?;
    if let Some(parts) = read("stacks.parquet")? {
        let mut st = concat(parts, out)?;
        renumber(&mut st, "stack", out)?;
        n_stacks = st.height();
        write_table(&mut st, &stage.path("stacks.parquet"))?;
    }
    if let Some(parts) = read("jitter.parquet")? {
        let (mut per_frame, mut per_stack) = (Vec::new(), Vec::new());
        for p in parts {
            let scope = p
                .column("scope")
                .map_err(|e| table_err(out, e))?
                .str()
                .map_err(|e| table_err(out, e))?
                .clone();
            let is_frame = scope.equal("frame");
            let is_stack = scope.equal("stack");
            per_frame.push(p.filter(&is_frame).map_err(|e| table_err(out, e))?);
            per_stack.push(p.filter(&is_stack).map_err(|e| table_err(out, e))?);
        }
        let mut stacks = concat(per_stack, out)?;
        renumber(&mut stacks, "index", out)?;
        let mut all = concat(per_frame, out)?;
        all.vstack_mut(&stacks).map_err(|e| table_err(out, e))?;
        all.rechunk_mut();
        write_table(&mut all, &stage.path("jitter.parquet"))?;
    }
    for name in ["config.json", "geometry.json", "geometry.png"] {
        let from = shards[0].dir.join(name);
        if from.exists() {
            let bytes = std::fs::read(&from).map_err(|e| IoError::file(&from, e))?;
            atomic::write_file(&stage.path(name), &bytes)?;
        }
    }
    let manifest = ReductionManifest {
        product: Some(ProductKind::Reduction.name().into()),
        fingerprint: base,
        frames: n_frames,
        rejected: Some(rejected),
        stacks: Some(n_stacks),
        shard: None,
        merged_from: Some(shards.iter().map(|s| s.dir.display().to_string()).collect()),
        products: stage.files()?,
    };
    atomic::write_file(&stage.path("manifest.json"), to_text(&manifest).as_bytes())?;
    stage.commit()?;
    Ok(n_frames)
}
