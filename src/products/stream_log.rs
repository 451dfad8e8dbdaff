//! What `cmws stream` measured, and its writer: `frames/part-NNNNN.parquet`, one row per frame
//! (the first, set up on, included), written [`BATCH`] frames at a time as the run goes:
//! `cnt0`, the frame's `writetime` and the coefficients' in ns on the streams' clock and their
//! difference in us, `posted` (false for a flagged frame, whose coefficients are not sent),
//! `kept` (taken from the source's circular buffer because the reader was behind), `flag`,
//! and the coefficients; `latency.png` (the latency's histogram, log-log, with the median and
//! 99th percentile marked); `stream.json` (counts, the latency's median, 99th percentile and
//! largest, and the first frame's latency, which includes the set-up). The run keeps only
//! counts and a fixed histogram of the latency ([`LatencyHistogram`]): its memory does not
//! grow with the frames.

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

/// The latency of posted frames as counts in bins 1/[`LatencyHistogram::PER_DECADE`] of a
/// decade wide from 0.1 us to 100 s (below and above, in the end bins), and the largest
/// exactly: fixed memory however long the run, quantiles to the bins' 0.6 %.
#[derive(Debug, Clone, PartialEq)]
pub struct LatencyHistogram {
    counts: Vec<u64>,
    n: u64,
    max_us: f64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self {
            counts: vec![0; (Self::DECADES * Self::PER_DECADE) as usize],
            n: 0,
            max_us: f64::NAN,
        }
    }
}

impl LatencyHistogram {
    /// Bins per decade.
    pub const PER_DECADE: f64 = 200.0;
    /// log10 of the lowest bin's lower edge (us).
    const LOW: f64 = -1.0;
    /// Decades covered.
    const DECADES: f64 = 9.0;

    fn bin(us: f64) -> usize {
        let k = ((us.max(1e-12).log10() - Self::LOW) * Self::PER_DECADE).floor();
        k.clamp(0.0, Self::DECADES * Self::PER_DECADE - 1.0) as usize
    }

    /// The lower edge of bin `k` (log10 us).
    fn edge(k: usize) -> f64 {
        Self::LOW + k as f64 / Self::PER_DECADE
    }

    pub fn add(&mut self, us: f64) {
        if !us.is_finite() {
            return;
        }
        self.counts[Self::bin(us)] += 1;
        self.n += 1;
        if self.max_us.is_nan() || us > self.max_us {
            self.max_us = us;
        }
    }

    pub fn len(&self) -> u64 {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The `p` quantile (nearest rank) in us: the geometric centre of its bin, the largest
    /// latency exactly for the last rank; `None` without latencies.
    pub fn quantile(&self, p: f64) -> Option<f64> {
        if self.n == 0 {
            return None;
        }
        let rank = ((p * self.n as f64).ceil() as u64).clamp(1, self.n);
        if rank == self.n {
            return Some(self.max_us);
        }
        let mut seen = 0;
        for (k, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                let centre = 10f64.powf(Self::edge(k) + 0.5 / Self::PER_DECADE);
                return Some(centre.min(self.max_us));
            }
        }
        Some(self.max_us)
    }
}

/// A stream's run: counts and the latency's histogram, not the frames (those are in the
/// parts as they go).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StreamLog {
    /// The first frame, reduced once the set-up was done.
    pub first: Option<FrameTimes>,
    /// Frames posted during the set-up, not read.
    pub passed_over: u64,
    /// Frames reduced after the first.
    pub frames: u64,
    /// Of those, flagged (their coefficients not posted).
    pub flagged: u64,
    /// Of those, taken from the source's circular buffer.
    pub kept: u64,
    /// Their latency.
    pub latency: LatencyHistogram,
    pub missed: u64,
    /// Times the source stream was re-created (its producer restarted) and followed.
    pub restarts: u64,
    /// Set when the run ended because no frame came for this long (s), and why.
    pub silent_s: Option<f64>,
    pub silent_because: Option<String>,
}

impl StreamLog {
    /// Counts a frame reduced after the first.
    pub fn record(&mut self, t: &FrameTimes) {
        self.frames += 1;
        self.kept += u64::from(t.kept);
        match t.latency_us() {
            Some(us) => self.latency.add(us),
            None => self.flagged += 1,
        }
    }

    /// The `p` quantile of the posted frames' latency (us; see [`LatencyHistogram`]).
    pub fn latency_quantile_us(&self, p: f64) -> Option<f64> {
        self.latency.quantile(p)
    }
}

/// Writes `latency.png` and `stream.json` into `stage`.
pub fn write(
    log: &StreamLog,
    design: &str,
    (from, to): (&str, &str),
    stage: &StagedDir,
) -> Result<(), IoError> {
    latency_picture(log, design, &stage.path("latency.png"))?;
    let summary = StreamJson {
        cmws_version: crate::VERSION.into(),
        design: design.into(),
        from: from.into(),
        to: to.into(),
        frames: log.frames,
        missed: log.missed,
        passed_over: log.passed_over,
        kept: log.kept,
        first_latency_ms: log.first.and_then(|r| r.latency_us()).map(|us| us * 1e-3),
        flagged: log.flagged,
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
    let h = &log.latency;
    let (Some(lo), Some(hi)) = (h.quantile(0.0), h.quantile(1.0)) else {
        return Ok(());
    };
    let (x0, x1) = (lo.max(1.0).log10().floor(), hi.max(10.0).log10().ceil());
    let bins = ((x1 - x0) * BINS_PER_DECADE).round() as usize;
    let mut counts = vec![0u64; bins];
    // the histogram's fine bins gathered into the picture's, by their centres
    for (k, &c) in h.counts.iter().enumerate().filter(|(_, &c)| c > 0) {
        let centre = LatencyHistogram::edge(k) + 0.5 / LatencyHistogram::PER_DECADE;
        let at = ((centre.max(0.0) - x0) * BINS_PER_DECADE).max(0.0) as usize;
        counts[at.min(bins - 1)] += c;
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
                log.frames, log.missed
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
/// `cnt0`, `frame_writetime_ns`, `posted_writetime_ns` (-1 when not posted), `latency_us`,
/// `posted`, `kept`, `flag` (why a frame was not used, else empty), `sigma_wfs` and
/// `a_<mode>` (rad RMS, NaN for a flagged frame).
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
            .i64(
                "posted_writetime_ns",
                r.iter()
                    .map(|row| row.times.posted_ns.unwrap_or(-1))
                    .collect(),
            )
            .f64(
                "latency_us",
                r.iter()
                    .map(|row| row.times.latency_us().unwrap_or(f64::NAN))
                    .collect(),
            )
            .bool(
                "posted",
                r.iter().map(|row| row.times.posted_ns.is_some()).collect(),
            )
            .bool("kept", r.iter().map(|row| row.times.kept).collect())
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_histograms_quantiles_are_the_sorted_latencies_to_its_bins_width() {
        let mut h = LatencyHistogram::default();
        // a run's shape: most frames near 30 us, a tail to 5 ms, a few far out
        let mut x = 12345u64;
        let mut all: Vec<f64> = (0..100_000)
            .map(|k| {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let u = (x >> 11) as f64 / (1u64 << 53) as f64;
                let us = if k % 1000 == 0 {
                    5e4 * (1.0 + u)
                } else {
                    30.0 * (1.0 + 20.0 * u.powi(6))
                };
                h.add(us);
                us
            })
            .collect();
        all.sort_by(f64::total_cmp);
        for p in [0.0, 0.1, 0.5, 0.9, 0.99, 0.999] {
            let rank = ((p * all.len() as f64).ceil() as usize).clamp(1, all.len());
            let exact = all[rank - 1];
            let got = h.quantile(p).unwrap();
            // a bin is 10^(1/200) = 1.16 % wide and the quantile its centre: 0.6 % either way
            assert!((got / exact - 1.0).abs() < 0.006, "p {p}: {got} vs {exact}");
        }
        assert_eq!(h.quantile(1.0), all.last().copied());
        assert_eq!(h.len(), 100_000);
        // a fixed size, however many frames
        assert_eq!(h.counts.len(), 1800);
        assert_eq!(LatencyHistogram::default().quantile(0.5), None);
    }
}
