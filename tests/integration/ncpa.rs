//! `cmws ncpa`: the loop closed on the science frames of the ideal scenario (the result the
//! cMWS exists for, measured by the `contrast` stage on the frames), its archives reduced
//! again by `cmws reduce`, and the bad input it refuses.

use super::{cmws, f64_column, repo};
use predicates::prelude::*;
use serde_json::Value;

/// The ideal scenario shortened to `frames`, settled from `settled` s.
fn ncpa(out: &std::path::Path, frames: usize, settled: f64) -> assert_cmd::Command {
    let mut c = cmws();
    c.arg("ncpa")
        .arg(repo("data/scenarios/ncpa-ideal.toml"))
        .arg("--pipeline")
        .arg(repo("pipelines/ncpa-ideal.toml"))
        .args(["--frames", &frames.to_string()])
        .args(["--settled-after", &settled.to_string()])
        .arg("--out")
        .arg(out);
    c
}

#[test]
fn the_loop_on_the_ideal_scenario_deepens_the_dark_hole_to_the_designs_floor() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ncpa");
    // 12 s at 50 Hz: the loop settles in about 1 s (10 updates at gain 0.5), the last 8 s
    // (400 frames) are averaged
    ncpa(&out, 600, 4.0).assert().success();
    let exp: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("experiment.json")).unwrap())
            .unwrap();
    let f = |k: &str| exp[k].as_f64().unwrap_or(f64::NAN);
    let run = |name: &str, k: &str| {
        exp["runs"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["run"] == name)
            .and_then(|r| r[k].as_f64())
            .unwrap_or(f64::NAN)
    };
    let (open, closed, floor) = (
        run("open", "settled_contrast"),
        run("closed", "settled_contrast"),
        f("design_floor"),
    );
    // the bounds: at least 30x, and within 2x of `design build`'s dark-hole mean
    assert!(
        f("improvement") >= 30.0,
        "improvement {} (open {open:.3e}, closed {closed:.3e})",
        f("improvement")
    );
    assert!(
        closed < 2.0 * floor,
        "closed {closed:.3e}, floor {floor:.3e}"
    );
    // no sensor of these modes beats the oracle's perfect correction of them (within the
    // errors of the two settled means)
    let (k, ke) = (f("oracle_improvement"), f("oracle_improvement_error"));
    let (c, ce) = (f("improvement"), f("improvement_error"));
    assert!(
        c <= k + 3.0 * (ke * ke + ce * ce).sqrt(),
        "closed {c} +/- {ce}, oracle {k} +/- {ke}"
    );
    // the residual the loop leaves in the sensed modes is a small part of what it found
    assert!(run("closed", "settled_sensed_rms") < 0.1 * run("open", "settled_sensed_rms"));
    for name in ["open", "closed", "oracle"] {
        for file in [
            "loop.parquet",
            "truth.parquet",
            "seeing.fits",
            "scenario.toml",
        ] {
            assert!(out.join(name).join(file).is_file(), "{name}/{file}");
        }
    }
    for file in [
        "contrast_time.png",
        "radial_contrast.png",
        "residual_time.png",
        "radial.parquet",
        "report.html",
        "report.md",
    ] {
        assert!(out.join(file).is_file(), "{file}");
    }
    // the closed run is a normal archive: `cmws reduce` with the same pipeline reads the
    // same dark hole from its frames as the loop did while they were made
    let reduced = dir.path().join("reduced");
    cmws()
        .arg("reduce")
        .arg(repo("pipelines/ncpa-ideal.toml"))
        .arg("--input")
        .arg(out.join("closed"))
        .arg("--out")
        .arg(&reduced)
        .assert()
        .success();
    let from_reduce = f64_column(&reduced.join("frames.parquet"), "dark_hole_contrast");
    let from_loop = f64_column(&out.join("closed/loop.parquet"), "dark_hole_contrast");
    assert_eq!(from_reduce.len(), from_loop.len());
    for (a, b) in from_reduce.iter().zip(&from_loop) {
        assert!((a - b).abs() <= 1e-12 * b.abs(), "{a} vs {b}");
    }
}

/// The ideal scenario with `from` replaced by `to`, written into `dir`; its design path made
/// absolute.
fn scenario_with(dir: &std::path::Path, from: &str, to: &str) -> std::path::PathBuf {
    scenario_of("ncpa-ideal", dir, from, to)
}

/// The shipped scenario `name` with `from` replaced by `to`, written into `dir`; its design
/// path made absolute.
fn scenario_of(name: &str, dir: &std::path::Path, from: &str, to: &str) -> std::path::PathBuf {
    let file = repo(&format!("data/scenarios/{name}.toml"));
    let text = std::fs::read_to_string(file).unwrap();
    assert!(text.contains(from), "fixture `{from}` not in the scenario");
    let designs = repo("data/designs");
    let text = text
        .replace(from, to)
        .replace("\"../designs/", &format!("\"{}/", designs.display()));
    let path = dir.join("scenario.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn refused(scenario: &std::path::Path, pipeline: &std::path::Path, expect: &[&str]) {
    let dir = scenario.parent().unwrap();
    let out = dir.join("out");
    let mut pred = predicate::str::contains(expect[0]).boxed();
    for e in &expect[1..] {
        pred = pred.and(predicate::str::contains(*e)).boxed();
    }
    cmws()
        .arg("ncpa")
        .arg(scenario)
        .arg("--pipeline")
        .arg(pipeline)
        .args(["--frames", "20", "--settled-after", "0.1", "--out"])
        .arg(&out)
        .assert()
        .code(2)
        .stderr(pred);
    assert!(!out.exists(), "partial output left behind");
}

#[test]
fn a_loop_refuses_a_bad_gain_update_interval_design_or_pipeline() {
    let pipeline = repo("pipelines/ncpa-ideal.toml");
    let dir = tempfile::tempdir().unwrap();
    let s = scenario_with(dir.path(), "gain = 0.5 ", "gain = 2.5 ");
    refused(
        &s,
        &pipeline,
        &["scenario.toml", "loop.gain", "2.5", "between 0 and 2"],
    );
    let s = scenario_with(dir.path(), "gain = 0.5 ", "gain = 0.0 ");
    refused(&s, &pipeline, &["loop.gain", "0"]);
    let s = scenario_with(dir.path(), "update_frames = 5 ", "update_frames = 0 ");
    refused(&s, &pipeline, &["loop.update_frames", "0", "at least 1"]);
    let s = scenario_with(dir.path(), "delay_frames = 1 ", "delay_frames = 0 ");
    refused(&s, &pipeline, &["loop.delay_frames", "0"]);
    // a design without an APP has no dark hole to deepen
    let s = scenario_with(
        dir.path(),
        "cmws-zernike6-app180-compensated.toml",
        "hmws-zernike6.toml",
    );
    refused(&s, &pipeline, &["hmws-zernike6", "no APP"]);
    // a pipeline whose stages do not reconstruct
    let s = scenario_with(dir.path(), "gain = 0.5 ", "gain = 0.5 ");
    let text = std::fs::read_to_string(&pipeline).unwrap();
    let no_photometry = text
        .replace("[[stage]]\nkind = \"photometry\"\n", "")
        .replace(
            "\"../data/designs/",
            &format!("\"{}/", repo("data/designs").display()),
        );
    assert_ne!(no_photometry, text);
    let p = dir.path().join("pipeline.toml");
    std::fs::write(&p, no_photometry).unwrap();
    refused(&s, &p, &["pipeline.toml", "photometry"]);
}

#[test]
fn a_loop_makes_the_same_bytes_on_one_thread_as_on_all() {
    let dir = tempfile::tempdir().unwrap();
    let run = |threads: Option<&str>, out: &std::path::Path| {
        let mut c = cmws();
        if let Some(n) = threads {
            c.args(["--threads", n]);
        }
        c.arg("ncpa")
            .arg(repo("data/scenarios/ncpa-ideal.toml"))
            .arg("--pipeline")
            .arg(repo("pipelines/ncpa-ideal.toml"))
            .args([
                "--runs",
                "closed",
                "--frames",
                "24",
                "--settled-after",
                "0.1",
            ])
            .arg("--out")
            .arg(out)
            .assert()
            .success();
    };
    let (one, all) = (dir.path().join("one"), dir.path().join("all"));
    run(Some("1"), &one);
    run(None, &all);
    // the frames, their truth and the telemetry: the batches of an update are made in
    // parallel, their results taken in frame order
    for file in [
        "closed/seeing.fits",
        "closed/truth.parquet",
        "closed/loop.parquet",
    ] {
        let (a, b) = (
            std::fs::read(one.join(file)).unwrap(),
            std::fs::read(all.join(file)).unwrap(),
        );
        assert!(a == b, "{file} differs between 1 thread and all");
    }
}

#[test]
fn the_fourier_zone_sensor_clears_its_zone_of_the_realistic_static_aberrations() {
    // the realistic NCPA (0.12 rad over Noll 4-91) without the post-AO residual, whose
    // halo would otherwise set the zone's floor: 10 s, the last 6 s (300 frames) averaged
    let dir = tempfile::tempdir().unwrap();
    let atmosphere = "[atmosphere]\n# the post-AO residual of cmws-ncpa.toml: Kolmogorov of D/r0 = 0.2 at 650 nm\nseeing_arcsec = 0.0035\nouter_scale_m = 20.0\nwind_speed_m_s = 10.0\nwind_direction_deg = 0.0\nscreen_length_px = 16384\n";
    let scenario = scenario_of("ncpa-realistic-fourier", dir.path(), atmosphere, "");
    let out = dir.path().join("out");
    cmws()
        .arg("ncpa")
        .arg(&scenario)
        .arg("--pipeline")
        .arg(repo("pipelines/ncpa-realistic-fourier.toml"))
        .args(["--frames", "500", "--settled-after", "4"])
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let exp: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("experiment.json")).unwrap())
            .unwrap();
    let zone = &exp["zone"];
    let (closed, oracle) = (
        zone["improvement"].as_f64().unwrap(),
        zone["oracle_improvement"].as_f64().unwrap(),
    );
    println!("zone: closed {closed:.2}x, oracle {oracle:.2}x");
    // the oracle (the ten modes corrected perfectly) clears the zone: 37x over 30 s, the
    // issue's aim 10x; the whole 2.7-6 lambda/D hole, fed by far more frequencies, only
    // 1.27x, so a zone measure that fell back to the hole's would fail here
    assert!(oracle >= 10.0, "oracle {oracle}");
    let hole = exp["oracle_improvement"].as_f64().unwrap();
    assert!(hole < 0.3 * oracle, "hole {hole}, zone {oracle}");
    // the sensor's loop: 9.9x over 30 s, held back by its linear crosstalk from the
    // unsensed aberrations (up to 0.011 rad a mode, the design model's to 0.0008 rad:
    // reports/VALIDATION.md); 5x is far above what a loop that did not sense the zone's
    // modes, or corrected them with the wrong sign (below 1x), gives
    assert!(closed >= 5.0, "closed {closed}");
    // the zone is in the telemetry and the summary, beside the design's own floor there
    let floor = zone["design_floor"].as_f64().unwrap();
    assert!(floor > 0.0 && floor < 1e-5, "{floor}");
    let z = f64_column(&out.join("closed/loop.parquet"), "zone_contrast");
    assert_eq!(z.len(), 500);
}
