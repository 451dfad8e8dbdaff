//! The products of a reduction, written into the staging directory: `frames.parquet` (one
//! row per frame, rejected ones included with their reason), `stacks.parquet`,
//! `jitter.parquet` (per frame and per stack), `focus_fit.json` with the Fig. 9 picture,
//! `geometry.json` with a picture of the co-add and the mask, a coefficient time series,
//! CSV copies on request, `config.json` (the pipeline as run, the design, the cmws version)
//! and last `manifest.json`, whose fingerprint of inputs and configuration lets a rerun skip
//! complete products.

use super::config::{
    AtmosphereParams, FocusFitParams, JitterParams, PipelineConfig, RegisterParams, SpectralParams,
    StackParams,
};
use super::inputs::Source;
use super::runner::Reduction;
use super::PipelineError;
use crate::io::atomic::{self, ProductKind, StagedDir};
use crate::io::json::{from_text, to_text};
use crate::io::table::{write_csv, write_parquet_with_units, Table};
use crate::io::IoError;
use crate::products::schema::{ConfigJson, GeometryJson, InputJson, ReductionManifest};
use crate::reduce::stage::FrameRecord;
use crate::reduce::stages::{self, jitter::MaskJitter};
use polars::prelude::DataFrame;
use sha2::{Digest, Sha256};
use std::path::Path;

/// SHA-256 of the configuration, the design, the cmws version and every input's path, size
/// and modification time (each part length-prefixed), in hex.
pub fn fingerprint(cfg: &PipelineConfig, sources: &[Source]) -> Result<String, PipelineError> {
    let mut h = Sha256::new();
    let mut part = |bytes: &[u8]| {
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(bytes);
    };
    part(cfg.to_json().to_string().as_bytes());
    part(crate::VERSION.as_bytes());
    let design = std::fs::read(&cfg.design).map_err(|e| crate::design::ConfigError::Read {
        file: cfg.design.display().to_string(),
        source: e,
    })?;
    part(&design);
    for s in sources {
        let m = std::fs::metadata(&s.path).map_err(|e| IoError::file(&s.path, e))?;
        let mtime = m
            .modified()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos());
        part(format!("{}|{}|{mtime}", s.path.display(), m.len()).as_bytes());
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// Whether `out` holds a finished reduction with this fingerprint whose listed products
/// are all present with their recorded sizes.
pub fn is_complete(out: &Path, fingerprint: &str) -> bool {
    let Ok(text) = std::fs::read_to_string(out.join("manifest.json")) else {
        return false;
    };
    let Ok(m) = from_text::<ReductionManifest>(&text) else {
        return false;
    };
    m.fingerprint == fingerprint
        && !m.products.is_empty()
        && m.products
            .iter()
            .all(|(name, size)| std::fs::metadata(out.join(name)).is_ok_and(|x| x.len() == *size))
}

/// The per-frame table: the frame's origin, the stage kinds' columns in registry order (every
/// table has the first reductions' stages' columns, others only where the pipeline lists
/// the kind), and whether (and why) it was rejected.
pub fn frames_table(cfg: &PipelineConfig, red: &Reduction) -> DataFrame {
    let rows = &red.archive.rows;
    let mut t = Table::new()
        .str("file", rows.iter().map(|r| r.origin.file.clone()).collect())
        .i64(
            "frame",
            rows.iter().map(|r| r.origin.frame as i64).collect(),
        )
        .f64("time_s", rows.iter().map(|r| r.origin.time_s).collect())
        .f64(
            "group",
            rows.iter()
                .map(|r| r.origin.group.unwrap_or(f64::NAN))
                .collect(),
        );
    let labels = red.archive.labels();
    let listed = |k: &stages::Kind| cfg.stages.iter().any(|s| s.kind.name == k.name);
    for kind in stages::REGISTRY
        .iter()
        .filter(|k| k.columns_always || listed(k))
    {
        for (name, values) in (kind.columns)(rows, &labels) {
            t = t.f64(&name, values);
        }
    }
    t.bool(
        "rejected",
        rows.iter().map(|r| r.rejection.is_some()).collect(),
    )
    .str("status", rows.iter().map(|r| status(r).into()).collect())
    .str(
        "reason",
        rows.iter()
            .map(|r| r.rejection.clone().unwrap_or_default())
            .collect(),
    )
    .frame()
}

/// A frame's `status`: `used`; `flagged` (its values kept, not used); or `rejected` (a
/// stage stopped it, the later stages' values NaN). `rejected` is true for both of the last.
fn status(r: &FrameRecord) -> &'static str {
    match (&r.rejection, r.stopped) {
        (None, _) => "used",
        (Some(_), false) => "flagged",
        (Some(_), true) => "rejected",
    }
}

/// The per-stack table.
pub fn stacks_table(red: &Reduction) -> DataFrame {
    let s = &red.archive.stacks;
    let col = |f: &dyn Fn(&crate::reduce::analysis::stacks::Stack) -> f64| {
        s.iter().map(f).collect::<Vec<f64>>()
    };
    let mut t = Table::new()
        .i64("stack", s.iter().map(|x| x.index as i64).collect())
        .f64("key", col(&|x| x.key))
        .i64("frames", s.iter().map(|x| x.frames as i64).collect())
        .i64("rejected", s.iter().map(|x| x.rejected as i64).collect())
        .f64("time_s", col(&|x| x.time_s));
    for (k, j) in red.archive.labels().iter().enumerate() {
        t = t
            .f64(&format!("a_{j}"), col(&|x| x.mean[k]))
            .f64(&format!("std_{j}"), col(&|x| x.std[k]))
            .f64(&format!("sem_{j}"), col(&|x| x.sem[k]))
            .f64(&format!("coadded_{j}"), col(&|x| x.coadded[k]))
            .f64(&format!("jitter_{j}"), col(&|x| x.jitter[k]));
    }
    let names: Vec<&str> = s
        .first()
        .map_or(Vec::new(), |x| x.measures.iter().map(|m| m.name).collect());
    for (k, name) in names.iter().enumerate() {
        t = t
            .f64(name, col(&|x| x.measures[k].mean))
            .f64(&format!("sem_{name}"), col(&|x| x.measures[k].sem));
    }
    t.frame()
}

/// Mask-jitter errors: one row per frame that had them, then one per stack.
pub fn jitter_table(red: &Reduction) -> DataFrame {
    let frames: Vec<(&FrameRecord, &MaskJitter)> = red
        .archive
        .rows
        .iter()
        .filter_map(|r| Some((r, r.get::<MaskJitter>().filter(|j| !j.0.is_empty())?)))
        .collect();
    let ls = red.archive.labels();
    let n = frames.len() + red.archive.stacks.len();
    let mut scope = Vec::with_capacity(n);
    let mut file = Vec::with_capacity(n);
    let mut index = Vec::with_capacity(n);
    let mut key = Vec::with_capacity(n);
    let mut sigma: Vec<Vec<f64>> = vec![Vec::with_capacity(n); ls.len()];
    for (r, jitter) in &frames {
        scope.push("frame".to_string());
        file.push(r.origin.file.clone());
        index.push(r.origin.frame as i64);
        key.push(r.origin.group.unwrap_or(f64::NAN));
        for (k, s) in sigma.iter_mut().enumerate() {
            s.push(jitter.0[k]);
        }
    }
    for st in &red.archive.stacks {
        scope.push("stack".to_string());
        file.push(String::new());
        index.push(st.index as i64);
        key.push(st.key);
        for (k, s) in sigma.iter_mut().enumerate() {
            s.push(st.jitter[k]);
        }
    }
    let mut t = Table::new()
        .str("scope", scope)
        .str("file", file)
        .i64("index", index)
        .f64("key", key);
    for (j, s) in ls.iter().zip(sigma) {
        t = t.f64(&format!("sigma_{j}"), s);
    }
    t.frame()
}

fn table(
    df: &mut DataFrame,
    stage: &StagedDir,
    name: &str,
    csv: bool,
) -> Result<(), PipelineError> {
    write_table(df, &stage.path(&format!("{name}.parquet")))?;
    if csv {
        write_csv(df, &stage.path(&format!("{name}.csv")))?;
    }
    Ok(())
}

/// Writes a reduction's table as Parquet with its columns' units
/// ([`crate::reduce::stages::unit_of`]) in the file's metadata.
pub fn write_table(df: &mut DataFrame, path: &Path) -> Result<(), IoError> {
    write_parquet_with_units(df, path, crate::reduce::stages::unit_of)
}

/// The running stage whose parameters are a `P`, if its products are saved.
fn saved<P: 'static>(cfg: &PipelineConfig) -> Option<&P> {
    cfg.spec_of::<P>().filter(|s| s.save)?.params::<P>()
}

/// Writes every product of `red`, the manifest last.
pub fn write_all(
    cfg: &PipelineConfig,
    red: &Reduction,
    fingerprint: &str,
    stage: &StagedDir,
) -> Result<(), PipelineError> {
    // the pictures are drawn on one core while the tables and analyses are written on the
    // other
    let (written, drawn) = rayon::join(
        || write_tables(cfg, red, fingerprint, stage),
        || crate::products::reduction_plots::write(&red.archive, stage),
    );
    written?;
    drawn?;
    let config = ConfigJson {
        cmws_version: crate::VERSION.into(),
        pipeline: cfg.to_json(),
        pipeline_file: cfg.file.clone(),
        design: std::fs::read_to_string(&cfg.design).unwrap_or_default(),
        response: red.archive.setup.response.clone(),
        inputs: red
            .sources
            .iter()
            .map(|s| InputJson {
                name: s.name.clone(),
                path: s.path.display().to_string(),
            })
            .collect(),
    };
    write_typed(stage, "config.json", &config)?;
    let manifest = ReductionManifest {
        product: Some(ProductKind::Reduction.name().into()),
        fingerprint: fingerprint.into(),
        frames: red.archive.rows.len(),
        rejected: Some(red.archive.rejected()),
        stacks: Some(red.archive.stacks.len()),
        shard: red.shard.map(|s| s.to_string()),
        merged_from: None,
        products: stage.files()?,
    };
    write_typed(stage, "manifest.json", &manifest)
}

/// The tables, the analyses' products and `geometry.json`.
fn write_tables(
    cfg: &PipelineConfig,
    red: &Reduction,
    fingerprint: &str,
    stage: &StagedDir,
) -> Result<(), PipelineError> {
    table(&mut frames_table(cfg, red), stage, "frames", cfg.csv)?;
    let stacked = saved::<StackParams>(cfg).is_some() && !red.archive.stacks.is_empty();
    if stacked {
        table(&mut stacks_table(red), stage, "stacks", cfg.csv)?;
    }
    if saved::<JitterParams>(cfg).is_some() || stacked {
        table(&mut jitter_table(red), stage, "jitter", cfg.csv)?;
    }
    // a shard holds some stacks only: the scan is fitted once the shards are merged
    let archive = &red.archive;
    if let (Some(p), None) = (saved::<FocusFitParams>(cfg), red.shard) {
        let fitted =
            crate::reduce::analysis::focus_fit::analyse(archive, p).map_err(|message| {
                PipelineError::Input {
                    path: "focus-fit".into(),
                    message,
                }
            })?;
        crate::products::focus_scan::write(archive, &fitted, stage)?;
    }
    let spectrum = match saved::<SpectralParams>(cfg) {
        Some(p) => {
            let s = crate::reduce::analysis::spectral::analyse(archive, p);
            if let Some(s) = &s {
                crate::products::spectral::write(archive, p, s, stage)?;
            }
            s
        }
        None => None,
    };
    if let Some(p) = saved::<AtmosphereParams>(cfg) {
        let window = cfg.params::<RegisterParams>().map(|r| r.radius_lod);
        let an =
            crate::reduce::analysis::atmosphere::analyse(archive, p, spectrum.as_ref(), window);
        crate::products::atmosphere::write(&an, &archive.setup.sensor.design.name, stage)?;
    }
    let setup = &red.archive.setup;
    let g = setup.geometry;
    let geometry = GeometryJson {
        scale_px_per_lod: g.scale_px_per_lod,
        rotation_deg: g.rotation_rad.to_degrees(),
        offset_px: [g.offset_px.0, g.offset_px.1],
        frames_coadded: setup.stacked_frames,
        source: setup.geometry_source.describe(),
        frame_px: [setup.dims.1, setup.dims.0],
    };
    write_typed(stage, "geometry.json", &geometry)?;
    if let Some(c) = &archive.coadd {
        let design = &setup.sensor.design;
        let from = crate::products::coadd::Provenance {
            design: &design.name,
            wavelength_nm: design.wavelength_nm,
            pipeline_file: &cfg.file,
            fingerprint,
        };
        crate::products::coadd::write(c, &g, &from, &stage.path("coadd.fits"))?;
        if let Some(cc) = crate::reduce::analysis::coadd_contrast::analyse(archive) {
            crate::products::coadd_contrast::write(&cc, stage)?;
        }
    }
    Ok(())
}

fn write_typed<T: serde::Serialize>(
    stage: &StagedDir,
    name: &str,
    v: &T,
) -> Result<(), PipelineError> {
    Ok(atomic::write_file(
        &stage.path(name),
        to_text(v).as_bytes(),
    )?)
}
