//! `cmws simulate SCENARIO --to shm:NAME --rate HZ`: a scenario's frames played into an
//! ImageStreamIO stream at a fixed rate, so a real-time reader can be driven on one machine.
//! The frames are made first (in parallel, as an archive's are), then written on absolute
//! deadlines `k / rate` after the start, cycling through them for the requested time. Each
//! write is stamped: `atime` is the frame's deadline, `writetime` the moment it was posted,
//! keywords `FRAMECNT` (frames played), `FRAMEIDX` (the scenario frame) and `TIME_S` (the
//! scenario time of that frame).

use crate::design::ConfigError;
use crate::io::shm::{now_ns, DataType, Keyword, ShmError, Stream, Value};
use crate::sim::observe::Observer;
use crate::sim::scenario::Scenario;
use rayon::prelude::*;
use std::time::{Duration, Instant};

/// Rates a producer can be asked for (Hz): the 50 Hz to 2 kHz.
pub const RATES_HZ: (f64, f64) = (50.0, 2000.0);

/// Frames kept in the stream's circular buffer: 64 ms at 1 kHz, for a reader off its core
/// for longer than a period (the longest gap seen on the 2-core machine was 3.5 ms).
pub const HISTORY: u32 = 64;

#[derive(Debug, thiserror::Error)]
pub enum PlayError {
    #[error(transparent)]
    Scenario(#[from] ConfigError),
    #[error(transparent)]
    Stream(#[from] ShmError),
    #[error(transparent)]
    Io(#[from] crate::io::IoError),
    /// The mirror did not answer a frame of a loop.
    #[error(
        "stream `{stream}`: no mirror command answered frame {iteration} of the loop within \
         {waited:?} (is `cmws dm` running, and `cmws stream` between them?)"
    )]
    NoReply {
        stream: String,
        iteration: usize,
        waited: Duration,
    },
    /// Stopped (Ctrl-C) before the loop ended; nothing written.
    #[error("stopped before the loop ended; no product written")]
    Stopped,
}

impl PlayError {
    /// Bad input (exit code 2) rather than a failure while running.
    pub fn is_bad_input(&self) -> bool {
        match self {
            Self::Io(e) => e.is_bad_input(),
            Self::Scenario(_) | Self::Stream(_) => true,
            Self::NoReply { .. } | Self::Stopped => false,
        }
    }
}

/// What a play did.
#[derive(Debug, Clone, PartialEq)]
pub struct Played {
    pub frames: u64,
    /// Frames posted more than one period after their deadline.
    pub late: u64,
    /// The latest post after its deadline (s).
    pub worst_late_s: f64,
}

/// Makes the scenario's frames (`tick(n)` per `n` made), then plays them into stream
/// `name` (created, or replaced) at `rate_hz` for `seconds` (at least every frame once).
pub fn play(
    scenario: Scenario,
    name: &str,
    rate_hz: f64,
    seconds: Option<f64>,
    tick: &(dyn Fn(usize) + Sync),
) -> Result<Played, PlayError> {
    let frame_bytes = 2 * scenario.roi_px.0 as u64 * scenario.roi_px.1 as u64;
    crate::io::limits::within_memory(
        &format!(
            "{}: the {} frames to play",
            scenario.source.display(),
            scenario.total_frames()
        ),
        frame_bytes.saturating_mul(scenario.total_frames() as u64),
    )?;
    let observer = Observer::new(scenario)?;
    let sc = &observer.scenario;
    let mut frames = Vec::with_capacity(sc.total_frames());
    let mut global = 0usize;
    for seg in &sc.segments {
        let made: Vec<_> = (0..seg.frames)
            .into_par_iter()
            .map(|k| {
                let f = observer.frame(seg, global + k);
                tick(1);
                let bytes: Vec<u8> = f.image.iter().flat_map(|v| v.to_ne_bytes()).collect();
                (bytes, global + k, f.truth.time_s)
            })
            .collect();
        frames.extend(made);
        global += seg.frames;
    }
    let (ny, nx) = (observer.grid.ny as u32, observer.grid.nx as u32);
    let mut stream = Stream::create(name, (nx, ny), DataType::U16, 10, 3, HISTORY)?;
    let total = match seconds {
        Some(s) => ((s * rate_hz).round() as u64).max(frames.len() as u64),
        None => frames.len() as u64,
    };
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let (start, start_ns) = (Instant::now(), now_ns());
    let mut played = Played {
        frames: 0,
        late: 0,
        worst_late_s: 0.0,
    };
    for k in 0..total {
        let deadline = start + period.mul_f64(k as f64);
        if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let (bytes, index, time_s) = &frames[(k % frames.len() as u64) as usize];
        let keywords = [
            Keyword::new("FRAMECNT", Value::Int(k as i64), "frames played"),
            Keyword::new("FRAMEIDX", Value::Int(*index as i64), "scenario frame"),
            Keyword::new(
                "TIME_S",
                Value::Float(*time_s),
                "scenario time of the frame (s)",
            ),
        ];
        let atime = start_ns + (k as f64 * 1e9 / rate_hz).round() as i64;
        stream.write(bytes, &keywords, Some(atime))?;
        let late = Instant::now()
            .saturating_duration_since(deadline)
            .as_secs_f64();
        played.worst_late_s = played.worst_late_s.max(late);
        played.late += u64::from(late > period.as_secs_f64());
        played.frames += 1;
    }
    Ok(played)
}
