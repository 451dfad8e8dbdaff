//! Resource limits checked before anything is allocated or written: the largest frame cmws
//! reads, the memory a run may take (half of what the machine has available now), and the
//! free disk space an archive needs. A request over a limit is bad input (exit 2) naming the
//! limit, instead of an allocation that aborts the process.

use super::IoError;
use std::path::Path;

/// The largest frame read, in pixels (an 8192 x 8192 detector; 512 MiB as float64).
pub const MAX_FRAME_PIXELS: u64 = 1 << 26;

/// Memory available now (bytes), from `/proc/meminfo`'s `MemAvailable`; `None` where the
/// system does not say.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Free space (bytes) on the file system that holds `path` (or its nearest existing parent).
pub fn free_disk(path: &Path) -> Option<u64> {
    let mut dir = if path.as_os_str().is_empty() {
        Path::new(".")
    } else {
        path
    };
    while !dir.exists() {
        dir = dir.parent().filter(|p| !p.as_os_str().is_empty())?;
    }
    let c = std::ffi::CString::new(std::os::unix::ffi::OsStrExt::as_bytes(dir.as_os_str())).ok()?;
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a NUL-terminated path and `s` a statvfs the call fills in
    let rc = unsafe { libc::statvfs(c.as_ptr(), &mut s) };
    (rc == 0).then(|| s.f_bavail as u64 * s.f_frsize as u64)
}

/// Refuses `needed` bytes of `what` beyond `limit` (`None`: no limit known).
pub fn within(
    what: &str,
    needed: u64,
    limit: Option<u64>,
    limit_name: &str,
) -> Result<(), IoError> {
    match limit {
        Some(l) if needed > l => Err(IoError::TooLarge {
            what: what.into(),
            needed,
            limit: l,
            limit_name: limit_name.into(),
        }),
        _ => Ok(()),
    }
}

/// Refuses more than half of the memory available now.
pub fn within_memory(what: &str, needed: u64) -> Result<(), IoError> {
    within(
        what,
        needed,
        available_memory().map(|m| m / 2),
        "half the memory available",
    )
}

/// `n` bytes for messages, in GB or MB.
pub fn human(n: u64) -> String {
    if n >= 1 << 30 {
        format!("{:.1} GB", n as f64 / (1u64 << 30) as f64)
    } else {
        format!("{:.1} MB", n as f64 / (1u64 << 20) as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_are_read_from_the_machine_and_refusals_name_them() {
        assert!(available_memory().is_some_and(|m| m > 1 << 20));
        assert!(free_disk(&std::env::temp_dir().join("not/yet/made")).is_some_and(|d| d > 0));
        let e = within("a cube", 10 << 30, Some(1 << 30), "free disk").unwrap_err();
        assert!(e.is_bad_input());
        let m = e.to_string();
        assert!(
            m.contains("a cube") && m.contains("10.0 GB") && m.contains("free disk"),
            "{m}"
        );
        assert!(within("a cube", 1, None, "free disk").is_ok());
    }
}
