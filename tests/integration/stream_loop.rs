//! The loop through the streams: `cmws simulate --dm` (the bench), `cmws stream` (the
//! sensor) and `cmws dm` (the mirror) as three processes, against `cmws closed-loop`'s loop
//! from the same 0.5 rad per mode at the same gain.

use crate::shm_interop::{opened, shm_dir};
use std::path::Path;
use std::process::{Command, Stdio};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn cmws() -> Command {
    let mut c = Command::new(assert_cmd::cargo::cargo_bin("cmws"));
    c.env("MILK_SHM_DIR", shm_dir()).arg("--no-progress");
    c
}

/// `iteration,residual_rms,...` of a `loop.csv`.
fn residuals(loop_csv: &Path) -> Vec<f64> {
    std::fs::read_to_string(loop_csv)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect()
}

fn converged_at(loop_json: &Path) -> Option<u64> {
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(loop_json).unwrap()).unwrap();
    j["converged_at"].as_u64()
}

/// The bench, the sensor and the mirror of one loop through the streams, as three processes:
/// `simulate SCENARIO --dm` for `iterations` corrections at `delay`, `stream PIPELINE`, `dm
/// --gain --every`. Returns the mirror's and the bench's standard output and the bench's
/// product folder, after checking each process succeeded.
fn loop_through_streams(
    dir: &Path,
    (scenario, pipeline): (&Path, &Path),
    (iterations, delay): (usize, usize),
    (gain, every): (&str, &str),
    realtime: &[&str],
) -> (String, String, std::path::PathBuf) {
    let id = std::process::id();
    let tag = dir.file_name().unwrap().to_string_lossy().into_owned();
    let (frames, modes, dm) = (
        format!("frames-{id}-{tag}"),
        format!("modes-{id}-{tag}"),
        format!("dm-{id}-{tag}"),
    );
    let bench = dir.join("bench");
    let producer = cmws()
        .arg("simulate")
        .arg(scenario)
        .args([
            "--to",
            &format!("shm:{frames}"),
            "--dm",
            &format!("shm:{dm}"),
        ])
        .args(["--iterations", &iterations.to_string()])
        .args(["--delay", &delay.to_string(), "--out"])
        .arg(&bench)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    drop(opened(&frames));
    let mut sensor = cmws()
        .arg("stream")
        .arg(pipeline)
        .args([
            "--from",
            &format!("shm:{frames}"),
            "--to",
            &format!("shm:{modes}"),
        ])
        .args(["--frames", &iterations.to_string()])
        .args(realtime)
        .arg("--out")
        .arg(dir.join("sensor"))
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let mirror = cmws()
        .arg("dm")
        .args([
            "--from",
            &format!("shm:{modes}"),
            "--to",
            &format!("shm:{dm}"),
        ])
        .args(["--gain", gain, "--every", every])
        .args(["--commands", &(iterations + 1).to_string()])
        .args(realtime)
        .output()
        .unwrap();
    let mirror_said = String::from_utf8_lossy(&mirror.stdout).into_owned()
        + &String::from_utf8_lossy(&mirror.stderr);
    assert!(mirror.status.success(), "{mirror_said}");
    assert!(sensor.wait().unwrap().success());
    let out = producer.wait_with_output().unwrap();
    assert!(out.status.success());
    for n in [&frames, &modes, &dm] {
        std::fs::remove_file(cmws::io::shm::Stream::path_of(n).unwrap()).ok();
    }
    (
        mirror_said,
        String::from_utf8_lossy(&out.stdout).into_owned(),
        bench,
    )
}

#[test]
fn the_loop_through_the_streams_converges_in_the_iterations_of_the_closed_loop() {
    // gain 0.7: the closed loop's residual crosses the 0.01 rad threshold between
    // iterations 4 (0.016) and 5 (0.0046), far from it on both sides, so the frames' photon
    // noise (a floor near 1e-3 rad) cannot move the crossing
    let (gain, iterations) = ("0.7", "10");
    let dir = tempfile::tempdir().unwrap();
    let cpus = allowed_cpus();
    let realtime: Vec<&str> = if may_run_real_time() {
        vec![
            "-v",
            "--rt-priority",
            "10",
            "--cpus",
            &cpus,
            "--lock-memory",
        ]
    } else {
        Vec::new()
    };
    let ideal = dir.path().join("closed-loop");
    let status = cmws()
        .arg("closed-loop")
        .arg(Path::new(ROOT).join("data/designs/wht-hmws-zernike6.toml"))
        .args(["--amplitude", "0.5", "--gain", gain, "--seed", "1"])
        .args(["--iterations", iterations, "--out"])
        .arg(&ideal)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let (said, bench_said, bench) = loop_through_streams(
        &dir.path().join("streams"),
        (
            &Path::new(ROOT).join("data/scenarios/stream-loop.toml"),
            &Path::new(ROOT).join("pipelines/stream-loop.toml"),
        ),
        (10, 0),
        (gain, "1"),
        // the sensor and the mirror as milk runs them, where this user may (root: CI's
        // machine); a user who may not is refused, which the test below holds
        &realtime,
    );
    if may_run_real_time() {
        assert!(
            said.contains(&format!("real time: CPUs {cpus}, SCHED_FIFO 10 on"))
                && said.contains("memory locked"),
            "{said}"
        );
    }
    assert!(
        said.contains("11 commands") && said.contains("0 missed"),
        "{said}"
    );
    assert!(bench_said.contains("at gain 0.7"), "{bench_said}");

    let expected = residuals(&ideal.join("loop.csv"));
    let got = residuals(&bench.join("loop.csv"));
    assert_eq!(got.len(), expected.len());
    let at = converged_at(&ideal.join("loop.json")).expect("the closed loop converges");
    assert_eq!(
        converged_at(&bench.join("loop.json")),
        Some(at),
        "{got:?} vs {expected:?}"
    );
    // the residual falls as the closed loop's: within 10 % (the pipeline reads pixelated
    // detector frames, not the model's fluxes) plus the 2e-3 rad of the photon-noise floor
    for (k, (g, e)) in got.iter().zip(&expected).enumerate() {
        assert!((g - e).abs() < 0.1 * e + 2e-3, "iteration {k}: {g} vs {e}");
    }
}

#[test]
fn the_loop_through_the_streams_is_the_in_process_loop_with_its_delay_and_update_interval() {
    // the ideal scenario's loop (one frame of delay) at gain 0.5, one update every 2 frames:
    // in one process (`cmws ncpa`), then across three processes
    let (gain, every, frames) = ("0.5", "2", 30);
    let dir = tempfile::tempdir().unwrap();
    let scenario = Path::new(ROOT).join("data/scenarios/ncpa-ideal.toml");
    let pipeline = Path::new(ROOT).join("pipelines/ncpa-ideal.toml");
    let in_process = dir.path().join("ncpa");
    let status = cmws()
        .arg("ncpa")
        .arg(&scenario)
        .arg("--pipeline")
        .arg(&pipeline)
        .args(["--runs", "closed", "--frames", &frames.to_string()])
        .args([
            "--settled-after",
            "0.2",
            "--gain",
            gain,
            "--update-frames",
            every,
        ])
        .arg("--out")
        .arg(&in_process)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let (_, _, bench) = loop_through_streams(
        &dir.path().join("streams"),
        (&scenario, &pipeline),
        (frames - 1, 1),
        (gain, every),
        &[],
    );
    let expected = crate::f64_column(&in_process.join("closed/loop.parquet"), "sensed_rms");
    let got = residuals(&bench.join("loop.csv"));
    assert_eq!(got.len(), expected.len());
    // the same frames, stages and integrator; the streams carry estimates and commands as
    // float32 (7 digits of 0.5 rad), so the two traces agree to ~1e-6 rad. One frame more or
    // less of delay moves the first corrected frames by ~0.1 rad, a gain of 0.6 for 0.5 by
    // 0.05 rad
    for (k, (g, e)) in got.iter().zip(&expected).enumerate() {
        assert!(
            (g - e).abs() < 1e-4,
            "frame {k}: streams {g}, in process {e}"
        );
    }
    assert!(expected[frames - 1] < 0.2 * expected[0], "{expected:?}");
}

/// This process's CPUs as `taskset -c` lists them (`Cpus_allowed_list`).
fn allowed_cpus() -> String {
    std::fs::read_to_string("/proc/self/status")
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .unwrap()
        .trim()
        .to_string()
}

/// Whether this user may take SCHED_FIFO 10 and lock memory without limit: root.
fn may_run_real_time() -> bool {
    Command::new("id").arg("-u").output().unwrap().stdout == b"0\n"
}

#[test]
fn real_time_options_out_of_range_or_refused_end_the_run_naming_flag_and_value() {
    let dir = tempfile::tempdir().unwrap();
    let dm = |extra: &[&str]| {
        let out = cmws()
            .args(["dm", "--from", "shm:rt-absent-a", "--to", "shm:rt-absent-b"])
            .args(["--gain", "0.5", "--commands", "1"])
            .args(extra)
            .current_dir(dir.path())
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, err) = dm(&["--rt-priority", "0"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("--rt-priority 0: a SCHED_FIFO priority is 1 to 99"),
        "{err}"
    );
    let (code, err) = dm(&["--cpus", "4096"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("CPU 4096 is not among this process's CPUs"),
        "{err}"
    );
    if !may_run_real_time() {
        // a user without the right is told what is missing, before any stream is opened
        let (code, err) = dm(&["--rt-priority", "10"]);
        assert_eq!(code, Some(2), "{err}");
        assert!(err.contains("the system refused it"), "{err}");
    }
}
