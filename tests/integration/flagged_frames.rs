//! Frames that look wrong are reduced, flagged with their reason and kept out of the stacks,
//! never silently used: a pixel beyond the camera's range, a flux far from its neighbours',
//! a stacking key that is there but not a number.

use super::{cmws, repo};
use cmws::io::fits::{write_cube, Key};
use cmws::io::frames::FitsCube;
use std::path::{Path, PathBuf};

/// The frame rows' `reason` column of the reduction in `dir`.
fn reasons(dir: &Path) -> Vec<String> {
    let df = cmws::io::table::read_parquet(&dir.join("frames.parquet")).unwrap();
    let ca = df.column("reason").unwrap().str().unwrap().clone();
    (0..ca.len())
        .map(|i| ca.get(i).unwrap_or("").to_string())
        .collect()
}

/// A focus scan of 24 frames per position at `dir/scan`.
fn scan(dir: &Path) -> PathBuf {
    let arch = dir.join("scan");
    cmws()
        .arg("simulate")
        .arg(repo("data/scenarios/defocus-scan.toml"))
        .args(["--full", "--frames", "24", "--out"])
        .arg(&arch)
        .assert()
        .success();
    arch
}

/// `cmws reduce` of the focus-scan pipeline (one focus position: no fit) on `input`.
fn reduce(input: &Path, out: &Path) {
    super::reduce_cmd("defocus-scan.toml", input, out)
        .args(["--set", "register.geometry_frames=4", "--skip", "focus-fit"])
        .assert()
        .success();
}

#[test]
fn a_cube_whose_data_lost_or_gained_bytes_is_refused_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let arch = scan(dir.path());
    let clean = std::fs::read(arch.join("focus_04.fits")).unwrap();
    let data: usize = 24 * 256 * 256 * 2;
    // the data end the file, padded to whole 2880-byte blocks
    let data_start = clean.len() - data.div_ceil(2880) * 2880;
    let out = dir.path().join("never");
    let refused = |bytes: &[u8], says: &str| {
        let bad = dir.path().join("bad").join("focus_04.fits");
        std::fs::create_dir_all(bad.parent().unwrap()).unwrap();
        std::fs::write(&bad, bytes).unwrap();
        let a = super::reduce_cmd("defocus-scan.toml", bad.parent().unwrap(), &out)
            .args(["--set", "register.geometry_frames=4", "--skip", "focus-fit"])
            .assert()
            .code(2);
        let err = String::from_utf8_lossy(&a.get_output().stderr).into_owned();
        assert!(err.contains("focus_04.fits") && err.contains(says), "{err}");
        assert!(!out.exists());
    };
    // one byte slipped into frame 16's pixels: every later 16-bit pixel is read across two
    // (before: frames 16-23 flagged by their flux, the file reduced; with the slip at frame
    // 1, a geometry fitted to frame 0 alone, 0.9 degrees and 2 % of scale off)
    for frame in [16, 1] {
        let mut bytes = clean.clone();
        bytes.insert(data_start + (frame * 256 * 256 + 128 * 256) * 2 + 1, 0x5a);
        refused(
            &bytes,
            "1 byte longer than its header's data and their padding",
        );
    }
    // a byte lost: the padding is 2880 - (data mod 2880) bytes, so lose more than that
    let pad = data.div_ceil(2880) * 2880 - data;
    let mut bytes = clean.clone();
    bytes.drain(data_start + 1000..data_start + 1000 + pad + 1);
    refused(&bytes, "1 byte short of the data its header describes");
    // the final padding alone missing is read (some writers leave it off)
    let unpadded = dir.path().join("unpadded");
    std::fs::create_dir_all(&unpadded).unwrap();
    std::fs::write(unpadded.join("focus_04.fits"), &clean[..data_start + data]).unwrap();
    super::reduce_cmd("defocus-scan.toml", &unpadded, &dir.path().join("read"))
        .args(["--set", "register.geometry_frames=4", "--skip", "focus-fit"])
        .assert()
        .success();
}

#[test]
fn corrupt_frames_are_flagged_with_their_reason_and_the_rest_are_not() {
    let dir = tempfile::tempdir().unwrap();
    let arch = scan(dir.path());
    let mut planes = FitsCube::open(&arch.join("focus_04.fits"))
        .unwrap()
        .read(0, 24)
        .unwrap()
        .iter()
        .map(cmws::io::pixels::Pixels::to_f64)
        .collect::<Vec<_>>();
    // one pixel a 12-bit camera cannot read, outside every aperture: it moved the flux by
    // 38 % and the Strehl from 0.50 to 0.36 with exit 0 before
    planes[5][[3, 200]] = 60000.0;
    // a frame with 40 % more light than its neighbours (above the offset), the star's peak
    // still under saturation
    planes[11].mapv_inplace(|v| 64.0 + (v - 64.0) * 1.4);
    // a frame whose star is sharper than the design allows: its core (the 5 x 5 pixels
    // about the zeroth order's peak, ~700 ADU) three times as bright, a Strehl of about 1.5
    // where a hologram's ceiling is 1 (a hot cluster, or a frame another camera mode wrote)
    for y in 126..131 {
        for x in 126..131 {
            let v = &mut planes[19][[y, x]];
            *v = 64.0 + (*v - 64.0) * 3.0;
        }
    }
    let keys = [
        Key::Float("SAMPLING", 4.0, "px per lambda/D"),
        Key::Float("EXPTIME", 0.02, "s"),
        Key::Float("FOCUSPOS", 0.0, "mm"),
    ];
    let input = dir.path().join("input");
    std::fs::create_dir(&input).unwrap();
    write_cube(&input.join("a.fits"), &planes, &keys).unwrap();
    // the same frames in a second file whose stacking key is not a number
    let mut odd = keys.to_vec();
    odd[2] = Key::Str("FOCUSPOS", "unknown".into(), "mm");
    write_cube(&input.join("b.fits"), &planes[..2], &odd).unwrap();
    // and in a third without the key, which joins no stack but is not suspect (a lab's
    // unaberrated reference has no SLM setting to stack by)
    write_cube(&input.join("c.fits"), &planes[..2], &keys[..2]).unwrap();
    let out = dir.path().join("reduced");
    reduce(&input, &out);
    let r = reasons(&out);
    assert_eq!(r.len(), 28);
    assert!(
        r[5].contains("pixels at or above saturation_adu 4095") && r[5].contains("60000"),
        "{}",
        r[5]
    );
    assert!(r[11].contains("x its block's median"), "{}", r[11]);
    assert!(
        r[19].contains("above the design's ceiling 1.000"),
        "{}",
        r[19]
    );
    for k in [24, 25] {
        assert!(
            r[k].contains("FOCUSPOS = unknown is not a finite number"),
            "{}",
            r[k]
        );
    }
    // and the frames a cosmic ray saturated in the simulation itself, by its truth
    let truth = cmws::io::table::read_parquet(&arch.join("truth.parquet")).unwrap();
    let files = truth.column("file").unwrap().str().unwrap().clone();
    let hits = truth
        .column("saturated_pixels")
        .unwrap()
        .cast(&polars::prelude::DataType::Float64)
        .unwrap();
    let hits = hits.f64().unwrap();
    let mut expected: Vec<usize> = (0..files.len())
        .filter(|&i| files.get(i) == Some("focus_04.fits"))
        .enumerate()
        .filter(|&(_, i)| hits.get(i).unwrap() > 0.0)
        .map(|(k, _)| k)
        .chain([5, 11, 19, 24, 25])
        .collect();
    expected.sort_unstable();
    expected.dedup();
    for &k in &expected {
        if ![5, 11, 19, 24, 25].contains(&k) {
            assert!(r[k].contains("saturation_adu"), "{}", r[k]);
        }
    }
    let flagged: Vec<usize> = (0..28).filter(|&k| !r[k].is_empty()).collect();
    assert_eq!(flagged, expected, "{r:?}");
}
