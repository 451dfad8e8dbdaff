//! `--mutants N --binary PATH`: the user's view of damaged files. `N` FITS mutants of a
//! simulated 20-frame focus-scan cube, each reduced by the `cmws` binary at `PATH` with the
//! shipped focus-scan pipeline (the focus fit left out: one file is one focus position),
//! against the unmutated cube's reduction. Counts panics (exit 101), hangs (over 120 s),
//! staging folders left behind, refusals (exit 2), and exit-0 runs that accepted a frame
//! more than 20 % off the clean frame's flux, or 0.3 rad off in a coefficient, or with a
//! Strehl above 1. Those are kept in `reports/fuzz-mutants/` with the clean cube; `--only
//! I,J,...` reruns just those mutants of the seeded sequence; `--mutator structural` draws them
//! from the second mutator ([`mutate::structural`]: blocks, frames and shape cards).

use crate::mutate::{self, Kind, Rng};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const HANG: Duration = Duration::from_secs(120);

fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// Per frame: accepted, flux, Strehl, coefficients.
type Rows = Vec<(bool, f64, f64, Vec<f64>)>;

fn rows(dir: &Path) -> Rows {
    let df = cmws::io::table::read_parquet(&dir.join("frames.parquet")).expect("frames.parquet");
    let f64s = |c: &str| -> Vec<f64> {
        let s = df
            .column(c)
            .unwrap()
            .cast(&polars::prelude::DataType::Float64)
            .unwrap();
        let ca = s.f64().unwrap().clone();
        (0..ca.len())
            .map(|i| ca.get(i).unwrap_or(f64::NAN))
            .collect()
    };
    let rejected = df.column("rejected").unwrap().bool().unwrap().clone();
    let modes: Vec<String> = df
        .get_column_names()
        .iter()
        .filter(|n| n.starts_with("a_"))
        .map(|n| n.to_string())
        .collect();
    let (flux, strehl) = (f64s("flux"), f64s("strehl"));
    let coeffs: Vec<Vec<f64>> = modes.iter().map(|m| f64s(m)).collect();
    (0..flux.len())
        .map(|i| {
            (
                !rejected.get(i).unwrap_or(true),
                flux[i],
                strehl[i],
                coeffs.iter().map(|c| c[i]).collect(),
            )
        })
        .collect()
}

fn reduce(binary: &Path, input: &Path, out: &Path) -> (Option<i32>, bool, String) {
    let mut child = Command::new(binary)
        .args(["--no-progress", "reduce"])
        .arg(repo("pipelines/defocus-scan.toml"))
        .arg("--input")
        .arg(input)
        .args(["--skip", "focus-fit", "--out"])
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the cmws binary");
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            use std::io::Read;
            child.stderr.take().unwrap().read_to_string(&mut err).ok();
            return (status.code(), false, err);
        }
        if started.elapsed() > HANG {
            child.kill().ok();
            child.wait().ok();
            return (None, true, String::new());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Where the mutants that came back exit 0 with a wrong frame accepted are kept.
const KEPT: &str = "reports/fuzz-mutants";

/// Returns the findings: panics, hangs, staging leftovers and wrongly accepted frames.
pub fn run(n: usize, binary: &Path, seed: u64, only: &[usize], structural: bool) -> usize {
    let work = tempfile::tempdir().expect("a temporary folder");
    let arch = work.path().join("scan");
    let s =
        cmws::sim::scenario::Scenario::from_file(&repo("data/scenarios/defocus-scan.toml"), false)
            .expect("the shipped scenario");
    cmws::products::archive::simulate(s, &arch, cmws::products::archive::Format::Fits, &|_| {})
        .expect("the clean archive");
    let clean = arch.join("focus_04.fits");
    let reference = work.path().join("reference");
    let (code, _, err) = reduce(binary, &clean, &reference);
    assert_eq!(code, Some(0), "the clean cube reduces: {err}");
    let truth = rows(&reference);
    let seed_bytes = std::fs::read(&clean).unwrap();
    let mut rng = Rng::new(seed);
    let (mut panics, mut hangs, mut leftovers, mut refused, mut ok, mut garbage) =
        (0, 0, 0, 0, 0, 0);
    let runs = work.path().join("runs");
    for i in 0..n {
        std::fs::create_dir_all(&runs).unwrap();
        let input = work.path().join(format!("m{i:03}.fits"));
        let bytes = if structural {
            mutate::structural(&mut rng, &seed_bytes, 256 * 256 * 2)
        } else {
            mutate::mutant(&mut rng, &seed_bytes, Kind::Fits)
        };
        if !only.is_empty() && !only.contains(&i) {
            continue;
        }
        std::fs::write(&input, &bytes).unwrap();
        let out = runs.join(format!("r{i:03}"));
        let (code, hung, err) = reduce(binary, &input, &out);
        let staged = std::fs::read_dir(&runs)
            .unwrap()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
            .count();
        leftovers += staged;
        let what = if hung {
            hangs += 1;
            "hang".to_string()
        } else if code == Some(101) || err.contains("panicked") {
            panics += 1;
            format!("PANIC {}", err.lines().last().unwrap_or(""))
        } else if code == Some(0) {
            ok += 1;
            let bad = wrong_accepted(&truth, &rows(&out));
            if bad.is_empty() {
                "exit 0, nothing wrong accepted".into()
            } else {
                garbage += 1;
                let kept = repo(KEPT);
                std::fs::create_dir_all(&kept).ok();
                std::fs::copy(&input, kept.join(format!("m{i:03}.fits"))).ok();
                std::fs::copy(&clean, kept.join("clean.fits")).ok();
                format!(
                    "exit 0, ACCEPTED WRONG (kept in {KEPT}): {}",
                    bad.join("; ")
                )
            }
        } else {
            refused += 1;
            format!("exit {code:?}: {}", err.lines().next().unwrap_or(""))
        };
        println!("mutant {i:3}: {what}");
        std::fs::remove_dir_all(&runs).ok();
        std::fs::remove_file(&input).ok();
    }
    println!(
        "{n} mutants: {panics} panics, {hangs} hangs, {leftovers} staging leftovers, {refused} refused, {ok} exit 0 of which {garbage} accepted a wrong frame"
    );
    panics + hangs + leftovers + garbage
}

/// What the mutant's accepted frames got wrong against the clean reduction's.
fn wrong_accepted(truth: &Rows, got: &Rows) -> Vec<String> {
    let mut out = Vec::new();
    for (k, g) in got.iter().enumerate().filter(|(_, g)| g.0) {
        let Some(t) = truth.get(k) else {
            out.push(format!("frame {k} has no clean counterpart"));
            continue;
        };
        // NaN is as wrong as 20 %
        let off = (g.1 - t.1).abs() / t.1.abs();
        if off.is_nan() || off > 0.2 {
            out.push(format!("frame {k} flux {:.4} x", g.1 / t.1));
        }
        if g.2 > 1.0 {
            out.push(format!("frame {k} Strehl {:.3}", g.2));
        }
        let worst =
            g.3.iter()
                .zip(&t.3)
                .map(|(a, b)| (a - b).abs())
                .fold(
                    0.0,
                    |m: f64, d| if d.is_nan() { f64::INFINITY } else { m.max(d) },
                );
        if worst > 0.3 {
            out.push(format!("frame {k} a coefficient {worst:.2} rad off"));
        }
    }
    out
}
