//! The `contrast` stage against the definition it measures, computed here from the raw
//! frames without the stage's code: the zero level from the camera's bias and dark, the hole
//! about the star's optical axis (the simulation's, moved by the frame's true tip and tilt),
//! the copies' apertures left out, over the unaberrated PSF's on-axis intensity at the
//! frame's flux (the design model's peak per unit of its light on the detector).

use super::{cmws, f64_column, repo};
use cmws::io::fits;
use cmws::sensing::{Optics, Sensor};
use std::path::Path;

/// `cmws-ncpa` with `edits` applied to its text, written into `dir` (design path absolute).
fn ncpa_scenario(dir: &Path, edits: &[(&str, &str)]) -> std::path::PathBuf {
    let mut text = std::fs::read_to_string(repo("data/scenarios/cmws-ncpa.toml")).unwrap();
    for (from, to) in edits {
        assert!(
            text.contains(from),
            "fixture `{from}` not in cmws-ncpa.toml"
        );
        text = text.replace(from, to);
    }
    let text = text.replace(
        "\"../designs/",
        &format!("\"{}/", repo("data/designs").display()),
    );
    let p = dir.join("scenario.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn simulate(scenario: &Path, frames: usize, out: &Path) {
    cmws()
        .arg("simulate")
        .arg(scenario)
        .args(["--frames", &frames.to_string(), "--out"])
        .arg(out)
        .assert()
        .success();
}

fn reduce(input: &Path, out: &Path, set: &[&str]) -> std::path::PathBuf {
    let mut c = cmws();
    c.arg("reduce")
        .arg(repo("pipelines/cmws-ncpa.toml"))
        .arg("--input")
        .arg(input)
        .arg("--out")
        .arg(out);
    for s in set {
        c.args(["--set", s]);
    }
    c.assert().success();
    out.join("frames.parquet")
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn compensated() -> Sensor {
    Sensor::build(
        &cmws::design::Design::from_file(&repo(
            "data/designs/cmws-zernike6-app180-compensated.toml",
        ))
        .unwrap(),
    )
    .unwrap()
}

#[test]
fn unaberrated_noisy_frames_read_the_designs_floor() {
    let dir = tempfile::tempdir().unwrap();
    // no turbulence, no drift; 6.3x the light on a camera of 4 e- per ADU (the peak pixel near
    // 4.7e4 ADU), so that 100 frames measure the floor to ~2 % (read, photon and
    // quantisation noise of 2.4 e- per pixel over the hole's ~720 pixels)
    let scenario = ncpa_scenario(
        dir.path(),
        &[
            ("seeing_arcsec = 0.0035", "seeing_arcsec = 1e-9"),
            (
                "rad = [0.2, 0.15, 0.1, 0.08, 0.12, 0.05]",
                "rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
            ),
            ("magnitude = 6.0", "magnitude = 4.0"),
            ("gain_e_per_adu = 1.0", "gain_e_per_adu = 4.0"),
        ],
    );
    let archive = dir.path().join("archive");
    simulate(&scenario, 100, &archive);
    // the camera's zero: 100 ADU of bias and 0.1 e- of dark at 4 e- per ADU
    let df = reduce(
        &archive,
        &dir.path().join("reduced"),
        &["detrend.offset=100.025"],
    );
    let c = f64_column(&df, "dark_hole_contrast");
    let mean = c.iter().sum::<f64>() / c.len() as f64;
    let sensor = compensated();
    let floor =
        cmws::sensing::dark_hole::measure(&sensor, sensor.design.app.as_ref().unwrap(), None)
            .mean_cmws;
    // the 10 %: the centroid's 0.4 px offset toward the APP core's bright side put the
    // hole 8-44 % too bright, the brightest pixel's normalisation moved it with the star's
    // sub-pixel place
    assert!(
        (mean / floor - 1.0).abs() < 0.1,
        "frames {mean:.3e}, design {floor:.3e}"
    );
    println!("unaberrated: frames {mean:.4e}, design {floor:.4e}");
}

#[test]
fn on_the_ncpa_frames_the_stage_reads_what_the_definition_gives() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = repo("data/scenarios/cmws-ncpa.toml");
    let archive = dir.path().join("archive");
    simulate(&scenario, 40, &archive);
    let df = reduce(&archive, &dir.path().join("reduced"), &[]);
    let stage = f64_column(&df, "dark_hole_contrast");
    let (shape, data) = fits::read_u16(&archive.join("seeing.fits")).unwrap();
    let (frames, ny, nx) = (shape[0], shape[1], shape[2]);
    let truth = archive.join("truth.parquet");
    let (tip, tilt) = (f64_column(&truth, "a_2"), f64_column(&truth, "a_3"));

    // the camera: 100 ADU of bias, 1 e- s^-1 of dark over 0.1 s, 1 e- per ADU
    let zero = 100.0 + 0.1;
    let sensor = compensated();
    let app = sensor.design.app.clone().unwrap();
    let q = 4.0;
    // the unaberrated PSF's on-axis intensity per unit of its light on this detector
    let point = cmws::optics::focal::FocalGrid {
        q,
        x0: 0,
        y0: 0,
        nx: 1,
        ny: 1,
    };
    let detector = cmws::optics::focal::FocalGrid {
        q,
        x0: -(nx as i64 / 2),
        y0: -(ny as i64 / 2),
        nx,
        ny,
    };
    let peak_per_flux = sensor.psf(None, &point, Optics::Full)[[0, 0]]
        / sensor.psf(None, &detector, Optics::Full).sum();
    let (copies, r_copy) = (sensor.aperture_centres_lod(), sensor.aperture_radius_lod());
    let mut ratios = Vec::new();
    for k in 0..frames {
        let img = &data[k * ny * nx..(k + 1) * ny * nx];
        let flux: f64 = img.iter().map(|&v| v as f64 - zero).sum();
        // 1 rad RMS of Noll 2 (3) moves the image 2/pi lambda/D along x (y)
        let star = (
            (nx / 2) as f64 + tip[k] * 2.0 * q / std::f64::consts::PI,
            (ny / 2) as f64 + tilt[k] * 2.0 * q / std::f64::consts::PI,
        );
        let (mut sum, mut n) = (0.0, 0usize);
        for y in 0..ny {
            for x in 0..nx {
                let u = ((x as f64 - star.0) / q, (y as f64 - star.1) / q);
                let in_hole = app.in_dark_hole(u.0, u.1)
                    && copies.iter().all(|c| (u.0 - c.0).hypot(u.1 - c.1) > r_copy);
                if in_hole {
                    sum += img[y * nx + x] as f64 - zero;
                    n += 1;
                }
            }
        }
        let independent = sum / n as f64 / (flux * peak_per_flux);
        ratios.push(stage[k] / independent);
    }
    let m = median(ratios.clone());
    println!(
        "stage / independent: median {m:.4}, first {:?}",
        &ratios[..5]
    );
    // the 5 %; a zero level 0.1 ADU off (the stage's or this one's) moves the ratio
    // by 0.1 ADU over the hole's ~0.5 ADU, 20 %
    assert!((m - 1.0).abs() < 0.05, "median ratio {m}");
}
