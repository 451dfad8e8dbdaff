//! Streams on a bench, against the reference ImageStreamIO library (`shm_interop`'s peer):
//! readers holding every semaphore, a producer's frames of the wrong size, a dead
//! producer's stream, a producer that restarts.

use super::shm_interop::{opened, peer_cmd, producer, shm_dir};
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

/// Runs `cmws stream` from `shm:from` (with `extra` options) and checks that it ends with
/// exit `code`, its message holding every one of `said`, and leaves no product.
fn refused(from: &str, extra: &[&str], code: i32, said: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let run = stream_from(from, "5", &out, extra);
    let err = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(code), "{err}");
    assert!(said.iter().all(|s| err.contains(s)), "{said:?} in {err}");
    assert!(!out.exists(), "no half-written product");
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
    // before the fix: a wait on semaphore -1, a segmentation fault (exit 139 in a shell)
    refused(&name, &[], 2, &[&name, "`sem`", "2 readers"]);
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
    refused(&name, &[], 2, &["frame_px", "[256, 256]", "128 x 128"]);
    s.destroy().unwrap();
    // a vector is not a camera: named as such, not blamed on detrend.border_px
    let mut s = Stream::create(&name, (65536, 1), DataType::F32, 4, 0, 0).unwrap();
    s.write(&vec![0u8; 65536 * 4], &[], None).unwrap();
    refused(&name, &[], 2, &["`naxis`", "a vector of 65536 elements"]);
    s.destroy().unwrap();
}

/// The `cnt0` of the frames a stream run reduced after the first (its set-up frame), in the
/// order it read them (its `frames/` parts' rows; a restarted producer counts from 1 again).
fn counters(out: &Path) -> Vec<i64> {
    let mut cnt0: Vec<i64> = crate::stream_files::parts(out)
        .iter()
        .flat_map(|p| crate::i64_column(p, "cnt0"))
        .collect();
    cnt0.remove(0);
    cnt0
}

/// Waits until stream `name` has posted `frames` frames.
fn posted(name: &str, frames: u64) {
    let s = opened(name);
    let start = std::time::Instant::now();
    while s.cnt0() < frames {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "{name}: no frames"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// `cmws stream` of the lab pipeline started in the background.
fn stream_started(from: &str, frames: &str, out: &Path) -> Child {
    std::process::Command::new(assert_cmd::cargo::cargo_bin("cmws"))
        .env("MILK_SHM_DIR", shm_dir())
        .args(["--no-progress", "stream"])
        .arg(Path::new(ROOT).join("pipelines/stream-lab.toml"))
        .args(["--from", &format!("shm:{from}"), "--to"])
        .arg(format!("mcap:{}", out.with_extension("mcap").display()))
        .args(["--frames", frames, "--timeout", "30", "--out"])
        .arg(out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn a_dead_producers_stream_is_not_read_and_a_silent_one_ends_the_run_with_exit_3() {
    shm_dir();
    let name = format!("bench-dead-{}", std::process::id());
    let mut old = producer(&name, "100", "30", Stdio::null());
    posted(&name, 150);
    old.kill().unwrap();
    old.wait().unwrap();
    // the killed producer's file stays, its last frame 150 posts in
    // before: its stale frame reduced and posted, then a wait for ever
    let said = [name.as_str(), "has ended", "no frame for 1 s"];
    refused(&name, &["--timeout", "1"], 3, &said);
    // started while the stream is dead, the run takes the new producer's frames alone
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("fresh");
    let waiting = stream_started(&name, "20", &out);
    std::thread::sleep(Duration::from_millis(500));
    let mut new = producer(&name, "100", "30", Stdio::null());
    let run = waiting.wait_with_output().unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let cnt0 = counters(&out);
    assert_eq!(cnt0.len(), 20);
    // the old stream's frames were 150 and up; the new producer's count from 1
    assert!(cnt0.iter().all(|&c| c < 150), "{cnt0:?}");
    assert!(cnt0.windows(2).all(|w| w[1] == w[0] + 1), "{cnt0:?}");
    new.kill().ok();
    new.wait().unwrap();
    std::fs::remove_file(Stream::path_of(&name).unwrap()).ok();
}

#[test]
fn a_restarted_producers_new_stream_is_followed_from_its_first_frame() {
    shm_dir();
    let name = format!("bench-restart-{}", std::process::id());
    let mut first = producer(&name, "50", "60", Stdio::null());
    posted(&name, 1);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let run = stream_started(&name, "150", &out);
    // the first producer runs 2 s at 50 Hz (100 frames at most), then dies; a new one
    // re-creates the stream (a new file of the same name) and plays on
    std::thread::sleep(Duration::from_secs(2));
    first.kill().unwrap();
    first.wait().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let mut second = producer(&name, "50", "60", Stdio::null());
    let run = run.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&run.stderr);
    // before: the old mapping followed, nothing more read, a wait for ever
    assert!(run.status.success(), "{err}");
    assert!(
        err.contains("has ended") && err.contains("re-created by pid"),
        "{err}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stream.json")).unwrap()).unwrap();
    assert_eq!(summary["restarts"], 1, "{summary}");
    let cnt0 = counters(&out);
    assert_eq!(cnt0.len(), 150);
    // where the new stream's counter starts again (at the table's start if the set-up
    // outlasted the first producer)
    let new = cnt0
        .windows(2)
        .position(|w| w[1] < w[0])
        .map_or(0, |d| d + 1);
    // every frame of the new stream, from its first: none passed over
    assert_eq!(cnt0[new], 1, "{cnt0:?}");
    assert!(cnt0[new..].windows(2).all(|w| w[1] == w[0] + 1), "{cnt0:?}");
    second.kill().ok();
    second.wait().unwrap();
    std::fs::remove_file(Stream::path_of(&name).unwrap()).ok();
}

#[test]
fn a_stream_laid_out_by_another_build_is_refused_naming_both_sizes() {
    shm_dir();
    let name = format!("bench-layout-{}", std::process::id());
    let mut s = Stream::create(&name, (256, 256), DataType::U16, 4, 0, 0).unwrap();
    s.write(&vec![0u8; 256 * 256 * 2], &[], None).unwrap();
    let file = Stream::path_of(&name).unwrap();
    let size = std::fs::metadata(&file).unwrap().len();
    // a build whose structures carry 64 more bytes (DAO_COMPAT, write history) under the
    // same version string: before, the library's "Error in the file", no numbers
    std::fs::OpenOptions::new()
        .write(true)
        .open(&file)
        .unwrap()
        .set_len(size + 64)
        .unwrap();
    let (found, expected) = (format!("{} bytes", size + 64), format!("{size} bytes"));
    refused(&name, &[], 2, &["file size", &found, &expected]);
    s.destroy().unwrap();
}

#[test]
fn frames_the_reference_library_kept_in_its_circular_buffer_are_read_in_order() {
    use cmws::io::shm::follow::{Follower, Start};
    shm_dir();
    let name = format!("bench-kept-{}", std::process::id());
    // 40 frames into a 64-frame buffer by ImageStreamIO_UpdateIm, which leaves the slots'
    // metadata unset: before, none was taken from the buffer, 39 of 40 missed
    let status = peer_cmd()
        .args(["write-kept", &name, "40", "1", "64"])
        .status()
        .unwrap();
    assert!(status.success());
    let stop = std::sync::atomic::AtomicBool::new(false);
    let mut from_first = Follower::new(Stream::open(&name).unwrap(), Start::First);
    let mut frame = vec![0u8; 32 * 16 * 2];
    for i in 0..40u64 {
        let read = from_first.next(&mut frame, &stop, None).unwrap().unwrap();
        assert_eq!((read.frame.cnt0, read.kept), (i + 1, i < 39));
        for (k, px) in frame.chunks_exact(2).enumerate() {
            let v = u64::from(u16::from_ne_bytes([px[0], px[1]]));
            assert_eq!(v, (i * 7 + k as u64) % 65536, "frame {i} pixel {k}");
        }
    }
    assert_eq!(from_first.missed, 0);
    drop(from_first);
    std::fs::remove_file(Stream::path_of(&name).unwrap()).ok();
}
