//! Broken input files for `cmws reduce`: a bad header value, a file name cfitsio cannot take,
//! and auxiliary images of the wrong size are named errors with exit code 2 and nothing
//! written, never a panic.

use super::{cmws, repo, simulate_scan};
use cmws::io::fits::{write_image, Key};
use cmws::io::frames::FitsCube;
use predicates::prelude::*;
use std::path::{Path, PathBuf};

/// One frame of the shipped focus scan at `dir/scan/focus_04.fits`.
fn scan(dir: &Path) -> PathBuf {
    let arch = dir.join("scan");
    simulate_scan(&arch, 1).success();
    arch.join("focus_04.fits")
}

/// The first frame of `cube`.
fn frame(cube: &Path) -> ndarray::Array2<f64> {
    FitsCube::open(cube)
        .unwrap()
        .read(0, 1)
        .unwrap()
        .remove(0)
        .to_f64()
}

/// `cmws reduce` of the focus-scan pipeline on `input` with `set`: exit 2, `needles` in the
/// message, no `--out`.
fn refused(input: &Path, set: &[String], needles: &[&str]) {
    let out = input.parent().unwrap().join("never");
    let mut c = cmws();
    c.arg("reduce")
        .arg(repo("pipelines/defocus-scan.toml"))
        .arg("--input")
        .arg(input)
        .arg("--out")
        .arg(&out);
    for s in set {
        c.args(["--set", s]);
    }
    let mut pred = predicate::str::contains("panicked").not().boxed();
    for n in needles {
        pred = pred.and(predicate::str::contains(*n)).boxed();
    }
    c.assert().code(2).stderr(pred);
    assert!(!out.exists(), "nothing is written");
}

#[test]
fn a_non_positive_sampling_cadence_or_exposure_keyword_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let good = scan(dir.path());
    for (key, value, says) in [
        ("SAMPLING", -4.0, "SAMPLING = -4"),
        ("CADENCE", 0.0, "CADENCE = 0"),
        ("EXPTIME", -0.02, "EXPTIME = -0.02"),
    ] {
        let bad = dir.path().join(format!("bad-{key}.fits"));
        write_image(&bad, &frame(&good), &[Key::Float(key, value, "")]).unwrap();
        let name = bad.file_name().unwrap().to_str().unwrap().to_string();
        refused(&bad, &[], &[&name, says, "must be a positive number"]);
    }
}

#[test]
fn a_file_name_that_is_not_utf8_is_named_given_or_found() {
    use std::os::unix::ffi::OsStrExt;
    let dir = tempfile::tempdir().unwrap();
    let good = scan(dir.path());
    let odd = dir.path().join("odd");
    std::fs::create_dir(&odd).unwrap();
    let name = std::ffi::OsStr::from_bytes(b"focus_\xff.fits");
    std::fs::copy(&good, odd.join(name)).unwrap();
    refused(&odd.join(name), &[], &["not UTF-8"]);
    refused(&odd, &[], &["not UTF-8"]);
}

#[test]
fn a_dark_or_a_bad_pixel_map_of_the_wrong_size_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let good = scan(dir.path());
    let small = dir.path().join("small.fits");
    write_image(&small, &ndarray::Array2::zeros((128, 128)), &[]).unwrap();
    for key in ["dark", "bad_pixels"] {
        refused(
            &good,
            &[format!("detrend.{key}=\"{}\"", small.display())],
            &["small.fits", "128 x 128", "256 x 256"],
        );
    }
}

#[test]
fn settings_that_would_give_confident_garbage_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let good = scan(dir.path());
    // no border to measure the offset on, or one covering the star: flux x26 and Strehl
    // 1.18 before, with exit 0
    refused(
        &good,
        &["detrend.border_px=0".into()],
        &["detrend.border_px", "0"],
    );
    refused(
        &good,
        &["detrend.border_px=200".into()],
        &["detrend.border_px", "200", "256 x 256"],
    );
    // every frame rejected without a word before
    refused(
        &good,
        &["detrend.saturation_adu=-1".into()],
        &["detrend.saturation_adu", "-1"],
    );
    // no stacks at all before
    refused(&good, &["focus.by=\"NOPE\"".into()], &["focus.by", "NOPE"]);
}

#[test]
fn a_date_that_is_not_a_date_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let good = scan(dir.path());
    let bad = dir.path().join("dated.fits");
    write_image(
        &bad,
        &frame(&good),
        &[
            Key::Float("SAMPLING", 4.0, "px per lambda/D"),
            Key::Str("DATE-OBS", "yesterday".into(), "when"),
        ],
    )
    .unwrap();
    refused(&bad, &[], &["dated.fits", "DATE-OBS", "yesterday"]);
}

#[test]
fn a_header_claiming_huge_frames_is_refused_before_reading() {
    let dir = tempfile::tempdir().unwrap();
    // a bare primary header: 16-bit, 100000 x 100000 x 100000, no data
    let cards = [
        "SIMPLE  =                    T",
        "BITPIX  =                   16",
        "NAXIS   =                    3",
        "NAXIS1  =               100000",
        "NAXIS2  =               100000",
        "NAXIS3  =               100000",
        "END",
    ];
    let mut block: Vec<u8> = cards
        .iter()
        .flat_map(|c| format!("{c:<80}").into_bytes())
        .collect();
    block.resize(2880, b' ');
    let huge = dir.path().join("huge.fits");
    std::fs::write(&huge, block).unwrap();
    refused(
        &huge,
        &["register.pixels_per_lod=4.0".into()],
        &["huge.fits", "100000 x 100000", "limit"],
    );
}
