//! Where `cmws stream` takes its frames: an ImageStreamIO stream (`shm:NAME`, in `cnt0`
//! order from its circular buffer while behind, waiting on a semaphore), an MCAP frame stream
//! followed as it is written (`mcap:PATH`, ending at its footer), or a directory that FITS
//! files arrive in (`dir:PATH`, taken in name order, each plane a frame).

use super::super::inputs::{container_of, Container, Reader, Source};
use super::super::PipelineError;
use crate::io::growing::GrowingFile;
use crate::io::pixels::{Pixels, U16Be};
use crate::io::raw::summarise;
use crate::io::shm::follow::{wait_for_live, Awaited, Follower, Start};
use crate::io::shm::{DataType, Frame, ShmError, Stream};
use crate::reduce::stage::{FrameRecord, Origin};
use crate::vectorise::vectorised;
use ndarray::Array2;
use std::collections::{BTreeSet, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

/// A source, as given on the command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceSpec {
    Shm(String),
    Mcap(PathBuf),
    Dir(PathBuf),
}

impl std::fmt::Display for SourceSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            Self::Shm(n) => write!(f, "shm:{n}"),
            Self::Mcap(p) => write!(f, "mcap:{}", p.display()),
            Self::Dir(p) => write!(f, "dir:{}", p.display()),
        }
    }
}

/// When and how a frame arrived: its counter (`cnt0`, or its place in a file source from 1),
/// its time stamp and acquisition time (ns since 1970), and whether it came from the source's
/// circular buffer because the reader was behind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamp {
    pub cnt0: u64,
    pub frame_ns: i64,
    pub atime_ns: i64,
    pub kept: bool,
}

impl Stamp {
    /// A frame from a file source: stamped and acquired at `ns`, never from a buffer.
    fn of_file(cnt0: u64, ns: i64) -> Self {
        Self {
            cnt0,
            frame_ns: ns,
            atime_ns: ns,
            kept: false,
        }
    }
}

/// What a source gave.
pub enum Arrival {
    Frame(Box<FrameRecord>, Stamp),
    /// A file that could not be read as frames (logged as flagged, not used).
    Unreadable(Stamp, String),
}

/// How long a file in a watched directory may stay unreadable (being written) before it is
/// flagged.
const SETTLE: Duration = Duration::from_secs(1);
/// How often a watched directory is listed when nothing is waiting.
const LOOK: Duration = Duration::from_millis(5);

/// An open source.
pub enum FrameSource {
    Shm(ShmSource),
    Mcap { reader: Reader, label: String },
    Dir(DirSource),
}

impl FrameSource {
    /// Opens `spec`: a file or directory that must be there, or a stream, waited for until
    /// it exists and its producer runs (a file left by a producer that has ended is not
    /// read), saying so on stderr; after `timeout`, [`PipelineError::Silent`].
    pub fn open(
        spec: &SourceSpec,
        stop: &Arc<AtomicBool>,
        timeout: Option<Duration>,
    ) -> Result<Self, PipelineError> {
        let missing = |p: &Path, e: std::io::Error| PipelineError::Input {
            path: spec.to_string(),
            message: format!("cannot open {}: {e}", p.display()),
        };
        Ok(match spec {
            SourceSpec::Shm(name) => Self::Shm(ShmSource::open(name, stop, timeout)?),
            SourceSpec::Mcap(path) => {
                let file = std::fs::File::open(path).map_err(|e| missing(path, e))?;
                let source = Source {
                    path: path.clone(),
                    name: spec.to_string(),
                    container: Container::Mcap,
                };
                let growing = GrowingFile::new(file, stop.clone());
                Self::Mcap {
                    reader: Reader::mcap(Box::new(growing), &source, None),
                    label: spec.to_string(),
                }
            }
            SourceSpec::Dir(dir) => {
                std::fs::read_dir(dir).map_err(|e| missing(dir, e))?;
                Self::Dir(DirSource {
                    dir: dir.clone(),
                    seen: BTreeSet::new(),
                    queue: VecDeque::new(),
                    current: None,
                    count: 0,
                })
            }
        })
    }

    /// The next frame, or `None` once `stop` is set, `until` has passed (a stream or a
    /// directory) or a file source has ended.
    pub fn next(
        &mut self,
        stop: &AtomicBool,
        until: Option<Instant>,
    ) -> Result<Option<Arrival>, PipelineError> {
        match self {
            Self::Shm(s) => Ok(s.next(stop, until)?),
            Self::Mcap { reader, label } => match reader.chunk(1) {
                Ok(mut frames) => {
                    let Some(raw) = frames.pop() else {
                        return Ok(None);
                    };
                    let ns = (raw.time_s * 1e9) as i64;
                    // the recording's log times are not this machine's clock: a frame read
                    // from an MCAP file is stamped when it is read, so its latency is the
                    // reduction's (its recorded time stays its acquisition time)
                    let stamp = Stamp {
                        frame_ns: crate::io::shm::now_ns(),
                        ..Stamp::of_file(raw.frame as u64 + 1, ns)
                    };
                    let origin = origin(label, raw.frame, ns);
                    Ok(Some(match raw.into_record(origin) {
                        Ok(record) => Arrival::Frame(Box::new(record), stamp),
                        Err(why) => Arrival::Unreadable(stamp, why),
                    }))
                }
                // the stop cut the file short
                Err(_) if stop.load(Ordering::Relaxed) => Ok(None),
                Err(e) => Err(e),
            },
            Self::Dir(d) => d.next(stop, until),
        }
    }

    /// Why no frame is coming, as a [`PipelineError::Silent`] would say it.
    pub fn quiet_because(&self) -> String {
        match self {
            Self::Shm(s) if s.follower.producer_gone() => format!(
                "its producer (pid {}) has ended",
                s.follower.stream.info().creator_pid
            ),
            Self::Shm(_) => "nothing posted".into(),
            _ => "no new file".into(),
        }
    }

    /// Times the stream was re-created by a restarted producer and followed.
    pub fn restarts(&self) -> u64 {
        match self {
            Self::Shm(s) => s.follower.restarts,
            _ => 0,
        }
    }

    /// What the source noticed since the last call, to be said (a stream's producer
    /// ending or restarting).
    pub fn notices(&mut self) -> Vec<String> {
        match self {
            Self::Shm(s) => s.follower.notices(),
            _ => Vec::new(),
        }
    }

    /// Passes over what has arrived and not been read (a stream's frames; a file source
    /// keeps everything, and passes over nothing); returns how many.
    pub fn skip_to_now(&mut self) -> u64 {
        match self {
            Self::Shm(s) => s.follower.skip_to_now(),
            _ => 0,
        }
    }

    /// Frames that were gone before they were read (a stream's overwritten buffer).
    pub fn missed(&self) -> u64 {
        match self {
            Self::Shm(s) => s.follower.missed,
            _ => 0,
        }
    }
}

fn origin(file: &str, frame: usize, ns: i64) -> Origin {
    Origin {
        file: file.to_string(),
        frame,
        time_s: ns as f64 * 1e-9,
        group: None,
    }
}

/// A stream and the buffer its frames are copied into (4-byte words, so it can be viewed as
/// `u16` or `f32` elements).
pub struct ShmSource {
    follower: Follower,
    words: Vec<u32>,
    datatype: DataType,
    dims: (usize, usize),
}

impl ShmSource {
    fn open(
        name: &str,
        stop: &AtomicBool,
        timeout: Option<Duration>,
    ) -> Result<Self, PipelineError> {
        let until = timeout.map(|t| Instant::now() + t);
        let silent = |why: String| PipelineError::Silent {
            from: format!("shm:{name}"),
            waited_s: timeout.map_or(0.0, |t| t.as_secs_f64()),
            why,
            after: "nothing reduced".into(),
        };
        let mut awaited = wait_for_live(name, stop, Some(Instant::now()))?;
        if !matches!(awaited, Awaited::Live(_)) {
            let file = Stream::path_of(name)?;
            let what = match awaited {
                Awaited::Dead(pid) => format!("its producer (pid {pid}) has ended"),
                _ => format!("no stream file {}", file.display()),
            };
            eprintln!("shm:{name}: {what}; waiting for a running producer to create it");
            awaited = wait_for_live(name, stop, until)?;
        }
        let stream = match awaited {
            Awaited::Live(s) => s,
            Awaited::Stopped => {
                return Err(PipelineError::Input {
                    path: format!("shm:{name}"),
                    message: "stopped while waiting for a running producer to create it".into(),
                })
            }
            Awaited::Absent => {
                return Err(silent(format!(
                    "no stream file {}",
                    Stream::path_of(name)?.display()
                )))
            }
            Awaited::Dead(pid) => {
                return Err(silent(format!("its producer (pid {pid}) has ended")))
            }
        };
        let info = stream.info();
        let dims = (if info.naxis >= 2 { info.size[1] } else { 1 }, info.size[0]);
        let types = [DataType::U16, DataType::F32];
        stream.expect(&types, (dims.1, dims.0))?;
        if info.naxis < 2 || dims.0 < 2 {
            return Err(ShmError::Field {
                stream: name.into(),
                field: "naxis",
                found: format!("{} (a vector of {} elements)", info.naxis, info.nelement),
                expected: "2: a stream of camera images".into(),
            }
            .into());
        }
        let datatype = DataType::from_code(info.datatype).expect("checked");
        let follower = Follower::new(stream, Start::Current);
        Ok(Self {
            words: vec![0; follower.stream.frame_bytes().div_ceil(4)],
            follower,
            datatype,
            dims: (dims.0 as usize, dims.1 as usize),
        })
    }

    fn next(
        &mut self,
        stop: &AtomicBool,
        until: Option<Instant>,
    ) -> Result<Option<Arrival>, ShmError> {
        let len = self.follower.stream.frame_bytes();
        let bytes = &mut bytemuck::cast_slice_mut::<u32, u8>(&mut self.words)[..len];
        let Some(read) = self.follower.next(bytes, stop, until)? else {
            return Ok(None);
        };
        // a frame a reference writer kept has no times of its own: stamped as it is read
        let known = |ns: i64| {
            if ns >= 0 {
                ns
            } else {
                crate::io::shm::now_ns()
            }
        };
        let stamp = Stamp {
            cnt0: read.frame.cnt0,
            frame_ns: known(read.frame.writetime_ns),
            atime_ns: known(read.frame.atime_ns),
            kept: read.kept,
        };
        Ok(Some(Arrival::Frame(
            Box::new(self.record(&read.frame)),
            stamp,
        )))
    }

    /// The frame just read as a record: 16-bit frames as [`U16Be`] with their sum and range
    /// (as the FITS reader hands them on), `f32` frames as they are.
    fn record(&self, frame: &Frame) -> FrameRecord {
        let origin = origin(
            self.follower.stream.name(),
            frame.cnt0 as usize,
            frame.writetime_ns,
        );
        let n = self.dims.0 * self.dims.1;
        match self.datatype {
            DataType::U16 => {
                let values = &bytemuck::cast_slice::<u32, u16>(&self.words)[..n];
                let mut stored = vec![U16Be::default(); n];
                vectorised(
                    #[inline(always)]
                    || {
                        for (s, v) in stored.iter_mut().zip(values) {
                            *s = U16Be::stored(*v);
                        }
                    },
                );
                let summary = summarise(&stored);
                let image = Array2::from_shape_vec(self.dims, stored).expect("one per pixel");
                let mut record = FrameRecord::new(origin, Pixels::U16(image));
                record.summary = Some(summary);
                record
            }
            _ => {
                let values = bytemuck::cast_slice::<u32, f32>(&self.words)[..n].to_vec();
                let image = Array2::from_shape_vec(self.dims, values).expect("one per pixel");
                FrameRecord::new(origin, image)
            }
        }
    }
}

/// A directory FITS files arrive in. Files are taken in name order, once each; names that
/// start with `.` are left for the writer to rename (a file written whole, then renamed,
/// is never read half-written). A file that cannot be read for [`SETTLE`] is flagged.
pub struct DirSource {
    dir: PathBuf,
    seen: BTreeSet<std::ffi::OsString>,
    queue: VecDeque<PathBuf>,
    current: Option<(Reader, String, i64)>,
    count: u64,
}

impl DirSource {
    fn next(
        &mut self,
        stop: &AtomicBool,
        until: Option<Instant>,
    ) -> Result<Option<Arrival>, PipelineError> {
        loop {
            if let Some((reader, name, ns)) = &mut self.current {
                let frames = reader.chunk(1);
                match frames.map(|mut f| f.pop()) {
                    Ok(Some(raw)) => {
                        self.count += 1;
                        let stamp = Stamp::of_file(self.count, *ns);
                        let origin = origin(name, raw.frame, *ns);
                        return Ok(Some(match raw.into_record(origin) {
                            Ok(record) => Arrival::Frame(Box::new(record), stamp),
                            Err(why) => Arrival::Unreadable(stamp, format!("{name}: {why}")),
                        }));
                    }
                    Ok(None) => self.current = None,
                    Err(e) => {
                        self.current = None;
                        self.count += 1;
                        return Ok(Some(Arrival::Unreadable(
                            Stamp::of_file(self.count, 0),
                            e.to_string(),
                        )));
                    }
                }
                continue;
            }
            if let Some(path) = self.queue.pop_front() {
                match self.open(&path, stop) {
                    Ok(opened) => self.current = Some(opened),
                    Err(why) => {
                        self.count += 1;
                        return Ok(Some(Arrival::Unreadable(
                            Stamp::of_file(self.count, 0),
                            why,
                        )));
                    }
                }
                continue;
            }
            if stop.load(Ordering::Relaxed) || until.is_some_and(|u| Instant::now() >= u) {
                return Ok(None);
            }
            self.look().map_err(|e| PipelineError::Input {
                path: format!("dir:{}", self.dir.display()),
                message: format!("cannot list: {e}"),
            })?;
            if self.queue.is_empty() {
                std::thread::sleep(LOOK);
            }
        }
    }

    /// Queues the FITS files not seen before, in name order.
    fn look(&mut self) -> std::io::Result<()> {
        let mut new = Vec::new();
        for entry in std::fs::read_dir(&self.dir)? {
            let entry = entry?;
            let name = entry.file_name();
            let path = entry.path();
            let hidden = name.to_string_lossy().starts_with('.');
            if !hidden && container_of(&path) == Some(Container::Fits) && !self.seen.contains(&name)
            {
                new.push(name);
            }
        }
        new.sort();
        for name in new {
            self.queue.push_back(self.dir.join(&name));
            self.seen.insert(name);
        }
        Ok(())
    }

    /// Opens a file that arrived, trying again for [`SETTLE`] while it cannot be read; with
    /// its name and its modification time (ns since 1970), when it was written.
    fn open(&self, path: &Path, stop: &AtomicBool) -> Result<(Reader, String, i64), String> {
        let name = path
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        let source = Source {
            path: path.to_path_buf(),
            name: name.clone(),
            container: Container::Fits,
        };
        let start = Instant::now();
        loop {
            match Reader::open(&source, None) {
                Ok((reader, _)) => {
                    let ns = std::fs::metadata(path)
                        .and_then(|m| m.modified())
                        .ok()
                        .and_then(|t| t.duration_since(SystemTime::UNIX_EPOCH).ok())
                        .map_or(0, |d| d.as_nanos() as i64);
                    return Ok((reader, name, ns));
                }
                Err(e) if start.elapsed() > SETTLE || stop.load(Ordering::Relaxed) => {
                    return Err(e.to_string())
                }
                Err(_) => std::thread::sleep(LOOK),
            }
        }
    }
}
