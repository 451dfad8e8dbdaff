//! The pipeline end to end on the simulator's own archives: the focus scan, the lab
//! calibration, determinism over thread counts, reruns, and bad input.

use super::calibrate::empirical;
use super::config::{Overrides, PipelineConfig};
use super::inputs::resolve;
use super::runner::{reduce, run_frames, Outcome, RunOptions};
use super::PipelineError;
use crate::io::json::{from_text, to_text};
use crate::io::table::read_parquet;
use crate::products::archive::{simulate, Format};
use crate::products::schema::{ConfigJson, GeometryJson, ReductionManifest, ResponseJson};
use crate::reduce::analysis::atmosphere::AtmosphereSummary;
use crate::reduce::analysis::focus_fit::FocusFitSummary;
use crate::reduce::analysis::spectral::SpectralSummary;
use crate::sim::scenario::Scenario;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn archive(scenario: &str, frames: usize, out: &Path, edit: impl FnOnce(&mut Scenario)) {
    let mut sc = Scenario::from_file(&root().join("data/scenarios").join(scenario), false).unwrap();
    sc.limit_frames(frames);
    edit(&mut sc);
    simulate(sc, out, Format::Fits, &|_| {}).unwrap();
}

/// A JSON product; a typed one must read back into its struct and write out as the same
/// text (a renamed or retyped field fails here).
fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap();
    match path.file_name().and_then(|n| n.to_str()) {
        Some("focus_fit.json") => round_trip::<FocusFitSummary>(path, &text),
        Some("atmosphere.json") => round_trip::<AtmosphereSummary>(path, &text),
        Some("spectral.json") => round_trip::<SpectralSummary>(path, &text),
        Some("geometry.json") => round_trip::<GeometryJson>(path, &text),
        Some("manifest.json") => round_trip::<ReductionManifest>(path, &text),
        Some("response.json") => round_trip::<ResponseJson>(path, &text),
        Some("config.json") => round_trip::<ConfigJson>(path, &text),
        _ => {}
    }
    serde_json::from_str(&text).unwrap()
}

fn round_trip<T: serde::Serialize + for<'de> serde::Deserialize<'de>>(path: &Path, text: &str) {
    let typed: T = from_text(text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(
        to_text(&typed),
        text,
        "{} does not round-trip",
        path.display()
    );
}

fn pipeline(name: &str) -> PipelineConfig {
    PipelineConfig::from_file(&root().join("pipelines").join(name), &Overrides::default()).unwrap()
}

/// A shipped pipeline with its text edited (paths stay relative to `pipelines/`).
fn edited(name: &str, edit: impl FnOnce(String) -> String) -> PipelineConfig {
    let text = std::fs::read_to_string(root().join("pipelines").join(name)).unwrap();
    PipelineConfig::from_toml(
        &edit(text),
        name,
        &root().join("pipelines"),
        &Overrides::default(),
    )
    .unwrap()
}

/// `cfg` without its focus fit, for tests whose claim is not the fit: its 256-screen seeing
/// curve is most of a test reduction's time.
fn without_fit(mut cfg: PipelineConfig) -> PipelineConfig {
    for s in cfg.stages.iter_mut() {
        if s.params::<super::config::FocusFitParams>().is_some() {
            s.skip = true;
        }
    }
    cfg
}

fn options(input: &Path, out: &Path, force: bool) -> RunOptions<'static> {
    RunOptions {
        inputs: Some(vec![input.to_path_buf()]),
        out: out.to_path_buf(),
        force,
        shard: None,
        on_start: &|_| {},
        on_chunk: &|_| {},
    }
}

fn f64s(df: &polars::prelude::DataFrame, c: &str) -> Vec<f64> {
    let ca = df.column(c).unwrap().f64().unwrap();
    (0..ca.len())
        .map(|i| ca.get(i).unwrap_or(f64::NAN))
        .collect()
}

fn strings(df: &polars::prelude::DataFrame, c: &str) -> Vec<String> {
    let ca = df.column(c).unwrap().str().unwrap();
    (0..ca.len())
        .map(|i| ca.get(i).unwrap_or("").to_string())
        .collect()
}

fn truth_by_file(dir: &Path, column: &str) -> Vec<(String, f64)> {
    let t = read_parquet(&dir.join("truth.parquet")).unwrap();
    let mut out: Vec<(String, f64, usize)> = Vec::new();
    for (f, x) in strings(&t, "file").into_iter().zip(f64s(&t, column)) {
        match out.iter_mut().find(|e| e.0 == f) {
            Some(e) => {
                e.1 += x;
                e.2 += 1;
            }
            None => out.push((f, x, 1)),
        }
    }
    out.into_iter().map(|(f, s, n)| (f, s / n as f64)).collect()
}

#[test]
fn a_seeing_free_focus_scan_gives_back_its_defocus_and_its_scale() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    // the shipped scan at its default size (20 frames per focus position), without the
    // atmosphere (under the scenario's 1" seeing the scale comes back, the next test, but
    // single positions do not to 0.05 rad in 0.4 s of frames: see pipelines/README.md)
    archive("defocus-scan.toml", 20, &arch, |s| s.turbulence = None);
    let out = dir.path().join("reduced");
    let cfg = pipeline("defocus-scan.toml");
    assert!(matches!(
        reduce(&cfg, &options(&arch, &out, false)).unwrap(),
        Outcome::Reduced { .. }
    ));
    let fit: serde_json::Value = read_json(&out.join("focus_fit.json"));
    let s = fit["fit"]["rad_per_mm"].as_f64().unwrap();
    // the scenario's 2.0 rad/mm; measured 1.983 (photon noise over 20 frames and the
    // ghosts: 2.007 from 300 frames per position without them, pipelines/README.md). Over
    // nine noise realisations (the scenario's seed and seeds 1-8) 1.983-2.076, mean 2.021,
    // sd 0.03: the bound is 3 sd and the ghosts' 1 % bias
    assert!((s / 2.0 - 1.0).abs() < 0.06, "fitted {s} rad/mm");
    // the geometry is solved on the sharpest file alone (the best-focused position): 4 px
    // per lambda0/D unrotated; measured 3.9955 and 0.045 deg (3.989-3.999 and -0.036 to
    // 0.065 deg over the nine realisations). A co-add of every position read -0.5 deg, the
    // copies' centroids walking with the scanned defocus. Bounds: the centroids of 8
    // frames' photon noise, well inside the 0.4 px an outer copy's aperture moved then
    let g = read_json(&out.join("geometry.json"));
    let scale = g["scale_px_per_lod"].as_f64().unwrap();
    let rotation = g["rotation_deg"].as_f64().unwrap();
    assert!((scale / 4.0 - 1.0).abs() < 0.004, "scale {scale}");
    assert!(rotation.abs() < 0.1, "rotation {rotation} deg");
    // the curve is drawn on the static aberration the best-focused stack senses: the
    // scenario's 0.2 rad of astigmatism (Noll 5), within the photon noise of 20 frames and
    // the cross-talk of that stack's own small defocus (measured 0.204)
    let astigmatism = fit["static_rad"]["5"].as_f64().unwrap();
    assert!((astigmatism - 0.2).abs() < 0.02, "static Z5 {astigmatism}");
    assert_eq!(
        fit["static_rad"]["4"].as_f64(),
        Some(0.0),
        "not the scanned mode"
    );
    let truth = truth_by_file(&arch, "a_4");
    for (p, (file, a)) in fit["positions"].as_array().unwrap().iter().zip(&truth) {
        let rec = p["recovered_rad"].as_f64();
        if a.abs() <= 1.0 + 1e-9 {
            // the 0.05 rad for |a| <= 1: at |a| = 1 the b = 1.5 design's curve has a
            // slope of 0.1, so this asks the readings for 0.005; over nine noise
            // realisations the error at |a| = 0.5 was 0.014 RMS (at most 0.027), at |a| = 1
            // 0.033 RMS (at most 0.066; 0.010 from 300 frames per position): 0.05 holds to
            // 0.5 rad, and 1 rad is held to 3 sd of its noise
            let rec = rec.unwrap();
            let bound = if a.abs() <= 0.5 + 1e-9 { 0.05 } else { 0.1 };
            assert!(
                (rec - a).abs() < bound,
                "{file}: truth {a:.3}, recovered {rec:.3}"
            );
        }
        let j = p["jitter_rad"].as_f64().unwrap();
        // the mask-jitter error of a stack, of the paper's order (0.04 rad per mode)
        assert!((0.002..0.1).contains(&j), "{file}: jitter {j}");
    }
    // the stack table's jitter errors over all modes average to the paper's order
    let jt = read_parquet(&out.join("jitter.parquet")).unwrap();
    let labels = ["4", "5", "6", "7", "8", "9"];
    let mut sum = (0.0, 0);
    for l in labels {
        for v in f64s(&jt, &format!("sigma_{l}")) {
            sum = (sum.0 + v, sum.1 + 1);
        }
    }
    let mean = sum.0 / sum.1 as f64;
    assert!((0.01..0.1).contains(&mean), "mean jitter error {mean}");
    // a second run with the same input and settings is skipped; forced, it redoes the work
    assert!(matches!(
        reduce(&cfg, &options(&arch, &out, false)).unwrap(),
        Outcome::UpToDate(_)
    ));
    assert!(matches!(
        reduce(&cfg, &options(&arch, &out, true)).unwrap(),
        Outcome::Reduced { .. }
    ));
}

#[test]
fn the_lab_archive_gives_an_empirical_g_that_matches_the_model() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("lab");
    archive("lab-calibration.toml", 6, &arch, |_| {});
    let cfg = pipeline("lab-calibration.toml");
    let red = run_frames(&cfg, resolve(&[arch]).unwrap(), &|_| {}).unwrap();
    let e = empirical(&red, 0.5).unwrap();
    assert_eq!(e.settings.len(), 12, "+-0.5 rad of six modes");
    for (m, d) in e.modes.iter().zip(&e.diagonal_difference) {
        // against the model fitted at the same +-0.5 rad settings: photon and read noise over
        // 6 frames, the ghosts; measured within 3 % but Z8, +8.9 %
        assert!(d.abs() < 0.1, "Z{m}: {d:+.3}");
    }
    // the design's own G (+-0.1 rad) is steeper: b = 1.5 rad bends the response within
    // +-0.5 rad, so a wide-swing lab calibration reads 7-24 % lower (this is the sensor, not
    // noise, and is why the comparison above refits the model at the lab's amplitudes)
    assert!(
        e.diagonal_difference_design.iter().all(|d| *d < 0.0),
        "{:?}",
        e.diagonal_difference_design
    );
}

#[test]
fn a_known_geometry_is_used_as_given() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    archive("defocus-scan.toml", 2, &arch, |_| {});
    let known =
        "geometry = { scale_px_per_lod = 4.0, rotation_deg = 0.25, offset_px = [128.0, 128.0] }";
    let cfg = without_fit(edited("defocus-scan.toml", |t| {
        t.replace(
            "geometry_frames = 8",
            &format!("geometry_frames = 8\n{known}"),
        )
    }));
    let out = dir.path().join("reduced");
    reduce(&cfg, &options(&arch, &out, false)).unwrap();
    let g = read_json(&out.join("geometry.json"));
    assert_eq!(g["scale_px_per_lod"].as_f64(), Some(4.0));
    // degrees to radians and back
    assert!(
        (g["rotation_deg"].as_f64().unwrap() - 0.25).abs() < 1e-12,
        "{g}"
    );
    assert_eq!(g["offset_px"], serde_json::json!([128.0, 128.0]));
    assert_eq!(g["source"], "as given");
    // config.json and manifest.json read back into their types (read_json checks them)
    assert_eq!(read_json(&out.join("config.json"))["response"], "simulated");
    assert_eq!(
        read_json(&out.join("manifest.json"))["product"],
        "reduction"
    );
}

#[test]
fn a_geometry_from_an_earlier_run_is_placed_on_this_runs_star() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    archive("defocus-scan.toml", 2, &arch, |_| {});
    let first = dir.path().join("first");
    reduce(
        &without_fit(pipeline("defocus-scan.toml")),
        &options(&arch, &first, false),
    )
    .unwrap();
    let solved = read_json(&first.join("geometry.json"));
    // an earlier run's geometry, turned, whose star sat elsewhere: its offset is not used
    let scale = solved["scale_px_per_lod"].as_f64().unwrap();
    let earlier = dir.path().join("earlier.json");
    let json = serde_json::json!({"scale_px_per_lod": scale, "rotation_deg": 0.25, "offset_px": [0.0, 0.0]});
    std::fs::write(&earlier, json.to_string()).unwrap();
    let cfg = without_fit(edited("defocus-scan.toml", |t| {
        t.replace(
            "geometry_frames = 8",
            &format!(
                "geometry_frames = 8\ngeometry_from = {:?}",
                earlier.display().to_string()
            ),
        )
    }));
    let out = dir.path().join("reduced");
    reduce(&cfg, &options(&arch, &out, false)).unwrap();
    let g = read_json(&out.join("geometry.json"));
    assert_eq!(g["scale_px_per_lod"].as_f64(), Some(scale));
    assert!(
        (g["rotation_deg"].as_f64().unwrap() - 0.25).abs() < 1e-12,
        "{g}"
    );
    assert!(
        g["source"].as_str().unwrap().ends_with("earlier.json"),
        "{g}"
    );
    assert_eq!(solved["source"], "solved on the co-add");
    // the star is found where the solved geometry anchored it: the same zeroth-order
    // centroid, re-centred from another start (five steps converge to well under 0.05 px)
    for i in 0..2 {
        let (a, b) = (
            g["offset_px"][i].as_f64().unwrap(),
            solved["offset_px"][i].as_f64().unwrap(),
        );
        assert!(
            (a - b).abs() < 0.05,
            "offset {i}: {a} against the solved {b}"
        );
    }
}

/// Every product but the processing log, byte for byte, from a run on one thread and one on
/// two, for three pipelines and their analyses (the focus fit, the co-add and its contrast,
/// the spectral bins and the atmospheric statistics): files of several chunks
/// (`chunk_frames = 5`, which divides no file's frames) with two in flight, and flux-outlier
/// blocks of 20 frames judged across the chunks' boundaries.
#[test]
fn every_product_is_the_same_on_one_and_two_threads() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        // the seeing curve with 32 screens: the claim is the order of its parallel sums, not
        // its accuracy
        ("defocus-scan", 22, "screens = 32\n"),
        ("cmws-ncpa", 66, ""),
        ("broadband-seeing", 66, ""),
    ];
    // the spectral model's screens and the Welch segments cut to the run's size: the
    // claim is the order of the sums, not their accuracy
    let smaller = |t: String| {
        t.replace("screens = 16", "screens = 2")
            .replace("welch_frames = 256", "welch_frames = 16\nscreens = 4")
    };
    for (name, frames, tail) in cases {
        let arch = dir.path().join(name);
        archive(&format!("{name}.toml"), frames, &arch, |_| {});
        let cfg = edited(&format!("{name}.toml"), |t| {
            let chunked = if t.contains("chunk_frames = 32") {
                t.replace("chunk_frames = 32", "chunk_frames = 5")
            } else {
                format!("chunk_frames = 5\n{t}")
            };
            smaller(chunked).replacen(
                "kind = \"detrend\"\n",
                "kind = \"detrend\"\nflux_outlier_frames = 20\n",
                1,
            ) + tail
        });
        assert_eq!(cfg.chunk_frames, 5);
        let run = |threads: usize| {
            let out = dir.path().join(format!("{name}-{threads}"));
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let outcome = pool.install(|| reduce(&cfg, &options(&arch, &out, true)).unwrap());
            let Outcome::Reduced { workers, .. } = outcome else {
                panic!("a fresh output is reduced");
            };
            assert_eq!(
                workers, threads,
                "the frame loop ran on the caller's pool size"
            );
            let mut files = std::collections::BTreeMap::new();
            for e in std::fs::read_dir(&out).unwrap() {
                let p = e.unwrap().path();
                let f = p.file_name().unwrap().to_string_lossy().into_owned();
                if f != crate::io::runlog::FILE {
                    files.insert(f, std::fs::read(&p).unwrap());
                }
            }
            files
        };
        let (one, two) = (run(1), run(2));
        assert_eq!(
            one.keys().collect::<Vec<_>>(),
            two.keys().collect::<Vec<_>>(),
            "{name}"
        );
        for (f, a) in &one {
            assert!(*a == two[f], "{name}: {f} differs between 1 and 2 threads");
        }
        // the analyses each case is there for ran
        let expected: &[&str] = match name {
            "defocus-scan" => &[
                "focus_fit.json",
                "coadd.fits",
                "jitter.parquet",
                "geometry.png",
            ],
            "cmws-ncpa" => &[
                "radial_contrast.parquet",
                "coadd.fits",
                "dark_hole_contrast.png",
            ],
            _ => &["spectral.json", "atmosphere.json"],
        };
        for f in expected {
            assert!(one.contains_key(*f), "{name}: no {f} in {:?}", one.keys());
        }
    }
}

#[test]
fn a_killed_run_leaves_nothing_and_the_rerun_completes() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    archive("defocus-scan.toml", 2, &arch, |_| {});
    let cfg = without_fit(pipeline("defocus-scan.toml"));
    let out = dir.path().join("reduced");
    // what a run killed mid-way leaves: its staging directory, under a process id that is gone
    let stale = dir.path().join(".reduced.partial-4000000");
    std::fs::create_dir(&stale).unwrap();
    std::fs::write(stale.join("frames.parquet"), "half").unwrap();
    reduce(&cfg, &options(&arch, &out, false)).unwrap();
    assert!(
        !stale.exists(),
        "the abandoned staging directory is cleared"
    );
    let first = std::fs::read(out.join("frames.parquet")).unwrap();
    // a complete earlier product is replaced whole
    reduce(&cfg, &options(&arch, &out, true)).unwrap();
    assert_eq!(first, std::fs::read(out.join("frames.parquet")).unwrap());
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

/// A hand-made cube with the keywords the focus-scan pipeline reads: SAMPLING, and the
/// FOCUSPOS it stacks by.
fn write_cube(path: &Path, planes: &[ndarray::Array2<f64>]) {
    use crate::io::fits::Key;
    crate::io::fits::write_cube(
        path,
        planes,
        &[
            Key::Float("SAMPLING", 4.0, ""),
            Key::Float("FOCUSPOS", 0.0, ""),
        ],
    )
    .unwrap();
}

#[test]
fn bad_frames_are_flagged_and_bad_files_stop_the_run_with_nothing_written() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    archive("defocus-scan.toml", 2, &arch, |_| {});
    let cfg = without_fit(pipeline("defocus-scan.toml"));
    // a cube with a NaN frame and an all-zero frame next to a good one
    let good = crate::io::frames::FitsCube::open(&arch.join("focus_04.fits"))
        .unwrap()
        .read(0, 1)
        .unwrap()
        .iter()
        .map(crate::io::pixels::Pixels::to_f64)
        .collect::<Vec<_>>();
    let mut nan = good[0].clone();
    nan[[10, 10]] = f64::NAN;
    let bad = dir.path().join("bad");
    std::fs::create_dir(&bad).unwrap();
    write_cube(
        &bad.join("mixed.fits"),
        &[good[0].clone(), nan, good[0].mapv(|_| 0.0)],
    );
    let out = dir.path().join("flagged");
    reduce(&cfg, &options(&bad, &out, false)).unwrap();
    let f = read_parquet(&out.join("frames.parquet")).unwrap();
    let flags = f.column("rejected").unwrap().bool().unwrap();
    let rejected: Vec<bool> = (0..flags.len()).map(|i| flags.get(i).unwrap()).collect();
    assert_eq!(rejected, [false, true, true]);
    let reasons = strings(&f, "reason");
    assert!(
        reasons[1].contains("1 non-finite pixels") && reasons[2].contains("every pixel is zero"),
        "{reasons:?}"
    );

    let fails = |input: &Path| -> String {
        let out = dir.path().join("never");
        let e = reduce(&cfg, &options(input, &out, true))
            .err()
            .expect("must fail");
        assert!(e.is_bad_input(), "{e}");
        assert!(!out.exists(), "no product after a failure");
        e.to_string()
    };
    // truncated FITS: the header survives, the data does not
    let trunc = dir.path().join("trunc.fits");
    let bytes = std::fs::read(arch.join("focus_00.fits")).unwrap();
    std::fs::write(&trunc, &bytes[..bytes.len() / 2]).unwrap();
    let e = fails(&trunc);
    assert!(e.contains("trunc.fits"), "{e}");
    // frames too small for the design
    let small = dir.path().join("small.fits");
    write_cube(
        &small,
        &[good[0].slice(ndarray::s![96..160, 96..160]).to_owned()],
    );
    let e = fails(&small);
    assert!(e.contains("small.fits") && e.contains("cannot hold"), "{e}");
    // an unreadable MCAP
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"\x89MCAP0\r\nnot really").unwrap();
    let e = fails(&junk);
    assert!(e.contains("junk.mcap") && e.contains("MCAP"), "{e}");
    // a pipeline file with an unknown stage
    let text = std::fs::read_to_string(root().join("pipelines/defocus-scan.toml")).unwrap();
    let e = PipelineConfig::from_toml(
        &text.replace("kind = \"jitter\"", "kind = \"jiter\""),
        "x.toml",
        &root().join("pipelines"),
        &Overrides::default(),
    )
    .unwrap_err();
    assert!(
        matches!(e, PipelineError::Invalid { .. }) && e.to_string().contains("jiter"),
        "{e}"
    );
}

#[test]
fn a_dark_frame_and_a_bad_pixel_mask_are_applied() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    // without cosmic rays (3e4 e- at 4 e-/ADU saturate, and would flag a frame at random)
    archive("defocus-scan.toml", 2, &arch, |s| {
        s.detector.cosmic_ray_rate_hz = 0.0
    });
    // the camera's electronic offset as a master dark (bias 64 ADU + 20 e/s x 20 ms / 4 e/ADU)
    let dark = dir.path().join("dark.fits");
    let shape = (256, 256);
    crate::io::fits::write_image(&dark, &ndarray::Array2::from_elem(shape, 64.1), &[]).unwrap();
    // a hot pixel in the Z4+ aperture's neighbourhood and one in a corner
    let mut raw = crate::io::frames::FitsCube::open(&arch.join("focus_04.fits"))
        .unwrap()
        .read(0, 2)
        .unwrap()
        .iter()
        .map(crate::io::pixels::Pixels::to_f64)
        .collect::<Vec<_>>();
    let hot = (60usize, 30usize);
    for p in &mut raw {
        p[hot] = 4095.0;
    }
    let input = dir.path().join("hot");
    std::fs::create_dir(&input).unwrap();
    write_cube(&input.join("hot.fits"), &raw);
    let mut mask = ndarray::Array2::<f64>::zeros(shape);
    mask[hot] = 1.0;
    mask[[0, 0]] = 1.0;
    let bad = dir.path().join("bad.fits");
    crate::io::fits::write_image(&bad, &mask, &[]).unwrap();
    let overrides = Overrides {
        set: vec![
            (
                "detrend".into(),
                "dark".into(),
                format!("\"{}\"", dark.display()),
            ),
            (
                "detrend".into(),
                "bad_pixels".into(),
                format!("\"{}\"", bad.display()),
            ),
            ("detrend".into(), "offset".into(), "0.0".into()),
        ],
        skip: vec![],
    };
    let cfg =
        PipelineConfig::from_file(&root().join("pipelines/defocus-scan.toml"), &overrides).unwrap();
    let red = run_frames(
        &cfg,
        resolve(std::slice::from_ref(&input)).unwrap(),
        &|_| {},
    )
    .unwrap();
    // the same frames with the same offset as a single level and no mask (and no
    // saturation level: unmasked, the hot pixel at full scale flags every frame, and the
    // geometry has no frame to be solved on)
    let fixed = Overrides {
        set: vec![
            ("detrend".into(), "offset".into(), "64.1".into()),
            ("detrend".into(), "saturation_adu".into(), "65535".into()),
        ],
        skip: vec![],
    };
    let cfg =
        PipelineConfig::from_file(&root().join("pipelines/defocus-scan.toml"), &fixed).unwrap();
    let plain = run_frames(&cfg, resolve(&[input]).unwrap(), &|_| {}).unwrap();
    for ((a, b), img) in red.archive.rows.iter().zip(&plain.archive.rows).zip(&raw) {
        assert!(a.rejection.is_none(), "{:?}", a.rejection);
        // repairing takes out the hot pixel's excess over its neighbours' median; the corner
        // pixel's repair moves the total by read noise (5 ADU) at most a few times over
        let mut around: Vec<f64> = (-1i64..=1)
            .flat_map(|dy| (-1i64..=1).map(move |dx| (dy, dx)))
            .filter(|&d| d != (0, 0))
            .map(|(dy, dx)| img[[(hot.0 as i64 + dy) as usize, (hot.1 as i64 + dx) as usize]])
            .collect();
        around.sort_by(f64::total_cmp);
        let excess = 4095.0 - 0.5 * (around[3] + around[4]);
        let flux = |r: &crate::reduce::stage::FrameRecord| {
            r.get::<crate::reduce::stages::detrend::Flux>().unwrap().0
        };
        let removed = flux(b) - flux(a);
        assert!(
            (removed - excess).abs() < 40.0,
            "removed {removed}, hot excess {excess}"
        );
    }
}

#[test]
fn the_focus_scan_under_seeing_needs_the_seeing_curve() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    // the shipped scan as it is: 1" seeing (D/r0 ~ 3 at 650 nm), 20 frames per position
    archive("defocus-scan.toml", 20, &arch, |_| {});
    let out = dir.path().join("reduced");
    reduce(&pipeline("defocus-scan.toml"), &options(&arch, &out, false)).unwrap();
    let fit: serde_json::Value = read_json(&out.join("focus_fit.json"));
    let s = fit["fit"]["rad_per_mm"].as_f64().unwrap();
    let clean = fit["fit_diffraction_limited_curve"]["rad_per_mm"]
        .as_f64()
        .unwrap();
    // the halo's dilution: the diffraction-limited curve reads the scale ~half (0.98)
    assert!(
        clean < 0.8 * s,
        "seeing makes the difference: {clean} vs {s}"
    );
    assert!((s - 2.0).abs() < (clean - 2.0).abs(), "{s} vs {clean}");
    // The 3 % is not reached under seeing at this size: 20 frames (0.4 s, 7.6 D of
    // frozen flow) leave each position's own mean defocus 0.1-0.2 rad off the commanded
    // one, and the ensemble curve is not the one realisation the frames see. Measured
    // 1.77 rad/mm on the shipped seed (whose true means over the five |a| <= 1 rad
    // positions have a slope of 1.78 themselves) and 1.93-2.08 on four other seeds; the
    // bound is that spread, not the target (see pipelines/README.md)
    assert!((s / 2.0 - 1.0).abs() < 0.25, "fitted {s} rad/mm");
    // Each position's recovered defocus carries its statistical error (the stack's standard
    // error, allowing for consecutive frames' correlation, and the curve's own Monte-Carlo
    // error, through the curve's slope), and the simulation's truth beside it. Twenty
    // frames' readings scatter by 0.2-0.3 around their mean, so the errors are 0.11-0.27
    // rad at |a| <= 1 (measured): a bound of 0.05 rad there is below the stacks' own noise.
    // The recovered values sit within 2.5 of their errors of the truth (measured at most
    // 0.45 of them on this seed, 0.75 over five seeds), and the curve's points within 0.01
    // of their ensemble's (256 screens with matched low orders: 0.0012 at focus, 0.0025 at
    // |a| = 1). An error over 0.4 rad would say nothing
    let curve_errors = fit["curve"]["reading_error_rad"].as_array().unwrap();
    assert!(curve_errors
        .iter()
        .all(|e| (1e-5..0.01).contains(&e.as_f64().unwrap())));
    for p in fit["positions"].as_array().unwrap() {
        let t = p["true_rad"].as_f64().unwrap();
        let (Some(rec), true) = (p["recovered_rad"].as_f64(), t.abs() <= 1.0) else {
            continue;
        };
        let e = p["recovered_error_rad"].as_f64().unwrap();
        assert!((0.02..0.4).contains(&e), "error {e} at {t:.3}");
        assert!(
            (rec - t).abs() < 2.5 * e,
            "recovered {rec:.3} +- {e:.3} for {t:.3}"
        );
        let diff = p["recovered_minus_true_rad"].as_f64().unwrap();
        assert!((diff - (rec - t)).abs() < 1e-12);
    }
}

#[test]
fn shards_merged_give_the_tables_of_a_single_run() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    archive("defocus-scan.toml", 5, &arch, |_| {});
    let text = std::fs::read_to_string(root().join("pipelines/defocus-scan.toml")).unwrap();
    // stacks per focus position, and time windows of 0.07 s that straddle the files (5
    // frames of 20 ms each)
    let windows = text.replace("by = \"FOCUSPOS\"", "window_s = 0.07");
    for (name, text) in [("focus", text.clone()), ("windows", windows)] {
        // shards are not fitted: the single run's fit is not what is compared
        let cfg = without_fit(
            PipelineConfig::from_toml(
                &text,
                name,
                &root().join("pipelines"),
                &Overrides::default(),
            )
            .unwrap(),
        );
        let single = dir.path().join(format!("{name}-single"));
        reduce(&cfg, &options(&arch, &single, false)).unwrap();
        let mut parts = Vec::new();
        for i in 1..=3 {
            let out = dir.path().join(format!("{name}-shard{i}"));
            let mut o = options(&arch, &out, false);
            o.shard = Some(super::shard::Shard { index: i, count: 3 });
            reduce(&cfg, &o).unwrap();
            parts.push(out);
        }
        let merged = dir.path().join(format!("{name}-merged"));
        // in any order
        parts.reverse();
        super::merge::merge(&parts, &merged, false).unwrap();
        for t in ["frames", "stacks", "jitter"] {
            let a = read_parquet(&single.join(format!("{t}.parquet"))).unwrap();
            let b = read_parquet(&merged.join(format!("{t}.parquet"))).unwrap();
            assert!(
                a.equals_missing(&b),
                "{name}: {t}.parquet differs\n{a}\n{b}"
            );
        }
        // a missing shard is refused
        let e = super::merge::merge(&parts[..2], &dir.path().join("never"), false).unwrap_err();
        assert!(
            e.to_string().contains("missing") || e.to_string().contains("of 3"),
            "{e}"
        );
    }
}

#[test]
fn a_seeing_run_gets_its_atmospheric_statistics() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    archive("defocus-scan.toml", 20, &arch, |_| {});
    let cfg = without_fit(edited("defocus-scan.toml", |t| {
        t + "\n[[stage]]\nkind = \"atmosphere\"\nwelch_frames = 16\n"
    }));
    let out = dir.path().join("reduced");
    reduce(&cfg, &options(&arch, &out, false)).unwrap();
    let a: serde_json::Value = read_json(&out.join("atmosphere.json"));
    let c = &a["correlation_sigma_cmws_sigma_s"];
    let (rho, lo, hi) = (
        c["rho"].as_f64().unwrap(),
        c["low"].as_f64().unwrap(),
        c["high"].as_f64().unwrap(),
    );
    assert!(lo < rho && rho < hi && hi <= 1.0 && lo >= -1.0, "{c}");
    // one pair per accepted frame: of 180, those a cosmic ray saturated are flagged
    let f = read_parquet(&out.join("frames.parquet")).unwrap();
    let rejected = f
        .column("rejected")
        .unwrap()
        .bool()
        .unwrap()
        .sum()
        .unwrap_or(0) as u64;
    let truth = read_parquet(&arch.join("truth.parquet")).unwrap();
    let hits = truth.column("saturated_pixels").unwrap();
    let hits = hits.cast(&polars::prelude::DataType::Float64).unwrap();
    let hit = hits
        .f64()
        .unwrap()
        .into_no_null_iter()
        .filter(|&n| n > 0.0)
        .count() as u64;
    assert_eq!(rejected, hit);
    assert_eq!(c["pairs"].as_u64().unwrap(), 180 - rejected);
    // the least-squares line passes through the means
    let (mx, my) = (
        a["mean_sigma_cmws_rad"].as_f64().unwrap(),
        a["mean_sigma_s_rad"].as_f64().unwrap(),
    );
    let (k, b) = (
        c["slope"].as_f64().unwrap(),
        c["intercept"].as_f64().unwrap(),
    );
    assert!((b + k * mx - my).abs() < 1e-9, "{c}");
    // through a focus scan sigma_cMWS hardly moves (measured rho ~ 0): the b = 1.5 design
    // saturates at ~0.5 rad of defocus while sigma_S follows the defocus; and seeing
    // dilutes every reading, so the sensor reads less than the true error in its modes
    assert!(
        mx < a["truth"]["mean_true_sensed_rad"].as_f64().unwrap(),
        "{a}"
    );
    let share = a["kolmogorov_share_of_sensed_modes"].as_f64().unwrap();
    assert!((share - 0.81).abs() < 0.01, "{share}");
    let m = &a["modal_spectrum"];
    assert!(
        m["d_over_r0"].as_f64().unwrap() > 0.0 && m["pupil_diameter_m"].as_f64() == Some(0.423)
    );
    assert!(a["truth"]["correlation_sigma_cmws_true_sensed"]["rho"]
        .as_f64()
        .is_some());
    for f in [
        "atmosphere_density.png",
        "modal_power.png",
        "temporal_psd.png",
        "modal_power.parquet",
        "temporal_psd.parquet",
    ] {
        assert!(std::fs::metadata(out.join(f)).unwrap().len() > 500, "{f}");
    }
    crate::products::report::write(&out).unwrap();
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("## Atmosphere: Noll comparison") && md.contains("through the sensor"));
    let psd = read_parquet(&out.join("temporal_psd.parquet")).unwrap();
    // 16-frame segments: 9 frequencies (0 to Nyquist) per mode, 25 Hz at the top
    assert_eq!(psd.height(), 6 * 9);
    assert!((f64s(&psd, "frequency_hz")[8] - 25.0).abs() < 1e-9);
}

/// The shipped broadband pipeline on `arch`; the spectrum JSON.
/// The shipped broadband pipeline's spectral products of `arch` (with its atmospheric
/// statistics where `atmosphere` says so: their 256-screen fit is most of the run's time).
fn spectral_run(arch: &Path, out: &Path, atmosphere: bool) -> serde_json::Value {
    let mut cfg = pipeline("broadband-seeing.toml");
    for s in cfg.stages.iter_mut() {
        if s.params::<super::config::AtmosphereParams>().is_some() {
            s.skip = !atmosphere;
        }
    }
    reduce(&cfg, &options(arch, out, false)).unwrap();
    read_json(&out.join("spectral.json"))
}

/// `W_4` (nm) of the scenario's static 0.3 rad of defocus at lambda0 = 633 nm.
const STATIC_W4_NM: f64 = 0.3 * 633.0 / std::f64::consts::TAU;

#[test]
fn the_spectral_fit_recovers_the_static_defocus_in_nanometres_and_the_filter_curve() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("bb");
    archive("broadband-seeing.toml", 40, &arch, |s| s.turbulence = None);
    let out = dir.path().join("reduced");
    let json = spectral_run(&arch, &out, false);
    let t = read_parquet(&out.join("spectral.parquet")).unwrap();
    let (l, tr) = (f64s(&t, "lambda_nm"), f64s(&t, "transmission"));
    assert_eq!(l.len(), 17, "20 nm bins over 550-900 nm");
    // T(lambda), deconvolved, follows the scenario's Bessel R curve: the bins reach +-70 nm,
    // so the 550-580 nm edge (0 to 0.91 in 30 nm) is smoothed; 0.1 RMS allows that
    let rms = (l
        .iter()
        .zip(&tr)
        .map(|(l, t)| (t - crate::sim::scenario::bessel_r(*l)).powi(2))
        .sum::<f64>()
        / l.len() as f64)
        .sqrt();
    assert!(rms < 0.1, "T {tr:?}: {rms} RMS from Bessel R");
    // W_4 within 10 % of the truth (the bound; measured 2.3 % high)
    let w4 = json["w_nm"][0]["w_nm"].as_f64().unwrap();
    assert!((w4 / STATIC_W4_NM - 1.0).abs() < 0.1, "W_4 {w4} nm");
    // every fitted bin's own a_4 follows 2 pi W / lambda: within 0.07 rad (the 4 % model
    // bias seen at mid-band plus 40 frames' photon noise: over eight noise realisations
    // 0.013 RMS, at most 0.052, at the band's faint edges), and the log-log slope, bins
    // weighted by T as in the fit (a bin's own light goes as T), is -1: measured -0.79, and
    // over nine realisations -0.56 to -1.17, mean -0.94, sd 0.19, so the bound is 3 sd (a
    // mask 0.08 px off moves it by 0.2, pipelines/README.md)
    let a4 = f64s(&t, "a_4");
    let pts: Vec<(f64, f64, f64)> = l
        .iter()
        .zip(&a4)
        .zip(&tr)
        .filter(|((_, a), _)| a.is_finite())
        .map(|((l, a), t)| (*l, *a, *t))
        .collect();
    assert!(pts.len() >= 10, "{pts:?}");
    for (l, a, _) in &pts {
        let truth = 0.3 * 633.0 / l;
        assert!((a - truth).abs() < 0.07, "a_4({l}) = {a}, truth {truth}");
    }
    let n: f64 = pts.iter().map(|p| p.2).sum();
    let (mx, my) = pts.iter().fold((0.0, 0.0), |(x, y), (l, a, t)| {
        (x + t * l.ln() / n, y + t * a.ln() / n)
    });
    let (sxy, sxx) = pts.iter().fold((0.0, 0.0), |(sxy, sxx), (l, a, t)| {
        let dx = l.ln() - mx;
        (sxy + t * dx * (a.ln() - my), sxx + t * dx * dx)
    });
    assert!((sxy / sxx + 1.0).abs() < 0.6, "slope {}", sxy / sxx);
    for f in ["spectral.json", "spectral.png"] {
        assert!(std::fs::metadata(out.join(f)).unwrap().len() > 500, "{f}");
    }
    // the report states the fit
    crate::products::report::write(&out).unwrap();
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("## Broadband spectral fit")
            && md.contains(&format!(
                "| 4 | {} |",
                crate::products::report::format::with_error(
                    w4,
                    json["w_nm"][0]["error_nm"].as_f64().unwrap()
                )
            )),
        "{md}"
    );
}

#[test]
fn a_kolmogorov_seeing_archive_gives_back_its_defocus_in_nanometres_and_its_d_over_r0() {
    // the shipped broadband scenario's 40 s under 1.2" seeing (320 m of frozen flow over a
    // non-repeating screen), every fourth frame (12.5 Hz: 0.64 m of wind between frames, so
    // each sees its own pupil of the screen, as about every third of the 50 Hz frames
    // does), reduced by the shipped pipeline
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("bb");
    archive("broadband-seeing.toml", 500, &arch, |s| s.cadence_hz = 12.5);
    let out = dir.path().join("reduced");
    let json = spectral_run(&arch, &out, true);
    // the bins' model is seen through Kolmogorov screens of the frames' Marechal error
    assert!(
        json["seeing_rad"].as_f64().unwrap() > 0.5,
        "{}",
        json["seeing_rad"]
    );
    // the truth is the frames' mean defocus: the static 0.3 rad (30.2 nm) plus the screen's
    // own mean over the path (-0.021 rad here, about the 0.03 rad expected of ~200
    // independent pupils)
    let truth = read_parquet(&arch.join("truth.parquet")).unwrap();
    let a4 = f64s(&truth, "a_4");
    let w_truth = a4.iter().sum::<f64>() / a4.len() as f64 * 633.0 / std::f64::consts::TAU;
    let w4 = json["w_nm"][0]["w_nm"].as_f64().unwrap();
    // measured 27.3 nm for 28.2 (the red bins, mostly their neighbours' light, read high
    // under seeing and the fit's weighting leans on the blue half)
    assert!(
        (w4 / w_truth - 1.0).abs() < 0.1,
        "W_4 {w4} nm, truth {w_truth}"
    );
    // D/r0 through the sensor against the scenario's: measured 3.62 for 3.78; the truth's
    // own Noll 4-9 variances imply 3.68. The tolerance is the 15 %: the readings'
    // variances are known to ~5 % from ~200 independent pupils and the sensor's saturated
    // response (d ln var / d ln(D/r0) ~ 0.8 instead of 5/3) magnifies that about twofold
    let a: serde_json::Value = read_json(&out.join("atmosphere.json"));
    let fitted = a["modal_spectrum"]["d_over_r0"].as_f64().unwrap();
    let r0 = crate::optics::atmosphere::r0_at(
        crate::optics::atmosphere::r0_from_seeing(1.2, 500e-9),
        500e-9,
        633e-9,
    );
    let scenario = 0.423 / r0;
    assert!(
        (fitted / scenario - 1.0).abs() < 0.15,
        "D/r0 {fitted}, scenario {scenario}"
    );
    // the product states the archive's own strength too (Noll fitted linearly: 3.67)
    let own = a["truth"]["d_over_r0_of_true_coefficients"]
        .as_f64()
        .unwrap();
    assert!(
        (fitted / own - 1.0).abs() < 0.15,
        "D/r0 {fitted}, the truth's {own}"
    );
    // and the archive itself is Kolmogorov: the true coefficients' variances against Noll
    let noll = crate::optics::noll::Noll::new(crate::optics::noll::PSD_CONSTANT);
    let log_mean = (4..=9)
        .map(|j| {
            let v = f64s(&truth, &format!("a_{j}"));
            (crate::reduce::analysis::atmosphere::statistics::sample_variance(&v)
                / noll.variance(j))
            .powf(0.6)
            .ln()
        })
        .sum::<f64>()
        / 6.0;
    let implied = log_mean.exp();
    println!(
        "W_4 {w4:.2} nm (truth {w_truth:.2}); D/r0 {fitted:.3} (scenario {scenario:.3}, the \
         truth's {own:.3}, its Noll variances {implied:.3})"
    );
    assert!(
        (implied / scenario - 1.0).abs() < 0.1,
        "truth implies {implied}, scenario {scenario}"
    );
}

#[test]
fn the_dark_hole_contrast_follows_the_drifting_quasi_static_wavefront() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("ncpa");
    // the shipped minute of drift, every fifth frame (2 Hz): the drift grows and falls back
    archive("cmws-ncpa.toml", 120, &arch, |s| s.cadence_hz = 2.0);
    let out = dir.path().join("reduced");
    reduce(&pipeline("cmws-ncpa.toml"), &options(&arch, &out, false)).unwrap();
    let frames = read_parquet(&out.join("frames.parquet")).unwrap();
    let truth = read_parquet(&arch.join("truth.parquet")).unwrap();
    let contrast = f64s(&frames, "dark_hole_contrast");
    let sigma = f64s(&frames, "dark_hole_contrast_sigma");
    let rejected = frames.column("rejected").unwrap().bool().unwrap().clone();
    let variance: Vec<f64> = f64s(&truth, "quasi_static_rms")
        .iter()
        .map(|r| r * r)
        .collect();
    assert_eq!(variance.len(), contrast.len(), "one truth row per frame");
    let used: Vec<usize> = (0..contrast.len())
        .filter(|&i| rejected.get(i) == Some(false))
        .collect();
    assert!(used.len() >= 110, "{} of 120 frames used", used.len());
    assert!(used.iter().all(|&i| contrast[i] > 0.0 && sigma[i] > 0.0));
    let pick = |v: &[f64]| used.iter().map(|&i| v[i]).collect::<Vec<f64>>();
    let c = crate::reduce::analysis::atmosphere::statistics::correlation(
        &pick(&contrast),
        &pick(&variance),
    )
    .unwrap();
    println!(
        "contrast {:.2e}-{:.2e} against quasi-static variance {:.3}-{:.3} rad^2: rho {:.3} [{:.3}, {:.3}]",
        pick(&contrast).iter().copied().fold(f64::INFINITY, f64::min),
        pick(&contrast).iter().copied().fold(0.0, f64::max),
        pick(&variance).iter().copied().fold(f64::INFINITY, f64::min),
        pick(&variance).iter().copied().fold(0.0, f64::max),
        c.rho,
        c.low,
        c.high
    );
    // the bound: the contrast follows the quasi-static wavefront it senses
    assert!(c.rho > 0.8, "{c:?}");
    // every 5 s stack carries the contrast's mean and standard error
    let stacks = read_parquet(&out.join("stacks.parquet")).unwrap();
    let (mean, sem) = (
        f64s(&stacks, "dark_hole_contrast"),
        f64s(&stacks, "sem_dark_hole_contrast"),
    );
    assert_eq!(mean.len(), 12);
    assert!(mean
        .iter()
        .zip(&sem)
        .all(|(m, s)| *m > 0.0 && *s > 0.0 && s < m));
    assert!(
        std::fs::metadata(out.join("dark_hole_contrast.png"))
            .unwrap()
            .len()
            > 5000
    );
}

/// The wide kernels (AVX2, FMA, the AVX lanes of the Poisson search, the MFT's intrinsics,
/// where the CPU has them) and their portable paths give the same bits: an archive of the
/// coronagraphic scenario and its reduction, made both ways, are byte for byte the same.
#[test]
fn the_wide_kernels_and_their_portable_paths_give_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = pipeline("cmws-ncpa.toml");
    let make = |tag: &str| {
        let (arch, out) = (
            dir.path().join(format!("arch-{tag}")),
            dir.path().join(format!("red-{tag}")),
        );
        archive("cmws-ncpa.toml", 4, &arch, |_| {});
        reduce(&cfg, &options(&arch, &out, false)).unwrap();
        let mut bytes = std::collections::BTreeMap::new();
        for (at, names) in [
            (&arch, &["seeing.fits", "truth.parquet"][..]),
            (
                &out,
                &[
                    "frames.parquet",
                    "stacks.parquet",
                    "jitter.parquet",
                    "geometry.json",
                    "radial_contrast.parquet",
                ][..],
            ),
        ] {
            for n in names {
                bytes.insert(n.to_string(), std::fs::read(at.join(n)).unwrap());
            }
        }
        let (_, pixels) = crate::io::fits::read_primary(&out.join("coadd.fits")).unwrap();
        bytes.insert(
            "coadd pixels".into(),
            pixels.iter().flat_map(|v| v.to_le_bytes()).collect(),
        );
        bytes
    };
    let wide = make("wide");
    let portable = crate::vectorise::tests::portable(|| make("portable"));
    for (name, w) in &wide {
        assert!(*w == portable[name], "{name} differs on the portable paths");
    }
}
