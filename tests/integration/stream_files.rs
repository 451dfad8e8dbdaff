//! `cmws stream` from file sources into an MCAP log: a directory FITS files arrive in, and an
//! MCAP frame stream followed while it is still being written; the per-frame parts, the log
//! and the latency picture; refused sources and sinks.

use crate::cmws;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn stream(from: &str, log: &Path, out: &Path) -> Command {
    stream_with(
        &Path::new(ROOT).join("pipelines/stream-lab.toml"),
        from,
        log,
        out,
    )
}

fn stream_with(pipeline: &Path, from: &str, log: &Path, out: &Path) -> Command {
    let mut c = Command::new(assert_cmd::cargo::cargo_bin("cmws"));
    c.arg("--no-progress")
        .arg("stream")
        .arg(pipeline)
        .args(["--from", from, "--to"])
        .arg(format!("mcap:{}", log.display()))
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null());
    c
}

/// `(cnt0, sigma_wfs)` of every frame in a run's `frames/` parts.
fn sigmas(out: &Path) -> Vec<(i64, f64)> {
    let mut rows = Vec::new();
    for part in parts(out) {
        let df = cmws::io::table::read_parquet(&part).unwrap();
        let cnt0 = df.column("cnt0").unwrap().i64().unwrap().clone();
        let sigma = df.column("sigma_wfs").unwrap().f64().unwrap().clone();
        rows.extend((0..df.height()).map(|i| (cnt0.get(i).unwrap(), sigma.get(i).unwrap())));
    }
    rows
}

/// Every frame's coefficients (`a_<j>` columns in order) in a run's `frames/` parts, in
/// `cnt0` order, or in a reduction's `frames.parquet` in archive order.
pub fn coefficients(tables: &[PathBuf]) -> Vec<Vec<f64>> {
    numbered(tables).into_iter().map(|r| r.1).collect()
}

/// [`coefficients`] with each frame's `cnt0` (its row in archive order for a reduction).
pub fn numbered(tables: &[PathBuf]) -> Vec<(i64, Vec<f64>)> {
    let mut rows: Vec<(i64, Vec<f64>)> = Vec::new();
    for t in tables {
        let df = cmws::io::table::read_parquet(t).unwrap();
        let names: Vec<String> = df
            .get_column_names()
            .iter()
            .map(|c| c.to_string())
            .filter(|c| c.starts_with("a_"))
            .collect();
        let order: Vec<i64> = match df.column("cnt0") {
            Ok(c) => {
                let c = c.i64().unwrap();
                (0..c.len()).map(|i| c.get(i).unwrap()).collect()
            }
            Err(_) => (0..df.height() as i64)
                .map(|i| i + rows.len() as i64)
                .collect(),
        };
        let cols: Vec<Vec<f64>> = names.iter().map(|n| crate::f64_column(t, n)).collect();
        for (i, k) in order.into_iter().enumerate() {
            rows.push((k, cols.iter().map(|c| c[i]).collect()));
        }
    }
    rows.sort_by_key(|r| r.0);
    rows
}

/// The lab stream's pipeline, written into `dir`, with the star's pixel given (the
/// simulator's, 128, 128), so that the stream (which otherwise places it on its first frame)
/// and `cmws reduce` (on the co-add of the first frames) read through the same geometry.
pub fn lab_pipeline_at_the_star(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(Path::new(ROOT).join("pipelines/stream-lab.toml"))
        .unwrap()
        .replace("\"../data/", &format!("\"{ROOT}/data/"))
        .replace(
            "frame_px = [256, 256] }",
            "frame_px = [256, 256], offset_px = [128.0, 128.0] }",
        );
    assert!(text.contains("offset_px"));
    let pipeline = dir.join("stream-lab.toml");
    std::fs::write(&pipeline, text).unwrap();
    pipeline
}

/// `cmws reduce` of `input` through the pipeline file `pipeline` into `out`.
pub fn reduced(pipeline: &Path, input: &Path, out: &Path) {
    cmws()
        .arg("reduce")
        .arg(pipeline)
        .arg("--input")
        .arg(input)
        .arg("--out")
        .arg(out)
        .assert()
        .success();
}

/// The parts of a stream run's `frames/`, in order.
pub fn parts(out: &Path) -> Vec<PathBuf> {
    let mut parts: Vec<PathBuf> = std::fs::read_dir(out.join("frames"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    parts.sort();
    parts
}

/// `(file, frame)` of each frame of a simulated archive's MCAP, in its order.
fn mcap_frames(archive: &Path) -> Vec<(String, i64)> {
    let bytes = std::fs::read(archive).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/camera/meta")
        .map(|m| {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            (
                v["file"].as_str().unwrap().to_string(),
                v["frame"].as_i64().unwrap(),
            )
        })
        .collect()
}

/// Coefficients equal to float rounding (the stream and the archive read the same u16
/// pixels through the same stages; the summation order of u16 and f32 pixels differs by
/// 1e-9 rad at most).
pub fn assert_same(what: &str, a: &[Vec<f64>], b: &[Vec<f64>]) {
    assert_eq!(a.len(), b.len(), "{what}: frames");
    for (k, (x, y)) in a.iter().zip(b).enumerate() {
        assert_eq!(x.len(), y.len(), "{what}: modes");
        for (u, v) in x.iter().zip(y) {
            assert!((u - v).abs() < 1e-9, "{what}, frame {k}: {x:?} vs {y:?}");
        }
    }
}

/// `(cnt0, sigma_wfs)` of every `/cmws/modes` message of a log.
fn logged(log: &Path) -> Vec<(i64, f64)> {
    let bytes = std::fs::read(log).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            assert_eq!(m.channel.topic, "/cmws/modes");
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            (
                v["cnt0"].as_i64().unwrap(),
                v["sigma_wfs"].as_f64().unwrap(),
            )
        })
        .collect()
}

#[test]
fn frames_arriving_as_files_or_in_a_growing_mcap_are_reduced_and_logged() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("arch");
    cmws()
        .arg("simulate")
        .arg(Path::new(ROOT).join("data/scenarios/lab-calibration.toml"))
        .args(["--frames", "2", "--format", "both", "--out"])
        .arg(&arch)
        .assert()
        .success();
    let mut cubes: Vec<PathBuf> = std::fs::read_dir(&arch)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "fits"))
        .collect();
    cubes.sort();
    let frames = 2 * cubes.len();

    let pipeline = lab_pipeline_at_the_star(dir.path());

    // FITS files arrive one by one, each written under a dot name and then renamed
    let incoming = dir.path().join("incoming");
    std::fs::create_dir(&incoming).unwrap();
    let (log, out) = (dir.path().join("dir.mcap"), dir.path().join("from-dir"));
    let mut run = stream_with(
        &pipeline,
        &format!("dir:{}", incoming.display()),
        &log,
        &out,
    )
    .args(["--frames", &(frames - 1).to_string()])
    .spawn()
    .unwrap();
    for cube in &cubes {
        let name = cube.file_name().unwrap().to_string_lossy();
        let hidden = incoming.join(format!(".{name}"));
        std::fs::copy(cube, &hidden).unwrap();
        std::fs::rename(&hidden, incoming.join(&*name)).unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(run.wait().unwrap().success());
    let from_dir = sigmas(&out);
    assert_eq!(from_dir.len(), frames, "the first frame and the rest");
    assert!(from_dir.iter().all(|(_, s)| s.is_finite() && *s > 0.0));
    assert_eq!(logged(&log), from_dir, "the log holds what the parts hold");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stream.json")).unwrap()).unwrap();
    assert_eq!(summary["frames"], frames as u64 - 1);
    assert_eq!(summary["flagged"], 0);
    assert!(std::fs::metadata(out.join("latency.png")).unwrap().len() > 1000);

    // the same frames from the simulator's MCAP stream, half of it there when the run starts
    let whole = std::fs::read(arch.join("archive.mcap")).unwrap();
    let growing = dir.path().join("growing.mcap");
    std::fs::write(&growing, &whole[..whole.len() / 2]).unwrap();
    let (log2, out2) = (dir.path().join("mcap.mcap"), dir.path().join("from-mcap"));
    let mut run = stream_with(
        &pipeline,
        &format!("mcap:{}", growing.display()),
        &log2,
        &out2,
    )
    .spawn()
    .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    assert!(run.try_wait().unwrap().is_none(), "follows the file");
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(&growing)
        .unwrap();
    f.write_all(&whole[whole.len() / 2..]).unwrap();
    drop(f);
    assert!(run.wait().unwrap().success(), "ends at the MCAP footer");
    let from_mcap = sigmas(&out2);
    assert_eq!(from_mcap.len(), frames);
    assert_eq!(logged(&log2), from_mcap);
    // a frame from a file is stamped when it is read (the recording's log times are not this
    // machine's clock): its latency is the reduction's, well under a second per frame even in
    // the test profile (before, it read 1.8e15 us, the recording's times against the clock)
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out2.join("stream.json")).unwrap()).unwrap();
    let p50 = summary["latency_p50_us"].as_f64().unwrap();
    assert!(p50 > 0.0 && p50 < 1e6, "latency p50 {p50} us");
    // every coefficient of every frame as `cmws reduce` reads it from the archive, with the
    // same pipeline: the directory's frames in the archive's order, the MCAP's matched by the
    // file and frame its metadata names
    let reduction = dir.path().join("reduced");
    reduced(&pipeline, &arch, &reduction);
    let table = reduction.join("frames.parquet");
    let by_archive = coefficients(std::slice::from_ref(&table));
    assert!(
        by_archive.iter().flatten().any(|a| a.abs() > 0.05),
        "the lab's SLM settings are read as aberrations, not zeros"
    );
    assert_same(
        "from the directory",
        &coefficients(&parts(&out)),
        &by_archive,
    );
    let files = {
        let df = cmws::io::table::read_parquet(&table).unwrap();
        let f = df.column("file").unwrap().str().unwrap().clone();
        let k = df.column("frame").unwrap().i64().unwrap().clone();
        (0..df.height())
            .map(|i| (f.get(i).unwrap().to_string(), k.get(i).unwrap()))
            .collect::<Vec<_>>()
    };
    let in_mcap_order: Vec<Vec<f64>> = mcap_frames(&arch.join("archive.mcap"))
        .iter()
        .map(|f| by_archive[files.iter().position(|g| g == f).unwrap()].clone())
        .collect();
    assert_same(
        "from the MCAP",
        &coefficients(&parts(&out2)),
        &in_mcap_order,
    );

    // refused: an existing log file, a missing directory; nothing written either way
    for (from, log, why) in [
        (format!("dir:{}", incoming.display()), &log, "exists"),
        (
            "dir:/nonexistent/in".to_string(),
            &dir.path().join("new.mcap"),
            "/nonexistent/in",
        ),
    ] {
        let refused = dir.path().join("refused");
        let o = stream(&from, log, &refused)
            .stderr(Stdio::piped())
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{said}");
        assert!(said.contains(why), "{said}");
        assert!(!refused.exists());
    }
}

#[test]
fn a_flagged_file_is_said_and_a_silent_directory_ends_the_run_with_exit_3_and_its_frames() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("arch");
    cmws()
        .arg("simulate")
        .arg(Path::new(ROOT).join("data/scenarios/lab-calibration.toml"))
        .args(["--frames", "2", "--out"])
        .arg(&arch)
        .assert()
        .success();
    let cube = std::fs::read_dir(&arch)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "fits"))
        .unwrap();
    let incoming = dir.path().join("incoming");
    std::fs::create_dir(&incoming).unwrap();
    std::fs::copy(&cube, incoming.join("a.fits")).unwrap();
    // not FITS: flagged after a second of trying, and said
    std::fs::write(incoming.join("b.fits"), b"not a FITS file").unwrap();
    let (log, out) = (dir.path().join("modes.mcap"), dir.path().join("out"));
    let run = stream(&format!("dir:{}", incoming.display()), &log, &out)
        .args(["--timeout", "2"])
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&run.stderr);
    // nothing more arrives: the run ends after 2 s, its frames written
    assert_eq!(run.status.code(), Some(3), "{said}");
    assert!(said.contains("no frame for 2 s"), "{said}");
    assert!(
        said.contains("frame 3 flagged") && said.contains("b.fits"),
        "{said}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stream.json")).unwrap()).unwrap();
    assert_eq!(
        (
            &summary["frames"],
            &summary["flagged"],
            &summary["silent_s"]
        ),
        (&2.into(), &1.into(), &2.0.into()),
        "{summary}"
    );
    assert_eq!(
        sigmas(&out).len(),
        3,
        "the first frame, the second, the flagged file"
    );
}
