//! `cmws reduce` and `cmws calibrate` on small simulated archives: the products a user gets,
//! the skip of complete products, and exit code 2 with nothing written for bad input.

use super::{cmws, repo};
use predicates::prelude::*;
use std::path::Path;

fn simulate(scenario: &str, frames: &str, out: &Path) {
    cmws()
        .arg("simulate")
        .arg(repo("data/scenarios").join(scenario))
        .args(["--frames", frames, "--format", "both", "--out"])
        .arg(out)
        .assert()
        .success();
}

#[test]
fn a_focus_scan_reduces_to_tables_plots_and_a_fit_and_is_skipped_when_complete() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    simulate("defocus-scan.toml", "3", &arch);
    let out = dir.path().join("reduced");
    let run = |extra: &[&str]| {
        cmws()
            .arg("reduce")
            .arg(repo("pipelines/defocus-scan.toml"))
            .arg("--input")
            .arg(&arch)
            .arg("--out")
            .arg(&out)
            // the seeing curve with 16 screens: this test's claim is the products, not the
            // curve's accuracy
            .args(["--set", "focus-fit.screens=16"])
            .args(extra)
            .assert()
            .success()
    };
    run(&["--csv"]).stdout(predicate::str::contains("27 frames"));
    for f in [
        "frames.parquet",
        "frames.csv",
        "stacks.parquet",
        "jitter.parquet",
        "focus_fit.json",
        "focus_scan.png",
        "focus_scan.svg",
        "focus_scan_modes.png",
        "focus_recovered.png",
        "geometry.png",
        "coefficients.png",
        "geometry.json",
        "config.json",
        "manifest.json",
    ] {
        let m = std::fs::metadata(out.join(f)).unwrap_or_else(|_| panic!("{f} missing"));
        assert!(m.len() > 100, "{f} is {} bytes", m.len());
    }
    let csv = std::fs::read_to_string(out.join("frames.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    for c in [
        "file",
        "frame",
        "time_s",
        "shift_x_px",
        "shift_y_px",
        "flux",
        "i_plus_4",
        "i_minus_4",
        "metric_4",
        "a_4",
        "sigma_wfs",
        "strehl",
        "sigma_s",
        "rejected",
        "reason",
    ] {
        assert!(
            header.split(',').any(|h| h == c),
            "frames.csv lacks {c}: {header}"
        );
    }
    let config = std::fs::read_to_string(out.join("config.json")).unwrap();
    assert!(config.contains(env!("CARGO_PKG_VERSION")) && config.contains("focus-fit"));
    // the report embeds every picture byte for byte and names every input with its checksum
    cmws().arg("report").arg(&out).assert().success();
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    let mut pngs: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    pngs.sort();
    let embedded: Vec<Vec<u8>> = html
        .split("src=\"data:image/png;base64,")
        .skip(1)
        .map(|rest| {
            use base64::Engine;
            let b64 = &rest[..rest.find('"').unwrap()];
            base64::engine::general_purpose::STANDARD
                .decode(b64)
                .unwrap()
        })
        .collect();
    assert_eq!(
        embedded.len(),
        pngs.len(),
        "one embedded figure per picture"
    );
    for (bytes, p) in embedded.iter().zip(&pngs) {
        assert_eq!(
            bytes,
            &std::fs::read(p).unwrap(),
            "{} embedded as written",
            p.display()
        );
        assert!(bytes.len() > 10_000, "{} is a real picture", p.display());
    }
    assert!(html.contains("focus_00.fits") && html.contains("SHA-256") && html.contains("rad/mm"));
    assert!(html.trim_end().ends_with("</html>"));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("![focus_scan.png](focus_scan.png)"));
    run(&["--csv"]).stdout(predicate::str::contains("complete"));
    // a changed setting is a different configuration: reduced again; without --csv the
    // earlier run's CSV copies would go, which only --force allows
    super::reduce_cmd("defocus-scan.toml", &arch, &out)
        .args(["--set", "focus-fit.screens=16"])
        .assert()
        .code(2)
        .stderr(predicate::str::contains("frames.csv").and(predicate::str::contains("--force")));
    run(&["--force"]).stdout(predicate::str::contains("27 frames"));
    // the same frames from the MCAP stream (no SAMPLING keyword there: given on the line)
    let from_mcap = dir.path().join("from-mcap");
    cmws()
        .arg("reduce")
        .arg(repo("pipelines/defocus-scan.toml"))
        .arg("--input")
        .arg(arch.join("archive.mcap"))
        .args(["--set", "register.pixels_per_lod=4.0"])
        .args(["--set", "focus-fit.screens=16", "--out"])
        .arg(&from_mcap)
        .assert()
        .success()
        .stdout(predicate::str::contains("27 frames").and(predicate::str::contains("9 stacks")));
}

#[test]
fn bad_pipelines_and_inputs_exit_2_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    simulate("defocus-scan.toml", "1", &arch);
    let text = std::fs::read_to_string(repo("pipelines/defocus-scan.toml")).unwrap();
    let bad = dir.path().join("bad.toml");
    let design = repo("data/designs/wht-hmws-zernike6.toml");
    let text = text
        .replace(
            "../data/designs/wht-hmws-zernike6.toml",
            &design.display().to_string(),
        )
        .replace("kind = \"strehl\"", "kind = \"strehel\"");
    std::fs::write(&bad, text).unwrap();
    let out = dir.path().join("never");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec![bad.display().to_string()], "strehel"),
        (
            vec![
                repo("pipelines/defocus-scan.toml").display().to_string(),
                "--set".into(),
                "register.method=guess".into(),
            ],
            "register.method",
        ),
        (
            vec![
                repo("pipelines/defocus-scan.toml").display().to_string(),
                "--set".into(),
                format!(
                    "register.geometry_from={}",
                    dir.path().join("no-lab/geometry.json").display()
                ),
            ],
            "no-lab/geometry.json",
        ),
        (
            vec![
                repo("pipelines/defocus-scan.toml").display().to_string(),
                "--input".into(),
                dir.path().join("nothing-here").display().to_string(),
            ],
            "nothing-here",
        ),
    ];
    for (args, needle) in cases {
        let mut c = cmws();
        c.arg("reduce").args(&args);
        if !args.iter().any(|a| a == "--input") {
            c.arg("--input").arg(&arch);
        }
        c.arg("--out")
            .arg(&out)
            .assert()
            .code(2)
            .stderr(predicate::str::contains(needle));
        assert!(!out.exists());
    }
}

#[test]
fn calibrate_writes_an_empirical_response_that_reduce_can_use() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("lab");
    simulate("lab-calibration.toml", "4", &arch);
    let cal = dir.path().join("cal");
    cmws()
        .arg("calibrate")
        .arg(repo("pipelines/lab-calibration.toml"))
        .arg("--input")
        .arg(&arch)
        .arg("--out")
        .arg(&cal)
        .assert()
        .success()
        .stdout(predicate::str::contains("empirical G of 6 modes"));
    let out = dir.path().join("with-empirical-g");
    cmws()
        .arg("reduce")
        .arg(repo("pipelines/lab-calibration.toml"))
        .arg("--input")
        .arg(arch.join("flat.fits"))
        // the reference alone has no SLMAMP to stack by
        .args(["--skip", "per-setting"])
        .arg("--set")
        .arg(format!(
            "photometry.response=\"{}\"",
            cal.join("response.json").display()
        ))
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let config = std::fs::read_to_string(out.join("config.json")).unwrap();
    assert!(config.contains("response.json"), "{config}");
}

#[test]
fn a_reduction_killed_mid_way_leaves_no_product_and_the_rerun_matches_a_clean_run() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    simulate("defocus-scan.toml", "20", &arch);
    let reduce = |out: &Path| {
        let mut c = std::process::Command::new(assert_cmd::cargo::cargo_bin("cmws"));
        c.arg("--no-progress")
            .arg("reduce")
            .arg(repo("pipelines/defocus-scan.toml"))
            .arg("--input")
            .arg(&arch)
            // 16 screens: the claim is the rerun's bytes, not the curve's accuracy
            .args(["--set", "focus-fit.screens=16"])
            .arg("--out")
            .arg(out);
        c
    };
    let clean = dir.path().join("clean");
    assert!(reduce(&clean).status().unwrap().success());
    let out = dir.path().join("killed");
    let mut child = reduce(&out).spawn().unwrap();
    // killed once its staging folder (a dot-named sibling of `out`) exists: the run has
    // begun its product and not committed it
    let staging = || {
        std::fs::read_dir(dir.path())
            .unwrap()
            .filter_map(|e| e.ok())
            .any(|e| e.file_name().to_string_lossy().starts_with('.'))
    };
    let started = std::time::Instant::now();
    while !staging() && started.elapsed().as_secs() < 120 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "ended before it staged"
        );
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    assert!(staging(), "no staging folder within 120 s");
    child.kill().unwrap(); // SIGKILL: no chance to clean up
    let status = child.wait().unwrap();
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(
        status.signal(),
        Some(9),
        "the kill landed mid-run: {status:?}"
    );
    assert!(!out.exists(), "a killed run must not leave a product");
    assert!(reduce(&out).status().unwrap().success());
    for f in [
        "frames.parquet",
        "stacks.parquet",
        "jitter.parquet",
        "focus_fit.json",
    ] {
        assert_eq!(
            std::fs::read(clean.join(f)).unwrap(),
            std::fs::read(out.join(f)).unwrap(),
            "{f} differs after the rerun"
        );
    }
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "staging left behind: {leftovers:?}");
}

#[test]
fn a_merge_carries_its_counts_and_its_report_says_it_is_a_merge_and_what_it_lacks() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    super::simulate_scan(&arch, 2).success();
    let mut shards = Vec::new();
    for i in 1..=2 {
        let s = dir.path().join(format!("shard{i}"));
        super::reduce_cmd("defocus-scan.toml", &arch, &s)
            .arg("--shard")
            .arg(format!("{i}/2"))
            .assert()
            .success();
        shards.push(s);
    }
    let merged = dir.path().join("merged");
    cmws()
        .arg("merge")
        .args(&shards)
        .arg("--out")
        .arg(&merged)
        .assert()
        .success();
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(merged.join("manifest.json")).unwrap())
            .unwrap();
    let frames = cmws::io::table::read_parquet(&merged.join("frames.parquet")).unwrap();
    let stacks = cmws::io::table::read_parquet(&merged.join("stacks.parquet")).unwrap();
    let rejected = frames
        .column("rejected")
        .unwrap()
        .bool()
        .unwrap()
        .sum()
        .unwrap_or(0) as u64;
    assert_eq!(manifest["frames"].as_u64(), Some(frames.height() as u64));
    assert_eq!(manifest["rejected"].as_u64(), Some(rejected));
    assert_eq!(manifest["stacks"].as_u64(), Some(stacks.height() as u64));
    assert!(stacks.height() > 1, "the scan's focus positions are stacks");
    cmws().arg("report").arg(&merged).assert().success();
    let md = std::fs::read_to_string(merged.join("report.md")).unwrap();
    let counts = format!(
        "{} frames, {rejected} rejected, {} stacks.",
        frames.height(),
        stacks.height()
    );
    assert!(md.contains(&counts), "{md}");
    assert!(md.contains("A merge of 2 shards"), "{md}");
    assert!(md.contains("focus-fit (focus_fit.json)"), "{md}");
}
