use super::{cmws, design_build, shipped};
use cmws::io::{fits, table};

#[test]
fn design_build_writes_every_product() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("z6");
    design_build("hmws-zernike6.toml", &out).success();
    for f in [
        "pupil_phase.fits",
        "aperture.fits",
        "modes.fits",
        "spots.csv",
        "spots.parquet",
        "response_matrix.fits",
        "response_matrix.csv",
        "psf.fits",
        "pupil.png",
        "psf.png",
        "summary.json",
        "design.toml",
    ] {
        let meta = std::fs::metadata(out.join(f)).unwrap_or_else(|_| panic!("{f} missing"));
        assert!(meta.len() > 100, "{f} is nearly empty");
    }
    let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
    // the typed summary reads it back and writes the same text (in its field order)
    let typed: cmws::products::schema::DesignSummary = serde_json::from_str(&text).unwrap();
    assert_eq!(serde_json::to_string_pretty(&typed).unwrap(), text);
    let summary: serde_json::Value = serde_json::from_str(&text).unwrap();
    let t = summary["zeroth_order_transmission"].as_f64().unwrap();
    assert!((t - 0.5).abs() < 0.02, "{t}");
    assert!(summary["min_copy_separation_lod"].as_f64().unwrap() >= 5.0);
    assert!(summary["response_condition_number"].as_f64().unwrap() >= 1.0);
    assert!(summary["nearby_terms"].is_array());

    let (shape, phase) = fits::read_primary(&out.join("pupil_phase.fits")).unwrap();
    assert_eq!(shape, vec![128, 128]);
    let s = std::f64::consts::FRAC_PI_2;
    assert!(phase.iter().all(|&p| p == 0.0 || (p - s).abs() < 1e-12));
    let (shape, _) = fits::read_primary(&out.join("modes.fits")).unwrap();
    assert_eq!(shape, vec![6, 128, 128]);
    assert_eq!(
        fits::read_key_f64(&out.join("psf.fits"), "SAMPLING").unwrap(),
        4.0
    );

    let spots = table::read_parquet(&out.join("spots.parquet")).unwrap();
    assert_eq!(spots.height(), 12);
    let names: Vec<String> = spots
        .get_column_names()
        .iter()
        .map(|c| c.to_string())
        .collect();
    for c in ["mode", "sign", "x_lod", "y_lod", "bias_rad"] {
        assert!(
            names.iter().any(|n| n == c),
            "spots.parquet lacks {c}: {names:?}"
        );
    }
    let csv = std::fs::read_to_string(out.join("spots.csv")).unwrap();
    assert!(csv.lines().nth(1).unwrap().starts_with("4,Z4,1,"), "{csv}");
}

#[test]
fn same_design_gives_the_same_bytes_whatever_the_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    for threads in ["1", "2"] {
        cmws()
            .args(["--threads", threads, "design", "build"])
            .arg(shipped("hmws-zernike6.toml"))
            .arg("--out")
            .arg(dir.path().join(threads))
            .assert()
            .success();
    }
    for f in [
        "summary.json",
        "response_matrix.csv",
        "psf.fits",
        "spots.parquet",
        "psf.png",
    ] {
        let a = std::fs::read(dir.path().join("1").join(f)).unwrap();
        let b = std::fs::read(dir.path().join("2").join(f)).unwrap();
        assert!(a == b, "{f} differs between 1 and 2 threads");
    }
}

#[test]
fn obscured_and_sub_aperture_designs_build() {
    let dir = tempfile::tempdir().unwrap();
    cmws()
        .args(["design", "build"])
        .arg(shipped("wht-hmws-zernike6.toml"))
        .arg("--out")
        .arg(dir.path().join("wht"))
        .assert()
        .success();
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("wht/summary.json")).unwrap(),
    )
    .unwrap();
    // s = 3 pi / 4: cos^2(3 pi / 8) = 0.146 for a half-filled binary grating (pixelation
    // moves the fill factor by ~1/N)
    let t = summary["zeroth_order_transmission"].as_f64().unwrap();
    assert!((t - 0.146).abs() < 0.02, "{t}");
}

#[test]
fn an_impossible_layout_is_refused_naming_the_constraint_and_the_best_found() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("layout");
    // 28 copies and the zeroth order 5 lambda/D apart do not fit in a 9 lambda/D disc
    let a = cmws()
        .args(["design", "optimise"])
        .arg(shipped("hmws-zernike14.toml"))
        .args([
            "--max-radius-lod",
            "9",
            "--moves-per-mode",
            "200",
            "--restarts",
            "1",
        ])
        .arg("--out")
        .arg(&out)
        .assert()
        .code(2);
    let err = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
    assert!(
        err.contains("hmws-zernike14.toml")
            && err.contains("min_separation_lod = 5")
            && err.contains("best layout found"),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn a_negative_wing_weight_is_refused_naming_the_flag_and_the_value() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("layout");
    let a = cmws()
        .args(["design", "optimise"])
        .arg(shipped("hmws-zernike6.toml"))
        .args(["--wing-weight=-0.5", "--out"])
        .arg(&out)
        .assert()
        .code(2);
    let err = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
    assert!(err.contains("--wing-weight -0.5"), "{err}");
    assert!(!out.exists());
}
