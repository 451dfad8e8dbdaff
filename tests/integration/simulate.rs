//! `cmws simulate`: archives that read back, truth that matches, bad scenarios refused.

use super::cmws;
use cmws::io::{fits, mcap, table};
use predicates::prelude::*;
use std::path::PathBuf;

fn scenario(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("data/scenarios")
        .join(name)
}

#[test]
fn a_small_focus_scan_reads_back_from_fits_and_mcap_and_matches_its_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("scan");
    cmws()
        .arg("simulate")
        .arg(scenario("defocus-scan.toml"))
        .args(["--frames", "3", "--format", "both", "--out"])
        .arg(&out)
        .assert()
        .success();
    let cube = out.join("focus_00.fits");
    let (shape, data) = fits::read_u16(&cube).unwrap();
    assert_eq!(shape, vec![3, 256, 256]);
    // astropy/DS9 convention for unsigned 16-bit: BITPIX 16 with BZERO 32768
    assert_eq!(fits::read_key_f64(&cube, "BZERO").unwrap(), 32768.0);
    assert_eq!(fits::read_key_f64(&cube, "BITPIX").unwrap(), 16.0);
    assert_eq!(fits::read_key_f64(&cube, "NAXIS").unwrap(), 3.0);
    assert_eq!(fits::read_key_f64(&cube, "FOCUSPOS").unwrap(), -1.0);
    assert_eq!(fits::read_key_string(&cube, "OBJECT").unwrap(), "Arcturus");
    // the standard keywords an astronomer's tools look for, from the scenario's camera
    let text = |k: &str| fits::read_key_string(&cube, k).unwrap();
    let number = |k: &str| fits::read_key_f64(&cube, k).unwrap();
    assert_eq!(text("TELESCOP"), "WHT (42.3 cm off-axis sub-aperture)");
    assert_eq!(text("BUNIT"), "ADU");
    assert_eq!(
        [number("GAIN"), number("RDNOISE"), number("BIASLVL")],
        [4.0, 20.0, 64.0]
    );
    assert_eq!(number("SATURATE"), 4095.0, "12 bits");
    // a linear WCS in lambda0/D about the zeroth order at 4 px per lambda0/D
    assert_eq!([text("CTYPE1"), text("CTYPE2")], ["U_LOD", "V_LOD"]);
    assert_eq!([number("CRPIX1"), number("CRPIX2")], [129.0, 129.0]);
    assert_eq!(
        [number("CRVAL1"), number("CDELT1"), number("CDELT2")],
        [0.0, 0.25, 0.25]
    );
    let frame0 = &data[..256 * 256];
    // in focus (the middle file) the zeroth order stands far above the background near CRPIX
    // (image motion at D/r0 ~ 3 is ~1 lambda/D RMS = 4 px); nothing saturates
    let (_, focus) = fits::read_u16(&out.join("focus_04.fits")).unwrap();
    let (at, peak) = focus[..256 * 256]
        .iter()
        .enumerate()
        .max_by_key(|(_, v)| **v)
        .unwrap();
    let (py, px) = (at / 256, at % 256);
    assert!(*peak < 4095 && *peak > 300, "peak {peak}");
    assert!(
        (px as f64 - 128.0).hypot(py as f64 - 128.0) < 20.0,
        "peak at ({px}, {py})"
    );
    let frames = mcap::read_frames(&out.join("archive.mcap")).unwrap();
    assert_eq!(frames.len(), 27, "9 positions x 3 frames");
    assert_eq!(
        frames[0].1.as_slice().unwrap(),
        frame0,
        "MCAP and FITS hold the same frame"
    );
    assert_eq!(frames[1].0, 20_000_000, "50 Hz cadence in nanoseconds");

    let truth = table::read_parquet(&out.join("truth.parquet")).unwrap();
    assert_eq!(truth.height(), 27);
    let a4 = truth.column("a_4").unwrap().f64().unwrap();
    let files = truth.column("file").unwrap().str().unwrap();
    // focus position -1 mm at 2 rad/mm on top of turbulence (D/r0 ~ 3 at 633 nm: defocus
    // spread ~0.4 rad): the first file's truth is near -2 rad, the middle one's near 0
    assert_eq!(files.get(0), Some("focus_00.fits"));
    assert!((a4.get(0).unwrap() + 2.0).abs() < 0.8, "{:?}", a4.get(0));
    assert!(a4.get(13).unwrap().abs() < 0.8 && files.get(13) == Some("focus_04.fits"));
    for c in [
        "frame",
        "time_s",
        "a_5",
        "a_9",
        "a_2",
        "a_3",
        "residual_rms",
        "strehl",
    ] {
        assert!(truth.column(c).is_ok(), "truth lacks {c}");
    }
}

#[test]
fn the_same_seed_gives_the_same_bytes_whatever_the_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    for t in ["1", "2"] {
        cmws()
            .args(["--threads", t, "simulate"])
            .arg(scenario("lab-calibration.toml"))
            .args(["--frames", "2", "--out"])
            .arg(dir.path().join(t))
            .assert()
            .success();
    }
    for f in ["flat.fits", "slm_z4_+0.50.fits", "truth.parquet"] {
        let a = std::fs::read(dir.path().join("1").join(f)).unwrap();
        let b = std::fs::read(dir.path().join("2").join(f)).unwrap();
        assert!(a == b, "{f} differs");
    }
}

#[test]
fn a_malformed_scenario_names_key_and_value_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            "lab-calibration.toml",
            "gain_e_per_adu = 4.0",
            "gain_e_per_adu = -4.0",
            "detector.gain_e_per_adu",
        ),
        (
            "lab-calibration.toml",
            "kind = \"laser\"",
            "kind = \"lazer\"",
            "band.kind",
        ),
        (
            "lab-calibration.toml",
            "bit_depth = 12",
            "bit_depth = 12\nbit_dept = 12",
            "bit_dept",
        ),
        (
            "defocus-scan.toml",
            "screen_length_px = 9216",
            "screen_length_px = 9216\nscreen = \"fft\"",
            "atmosphere.screen",
        ),
        (
            "defocus-scan.toml",
            "screen_length_px = 9216",
            "screen_length_px = 9216000",
            "atmosphere.screen_length_px",
        ),
        // an archive all at full scale before
        (
            "lab-calibration.toml",
            "bias_adu = 64.0",
            "bias_adu = 1e9",
            "detector.bias_adu",
        ),
        // 1e12 frames: more than any disk, refused before the truth table is allocated
        (
            "broadband-seeing.toml",
            "frames = 2000",
            "frames = 1000000000000",
            "free disk space",
        ),
    ];
    for (name, from, to, key) in cases {
        let text = std::fs::read_to_string(scenario(name)).unwrap();
        assert!(text.contains(from), "fixture text `{from}` not in {name}");
        let bad = dir.path().join("bad.toml");
        // the design path is relative to the scenario: point it at the shipped design
        let fixed = text.replace(from, to).replace(
            "../designs/",
            &format!("{}/data/designs/", env!("CARGO_MANIFEST_DIR")),
        );
        std::fs::write(&bad, fixed).unwrap();
        cmws()
            .arg("simulate")
            .arg(&bad)
            .arg("--out")
            .arg(dir.path().join("out"))
            .assert()
            .code(2)
            .stderr(predicate::str::contains(key).and(predicate::str::contains("bad.toml")));
        assert!(!dir.path().join("out").exists());
    }
}
