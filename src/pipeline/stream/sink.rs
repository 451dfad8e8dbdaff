//! Where `cmws stream` sends each frame's coefficients: ImageStreamIO streams (`shm:NAME`:
//! float32, one element per sensed mode, `atime` = the frame's, keywords `FRAMECNT` = the
//! frame's `cnt0`, `FRAMETS` = its time stamp in s, `SIGMA` = sigma_wfs; the last 256 posts
//! kept in its circular buffer) and MCAP logs (`mcap:PATH`, [`ModesLog`]).

use super::super::PipelineError;
use super::source::Stamp;
use crate::io::shm::{DataType, Keyword, Stream, Value};
use crate::optics::modes::ModeId;
use crate::products::modes_log::ModesLog;
use crate::reduce::stages::photometry::sigma_wfs;
use std::path::PathBuf;

/// A sink, as given on the command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SinkSpec {
    Shm(String),
    Mcap(PathBuf),
}

/// Posts a coefficient stream keeps in its circular buffer, for a reader (a DM loop) that
/// falls behind.
const SINK_HISTORY: u32 = 256;

/// The open sinks and the bytes of one post.
pub struct Sinks {
    streams: Vec<Stream>,
    logs: Vec<ModesLog>,
    bytes: Vec<u8>,
}

impl Sinks {
    /// Creates every sink for coefficients of the modes `ids` (a stream created or replaced,
    /// a log file new).
    pub fn open(specs: &[SinkSpec], ids: &[ModeId]) -> Result<Self, PipelineError> {
        let mut sinks = Self {
            streams: Vec::new(),
            logs: Vec::new(),
            bytes: vec![0u8; 4 * ids.len()],
        };
        for spec in specs {
            match spec {
                SinkSpec::Shm(name) => sinks.streams.push(Stream::create(
                    name,
                    (ids.len() as u32, 1),
                    DataType::F32,
                    10,
                    3,
                    SINK_HISTORY,
                )?),
                SinkSpec::Mcap(path) => sinks.logs.push(ModesLog::create(path, ids)?),
            }
        }
        Ok(sinks)
    }

    /// Sends one frame's coefficients to every sink; returns when they were posted (the
    /// first stream's `writetime`, else the clock after the logs were written; ns).
    pub fn post(&mut self, coeffs: &[f64], stamp: Stamp) -> Result<i64, PipelineError> {
        for (o, c) in self.bytes.chunks_exact_mut(4).zip(coeffs) {
            o.copy_from_slice(&(*c as f32).to_ne_bytes());
        }
        let sigma = sigma_wfs(coeffs);
        let keywords = [
            Keyword::new(
                "FRAMECNT",
                Value::Int(stamp.cnt0 as i64),
                "input frame cnt0",
            ),
            Keyword::new(
                "FRAMETS",
                Value::Float(stamp.frame_ns as f64 * 1e-9),
                "input frame writetime (s)",
            ),
            Keyword::new("SIGMA", Value::Float(sigma), "sigma_wfs (rad RMS)"),
        ];
        let mut posted = None;
        for stream in &mut self.streams {
            stream.write(&self.bytes, &keywords, Some(stamp.atime_ns))?;
            posted.get_or_insert(stream.writetime_ns());
        }
        for log in &mut self.logs {
            log.write(stamp.cnt0, stamp.frame_ns, coeffs, sigma, now_ns())?;
        }
        Ok(posted.unwrap_or_else(now_ns))
    }

    /// Completes the logs.
    pub fn finish(self) -> Result<(), PipelineError> {
        for log in self.logs {
            log.finish()?;
        }
        Ok(())
    }
}

/// The realtime clock (ns since 1970), the streams' `writetime` clock.
fn now_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}
