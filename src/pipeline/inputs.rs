//! Inputs: FITS cubes or single frames (any BITPIX, scaled, `.fz` tile-compressed) and MCAP
//! files of `foxglove.RawImage` frames, named directly, as a directory, or by a glob
//! (`*` and `?` in the file name). A directory holding FITS files is read for those (an
//! archive written with `--format both` also holds the same frames as MCAP); one holding
//! only MCAP files is read for those. Frames are read a chunk at a time.

use super::PipelineError;
use crate::io::frames::FitsCube;
use crate::io::mcap::FrameReader;
use crate::io::pixels::Pixels;
pub use crate::io::raw::Plane;
use crate::reduce::stage::{FrameRecord, Origin};
use std::io::Read;
use std::path::{Path, PathBuf};

/// The container of a source.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Container {
    Fits,
    Mcap,
}

/// One input file.
#[derive(Debug, Clone, PartialEq)]
pub struct Source {
    pub path: PathBuf,
    /// The file's name as products refer to it.
    pub name: String,
    pub container: Container,
}

pub(crate) fn container_of(p: &Path) -> Option<Container> {
    let n = p.file_name()?.to_string_lossy().to_lowercase();
    let fits = [".fits", ".fit", ".fts", ".fits.fz", ".fz", ".fits.gz"];
    if fits.iter().any(|e| n.ends_with(e)) {
        Some(Container::Fits)
    } else if n.ends_with(".mcap") {
        Some(Container::Mcap)
    } else {
        None
    }
}

fn input_err(path: &Path, message: impl Into<String>) -> PipelineError {
    PipelineError::Input {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// The glob (`*`, `?`, `[...]`) of a file name in `path`.
fn file_pattern(path: &Path, name: &str) -> Result<glob::Pattern, PipelineError> {
    glob::Pattern::new(name).map_err(|e| input_err(path, format!("not a file-name pattern: {e}")))
}

fn listing(dir: &Path) -> Result<Vec<PathBuf>, PipelineError> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| input_err(dir, format!("cannot list: {e}")))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    v.sort();
    Ok(v)
}

/// The sources named by `paths`, in order (each directory and glob sorted by name).
pub fn resolve(paths: &[PathBuf]) -> Result<Vec<Source>, PipelineError> {
    let mut out: Vec<Source> = Vec::new();
    for p in paths {
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let found: Vec<PathBuf> = if name.contains(['*', '?', '[']) {
            let dir = p
                .parent()
                .filter(|d| !d.as_os_str().is_empty())
                .unwrap_or(Path::new("."));
            let pattern = file_pattern(p, &name)?;
            let hits: Vec<PathBuf> = listing(dir)?
                .into_iter()
                .filter(|f| {
                    f.file_name()
                        .is_some_and(|n| pattern.matches(&n.to_string_lossy()))
                })
                .collect();
            if hits.is_empty() {
                return Err(input_err(p, "no file matches this pattern"));
            }
            hits
        } else if p.is_dir() {
            let files: Vec<PathBuf> = listing(p)?
                .into_iter()
                .filter(|f| container_of(f).is_some())
                .collect();
            let fits: Vec<PathBuf> = files
                .iter()
                .filter(|f| container_of(f) == Some(Container::Fits))
                .cloned()
                .collect();
            let chosen = if fits.is_empty() { files } else { fits };
            if chosen.is_empty() {
                return Err(input_err(p, "the directory holds no FITS or MCAP files"));
            }
            chosen
        } else if p.is_file() {
            vec![p.clone()]
        } else {
            return Err(input_err(p, "no such file or directory"));
        };
        for f in found {
            let container = container_of(&f)
                .ok_or_else(|| input_err(&f, "not a FITS (.fits, .fz) or MCAP (.mcap) file"))?;
            let name = f
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            if !out.iter().any(|s| s.path == f) {
                out.push(Source {
                    path: f,
                    name,
                    container,
                });
            }
        }
    }
    if out.is_empty() {
        return Err(PipelineError::Input {
            path: "(none)".into(),
            message: "no inputs: give --input or list `inputs` in the pipeline file".into(),
        });
    }
    Ok(out)
}

/// Header facts of a source that the reduction uses.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SourceInfo {
    /// Seconds of DATE-OBS since 1970 (FITS), or of the first message (MCAP).
    pub start_s: Option<f64>,
    /// Seconds between frames (1/CADENCE, else EXPTIME).
    pub frame_s: Option<f64>,
    /// Pixels per lambda0/D (SAMPLING).
    pub sampling: Option<f64>,
    /// The stacking key's value.
    pub group: Option<f64>,
    /// The stacking key's text when it is there but not a finite number.
    pub bad_group: Option<String>,
    /// The sensor design the frames were taken with (DESIGN).
    pub design: Option<String>,
    /// The filter (FILTER).
    pub filter: Option<String>,
}

/// Reads a source's frames a chunk at a time.
pub enum Reader {
    Fits {
        cube: FitsCube,
        next: usize,
        name: String,
        path: PathBuf,
    },
    Mcap {
        frames: FrameReader,
        path: PathBuf,
        name: String,
    },
}

/// A frame as read: where it is, when (nanoseconds or seconds), its group, and the pixels.
pub struct RawFrame {
    pub frame: usize,
    /// Seconds since the source's start.
    pub time_s: f64,
    pub group: Option<f64>,
    /// The stacking key's text when it is there but not a finite number.
    pub bad_group: Option<String>,
    /// The pixels, decoded or still to be ([`Plane::decode`]).
    pub plane: Plane,
}

impl RawFrame {
    /// The frame as a record for the stages, its pixels read and decoded.
    pub fn into_record(self, origin: Origin) -> Result<FrameRecord, String> {
        let (image, summary) = self.plane.decode().map_err(|e| e.to_string())?;
        let mut record = FrameRecord::new(origin, image);
        record.summary = summary;
        Ok(record)
    }
}

impl Reader {
    /// Opens `source`; `group_key` is the stacking header key, if any.
    pub fn open(
        source: &Source,
        group_key: Option<&str>,
    ) -> Result<(Self, SourceInfo), PipelineError> {
        match source.container {
            Container::Fits => {
                let mut cube = FitsCube::open(&source.path)
                    .map_err(|e| input_err(&source.path, e.to_string()))?;
                let mut positive = |key: &str, what: &str| match cube.key_f64(key) {
                    Some(v) if !(v.is_finite() && v > 0.0) => Err(input_err(
                        &source.path,
                        format!("{key} = {v}: must be a positive number ({what})"),
                    )),
                    v => Ok(v),
                };
                let sampling = positive("SAMPLING", "pixels per lambda0/D")?;
                let cadence = positive("CADENCE", "frames per second")?;
                let exposure = positive("EXPTIME", "seconds")?;
                let start_s = match cube.key_string("DATE-OBS") {
                    Some(d) => Some(crate::io::time::epoch_seconds(&d).ok_or_else(|| {
                        input_err(
                            &source.path,
                            format!("DATE-OBS = '{d}' is not an ISO-8601 date and time"),
                        )
                    })?),
                    None => None,
                };
                let info = SourceInfo {
                    start_s,
                    frame_s: cadence.map(|c| 1.0 / c).or(exposure),
                    sampling,
                    group: group_key.and_then(|k| cube.key_f64(k)),
                    bad_group: group_key
                        .filter(|&k| cube.key_f64(k).is_none())
                        .and_then(|k| cube.key_string(k)),
                    design: cube.key_string("DESIGN"),
                    filter: cube.key_string("FILTER"),
                };
                Ok((
                    Self::Fits {
                        cube,
                        next: 0,
                        name: source.name.clone(),
                        path: source.path.clone(),
                    },
                    info,
                ))
            }
            Container::Mcap => {
                let f = std::fs::File::open(&source.path)
                    .map_err(|e| input_err(&source.path, format!("cannot open: {e}")))?;
                let reader = Self::mcap(Box::new(f), source, group_key);
                Ok((reader, SourceInfo::default()))
            }
        }
    }

    /// An MCAP frame stream read from `bytes` (a file, or one still being written).
    pub fn mcap(bytes: Box<dyn Read + Send>, source: &Source, group_key: Option<&str>) -> Self {
        Self::Mcap {
            frames: FrameReader::new(bytes, group_key),
            path: source.path.clone(),
            name: source.name.clone(),
        }
    }

    /// Continues reading at frame `frame` (FITS; an MCAP stream reads on from where it is).
    pub fn seek(&mut self, frame: usize) {
        if let Self::Fits { next, .. } = self {
            *next = frame;
        }
    }

    /// Refuses reading `frames` frames at a time (with `copies` of them in memory at once)
    /// where that would take more than half the memory available; FITS says the frame size
    /// up front, MCAP frames are bounded by the record length limit.
    pub fn check_memory(
        &self,
        frames: usize,
        copies: usize,
        key: &str,
    ) -> Result<(), PipelineError> {
        if let Self::Fits { cube, path, .. } = self {
            let bytes = (frames * copies) as u64 * (cube.ny * cube.nx * 8) as u64;
            crate::io::limits::within_memory(
                &format!("{key} = {frames} frames of {} x {} px", cube.nx, cube.ny),
                bytes,
            )
            .map_err(|e| input_err(path, e.to_string()))?;
        }
        Ok(())
    }

    /// Hands a filed frame's pixels back for the next chunk's reuse.
    pub fn recycle(&mut self, pixels: Pixels) {
        if let Self::Fits { cube, .. } = self {
            cube.recycle(pixels);
        }
    }

    /// The number of frames, when the container says so up front.
    pub fn frames(&self) -> Option<usize> {
        match self {
            Self::Fits { cube, .. } => Some(cube.planes),
            Self::Mcap { .. } => None,
        }
    }

    pub fn name(&self) -> &str {
        match self {
            Self::Fits { name, .. } | Self::Mcap { name, .. } => name,
        }
    }

    /// Up to `n` more frames (none at the end). MCAP times are the messages' log times
    /// (seconds); FITS times are left at NaN for the caller to set from the header.
    pub fn chunk(&mut self, n: usize) -> Result<Vec<RawFrame>, PipelineError> {
        match self {
            Self::Fits {
                cube, next, path, ..
            } => {
                let planes = cube
                    .read_planes(*next, n)
                    .map_err(|e| input_err(path, format!("frames {}..: {}", *next, e.reason())))?;
                let start = *next;
                *next += planes.len();
                Ok(planes
                    .into_iter()
                    .enumerate()
                    .map(|(k, plane)| RawFrame {
                        frame: start + k,
                        time_s: f64::NAN,
                        group: None,
                        bad_group: None,
                        plane,
                    })
                    .collect())
            }
            Self::Mcap { frames, path, .. } => Ok(frames
                .frames(n)
                .map_err(|e| input_err(path, e))?
                .into_iter()
                .map(|f| RawFrame {
                    frame: f.frame,
                    time_s: f.time_s,
                    group: f.group,
                    bad_group: f.bad_group,
                    plane: Plane::Decoded(f.pixels, None),
                })
                .collect()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wildcards_match_file_names() {
        let matches = |p: &str, n: &str| file_pattern(Path::new(p), p).unwrap().matches(n);
        assert!(matches("focus_*.fits", "focus_03.fits"));
        assert!(matches("slm_z?_*.fits", "slm_z4_+0.50.fits"));
        assert!(!matches("focus_*.fits", "focus_03.fits.fz"));
        assert!(matches("*", ""));
        assert!(matches("focus_0[0-4].fits", "focus_03.fits"));
        let e = file_pattern(Path::new("a/[x"), "[x").unwrap_err();
        assert!(e.to_string().contains("a/[x"), "{e}");
    }

    #[test]
    fn directories_prefer_fits_and_missing_inputs_are_named() {
        let d = tempfile::tempdir().unwrap();
        for n in ["b.fits", "a.fits", "archive.mcap", "notes.txt"] {
            std::fs::write(d.path().join(n), "x").unwrap();
        }
        let s = resolve(&[d.path().to_path_buf()]).unwrap();
        let names: Vec<&str> = s.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["a.fits", "b.fits"]);
        let s = resolve(&[d.path().join("*.mcap")]).unwrap();
        assert_eq!(s[0].container, Container::Mcap);
        let e = resolve(&[d.path().join("nothere.fits")])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("nothere.fits") && e.contains("no such file"),
            "{e}"
        );
        let e = resolve(&[d.path().join("notes.txt")])
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a FITS"), "{e}");
    }

    #[test]
    fn an_mcap_image_channel_of_another_schema_or_encoding_is_refused() {
        let d = tempfile::tempdir().unwrap();
        for (schema, encoding) in [
            ("sensor_msgs/Image", "ros1"),
            ("foxglove.RawImage", "protobuf"),
        ] {
            let path = d.path().join(format!("{encoding}.mcap"));
            {
                let f = std::fs::File::create(&path).unwrap();
                let mut w = mcap::WriteOptions::new()
                    .create(std::io::BufWriter::new(f))
                    .unwrap();
                let s = w.add_schema(schema, "", b"").unwrap();
                let c = w
                    .add_channel(s, "/camera/image", encoding, &Default::default())
                    .unwrap();
                let header = mcap::records::MessageHeader {
                    channel_id: c,
                    sequence: 0,
                    log_time: 0,
                    publish_time: 0,
                };
                w.write_to_known_channel(&header, &[0u8; 16]).unwrap();
                w.finish().unwrap();
            }
            let source = Source {
                path: path.clone(),
                name: "x.mcap".into(),
                container: Container::Mcap,
            };
            let (mut r, _) = Reader::open(&source, None).unwrap();
            let e = r.chunk(4).err().expect("refused").to_string();
            assert!(
                e.contains(schema)
                    && e.contains(encoding)
                    && e.contains("foxglove.RawImage in JSON"),
                "{e}"
            );
        }
    }
}
