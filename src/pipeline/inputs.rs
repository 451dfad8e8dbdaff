//! Inputs: FITS cubes or single frames (any BITPIX, scaled, `.fz` tile-compressed) and MCAP
//! files of `foxglove.RawImage` frames, named directly, as a directory, or by a glob
//! (`*` and `?` in the file name). A directory holding FITS files is read for those (an
//! archive written with `--format both` also holds the same frames as MCAP); one holding
//! only MCAP files is read for those. Frames are read a chunk at a time.

use super::PipelineError;
use crate::io::frames::FitsCube;
use crate::io::pixels::Pixels;
pub use crate::io::raw::Plane;
use crate::reduce::stage::{FrameRecord, Origin};
use base64::Engine;
use ndarray::Array2;
use std::io::Read;
use std::path::{Path, PathBuf};

/// The largest MCAP record accepted (a 4k x 4k 32-bit frame in base64 JSON is ~90 MB).
const MAX_MCAP_RECORD: usize = 256 << 20;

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
        messages: Box<mcap::io::MessageReader<std::io::BufReader<Box<dyn Read + Send>>>>,
        next: usize,
        pending: Option<(u64, Pixels)>,
        group_key: Option<String>,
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
            messages: Box::new(mcap::io::MessageReader::new_with_options(
                std::io::BufReader::new(bytes),
                // a corrupt length field must be an error, not a huge allocation
                mcap::sans_io::LinearReaderOptions::default()
                    .with_record_length_limit(MAX_MCAP_RECORD),
            )),
            next: 0,
            pending: None,
            group_key: group_key.map(str::to_lowercase),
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
            Self::Mcap {
                messages,
                next,
                pending,
                group_key,
                path,
                ..
            } => {
                let mut out = Vec::new();
                while out.len() < n {
                    let Some(m) = messages.next() else { break };
                    let m = m.map_err(|e| input_err(path, format!("unreadable MCAP: {e}")))?;
                    match m.channel.topic.as_str() {
                        "/camera/image" => {
                            raw_image_channel(&m.channel).map_err(|e| input_err(path, e))?;
                            emit(pending, (None, None), next, &mut out);
                            *pending = Some((
                                m.log_time,
                                decode_raw_image(&m.data).map_err(|e| input_err(path, e))?,
                            ));
                        }
                        "/camera/meta" => {
                            let group = group_key
                                .as_deref()
                                .map_or((None, None), |k| meta_group(&m.data, k));
                            emit(pending, group, next, &mut out);
                        }
                        _ => {}
                    }
                }
                if out.len() < n {
                    emit(pending, (None, None), next, &mut out);
                }
                Ok(out)
            }
        }
    }
}

/// Moves the frame waiting for its metadata (if any) into `out` as frame `next`.
fn emit(
    pending: &mut Option<(u64, Pixels)>,
    (group, bad_group): (Option<f64>, Option<String>),
    next: &mut usize,
    out: &mut Vec<RawFrame>,
) {
    if let Some((t, image)) = pending.take() {
        out.push(RawFrame {
            frame: *next,
            time_s: t as f64 * 1e-9,
            group,
            bad_group,
            plane: Plane::Decoded(image, None),
        });
        *next += 1;
    }
}

/// A field of a `/camera/meta` object, by key (case-insensitive; FOCUSPOS is the simulator's
/// `focus_mm`): its value when a number, else its text when it is there at all.
fn meta_group(data: &[u8], key: &str) -> (Option<f64>, Option<String>) {
    let Ok(serde_json::Value::Object(obj)) = serde_json::from_slice(data) else {
        return (None, None);
    };
    let alias = if key == "focuspos" { "focus_mm" } else { key };
    match obj
        .iter()
        .find(|(k, _)| k.to_lowercase() == key || k.as_str() == alias)
    {
        None => (None, None),
        Some((_, v)) => match v.as_f64() {
            Some(x) => (Some(x), None),
            None => (None, Some(v.to_string())),
        },
    }
}

/// Refuses a `/camera/image` channel that does not carry `foxglove.RawImage` in JSON (a
/// protobuf or ROS encoding would decode as garbage or not at all).
fn raw_image_channel(c: &mcap::Channel) -> Result<(), String> {
    let schema = c.schema.as_ref().map(|s| s.name.as_str());
    if c.message_encoding != "json" || schema.is_some_and(|n| n != "foxglove.RawImage") {
        return Err(format!(
            "channel {} carries `{}` in `{}` encoding; cmws reads foxglove.RawImage in JSON",
            c.topic,
            schema.unwrap_or("(no schema)"),
            c.message_encoding
        ));
    }
    Ok(())
}

/// The pixels of a JSON `foxglove.RawImage` (mono8, mono16 or 32FC1, little-endian).
pub fn decode_raw_image(data: &[u8]) -> Result<Pixels, String> {
    let v: serde_json::Value =
        serde_json::from_slice(data).map_err(|e| format!("RawImage is not JSON: {e}"))?;
    let w = v["width"].as_u64().ok_or("RawImage without width")? as usize;
    let h = v["height"].as_u64().ok_or("RawImage without height")? as usize;
    let enc = v["encoding"].as_str().unwrap_or("mono16");
    let raw = base64::engine::general_purpose::STANDARD
        .decode(v["data"].as_str().ok_or("RawImage without data")?)
        .map_err(|e| format!("RawImage data: {e}"))?;
    // every value of these encodings is exact in f32
    let px: Vec<f32> = match enc {
        "mono8" | "8UC1" => raw.iter().map(|&b| f32::from(b)).collect(),
        "mono16" | "16UC1" => raw
            .chunks_exact(2)
            .map(|c| f32::from(u16::from_le_bytes([c[0], c[1]])))
            .collect(),
        "32FC1" => raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
        other => return Err(format!("RawImage encoding `{other}` is not supported")),
    };
    if px.len() != w * h || w * h == 0 {
        return Err(format!("RawImage of {w} x {h} holds {} pixels", px.len()));
    }
    Array2::from_shape_vec((h, w), px)
        .map(Pixels::F32)
        .map_err(|e| e.to_string())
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
    fn raw_images_of_every_supported_encoding_decode_and_bad_ones_are_named() {
        let b64 = |bytes: &[u8]| base64::engine::general_purpose::STANDARD.encode(bytes);
        let msg = |enc: &str, w: usize, h: usize, bytes: &[u8]| {
            serde_json::json!({"width": w, "height": h, "encoding": enc, "data": b64(bytes)})
                .to_string()
        };
        let m8 = decode_raw_image(msg("mono8", 2, 1, &[3, 250]).as_bytes()).unwrap();
        assert_eq!(m8.at((0, 1)), 250.0);
        let m16 = decode_raw_image(msg("mono16", 1, 2, &[1, 1, 0, 2]).as_bytes()).unwrap();
        assert_eq!((m16.at((0, 0)), m16.at((1, 0))), (257.0, 512.0));
        let f = 1.5f32.to_le_bytes();
        let f32c1 = decode_raw_image(msg("32FC1", 1, 1, &f).as_bytes()).unwrap();
        assert_eq!(f32c1.at((0, 0)), 1.5);
        let e = decode_raw_image(msg("rgb8", 1, 1, &[1, 2, 3]).as_bytes()).unwrap_err();
        assert!(e.contains("rgb8"), "{e}");
        let e = decode_raw_image(msg("mono16", 4, 4, &[0, 0]).as_bytes()).unwrap_err();
        assert!(e.contains("4 x 4 holds 1 pixels"), "{e}");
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
