//! Broken design files: a clear message naming the key or pair and the value, exit code 2,
//! and no output directory (not even a partial one).

use super::{cmws, shipped};
use predicates::prelude::*;

fn broken(from: &str, to: &str, expect: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(shipped("hmws-zernike6.toml")).unwrap();
    assert!(
        text.contains(from),
        "fixture text `{from}` not in the shipped design"
    );
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, text.replace(from, to)).unwrap();
    let out = dir.path().join("out");
    let mut pred = predicate::str::contains("bad.toml").boxed();
    for e in expect {
        pred = pred.and(predicate::str::contains(*e)).boxed();
    }
    cmws()
        .args(["design", "build"])
        .arg(&bad)
        .arg("--out")
        .arg(&out)
        .assert()
        .code(2)
        .stderr(pred);
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        left,
        vec![std::ffi::OsString::from("bad.toml")],
        "partial output left behind"
    );
}

#[test]
fn copies_beyond_the_pupil_grids_field_are_refused_not_planned() {
    // radius 1e6 planned a 7.7 million px focal plane before, growing until killed
    broken(
        "radius_lod = 12.0",
        "radius_lod = 1e6",
        &["hologram", "64 lambda/D"],
    );
}

#[test]
fn a_typo_in_a_key_is_named() {
    broken("radius_lod = 12.0", "radus_lod = 12.0", &["radus_lod"]);
}

#[test]
fn a_negative_radius_is_named_with_its_value() {
    broken(
        "aperture_radius_lod = 1.22",
        "aperture_radius_lod = -1.22",
        &["photometry.aperture_radius_lod", "-1.22"],
    );
}

#[test]
fn an_unknown_mode_name_is_named() {
    broken(
        "\"Z9\"]",
        "\"Z9\", \"coma-diagonal\"]",
        &["modes.sensed[6]", "coma-diagonal"],
    );
}

#[test]
fn an_overlapping_layout_names_the_pairs() {
    broken(
        "radius_lod = 12.0",
        "radius_lod = 8.0",
        &[
            "Z4+",
            "Z5+",
            "4.14 lambda/D apart",
            "min_separation_lod = 5",
        ],
    );
}

#[test]
fn a_missing_file_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    cmws()
        .args(["design", "build", "nowhere.toml", "--out"])
        .arg(dir.path().join("o"))
        .assert()
        .code(2)
        .stderr(predicate::str::contains("nowhere.toml"));
}

#[test]
fn a_missing_design_or_scenario_is_named_with_its_reason_said_once() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.toml");
    for args in [["design", "build"].as_slice(), ["simulate"].as_slice()] {
        let a = cmws()
            .args(args)
            .arg(&missing)
            .arg("--out")
            .arg(dir.path().join("out"))
            .assert()
            .code(2);
        let err = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
        assert!(err.contains("missing.toml"), "{err}");
        // "(os error 2)" twice in one message before
        assert_eq!(err.matches("os error 2").count(), 1, "{args:?}: {err}");
    }
}

#[test]
fn a_missing_key_is_named_with_its_table_not_shown_as_a_parser_excerpt() {
    broken(
        "name = \"hmws-zernike6\"\n",
        "",
        &["key `name` = (missing): is required"],
    );
    broken(
        "grid_px = 128",
        "",
        &["key `pupil.grid_px` = (missing): is required"],
    );
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(shipped("hmws-zernike6.toml")).unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, text.replace("wavelength_nm = 650.0", "")).unwrap();
    cmws()
        .args(["design", "build"])
        .arg(&bad)
        .arg("--out")
        .arg(dir.path().join("out"))
        .assert()
        .code(2)
        .stderr(predicate::str::contains("wavelength_nm").and(predicate::str::contains("|").not()));
}
