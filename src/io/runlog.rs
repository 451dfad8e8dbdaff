//! The processing log every folder product carries (`log.json`, written as the product is
//! committed, like `manifest.json` its own without being listed in it): when and where it was
//! made, by which command line and cmws version, how long it took, on how many threads, and
//! the warnings the command said on the way (the command line's logger hands them over with
//! [`record_warning`]).

use super::IoError;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Mutex;

/// The product file the log is written to.
pub const FILE: &str = "log.json";

static WARNINGS: Mutex<Vec<String>> = Mutex::new(Vec::new());

/// Keeps a warning the command said, for the logs of the products it writes next.
pub fn record_warning(message: String) {
    WARNINGS
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .push(message);
}

/// The warnings said so far, in order.
pub fn warnings() -> Vec<String> {
    WARNINGS.lock().unwrap_or_else(|p| p.into_inner()).clone()
}

/// `log.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ProcessingLog {
    /// The product's kind (`reduction`, `design-build`, ...).
    pub product: String,
    pub cmws_version: String,
    /// The command line, as given.
    pub command: Vec<String>,
    pub host: String,
    /// UTC, `YYYY-MM-DDThh:mm:ss.fffZ`: when the product was begun and when the log written.
    pub started_utc: String,
    pub finished_utc: String,
    /// Seconds from the first to the second.
    pub run_s: f64,
    /// The worker threads the command ran on.
    pub threads: usize,
    /// The warnings the command said before the log was written.
    pub warnings: Vec<String>,
}

/// Whether the file at `path` is a processing log (and not a user's file of that name).
pub fn is_log(path: &Path) -> bool {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str::<ProcessingLog>(&t).ok())
        .is_some()
}

/// The machine's name (empty where the system does not say).
fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

fn utc(t: jiff::Timestamp) -> String {
    t.round(jiff::Unit::Millisecond)
        .unwrap_or(t)
        .strftime("%Y-%m-%dT%H:%M:%S%.3fZ")
        .to_string()
}

/// Writes the log of a `product` begun at `started` to `path`.
pub fn write(path: &Path, product: &str, started: jiff::Timestamp) -> Result<(), IoError> {
    let now = jiff::Timestamp::now();
    let log = ProcessingLog {
        product: product.into(),
        cmws_version: crate::VERSION.into(),
        command: std::env::args().collect(),
        host: host(),
        started_utc: utc(started),
        finished_utc: utc(now),
        run_s: now.duration_since(started).as_secs_f64(),
        threads: rayon::current_num_threads(),
        warnings: warnings(),
    };
    let text = serde_json::to_string_pretty(&log).expect("JSON values serialise");
    super::atomic::write_file(path, text.as_bytes())
}
