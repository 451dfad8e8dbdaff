//! `cmws stream`: the pipeline's per-frame stages on each frame as an ImageStreamIO stream
//! posts it, and the modal coefficients posted to another stream (float32, one element per
//! sensed mode; keywords `FRAMECNT` = the frame's `cnt0`, `FRAMETS` = its `writetime` in s,
//! `SIGMA` = the coefficients' quadrature sum). The set-up is done once, on the first frame
//! ([`prepare_stream`]), and the frames posted meanwhile are passed over; after it, a gap in
//! the source's `cnt0` counts as missed. The reader waits on its own semaphore, never
//! spinning. A frame a
//! stage flags is logged and its coefficients are not posted. Ends after `frames` frames,
//! or when `stop` is set (Ctrl-C).

use super::config::PipelineConfig;
use super::prepare::prepare_stream;
use super::PipelineError;
use crate::io::pixels::{Pixels, U16Be};
use crate::io::raw::summarise;
use crate::io::shm::{DataType, Frame, Keyword, ShmError, Stream, Value, Wait};
use crate::products::stream_log::{FrameTimes, StreamLog};
use crate::reduce::stage::{FrameRecord, Origin};
use crate::reduce::stages::photometry::Reading;
use crate::vectorise::vectorised;
use ndarray::Array2;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How long a read waits for a write under way before naming its writer stuck.
const WRITE_PATIENCE: Duration = Duration::from_millis(100);
/// How often a wait wakes to look at `stop`.
const WAKE: Duration = Duration::from_millis(100);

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
    stream: Stream,
    words: Vec<u32>,
    datatype: DataType,
    dims: (usize, usize),
    last: Option<u64>,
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
            stream,
            datatype,
            dims: (dims.0 as usize, dims.1 as usize),
            last: None,
        })
    }

    /// The next frame posted (skipping posts of a frame already read), or `None` once
    /// `stop` is set; frames the source posted in between are counted in `missed`.
    fn next(&mut self, stop: &AtomicBool, missed: &mut u64) -> Result<Option<Frame>, ShmError> {
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(None);
            }
            if self.stream.wait(WAKE)? != Wait::Posted {
                continue;
            }
            let len = self.stream.frame_bytes();
            let bytes = &mut bytemuck::cast_slice_mut::<u32, u8>(&mut self.words)[..len];
            let frame = self.stream.read(bytes, WRITE_PATIENCE)?;
            if self.last.is_some_and(|l| frame.cnt0 <= l) {
                continue;
            }
            if let Some(l) = self.last {
                *missed += frame.cnt0 - l - 1;
            }
            self.last = Some(frame.cnt0);
            return Ok(Some(frame));
        }
    }

    /// The frame just read as a record: 16-bit frames as [`U16Be`] with their sum and range
    /// (as the FITS reader hands them on), `f32` frames as they are.
    fn record(&self, frame: &Frame) -> FrameRecord {
        let origin = Origin {
            file: self.stream.name().to_string(),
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

/// Runs the stream; returns the design's name and what was measured.
pub fn run(cfg: &PipelineConfig, spec: &StreamSpec) -> Result<(String, StreamLog), PipelineError> {
    let mut source = Source::open(spec.from)?;
    let mut log = StreamLog::default();
    let Some(first) = source.next(spec.stop, &mut log.missed)? else {
        return Err(PipelineError::Input {
            path: format!("shm:{}", spec.from),
            message: "stopped before its first frame arrived".into(),
        });
    };
    let mut record = source.record(&first);
    let prepared = prepare_stream(cfg, &mut record, &format!("shm:{}", spec.from))?;
    let modes = prepared.setup.sensor.basis.len();
    let mut sink = Stream::create(spec.to, (modes as u32, 1), DataType::F32, 10, 3)?;
    // frames posted during the set-up are passed over, not missed
    source.last = Some(source.stream.info().cnt0);
    let mut out = vec![0u8; 4 * modes];
    while spec.frames.is_none_or(|n| (log.frames.len() as u64) < n) {
        let Some(frame) = source.next(spec.stop, &mut log.missed)? else {
            break;
        };
        let mut record = source.record(&frame);
        for stage in &prepared.stages {
            if stage.run(&mut record).is_err() {
                break;
            }
        }
        let reading = record
            .get::<Reading>()
            .filter(|_| record.rejection.is_none() && !record.stopped);
        let posted_ns = match reading {
            Some(r) => {
                for (o, c) in out.chunks_exact_mut(4).zip(&r.coeffs) {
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
                sink.write(&out, &keywords, Some(frame.atime_ns))?;
                Some(sink.info().writetime_ns)
            }
            None => None,
        };
        log.frames.push(FrameTimes {
            cnt0: frame.cnt0,
            frame_ns: frame.writetime_ns,
            posted_ns,
        });
    }
    Ok((prepared.setup.sensor.design.name.clone(), log))
}

fn keyword(name: &str, value: Value, comment: &str) -> Keyword {
    Keyword {
        name: name.into(),
        value,
        comment: comment.into(),
    }
}
