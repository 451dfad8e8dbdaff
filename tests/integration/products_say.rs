//! Every product says what it is (issue 38 item 8): a reduction's registered co-add as FITS
//! with its units, a WCS about the star, the design and the fingerprint; units in the
//! Parquet tables' metadata; a frame's status (used, flagged, rejected); and a processing
//! log in every folder product, the command's warnings in it.

use super::{cmws, simulate_scan};
use cmws::io::fits::{read_key_f64, read_key_string, read_primary};
use std::path::Path;

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn a_reduction_writes_its_registered_coadd_units_statuses_and_log() {
    let dir = tempfile::tempdir().unwrap();
    let scan = dir.path().join("scan");
    simulate_scan(&scan, 3).success();
    let out = dir.path().join("red");
    super::reduce_cmd("defocus-scan.toml", &scan, &out)
        .assert()
        .success();

    // the co-add: every used frame, the star where the geometry puts it
    let status = super::str_column(&out.join("frames.parquet"), "status");
    let used = status.iter().filter(|s| *s == "used").count();
    assert!(
        used > 0
            && status
                .iter()
                .all(|s| ["used", "flagged", "rejected"].contains(&s.as_str()))
    );
    let rejected = cmws::io::table::read_parquet(&out.join("frames.parquet")).unwrap();
    let rejected = rejected.column("rejected").unwrap().bool().unwrap().clone();
    for (k, s) in status.iter().enumerate() {
        assert_eq!(rejected.get(k), Some(s != "used"), "frame {k}: {s}");
    }
    let coadd = out.join("coadd.fits");
    assert_eq!(read_key_string(&coadd, "BUNIT").unwrap(), "ADU");
    assert_eq!(read_key_f64(&coadd, "NCOMBINE").unwrap(), used as f64);
    assert_eq!(read_key_string(&coadd, "CTYPE1").unwrap(), "U_LOD");
    let cube = std::fs::read_dir(&scan)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "fits"))
        .unwrap();
    assert_eq!(
        read_key_string(&coadd, "DESIGN").unwrap(),
        read_key_string(&cube, "DESIGN").unwrap(),
        "the archive's design"
    );
    let manifest = json(&out.join("manifest.json"));
    assert_eq!(
        read_key_string(&coadd, "PIPEFP").unwrap(),
        manifest["fingerprint"].as_str().unwrap()
    );
    let geometry = json(&out.join("geometry.json"));
    let (x0, y0) = (
        geometry["offset_px"][0].as_f64().unwrap(),
        geometry["offset_px"][1].as_f64().unwrap(),
    );
    let (cx, cy) = (
        read_key_f64(&coadd, "CRPIX1").unwrap() - 1.0,
        read_key_f64(&coadd, "CRPIX2").unwrap() - 1.0,
    );
    // the whole-pixel registration leaves each frame within half a pixel of the geometry
    assert!(
        (cx - x0).abs() <= 0.5 && (cy - y0).abs() <= 0.5,
        "{cx} {cy} vs {x0} {y0}"
    );
    let scale = geometry["scale_px_per_lod"].as_f64().unwrap();
    assert!((read_key_f64(&coadd, "CDELT1").unwrap() * scale - 1.0).abs() < 1e-12);
    let (dims, pixels) = read_primary(&coadd).unwrap();
    let frame_px = &geometry["frame_px"];
    assert_eq!(
        dims,
        [
            frame_px[1].as_u64().unwrap() as usize,
            frame_px[0].as_u64().unwrap() as usize
        ]
    );
    // the brightest pixel is the zeroth order's, on the star within the focus scan's blur
    let at = (0..pixels.len())
        .max_by(|&a, &b| pixels[a].total_cmp(&pixels[b]))
        .unwrap();
    let (px, py) = ((at % dims[1]) as f64, (at / dims[1]) as f64);
    assert!(
        (px - cx).hypot(py - cy) < 0.5 * scale,
        "peak at ({px}, {py}), star at ({cx:.2}, {cy:.2})"
    );
    // the background is off: the co-add's median pixel is near zero, not the bias
    let mut sorted = pixels.clone();
    sorted.sort_by(f64::total_cmp);
    assert!(
        sorted[sorted.len() / 2].abs() < 2.0,
        "median {}",
        sorted[sorted.len() / 2]
    );

    // units in the tables' metadata
    let units = cmws::io::table::read_units(&out.join("frames.parquet")).unwrap();
    assert_eq!(units["flux"], "ADU");
    assert_eq!(units["a_4"], "rad RMS");
    assert_eq!(units["time_s"], "s");
    assert!(
        !units.contains_key("file"),
        "a column without a unit is left out"
    );
    let units = cmws::io::table::read_units(&out.join("stacks.parquet")).unwrap();
    assert_eq!(units["sem_4"], "rad RMS");

    // the processing log
    let log = json(&out.join("log.json"));
    assert_eq!(log["product"], "reduction");
    let command: Vec<&str> = log["command"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(command.contains(&"reduce"), "{command:?}");
    assert!(log["run_s"].as_f64().unwrap() > 0.0);
    assert!(log["threads"].as_u64().unwrap() >= 1);
    assert!(!log["host"].as_str().unwrap().is_empty());

    // a rebuild beside a user's file keeps it and says so, in the log too
    std::fs::write(out.join("notes.txt"), "seeing 0.8 arcsec").unwrap();
    let a = super::reduce_cmd("defocus-scan.toml", &scan, &out)
        .arg("--force")
        .assert()
        .success();
    let err = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
    let log = json(&out.join("log.json"));
    let warnings: Vec<&str> = log["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(
        warnings.iter().any(|w| w.contains("notes.txt")),
        "{warnings:?}; stderr {err}"
    );
}

#[test]
fn a_design_build_carries_a_processing_log() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("z6");
    super::design_build("hmws-zernike6.toml", &out).success();
    let log = json(&out.join("log.json"));
    assert_eq!(log["product"], cmws::io::atomic::ProductKind::Design.name());
    let command = log["command"].as_array().unwrap();
    assert!(command.iter().any(|a| a == "build"), "{command:?}");
    assert!(log["run_s"].as_f64().unwrap() > 0.0);
}

#[test]
fn a_cmws_reduction_draws_its_coadded_dark_hole_with_its_five_sigma_curve() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("arch");
    cmws()
        .arg("simulate")
        .arg(super::repo("data/scenarios/cmws-ncpa.toml"))
        .args(["--frames", "60", "--out"])
        .arg(&arch)
        .assert()
        .success();
    let out = dir.path().join("red");
    super::reduce_cmd("cmws-ncpa.toml", &arch, &out)
        .assert()
        .success();
    assert!(out.join("radial_contrast.png").exists());
    let table = out.join("radial_contrast.parquet");
    let radius = super::f64_column(&table, "radius_lod");
    let (mean, std, five) = (
        super::f64_column(&table, "mean"),
        super::f64_column(&table, "std"),
        super::f64_column(&table, "five_sigma"),
    );
    // the dark hole's annuli, 2.7-6 lambda/D in quarter steps
    assert!(radius.len() > 8 && radius[0] < 3.0 && *radius.last().unwrap() > 5.5);
    for k in 0..radius.len() {
        assert_eq!(five[k], 5.0 * std[k]);
        assert!(mean[k] > 0.0 && std[k] > 0.0, "{k}: {} {}", mean[k], std[k]);
    }
    assert_eq!(
        cmws::io::table::read_units(&table).unwrap()["five_sigma"],
        "of peak"
    );
    // the co-add is the frames' mean, both in units of the unaberrated peak at the frames'
    // flux: its hole (the annuli, pixel-weighted) reads as the frames' mean contrast does,
    // within the part the annuli leave out (the sector's 5-degree edges) and the frames'
    // flux spread (measured: 0.92)
    let pixels = {
        let df = cmws::io::table::read_parquet(&table).unwrap();
        let c = df.column("pixels").unwrap().i64().unwrap().clone();
        (0..c.len())
            .map(|i| c.get(i).unwrap() as f64)
            .collect::<Vec<_>>()
    };
    let coadded =
        mean.iter().zip(&pixels).map(|(m, n)| m * n).sum::<f64>() / pixels.iter().sum::<f64>();
    let frames = super::f64_column(&out.join("frames.parquet"), "dark_hole_contrast");
    let per_frame = frames.iter().sum::<f64>() / frames.len() as f64;
    let ratio = coadded / per_frame;
    assert!(
        (0.75..1.25).contains(&ratio),
        "{coadded:.3e} / {per_frame:.3e}"
    );
}
