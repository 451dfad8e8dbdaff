//! Integration tests: the real `cmws` binary on the shipped designs and on broken ones.

mod bad_files;
mod bad_input;
mod dark_hole_measure;
mod design_build;
mod flagged_frames;
mod golden;
mod layering;
mod mismatch;
mod mixups;
mod ncpa;
mod out_safety;
mod products_say;
mod reduce;
mod response_curve;
mod shm_bench;
mod shm_interop;
mod simulate;
mod stream_files;
mod stream_loop;
mod user_files;

use std::path::PathBuf;

/// A file of the repository.
pub fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// The float column `name` of the Parquet table at `path` (NaN for nulls).
pub fn f64_column(path: &std::path::Path, name: &str) -> Vec<f64> {
    let df = cmws::io::table::read_parquet(path).unwrap();
    let c = df.column(name).unwrap().f64().unwrap().clone();
    (0..c.len()).map(|i| c.get(i).unwrap_or(f64::NAN)).collect()
}

/// The integer column `name` of the Parquet table at `path`.
pub fn i64_column(path: &std::path::Path, name: &str) -> Vec<i64> {
    let df = cmws::io::table::read_parquet(path).unwrap();
    let c = df.column(name).unwrap().i64().unwrap().clone();
    (0..c.len()).map(|i| c.get(i).unwrap()).collect()
}

/// The string column `name` of the Parquet table at `path` (empty for nulls).
pub fn str_column(path: &std::path::Path, name: &str) -> Vec<String> {
    let df = cmws::io::table::read_parquet(path).unwrap();
    let c = df.column(name).unwrap().str().unwrap().clone();
    (0..c.len())
        .map(|i| c.get(i).unwrap_or("").to_string())
        .collect()
}

/// The names in `dir`, sorted.
pub fn names(dir: &std::path::Path) -> Vec<String> {
    let mut n: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    n.sort();
    n
}

/// `cmws design build` of the shipped design file `name` into `out`.
pub fn design_build(name: &str, out: &std::path::Path) -> assert_cmd::assert::Assert {
    cmws()
        .args(["design", "build"])
        .arg(shipped(name))
        .arg("--out")
        .arg(out)
        .assert()
}

/// `cmws simulate` of the shipped focus scan, `frames` per position, into `out`.
pub fn simulate_scan(out: &std::path::Path, frames: usize) -> assert_cmd::assert::Assert {
    cmws()
        .arg("simulate")
        .arg(repo("data/scenarios/defocus-scan.toml"))
        .args(["--frames", &frames.to_string(), "--out"])
        .arg(out)
        .assert()
}

/// A shipped design file.
pub fn shipped(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("data/designs")
        .join(name)
}

/// `cmws reduce` of the shipped pipeline file `pipeline` on `input` into `out`, to which a
/// test adds its options.
pub fn reduce_cmd(
    pipeline: &str,
    input: &std::path::Path,
    out: &std::path::Path,
) -> assert_cmd::Command {
    let mut c = cmws();
    c.arg("reduce")
        .arg(
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("pipelines")
                .join(pipeline),
        )
        .arg("--input")
        .arg(input)
        .arg("--out")
        .arg(out);
    c
}

/// The `cmws` binary, quiet and without progress bars.
pub fn cmws() -> assert_cmd::Command {
    let mut c = assert_cmd::Command::cargo_bin("cmws").expect("binary built");
    c.arg("--no-progress");
    c
}
