//! `--out` never replaces what is not a cmws product of the same kind: a foreign folder
//! (even the input's own), a file, the input itself; and a replacement killed at any step
//! leaves one complete product, with the leftovers cleaned up by the next run.

use super::{cmws, names, repo};
use predicates::prelude::*;
use std::path::{Path, PathBuf};

fn simulate(out: &Path, seed: &str) -> assert_cmd::assert::Assert {
    cmws()
        .arg("simulate")
        .arg(repo("data/scenarios/defocus-scan.toml"))
        .args(["--frames", "1", "--seed", seed, "--out"])
        .arg(out)
        .assert()
}

/// Whether `dir` holds a complete product: its manifest lists files that are all there
/// with their recorded sizes.
fn complete(dir: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(dir.join("manifest.json")) else {
        return false;
    };
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let files = v["files"].as_object().unwrap();
    !files.is_empty()
        && files.iter().all(|(name, size)| {
            std::fs::metadata(dir.join(name)).is_ok_and(|m| Some(m.len()) == size.as_u64())
        })
}

#[test]
fn reducing_into_the_inputs_own_folder_is_refused_and_deletes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    simulate(&arch, "1").success();
    let v = dir.path().join("v");
    std::fs::create_dir(&v).unwrap();
    std::fs::copy(arch.join("focus_04.fits"), v.join("focus_04.fits")).unwrap();
    std::fs::write(v.join("notes.txt"), "x\n").unwrap();
    for force in [false, true] {
        let mut c = cmws();
        c.arg("reduce")
            .arg(repo("pipelines/defocus-scan.toml"))
            .arg("--input")
            .arg(v.join("focus_04.fits"))
            .arg("--out")
            .arg(&v);
        if force {
            c.arg("--force");
        }
        c.assert()
            .code(2)
            .stderr(predicate::str::contains("holds the input"));
    }
    assert_eq!(names(&v), ["focus_04.fits", "notes.txt"]);
    // a foreign folder that holds no input is refused too, with or without --force
    let w = dir.path().join("w");
    std::fs::create_dir(&w).unwrap();
    std::fs::write(w.join("notes.txt"), "x\n").unwrap();
    cmws()
        .arg("reduce")
        .arg(repo("pipelines/defocus-scan.toml"))
        .arg("--input")
        .arg(v.join("focus_04.fits"))
        .args(["--force", "--out"])
        .arg(&w)
        .assert()
        .code(2)
        .stderr(predicate::str::contains("not a cmws reduction"));
    assert_eq!(names(&w), ["notes.txt"]);
    // an archive is a product, but not a reduction
    cmws()
        .arg("reduce")
        .arg(repo("pipelines/defocus-scan.toml"))
        .arg("--input")
        .arg(v.join("focus_04.fits"))
        .arg("--out")
        .arg(&arch)
        .assert()
        .code(2)
        .stderr(predicate::str::contains("holds a cmws archive product"));
    assert!(complete(&arch));
    assert_eq!(
        names(dir.path()),
        ["scan", "v", "w"],
        "no staging folder left"
    );
}

#[test]
fn simulate_and_design_build_refuse_foreign_folders_files_and_their_input() {
    let dir = tempfile::tempdir().unwrap();
    let mine = dir.path().join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("thesis.tex"), "x").unwrap();
    simulate(&mine, "1")
        .code(2)
        .stderr(predicate::str::contains("--out").and(predicate::str::contains("mine")));
    assert_eq!(names(&mine), ["thesis.tex"]);
    let file = dir.path().join("file.txt");
    std::fs::write(&file, "keep").unwrap();
    cmws()
        .args(["design", "build"])
        .arg(repo("data/designs/hmws-zernike6.toml"))
        .arg("--out")
        .arg(&file)
        .assert()
        .code(2)
        .stderr(predicate::str::contains("is an existing file"));
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep");
    // a folder holding the design file is the input's folder
    let designs = dir.path().join("designs");
    std::fs::create_dir(&designs).unwrap();
    std::fs::copy(
        repo("data/designs/hmws-zernike6.toml"),
        designs.join("d.toml"),
    )
    .unwrap();
    cmws()
        .args(["design", "build"])
        .arg(designs.join("d.toml"))
        .arg("--out")
        .arg(&designs)
        .assert()
        .code(2)
        .stderr(predicate::str::contains("holds the input"));
    assert_eq!(names(&designs), ["d.toml"]);
    assert_eq!(names(dir.path()), ["designs", "file.txt", "mine"]);
}

#[test]
fn a_replacement_killed_at_any_step_leaves_one_complete_product_and_the_next_run_cleans_up() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("arch");
    simulate(&out, "1").success();
    let first = std::fs::read(out.join("focus_04.fits")).unwrap();
    for step in ["staged", "commit", "swapped"] {
        let killed = cmws()
            .env("CMWS_FAULT_AT", step)
            .arg("simulate")
            .arg(repo("data/scenarios/defocus-scan.toml"))
            .args(["--frames", "1", "--seed", "2", "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(
            !killed.status.success(),
            "{step}: the fault hook did not fire"
        );
        assert!(complete(&out), "{step}: no complete product at --out");
        let now = std::fs::read(out.join("focus_04.fits")).unwrap();
        assert_eq!(
            now == first,
            step != "swapped",
            "{step}: the old product should be in place until the swap, the new one after"
        );
        assert!(
            names(dir.path()).len() > 1,
            "{step}: the kill left nothing to clean up"
        );
        simulate(&out, "1").success();
        assert_eq!(
            names(dir.path()),
            ["arch"],
            "{step}: leftovers not cleaned up"
        );
        assert_eq!(std::fs::read(out.join("focus_04.fits")).unwrap(), first);
    }
}

/// A 1 MB tmpfs at `dir`, unmounted when dropped (the suite runs as root, as CI does).
struct Tiny(PathBuf);

impl Tiny {
    fn mount(dir: &Path) -> Self {
        std::fs::create_dir_all(dir).unwrap();
        let ok = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=1m", "tmpfs"])
            .arg(dir)
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "mounting a 1 MB tmpfs needs root (CAP_SYS_ADMIN)");
        Self(dir.to_path_buf())
    }
}

impl Drop for Tiny {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_names_the_out_folder_once_and_leaves_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    simulate(&arch, "1").success();
    let tiny = Tiny::mount(&dir.path().join("tiny"));
    let out = tiny.0.join("reduced");
    let assert = super::reduce_cmd("defocus-scan.toml", &arch, &out)
        .assert()
        .code(1);
    let err = String::from_utf8_lossy(&assert.get_output().stderr).into_owned();
    assert!(
        err.contains(&format!("{}/", out.display())) && err.contains("No space left"),
        "{err}"
    );
    assert!(
        !err.contains(".partial"),
        "the staging folder is not the user's: {err}"
    );
    assert_eq!(err.matches("os error 28").count(), 1, "said once: {err}");
    assert!(
        names(&tiny.0).is_empty(),
        "nothing left: {:?}",
        names(&tiny.0)
    );
}
