//! `cmws stream`: the pipeline's per-frame stages on each frame as an ImageStreamIO stream
//! posts it, and the modal coefficients posted to another stream (float32, one element per
//! sensed mode; keywords `FRAMECNT` = the frame's `cnt0`, `FRAMETS` = its `writetime` in s,
//! `SIGMA` = the coefficients' quadrature sum; the last 256 posts kept in its circular buffer).
//! The set-up is done once, on the first frame ([`prepare_stream`]), which is then reduced
//! and posted; the frames posted during the set-up are passed over (counted). After that the
//! frames are taken in `cnt0` order: while the reader is behind, from the source's circular
//! buffer (as cmws's producer keeps it), and a frame no longer there counts as missed. The
//! reader waits on its own semaphore, never spinning. A frame a stage flags is logged and its
//! coefficients are not posted. Ends after `frames` frames, or when `stop` is set (Ctrl-C).

use super::config::PipelineConfig;
use super::prepare::prepare_stream;
use super::PipelineError;
use crate::io::pixels::{Pixels, U16Be};
use crate::io::raw::summarise;
use crate::io::shm::follow::{Follower, Read, Start};
use crate::io::shm::{DataType, Frame, Keyword, ShmError, Stream, Value};
use crate::products::stream_log::{FrameTimes, StreamLog};
use crate::reduce::stage::{FrameRecord, Origin, Stage};
use crate::reduce::stages::photometry::Reading;
use crate::vectorise::vectorised;
use ndarray::Array2;
use std::sync::atomic::AtomicBool;

/// Where a stream run reads and writes, and when it ends.
pub struct StreamSpec<'a> {
    pub from: &'a str,
    pub to: &'a str,
    /// Frames to reduce (after the first); `None` until `stop`.
    pub frames: Option<u64>,
    pub stop: &'a AtomicBool,
}

/// The source stream and the buffer its frames are copied into (4-byte words, so it can be
/// viewed as `u16` or `f32` elements).
struct Source {
    follower: Follower,
    words: Vec<u32>,
    datatype: DataType,
    dims: (usize, usize),
}

impl Source {
    fn open(name: &str) -> Result<Self, ShmError> {
        let stream = Stream::open(name)?;
        let info = stream.info();
        let dims = (if info.naxis >= 2 { info.size[1] } else { 1 }, info.size[0]);
        let types = [DataType::U16, DataType::F32];
        stream.expect(&types, (dims.1, dims.0))?;
        let datatype = DataType::from_code(info.datatype).expect("checked");
        Ok(Self {
            words: vec![0; stream.frame_bytes().div_ceil(4)],
            follower: Follower::new(stream, Start::Current),
            datatype,
            dims: (dims.0 as usize, dims.1 as usize),
        })
    }

    /// The next frame (see [`Follower::next`]), or `None` once `stop` is set.
    fn next(&mut self, stop: &AtomicBool) -> Result<Option<Read>, ShmError> {
        let len = self.follower.stream.frame_bytes();
        let bytes = &mut bytemuck::cast_slice_mut::<u32, u8>(&mut self.words)[..len];
        self.follower.next(bytes, stop, None)
    }

    /// The frame just read as a record: 16-bit frames as [`U16Be`] with their sum and range
    /// (as the FITS reader hands them on), `f32` frames as they are.
    fn record(&self, frame: &Frame) -> FrameRecord {
        let origin = Origin {
            file: self.follower.stream.name().to_string(),
            frame: frame.cnt0 as usize,
            time_s: frame.writetime_ns as f64 * 1e-9,
            group: None,
        };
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

/// Frames of coefficients the sink keeps in its circular buffer, for a reader (a DM loop)
/// that falls behind.
const SINK_HISTORY: u32 = 256;

/// Runs the stream; returns the design's name and what was measured.
pub fn run(cfg: &PipelineConfig, spec: &StreamSpec) -> Result<(String, StreamLog), PipelineError> {
    let mut source = Source::open(spec.from)?;
    let mut log = StreamLog::default();
    let Some(first) = source.next(spec.stop)? else {
        return Err(PipelineError::Input {
            path: format!("shm:{}", spec.from),
            message: "stopped before its first frame arrived".into(),
        });
    };
    let prepared = prepare_stream(
        cfg,
        &mut source.record(&first.frame),
        &format!("shm:{}", spec.from),
    )?;
    let modes = prepared.setup.sensor.basis.len();
    let mut sink = Sink {
        stream: Stream::create(
            spec.to,
            (modes as u32, 1),
            DataType::F32,
            10,
            3,
            SINK_HISTORY,
        )?,
        bytes: vec![0u8; 4 * modes],
    };
    // the first frame, still in the buffer, is reduced once the set-up is done; the frames
    // posted meanwhile are passed over (stale for a loop), and counted
    let mut record = source.record(&first.frame);
    log.first = Some(sink.reduce_and_post(&prepared.stages, &mut record, first)?);
    log.passed_over = source.follower.skip_to_now();
    while spec.frames.is_none_or(|n| (log.frames.len() as u64) < n) {
        let Some(read) = source.next(spec.stop)? else {
            break;
        };
        let mut record = source.record(&read.frame);
        let times = sink.reduce_and_post(&prepared.stages, &mut record, read)?;
        log.frames.push(times);
    }
    log.missed = source.follower.missed;
    Ok((prepared.setup.sensor.design.name.clone(), log))
}

/// The coefficients' stream and the bytes of one post.
struct Sink {
    stream: Stream,
    bytes: Vec<u8>,
}

impl Sink {
    /// Runs the stages on `record` and posts its coefficients, unless a stage flagged it.
    fn reduce_and_post(
        &mut self,
        stages: &[Box<dyn Stage>],
        record: &mut FrameRecord,
        read: Read,
    ) -> Result<FrameTimes, ShmError> {
        for stage in stages {
            if stage.run(record).is_err() {
                break;
            }
        }
        let frame = read.frame;
        let reading = record
            .get::<Reading>()
            .filter(|_| record.rejection.is_none() && !record.stopped);
        let posted_ns = match reading {
            Some(r) => {
                for (o, c) in self.bytes.chunks_exact_mut(4).zip(&r.coeffs) {
                    o.copy_from_slice(&(*c as f32).to_ne_bytes());
                }
                let keywords = [
                    keyword(
                        "FRAMECNT",
                        Value::Int(frame.cnt0 as i64),
                        "input frame cnt0",
                    ),
                    keyword(
                        "FRAMETS",
                        Value::Float(frame.writetime_ns as f64 * 1e-9),
                        "input frame writetime (s)",
                    ),
                    keyword("SIGMA", Value::Float(r.sigma_wfs()), "sigma_wfs (rad RMS)"),
                ];
                self.stream
                    .write(&self.bytes, &keywords, Some(frame.atime_ns))?;
                Some(self.stream.info().writetime_ns)
            }
            None => None,
        };
        Ok(FrameTimes {
            cnt0: frame.cnt0,
            frame_ns: frame.writetime_ns,
            posted_ns,
            kept: read.kept,
        })
    }
}

fn keyword(name: &str, value: Value, comment: &str) -> Keyword {
    Keyword {
        name: name.into(),
        value,
        comment: comment.into(),
    }
}
