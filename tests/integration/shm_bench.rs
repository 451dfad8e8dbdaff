//! Streams on a bench, against the reference ImageStreamIO library (`shm_interop`'s peer):
//! readers holding every semaphore, a producer's frames of the wrong size, a dead
//! producer's stream, a producer that restarts.

use super::shm_interop::{peer_cmd, shm_dir};
use cmws::io::shm::{DataType, Stream};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::Duration;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// `cmws stream` of the lab pipeline from `shm:from`, `frames` frames, into `out` (its
/// coefficients logged beside it), ended after 60 s at most.
fn stream_from(from: &str, frames: &str, out: &Path, extra: &[&str]) -> std::process::Output {
    let log = out.with_extension("mcap");
    crate::cmws()
        .env("MILK_SHM_DIR", shm_dir())
        .arg("stream")
        .arg(Path::new(ROOT).join("pipelines/stream-lab.toml"))
        .args(["--from", &format!("shm:{from}"), "--to"])
        .arg(format!("mcap:{}", log.display()))
        .args(["--frames", frames])
        .args(extra)
        .arg("--out")
        .arg(out)
        .timeout(Duration::from_secs(60))
        .output()
        .unwrap()
}

/// A reference reader holding one of `name`'s semaphores (for 30 s), and its index.
fn holder(name: &str) -> (Child, i32) {
    let mut child = peer_cmd()
        .args(["hold", name, "30"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let index = line
        .trim()
        .strip_prefix("held ")
        .unwrap_or_else(|| panic!("{line:?}"))
        .parse()
        .unwrap();
    (child, index)
}

#[test]
fn a_stream_whose_semaphores_all_have_readers_is_refused_naming_them() {
    shm_dir();
    let name = format!("bench-held-{}", std::process::id());
    let s = Stream::create(&name, (256, 256), DataType::U16, 2, 0, 0).unwrap();
    let mut held: Vec<(Child, i32)> = (0..2).map(|_| holder(&name)).collect();
    let mut indices: Vec<i32> = held.iter().map(|h| h.1).collect();
    indices.sort();
    assert_eq!(indices, [0, 1], "the two readers hold both semaphores");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let run = stream_from(&name, "1", &out, &[]);
    let err = String::from_utf8_lossy(&run.stderr);
    // before the fix: a wait on semaphore -1, a segmentation fault (exit 139 in a shell)
    assert_eq!(run.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&name) && err.contains("`sem`") && err.contains("2 readers"),
        "{err}"
    );
    assert!(!out.exists(), "no half-written product");
    for (child, _) in &mut held {
        child.kill().ok();
        child.wait().unwrap();
    }
    s.destroy().unwrap();
}

#[test]
fn a_stream_of_another_image_size_than_the_pipelines_geometry_is_refused() {
    shm_dir();
    let name = format!("bench-size-{}", std::process::id());
    // a 128 x 128 float32 camera for the lab pipeline's 256 x 256 frames: before the check,
    // reduced with exit 0, the copies' apertures placed on the wrong pixels
    let mut s = Stream::create(&name, (128, 128), DataType::F32, 4, 0, 0).unwrap();
    s.write(&vec![0u8; 128 * 128 * 4], &[], None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let run = stream_from(&name, "1", &out, &[]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{err}");
    assert!(
        err.contains("frame_px") && err.contains("[256, 256]") && err.contains("128 x 128"),
        "{err}"
    );
    assert!(!out.exists(), "no half-written product");
    s.destroy().unwrap();
}
