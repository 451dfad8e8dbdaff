//! What `cmws stream` measured, and its writer: `latency.parquet` (one row per frame read:
//! `cnt0`, the frame's `writetime` and the coefficients' in ns on the streams' clock, their
//! difference in us, `posted` false for a flagged frame, whose coefficients are not sent)
//! and `stream.json` (counts and the latency's median, 99th percentile and largest).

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
}

/// A stream's run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StreamLog {
    pub frames: Vec<FrameTimes>,
    pub missed: u64,
}

impl StreamLog {
    /// Latencies of the posted frames (us), sorted.
    pub fn latencies_us(&self) -> Vec<f64> {
        let mut l: Vec<f64> = self
            .frames
            .iter()
            .filter_map(|f| f.posted_ns.map(|p| (p - f.frame_ns) as f64 * 1e-3))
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
                .map(|r| {
                    r.posted_ns
                        .map_or(f64::NAN, |p| (p - r.frame_ns) as f64 * 1e-3)
                })
                .collect(),
        )
        .bool("posted", f.iter().map(|r| r.posted_ns.is_some()).collect())
        .frame();
    write_parquet(&mut t, &stage.path("latency.parquet"))?;
    let summary = StreamJson {
        cmws_version: crate::VERSION.into(),
        design: design.into(),
        from: from.into(),
        to: to.into(),
        frames: f.len() as u64,
        missed: log.missed,
        flagged: f.iter().filter(|r| r.posted_ns.is_none()).count() as u64,
        latency_p50_us: log.latency_quantile_us(0.5),
        latency_p99_us: log.latency_quantile_us(0.99),
        latency_max_us: log.latency_quantile_us(1.0),
    };
    atomic::write_file(&stage.path("stream.json"), to_text(&summary).as_bytes())
}
