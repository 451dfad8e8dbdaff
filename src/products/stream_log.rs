//! What `cmws stream` measured, and its writer: `latency.parquet` (one row per frame reduced
//! after the first: `cnt0`, the frame's `writetime` and the coefficients' in ns on the
//! streams' clock, their difference in us, `posted` false for a flagged frame, whose
//! coefficients are not sent, `kept` true for a frame taken from the source's circular
//! buffer because the reader was behind) and `stream.json` (counts, the latency's median,
//! 99th percentile and largest, and the first frame's latency, which includes the set-up).

use crate::io::atomic::{self, StagedDir};
use crate::io::json::to_text;
use crate::io::table::{write_parquet, Table};
use crate::io::IoError;
use crate::products::schema::StreamJson;

/// One frame read from the source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameTimes {
    pub cnt0: u64,
    /// The frame's `writetime` (ns).
    pub frame_ns: i64,
    /// The coefficients' `writetime` (ns), `None` when the frame was flagged.
    pub posted_ns: Option<i64>,
    /// Taken from the source's circular buffer (the reader was behind).
    pub kept: bool,
}

impl FrameTimes {
    /// Frame posted to coefficients posted (us).
    pub fn latency_us(&self) -> Option<f64> {
        self.posted_ns.map(|p| (p - self.frame_ns) as f64 * 1e-3)
    }
}

/// A stream's run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StreamLog {
    /// The first frame, reduced once the set-up was done.
    pub first: Option<FrameTimes>,
    /// Frames posted during the set-up, not read.
    pub passed_over: u64,
    /// The frames after the first.
    pub frames: Vec<FrameTimes>,
    pub missed: u64,
}

impl StreamLog {
    /// Latencies of the posted frames (us), sorted.
    pub fn latencies_us(&self) -> Vec<f64> {
        let mut l: Vec<f64> = self
            .frames
            .iter()
            .filter_map(FrameTimes::latency_us)
            .collect();
        l.sort_by(f64::total_cmp);
        l
    }

    /// The `p` quantile (nearest rank) of the posted frames' latency (us).
    pub fn latency_quantile_us(&self, p: f64) -> Option<f64> {
        let l = self.latencies_us();
        let last = l.len().checked_sub(1)?;
        Some(l[((p * last as f64).round() as usize).min(last)])
    }
}

/// Writes `latency.parquet` and `stream.json` into `stage`.
pub fn write(
    log: &StreamLog,
    design: &str,
    (from, to): (&str, &str),
    stage: &StagedDir,
) -> Result<(), IoError> {
    let f = &log.frames;
    let mut t = Table::new()
        .i64("cnt0", f.iter().map(|r| r.cnt0 as i64).collect())
        .i64("frame_writetime_ns", f.iter().map(|r| r.frame_ns).collect())
        .i64(
            "posted_writetime_ns",
            f.iter().map(|r| r.posted_ns.unwrap_or(-1)).collect(),
        )
        .f64(
            "latency_us",
            f.iter()
                .map(|r| r.latency_us().unwrap_or(f64::NAN))
                .collect(),
        )
        .bool("posted", f.iter().map(|r| r.posted_ns.is_some()).collect())
        .bool("kept", f.iter().map(|r| r.kept).collect())
        .frame();
    write_parquet(&mut t, &stage.path("latency.parquet"))?;
    let summary = StreamJson {
        cmws_version: crate::VERSION.into(),
        design: design.into(),
        from: from.into(),
        to: to.into(),
        frames: f.len() as u64,
        missed: log.missed,
        passed_over: log.passed_over,
        kept: f.iter().filter(|r| r.kept).count() as u64,
        first_latency_ms: log.first.and_then(|r| r.latency_us()).map(|us| us * 1e-3),
        flagged: f.iter().filter(|r| r.posted_ns.is_none()).count() as u64,
        latency_p50_us: log.latency_quantile_us(0.5),
        latency_p99_us: log.latency_quantile_us(0.99),
        latency_max_us: log.latency_quantile_us(1.0),
    };
    atomic::write_file(&stage.path("stream.json"), to_text(&summary).as_bytes())
}
