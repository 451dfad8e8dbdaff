//! `cmws simulate`: a synthetic frame archive with truth. Frames are made in parallel in
//! chunks and streamed to disk in order (memory stays at a few chunks whatever the archive
//! size): one uint16 FITS cube per segment (focus position, SLM setting, or the whole seeing
//! run), and/or one MCAP file, plus `truth.parquet` and the scenario used. Everything is
//! staged and appears only once complete.

use crate::design::ConfigError;
use crate::io::atomic::{self, ProductKind, StagedDir};
use crate::io::fits::{CubeWriter, Key};
use crate::io::mcap::FrameStream;
use crate::io::table::{write_parquet, Table};
use crate::io::IoError;
use crate::sim::observe::{Frame, Observer, Truth};
use crate::sim::scenario::Scenario;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Frames made per parallel batch.
pub const CHUNK_FRAMES: usize = 32;

/// Which containers to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Fits,
    Mcap,
    Both,
}

#[derive(Debug, thiserror::Error)]
pub enum ArchiveError {
    #[error(transparent)]
    Scenario(#[from] ConfigError),
    #[error(transparent)]
    Io(#[from] IoError),
}

impl ArchiveError {
    /// Bad input (exit code 2) rather than a failure while writing.
    pub fn is_bad_input(&self) -> bool {
        match self {
            Self::Scenario(_) => true,
            Self::Io(e) => e.is_bad_input(),
        }
    }
}

struct TruthRow {
    file: String,
    frame: usize,
    truth: Truth,
}

fn header(o: &Observer, seg: &crate::sim::scenario::Segment, start_s: f64) -> Vec<Key> {
    let sc = &o.scenario;
    let mut keys = vec![
        Key::Str(
            "DATE-OBS",
            crate::io::time::add_seconds(&sc.date_obs, start_s)
                .unwrap_or_else(|| sc.date_obs.clone()),
            "UTC start of the first frame",
        ),
        Key::Float("EXPTIME", sc.exposure_s, "exposure per frame (s)"),
        Key::Float("CADENCE", sc.cadence_hz, "frames per second"),
        Key::Str("FILTER", sc.filter.clone(), "filter"),
        Key::Str("OBJECT", sc.target.clone(), "target"),
        Key::Str("INSTRUME", sc.instrument.clone(), "camera"),
        Key::Str("DESIGN", sc.design.name.clone(), "cmws sensor design"),
        Key::Float("LAMBDA0", sc.design.wavelength_nm, "design wavelength (nm)"),
        Key::Float("SAMPLING", sc.pixels_per_lod, "pixels per lambda0/D"),
        Key::Str("TELESCOP", sc.telescope.clone(), "telescope"),
        Key::Str("BUNIT", "ADU".into(), "pixel values: detector counts"),
        Key::Float("GAIN", sc.detector.gain_e_per_adu, "detector gain (e-/ADU)"),
        Key::Float("RDNOISE", sc.detector.read_noise_e, "read noise (e- RMS)"),
        Key::Float("BIASLVL", sc.detector.bias_adu, "detector bias (ADU)"),
        Key::Float(
            "SATURATE",
            f64::from(sc.detector.max_adu()),
            "ADC saturation (ADU)",
        ),
        Key::Str("CTYPE1", "U_LOD".into(), "focal x in lambda0/D"),
        Key::Str("CTYPE2", "V_LOD".into(), "focal y in lambda0/D"),
        Key::Float(
            "CRPIX1",
            (o.grid.nx / 2) as f64 + 1.0,
            "zeroth order (1-based pixel)",
        ),
        Key::Float(
            "CRPIX2",
            (o.grid.ny / 2) as f64 + 1.0,
            "zeroth order (1-based pixel)",
        ),
        Key::Float("CRVAL1", 0.0, "the zeroth order"),
        Key::Float("CRVAL2", 0.0, "the zeroth order"),
        Key::Float("CDELT1", 1.0 / sc.pixels_per_lod, "lambda0/D per pixel"),
        Key::Float("CDELT2", 1.0 / sc.pixels_per_lod, "lambda0/D per pixel"),
        Key::Str("SCENARIO", sc.name.clone(), "cmws scenario"),
        Key::Int("SEED", sc.seed as i64, "simulation seed"),
        Key::Str("CMWSVER", crate::VERSION.to_string(), "cmws version"),
    ];
    if let (true, Some(&(noll, rad))) = (seg.on_slm, seg.extra.first()) {
        keys.push(Key::Int("SLMNOLL", noll as i64, "SLM-injected Noll mode"));
        keys.push(Key::Float(
            "SLMAMP",
            rad,
            "SLM-injected amplitude (rad RMS)",
        ));
    }
    if let Some(mm) = seg.focus_mm {
        keys.push(Key::Float(
            "FOCUSPOS",
            mm,
            "secondary-mirror focus position (mm)",
        ));
    }
    keys
}

/// Writes the archive of `scenario` into `out`; `tick(n)` is told of every `n` frames made.
/// Refuses an archive larger than the free disk space beside `out`, or whose truth table
/// would take more than half the memory available, before anything is made.
fn check_size(sc: &Scenario, out: &Path, format: Format) -> Result<(), IoError> {
    let frames = sc.total_frames() as u64;
    let frame_bytes = 2 * sc.roi_px.0 as u64 * sc.roi_px.1 as u64;
    // MCAP holds each frame in base64 inside JSON: 4/3 of the bytes
    let per_frame = match format {
        Format::Fits => frame_bytes,
        Format::Mcap => frame_bytes * 4 / 3,
        Format::Both => frame_bytes + frame_bytes * 4 / 3,
    };
    let parent = out.parent().unwrap_or(Path::new("."));
    let what = |of: &str| format!("{}: {of} {frames} frames", sc.source.display());
    crate::io::limits::within(
        &what("an archive of"),
        frames.saturating_mul(per_frame),
        crate::io::limits::free_disk(parent),
        "the free disk space",
    )?;
    crate::io::limits::within_memory(
        &what("the truth table of"),
        frames.saturating_mul(std::mem::size_of::<TruthRow>() as u64 + 64),
    )
}

pub fn simulate(
    scenario: Scenario,
    out: &Path,
    format: Format,
    tick: &(dyn Fn(usize) + Sync),
) -> Result<(PathBuf, usize), ArchiveError> {
    check_size(&scenario, out, format)?;
    let stage = StagedDir::new(out, ProductKind::Archive, &[scenario.source.as_path()])?;
    let observer = Observer::new(scenario)?;
    let mut archive = ArchiveWriter::create(&observer, stage.path(""), format)?;
    let mut global = 0usize;
    for seg in &observer.scenario.segments {
        archive.begin(seg)?;
        for chunk_start in (0..seg.frames).step_by(CHUNK_FRAMES) {
            let chunk_end = (chunk_start + CHUNK_FRAMES).min(seg.frames);
            let frames: Vec<Frame> = (chunk_start..chunk_end)
                .into_par_iter()
                .map(|k| observer.frame(seg, global + k))
                .collect();
            archive.push(frames)?;
            tick(chunk_end - chunk_start);
        }
        global += seg.frames;
    }
    archive.finish()?;
    Ok((stage.commit()?, global))
}

/// An archive being written into a folder, frames in order, segment by segment: FITS cubes
/// and/or the MCAP file as the frames come, then `truth.parquet`, `scenario.toml` and
/// `design.toml` at [`Self::finish`]. The folder is a staging directory's (or inside one):
/// nothing appears until its product is committed.
pub struct ArchiveWriter<'a> {
    observer: &'a Observer,
    dir: PathBuf,
    format: Format,
    mcap: Option<FrameStream>,
    /// The segment being written: its cube (FITS formats), file name and frames so far.
    segment: Option<(
        Option<CubeWriter>,
        &'a crate::sim::scenario::Segment,
        String,
        usize,
    )>,
    /// Frames of the archive before the segment's.
    global: usize,
    rows: Vec<TruthRow>,
}

impl<'a> ArchiveWriter<'a> {
    pub fn create(observer: &'a Observer, dir: PathBuf, format: Format) -> Result<Self, IoError> {
        let mcap = match format {
            Format::Mcap | Format::Both => Some(FrameStream::create(&dir.join("archive.mcap"))?),
            Format::Fits => None,
        };
        Ok(Self {
            observer,
            dir,
            format,
            mcap,
            segment: None,
            global: 0,
            rows: Vec::with_capacity(observer.scenario.total_frames()),
        })
    }

    /// Starts segment `seg` (its cube), ending the one before.
    pub fn begin(&mut self, seg: &'a crate::sim::scenario::Segment) -> Result<(), IoError> {
        self.end_segment()?;
        let file = format!("{}.fits", seg.stem);
        let start_s = self.global as f64 / self.observer.scenario.cadence_hz;
        let cube = match self.format {
            Format::Fits | Format::Both => Some(CubeWriter::create(
                &self.dir.join(&file),
                seg.frames,
                self.observer.grid.ny,
                self.observer.grid.nx,
                &header(self.observer, seg, start_s),
            )?),
            Format::Mcap => None,
        };
        self.segment = Some((cube, seg, file, 0));
        Ok(())
    }

    /// Appends the segment's next frames.
    pub fn push(&mut self, frames: Vec<Frame>) -> Result<(), IoError> {
        let Some((cube, seg, file, done)) = self.segment.as_mut() else {
            panic!("ArchiveWriter::push before begin");
        };
        if let Some(c) = cube.as_mut() {
            c.append(&frames.iter().map(|f| &f.image).collect::<Vec<_>>())?;
        }
        for f in frames {
            let index = *done;
            *done += 1;
            if let Some(m) = self.mcap.as_mut() {
                let meta = serde_json::json!({"file": file, "frame": index, "time_s": f.truth.time_s, "focus_mm": seg.focus_mm, "segment": seg.stem});
                m.write(
                    &f.image,
                    (f.truth.time_s * 1e9).round() as u64,
                    &seg.stem,
                    &meta,
                )?;
            }
            // the truth names what holds the frame: the FITS cube and the plane in it, or
            // the MCAP stream and the message's place in it
            let (holder, at) = match cube {
                Some(_) => (file.clone(), index),
                None => ("archive.mcap".to_string(), self.global + index),
            };
            self.rows.push(TruthRow {
                file: holder,
                frame: at,
                truth: f.truth,
            });
        }
        Ok(())
    }

    fn end_segment(&mut self) -> Result<(), IoError> {
        if let Some((cube, _, _, done)) = self.segment.take() {
            if let Some(c) = cube {
                c.finish()?;
            }
            self.global += done;
        }
        Ok(())
    }

    /// Ends the last segment and writes the truth and the scenario and design used.
    pub fn finish(mut self) -> Result<usize, IoError> {
        self.end_segment()?;
        if let Some(m) = self.mcap.take() {
            m.finish()?;
        }
        let sc = &self.observer.scenario;
        write_truth(self.observer, &self.rows, &self.dir.join("truth.parquet"))?;
        atomic::write_file(&self.dir.join("scenario.toml"), sc.to_toml().as_bytes())?;
        atomic::write_file(
            &self.dir.join("design.toml"),
            sc.design.to_toml().as_bytes(),
        )?;
        Ok(self.global)
    }
}

fn write_truth(o: &Observer, rows: &[TruthRow], path: &Path) -> Result<(), IoError> {
    let col = |f: &dyn Fn(&Truth) -> f64| rows.iter().map(|r| f(&r.truth)).collect::<Vec<f64>>();
    let mut t = Table::new()
        .str("file", rows.iter().map(|r| r.file.clone()).collect())
        .i64("frame", rows.iter().map(|r| r.frame as i64).collect())
        .f64("time_s", col(&|t| t.time_s));
    let ids = o.sensor.basis.ids();
    for (k, id) in ids.iter().enumerate() {
        t = t.f64(&format!("a_{}", id.label()), col(&|t| t.sensed[k]));
    }
    for (k, j) in [2usize, 3].iter().enumerate() {
        if !ids.iter().any(|id| id.label() == j.to_string()) {
            t = t.f64(&format!("a_{j}"), col(&|t| t.tip_tilt[k]));
        }
    }
    let mut df = t
        .f64("residual_rms", col(&|t| t.residual_rms))
        .f64("strehl", col(&|t| t.strehl))
        .i64(
            "cosmic_rays",
            rows.iter()
                .map(|r| r.truth.events.cosmic_rays as i64)
                .collect(),
        )
        .i64(
            "saturated_pixels",
            rows.iter()
                .map(|r| r.truth.events.saturated_pixels as i64)
                .collect(),
        )
        .f64("quasi_static_rms", col(&|t| t.quasi_static_rms))
        .frame();
    write_parquet(&mut df, path)
}
