//! What `cmws stream` measured, and its writer: `latency.parquet` (one row per frame reduced
//! after the first: `cnt0`, the frame's `writetime` and the coefficients' in ns on the
//! streams' clock, their difference in us, `posted` false for a flagged frame, whose
//! coefficients are not sent, `kept` true for a frame taken from the source's circular
//! buffer because the reader was behind), `latency.png` (its histogram, log-log, with the
//! median and 99th percentile marked), `stream.json` (counts, the latency's median, 99th
//! percentile and largest, and the first frame's latency, which includes the set-up) and
//! `frames/part-NNNNN.parquet`, the per-frame coefficients, written [`BATCH`] frames at a time
//! as the run goes (memory does not grow with it).

use crate::io::atomic::{self, StagedDir};
use crate::io::json::to_text;
use crate::io::table::{write_parquet, Table};
use crate::io::IoError;
use crate::optics::modes::ModeId;
use crate::products::schema::StreamJson;
use crate::reduce::stages::photometry::sigma_wfs;
use crate::report::plots::{line_plot, LinePlot, Series};
use plotters::style::RGBColor;
use std::path::{Path, PathBuf};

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
    /// Times the source stream was re-created (its producer restarted) and followed.
    pub restarts: u64,
    /// Set when the run ended because no frame came for this long (s), and why.
    pub silent_s: Option<f64>,
    pub silent_because: Option<String>,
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
    latency_picture(log, design, &stage.path("latency.png"))?;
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
        restarts: log.restarts,
        silent_s: log.silent_s,
        silent_because: log.silent_because.clone(),
    };
    atomic::write_file(&stage.path("stream.json"), to_text(&summary).as_bytes())
}

/// Latency histogram bins per decade.
const BINS_PER_DECADE: f64 = 20.0;

/// The posted frames' latency as a histogram on log axes, the median and 99th percentile
/// marked.
fn latency_picture(log: &StreamLog, design: &str, path: &Path) -> Result<(), IoError> {
    let l = log.latencies_us();
    let (Some(&lo), Some(&hi)) = (l.first(), l.last()) else {
        return Ok(());
    };
    let (x0, x1) = (lo.max(1.0).log10().floor(), hi.max(10.0).log10().ceil());
    let bins = ((x1 - x0) * BINS_PER_DECADE).round() as usize;
    let mut counts = vec![0u64; bins];
    for v in &l {
        let k = ((v.max(1.0).log10() - x0) * BINS_PER_DECADE) as usize;
        counts[k.min(bins - 1)] += 1;
    }
    let edge = |k: usize| x0 + k as f64 / BINS_PER_DECADE;
    let mut steps = Vec::new();
    for (k, &c) in counts.iter().enumerate() {
        // log10 of the count; an empty bin drawn at -0.5, below a single frame
        let y = if c == 0 { -0.5 } else { (c as f64).log10() };
        steps.extend([(edge(k), y), (edge(k + 1), y)]);
    }
    let top = counts
        .iter()
        .max()
        .map_or(1.0, |&c| (c as f64).log10().ceil() + 0.5);
    let mark = |name: &str, p: f64, color: RGBColor| {
        let v = log.latency_quantile_us(p).unwrap_or(lo).max(1.0).log10();
        Series {
            name: Some(format!("{name} {:.0} us", 10f64.powf(v))),
            points: vec![(v, -0.5), (v, top)],
            color,
            width: 2,
            dashed: true,
        }
    };
    line_plot(
        path,
        &LinePlot {
            title: format!(
                "{design}: frame -> coefficients, {} frames, {} missed",
                log.frames.len(),
                log.missed
            ),
            x_label: "log10 latency (us)".into(),
            y_label: "log10 frames per bin (1/20 decade)".into(),
            x_range: (x0, x1),
            y_range: (-0.5, top),
            series: vec![
                Series {
                    name: Some("frames".into()),
                    points: steps,
                    color: RGBColor(20, 20, 20),
                    width: 2,
                    dashed: false,
                },
                mark("median", 0.5, RGBColor(30, 90, 200)),
                mark("p99", 0.99, RGBColor(200, 30, 30)),
            ],
            markers: Vec::new(),
        },
    )
}

/// Frames per `frames/part-NNNNN.parquet`.
pub const BATCH: usize = 10_000;

/// One frame's coefficients, `None` when it was flagged (with why).
pub struct FrameResult {
    pub times: FrameTimes,
    pub coeffs: Result<Vec<f64>, String>,
}

/// The per-frame coefficients, written in parts of [`BATCH`] frames by a thread of their own
/// (a part's write, the first above all, takes milliseconds the frame loop cannot wait):
/// `cnt0`, `frame_writetime_ns`, `posted`, `flag` (why a frame was not used, else empty),
/// `sigma_wfs` and `a_<mode>` (rad RMS, NaN for a flagged frame).
pub struct FrameBatches {
    rows: Vec<FrameResult>,
    parts: Option<std::sync::mpsc::SyncSender<Vec<FrameResult>>>,
    writer: Option<std::thread::JoinHandle<Result<(), IoError>>>,
}

/// Where parts go and what their coefficient columns are called.
struct PartWriter {
    dir: PathBuf,
    modes: Vec<String>,
    parts: usize,
}

impl FrameBatches {
    /// Parts go into `dir` (created).
    pub fn new(dir: PathBuf, ids: &[ModeId]) -> Result<Self, IoError> {
        std::fs::create_dir_all(&dir).map_err(|e| IoError::file(&dir, e))?;
        let mut part = PartWriter {
            dir,
            modes: ids.iter().map(|id| format!("a_{}", id.label())).collect(),
            parts: 0,
        };
        // two parts in flight at most: a writer slower than the frames holds the loop back
        // rather than memory growing
        let (parts, received) = std::sync::mpsc::sync_channel::<Vec<FrameResult>>(2);
        let writer = std::thread::Builder::new()
            .name("frames-parts".into())
            .spawn(move || received.iter().try_for_each(|rows| part.write(&rows)))
            .map_err(|e| IoError::Threads(e.to_string()))?;
        Ok(Self {
            rows: Vec::with_capacity(BATCH),
            parts: Some(parts),
            writer: Some(writer),
        })
    }

    pub fn push(&mut self, row: FrameResult) -> Result<(), IoError> {
        self.rows.push(row);
        if self.rows.len() == BATCH {
            self.send()?;
        }
        Ok(())
    }

    fn send(&mut self) -> Result<(), IoError> {
        let rows = std::mem::replace(&mut self.rows, Vec::with_capacity(BATCH));
        let sent = self.parts.as_ref().is_some_and(|p| p.send(rows).is_ok());
        if sent {
            Ok(())
        } else {
            // the writer has stopped: its error says why
            self.finish()
        }
    }

    /// Writes the frames not yet written and waits for every part.
    pub fn finish(&mut self) -> Result<(), IoError> {
        if !self.rows.is_empty() {
            if let Some(p) = &self.parts {
                p.send(std::mem::take(&mut self.rows)).ok();
            }
        }
        self.parts = None;
        match self.writer.take().map(|w| w.join()) {
            None => Ok(()),
            Some(Ok(written)) => written,
            Some(Err(_)) => Err(IoError::Threads("the frames-parts writer panicked".into())),
        }
    }
}

impl PartWriter {
    fn write(&mut self, r: &[FrameResult]) -> Result<(), IoError> {
        let coeff = |k: usize| -> Vec<f64> {
            r.iter()
                .map(|row| row.coeffs.as_ref().map_or(f64::NAN, |c| c[k]))
                .collect()
        };
        let mut t = Table::new()
            .i64("cnt0", r.iter().map(|row| row.times.cnt0 as i64).collect())
            .i64(
                "frame_writetime_ns",
                r.iter().map(|row| row.times.frame_ns).collect(),
            )
            .bool(
                "posted",
                r.iter().map(|row| row.times.posted_ns.is_some()).collect(),
            )
            .str(
                "flag",
                r.iter()
                    .map(|row| row.coeffs.as_ref().err().cloned().unwrap_or_default())
                    .collect(),
            )
            .f64(
                "sigma_wfs",
                r.iter()
                    .map(|row| row.coeffs.as_ref().map_or(f64::NAN, |c| sigma_wfs(c)))
                    .collect(),
            );
        for (k, name) in self.modes.iter().enumerate() {
            t = t.f64(name, coeff(k));
        }
        let path = self.dir.join(format!("part-{:05}.parquet", self.parts));
        write_parquet(&mut t.frame(), &path)?;
        self.parts += 1;
        Ok(())
    }
}
