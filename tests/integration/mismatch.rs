//! An archive that is not the pipeline's is refused before anything is reduced: its
//! `DESIGN`, `FILTER` or `SAMPLING` header against the pipeline's design, `filter` and
//! `register.pixels_per_lod` (`--ignore-headers` reduces it all the same); and a run that
//! rejects every frame is a failure that writes nothing.

use super::{reduce_cmd, simulate_scan};
use cmws::io::fits::{write_cube, Key};
use cmws::io::frames::FitsCube;
use predicates::prelude::*;
use std::path::Path;

/// `dir/<name>/focus_04.fits`: the scan's frame with `design` and `filter` in its header.
fn relabelled(
    scan: &Path,
    dir: &Path,
    name: &str,
    design: &str,
    filter: &str,
) -> std::path::PathBuf {
    let sampling = FitsCube::open(&scan.join("focus_04.fits"))
        .unwrap()
        .key_f64("SAMPLING")
        .unwrap();
    resampled(scan, dir, name, (design, filter, sampling))
}

/// [`relabelled`] with its `SAMPLING` too.
fn resampled(
    scan: &Path,
    dir: &Path,
    name: &str,
    (design, filter, sampling): (&str, &str, f64),
) -> std::path::PathBuf {
    let mut cube = FitsCube::open(&scan.join("focus_04.fits")).unwrap();
    let n = cube.planes;
    let planes: Vec<_> = cube
        .read(0, n)
        .unwrap()
        .iter()
        .map(|p| p.to_f64())
        .collect();
    let out = dir.join(name);
    std::fs::create_dir_all(&out).unwrap();
    let keys = [
        Key::Float("SAMPLING", sampling, "px per lambda0/D"),
        Key::Str("DESIGN", design.into(), "design"),
        Key::Str("FILTER", filter.into(), "filter"),
        Key::Float("FOCUSPOS", 0.0, "mm"),
    ];
    write_cube(&out.join("focus_04.fits"), &planes, &keys).unwrap();
    out
}

#[test]
fn another_sensors_or_filters_archive_is_refused_naming_both_values() {
    let dir = tempfile::tempdir().unwrap();
    let scan = dir.path().join("scan");
    simulate_scan(&scan, 1).success();
    let out = dir.path().join("reduced");
    let ncpa = relabelled(
        &scan,
        dir.path(),
        "ncpa",
        "cmws-zernike6-app180-compensated",
        "NB650/10",
    );
    reduce_cmd("defocus-scan.toml", &ncpa, &out)
        .assert()
        .code(2)
        .stderr(
            predicate::str::contains("DESIGN = 'cmws-zernike6-app180-compensated'")
                .and(predicate::str::contains("the design 'wht-hmws-zernike6'"))
                .and(predicate::str::contains("--ignore-headers")),
        );
    let broadband = relabelled(&scan, dir.path(), "bb", "wht-hmws-zernike6", "Bessel R");
    reduce_cmd("defocus-scan.toml", &broadband, &out)
        .assert()
        .code(2)
        .stderr(
            predicate::str::contains("FILTER = 'Bessel R'")
                .and(predicate::str::contains("filter 'NB650/10'")),
        );
    reduce_cmd("broadband-seeing.toml", &scan, &out)
        .assert()
        .code(2)
        .stderr(
            predicate::str::contains("FILTER = 'NB650/10'")
                .and(predicate::str::contains("'Bessel R'")),
        );
    reduce_cmd("defocus-scan.toml", &scan, &out)
        .args(["--set", "register.pixels_per_lod=3.5"])
        .assert()
        .code(2)
        .stderr(
            predicate::str::contains("SAMPLING = 4")
                .and(predicate::str::contains("pixels_per_lod = 3.5")),
        );
    assert!(!out.exists(), "nothing written");
    // told to, it reduces the relabelled frame
    reduce_cmd("defocus-scan.toml", &broadband, &out)
        .arg("--ignore-headers")
        .assert()
        .success();
}

#[test]
fn a_sampling_header_the_frames_do_not_have_is_refused_when_the_solve_departs_from_it() {
    let dir = tempfile::tempdir().unwrap();
    let scan = dir.path().join("scan");
    // enough frames for the geometry's co-add (with one, every frame is refused anyway, its
    // Strehl read against the wrong scale above the ceiling)
    simulate_scan(&scan, 20).success();
    let out = dir.path().join("reduced");
    let labels = ("wht-hmws-zernike6", "NB650/10");
    // twice the frames' 4 px per lambda/D: the solve ends at 7.43 on copies that are not
    // the design's, and its frames were reduced (exit 0) before
    let doubled = resampled(&scan, dir.path(), "doubled", (labels.0, labels.1, 8.0));
    reduce_cmd("defocus-scan.toml", &doubled, &out)
        .assert()
        .code(2)
        .stderr(
            predicate::str::contains("the header's SAMPLING = 8")
                .and(predicate::str::contains("solved at 7."))
                .and(predicate::str::contains("register.pixels_per_lod")),
        );
    assert!(!out.exists(), "nothing written");
    // 2 % off: the solve finds the frames' own scale, within the 3 % allowed
    let near = resampled(&scan, dir.path(), "near", (labels.0, labels.1, 4.08));
    reduce_cmd("defocus-scan.toml", &near, &out)
        .assert()
        .success();
    let g: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("geometry.json")).unwrap()).unwrap();
    let scale = g["scale_px_per_lod"].as_f64().unwrap();
    assert!((scale / 4.0 - 1.0).abs() < 0.01, "solved at {scale}");
}

#[test]
fn a_run_that_rejects_every_frame_fails_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let scan = dir.path().join("scan");
    simulate_scan(&scan, 2).success();
    let out = dir.path().join("reduced");
    reduce_cmd("defocus-scan.toml", &scan, &out)
        .args(["--set", "register.max_shift_px=0.001"])
        .assert()
        .code(2)
        .stderr(
            predicate::str::contains("every one of the inputs' 18 frames was rejected")
                // most by `register` (a cosmic ray that saturates the 12-bit camera flags
                // its frame first, at random)
                .and(predicate::str::is_match(r"1[0-8] by `register`").unwrap())
                .and(predicate::str::contains("exceeds 0.001 px")),
        );
    assert!(!out.exists());
}
