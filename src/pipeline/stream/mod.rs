//! `cmws stream`: the pipeline's per-frame stages on each frame as it arrives from a source
//! ([`source`]: an ImageStreamIO stream, an MCAP file being written, a directory FITS files
//! arrive in), each frame's modal coefficients sent to the sinks ([`sink`]: coefficient
//! streams, MCAP logs) and kept in `frames/` parts ([`FrameBatches`]). The set-up is done
//! once, on the first frame ([`prepare_stream`]), which is then reduced and sent; frames a
//! stream posted during the set-up are passed over (counted). A frame a stage flags, or a
//! file that cannot be read, is logged and its coefficients are not sent. Ends after
//! `frames` frames, when a file source ends, or when `stop` is set (Ctrl-C).

pub mod sink;
pub mod source;

use super::config::PipelineConfig;
use super::prepare::prepare_stream;
use super::PipelineError;
use crate::products::stream_log::{FrameBatches, FrameResult, FrameTimes, StreamLog};
use crate::reduce::stage::{run_all, FrameRecord, Stage};
use crate::reduce::stages::photometry::usable_reading;
use sink::{SinkSpec, Sinks};
use source::{Arrival, FrameSource, SourceSpec, Stamp};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Where a stream run reads and writes, and when it ends.
pub struct StreamSpec {
    pub from: SourceSpec,
    pub to: Vec<SinkSpec>,
    /// Where the `frames/` parts go (inside the product's staging directory).
    pub frames_dir: PathBuf,
    /// Frames to reduce (after the first); `None` until `stop` or the source's end.
    pub frames: Option<u64>,
    /// The run ends when no frame has come for this long (a stream or directory source):
    /// [`PipelineError::Silent`] before the first frame, [`StreamLog::silent_s`] after it.
    pub timeout: Option<Duration>,
    pub stop: Arc<AtomicBool>,
}

/// Runs the stream; returns the design's name and what was measured.
pub fn run(cfg: &PipelineConfig, spec: &StreamSpec) -> Result<(String, StreamLog), PipelineError> {
    let label = spec.from.to_string();
    let mut source = FrameSource::open(&spec.from, &spec.stop, spec.timeout)?;
    let mut log = StreamLog::default();
    let deadline = || spec.timeout.map(|t| Instant::now() + t);
    let (mut first, stamp) = loop {
        let arrival = source.next(&spec.stop, deadline());
        say(&mut source, &label);
        match arrival? {
            Some(Arrival::Frame(record, stamp)) => break (record, stamp),
            Some(Arrival::Unreadable(_, why)) => eprintln!("{label}: passed over: {why}"),
            None if !spec.stop.load(Ordering::Relaxed) && spec.timeout.is_some() => {
                return Err(silent(spec, &source, "nothing reduced".into()));
            }
            None => {
                return Err(PipelineError::Input {
                    path: label,
                    message: "ended before its first frame arrived".into(),
                })
            }
        }
    };
    let fresh = copy_of(&first);
    let prepared = prepare_stream(cfg, &mut first, &label)?;
    let ids = prepared.setup.sensor.basis.ids().to_vec();
    let mut sinks = Sinks::open(&spec.to, &ids)?;
    let mut batches = FrameBatches::new(spec.frames_dir.clone(), &ids)?;
    let mut flags = FlagLog::new(&label);
    let mut reduce = |arrival: Arrival| -> Result<FrameTimes, PipelineError> {
        let result = match arrival {
            Arrival::Frame(record, stamp) => {
                reduce_and_send(&prepared.stages, *record, stamp, &mut sinks)?
            }
            Arrival::Unreadable(stamp, why) => FrameResult {
                times: unsent(stamp),
                coeffs: Err(format!("unreadable: {why}")),
            },
        };
        if let Err(why) = &result.coeffs {
            flags.flagged(result.times.cnt0, why);
        }
        let times = result.times;
        batches.push(result)?;
        Ok(times)
    };
    // what arrived during the set-up is passed over before the first frame's result is
    // sent: a frame sent in answer to that result (a closed loop's next) must be read
    log.passed_over = source.skip_to_now();
    log.first = Some(reduce(Arrival::Frame(Box::new(fresh), stamp))?);
    while spec.frames.is_none_or(|n| log.frames < n) {
        let arrival = source.next(&spec.stop, deadline());
        say(&mut source, &label);
        let Some(arrival) = arrival? else {
            if !spec.stop.load(Ordering::Relaxed) {
                log.silent_s = spec.timeout.map(|t| t.as_secs_f64());
                log.silent_because = log.silent_s.map(|_| source.quiet_because());
            }
            break;
        };
        let times = reduce(arrival)?;
        log.record(&times);
    }
    flags.finish();
    batches.finish()?;
    sinks.finish()?;
    log.missed = source.missed();
    log.restarts = source.restarts();
    Ok((prepared.setup.sensor.design.name.clone(), log))
}

/// Says flagged frames on stderr without flooding it: at most one line a second, naming the
/// frame and why, and how many were flagged since the last line.
struct FlagLog<'a> {
    label: &'a str,
    said_at: Option<Instant>,
    unsaid: u64,
}

impl<'a> FlagLog<'a> {
    /// One line a second at most.
    const EVERY: Duration = Duration::from_secs(1);

    fn new(label: &'a str) -> Self {
        Self {
            label,
            said_at: None,
            unsaid: 0,
        }
    }

    fn flagged(&mut self, cnt0: u64, why: &str) {
        if self.said_at.is_some_and(|t| t.elapsed() < Self::EVERY) {
            self.unsaid += 1;
            return;
        }
        let since = match self.unsaid {
            0 => String::new(),
            n => format!(" ({n} more flagged since the last said)"),
        };
        eprintln!(
            "{}: frame {cnt0} flagged, not used: {why}{since}",
            self.label
        );
        self.said_at = Some(Instant::now());
        self.unsaid = 0;
    }

    /// Says how many were flagged after the last line.
    fn finish(self) {
        if self.unsaid > 0 {
            eprintln!(
                "{}: {} more frames flagged, not used (frames/ names each and why)",
                self.label, self.unsaid
            );
        }
    }
}

/// Says on stderr what the source noticed (a producer that ended or restarted).
fn say(source: &mut FrameSource, label: &str) {
    for notice in source.notices() {
        eprintln!("{label}: {notice}");
    }
}

/// The run's end when its source gave nothing for `--timeout`, `after` saying what it did.
fn silent(spec: &StreamSpec, source: &FrameSource, after: String) -> PipelineError {
    PipelineError::Silent {
        from: spec.from.to_string(),
        waited_s: spec.timeout.map_or(0.0, |t| t.as_secs_f64()),
        why: source.quiet_because(),
        after,
    }
}

/// A record of the same frame, as it arrived (set-up works on the first frame in place).
fn copy_of(r: &FrameRecord) -> FrameRecord {
    let mut copy = FrameRecord::new(r.origin.clone(), r.image.clone());
    copy.summary = r.summary;
    copy
}

fn unsent(stamp: Stamp) -> FrameTimes {
    FrameTimes {
        cnt0: stamp.cnt0,
        frame_ns: stamp.frame_ns,
        posted_ns: None,
        kept: stamp.kept,
    }
}

/// Runs the stages on `record` and sends its coefficients, unless a stage flagged it.
fn reduce_and_send(
    stages: &[Box<dyn Stage>],
    mut record: FrameRecord,
    stamp: Stamp,
    sinks: &mut Sinks,
) -> Result<FrameResult, PipelineError> {
    run_all(stages, &mut record);
    Ok(match usable_reading(&record) {
        Ok(r) => {
            let posted = sinks.post(&r.coeffs, stamp)?;
            FrameResult {
                times: FrameTimes {
                    posted_ns: Some(posted),
                    ..unsent(stamp)
                },
                coeffs: Ok(r.coeffs.clone()),
            }
        }
        Err(why) => FrameResult {
            times: unsent(stamp),
            coeffs: Err(why),
        },
    })
}
