//! Nothing a user made is lost: a command's single-file `--out` (and `--plot`, `--to mcap:`)
//! never lands on a file that is not an earlier output of that command, and a product
//! rebuilt in place keeps the files its command did not write (or refuses, naming them).

use super::{cmws, design_build, names, reduce_cmd, repo, shipped, simulate_scan};
use predicates::prelude::*;
use std::path::{Path, PathBuf};

/// A design product as `design build` leaves it, its files holding `bytes`.
fn design_product(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let out = dir.join("z6");
    design_build("hmws-zernike6.toml", &out).success();
    [
        "psf.fits",
        "psf.png",
        "summary.json",
        "spots.csv",
        "manifest.json",
    ]
    .iter()
    .map(|f| (out.join(f), std::fs::read(out.join(f)).unwrap()))
    .collect()
}

fn unchanged(files: &[(PathBuf, Vec<u8>)]) {
    for (path, bytes) in files {
        assert_eq!(
            &std::fs::read(path).unwrap(),
            bytes,
            "{} changed",
            path.display()
        );
    }
}

fn noll(out: &Path) -> assert_cmd::assert::Assert {
    cmws()
        .args(["noll", "--max-j", "5", "--out"])
        .arg(out)
        .assert()
}

fn stats(out: &Path) -> assert_cmd::assert::Assert {
    cmws()
        .args([
            "atmosphere",
            "stats",
            "--d-over-r0",
            "4",
            "--screens",
            "2",
            "--max-j",
            "6",
        ])
        .args(["--grid-px", "16", "--out"])
        .arg(out)
        .assert()
}

fn curve(out: &Path, plot: &Path) -> assert_cmd::assert::Assert {
    cmws()
        .arg("response-curve")
        .arg(shipped("hmws-zernike6.toml"))
        .args(["--mode", "4", "--amplitudes", "-0.1:0.1:3", "--out"])
        .arg(out)
        .arg("--plot")
        .arg(plot)
        .assert()
}

fn closed_loop(out: &Path) -> assert_cmd::assert::Assert {
    cmws()
        .arg("closed-loop")
        .arg(shipped("hmws-zernike6.toml"))
        .args([
            "--amplitude",
            "0.3",
            "--gain",
            "1",
            "--iterations",
            "2",
            "--seed",
            "1",
        ])
        .arg("--out")
        .arg(out)
        .assert()
}

#[test]
fn a_table_commands_out_never_lands_on_another_products_file() {
    let dir = tempfile::tempdir().unwrap();
    let design = design_product(dir.path());
    let z6 = dir.path().join("z6");
    for target in ["psf.fits", "summary.json", "spots.csv", "manifest.json"] {
        noll(&z6.join(target))
            .code(2)
            .stderr(predicate::str::contains(format!(
                "--out {}",
                z6.join(target).display()
            )));
        stats(&z6.join(target)).code(2);
    }
    // the design's own PNG looks like a picture, but it is the design's
    curve(&dir.path().join("c.csv"), &z6.join("psf.png"))
        .code(2)
        .stderr(predicate::str::contains("--plot").and(predicate::str::contains("design product")));
    unchanged(&design);
    // a closed loop's summary, and one table command's output as another's
    let lp = dir.path().join("loop");
    closed_loop(&lp).success();
    let loop_json = std::fs::read(lp.join("loop.json")).unwrap();
    stats(&lp.join("loop.json"))
        .code(2)
        .stderr(predicate::str::contains("closed-loop product"));
    noll(&lp.join("loop.json")).code(2);
    assert_eq!(std::fs::read(lp.join("loop.json")).unwrap(), loop_json);
    let n = dir.path().join("noll.csv");
    noll(&n).success();
    let noll_table = std::fs::read(&n).unwrap();
    stats(&n).code(2);
    curve(&n, &dir.path().join("c.png")).code(2);
    assert_eq!(std::fs::read(&n).unwrap(), noll_table);
    // an earlier output of the same command is replaced; a missing folder is made
    noll(&n).success();
    stats(&dir.path().join("s.csv")).success();
    stats(&dir.path().join("s.csv")).success();
    noll(&dir.path().join("new/deeper/noll.csv")).success();
    // an MCAP log is always a new file
    let log = dir.path().join("modes.mcap");
    std::fs::write(&log, "recorded last night").unwrap();
    cmws()
        .arg("stream")
        .arg(repo("pipelines/lab-calibration.toml"))
        .args(["--from", "dir:/nonexistent", "--to"])
        .arg(format!("mcap:{}", log.display()))
        .arg("--out")
        .arg(dir.path().join("st"))
        .assert()
        .code(2)
        .stderr(predicate::str::contains("--to").and(predicate::str::contains("new file")));
    assert_eq!(
        std::fs::read_to_string(&log).unwrap(),
        "recorded last night"
    );
    let leftovers: Vec<String> = names(dir.path())
        .into_iter()
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn a_rebuilt_design_archive_or_loop_keeps_the_users_files_beside_it() {
    let dir = tempfile::tempdir().unwrap();
    design_product(dir.path());
    let z6 = dir.path().join("z6");
    // a response curve written into the design's folder, as `make demo` does
    curve(&z6.join("defocus.csv"), &z6.join("defocus.png")).success();
    std::fs::write(z6.join("notes.txt"), "seeing 0.8\"").unwrap();
    let kept: Vec<(PathBuf, Vec<u8>)> = ["defocus.csv", "defocus.png", "notes.txt"]
        .iter()
        .map(|f| (z6.join(f), std::fs::read(z6.join(f)).unwrap()))
        .collect();
    design_build("hmws-zernike6.toml", &z6)
        .success()
        .stderr(predicate::str::contains(
            "kept defocus.csv, defocus.png, notes.txt",
        ));
    unchanged(&kept);
    // the curve can be redone in place, and the design rebuilt again around it
    curve(&z6.join("defocus.csv"), &z6.join("defocus.png")).success();
    // an archive and a closed loop, the same
    let arch = dir.path().join("scan");
    simulate_scan(&arch, 1).success();
    std::fs::write(arch.join("observing-log.txt"), "dome closed at 3am").unwrap();
    simulate_scan(&arch, 1).success();
    assert_eq!(
        std::fs::read_to_string(arch.join("observing-log.txt")).unwrap(),
        "dome closed at 3am"
    );
    let lp = dir.path().join("loop");
    closed_loop(&lp).success();
    std::fs::create_dir(lp.join("mine")).unwrap();
    std::fs::write(lp.join("mine/plot.py"), "import numpy").unwrap();
    closed_loop(&lp).success();
    assert_eq!(
        std::fs::read_to_string(lp.join("mine/plot.py")).unwrap(),
        "import numpy"
    );
}

#[test]
fn reduce_force_and_merge_keep_the_report_and_refuse_to_drop_a_single_runs_analyses() {
    let dir = tempfile::tempdir().unwrap();
    let arch = dir.path().join("scan");
    simulate_scan(&arch, 2).success();
    let red = dir.path().join("red");
    reduce_cmd("defocus-scan.toml", &arch, &red)
        .assert()
        .success();
    cmws().arg("report").arg(&red).assert().success();
    let report = std::fs::read(red.join("report.md")).unwrap();
    reduce_cmd("defocus-scan.toml", &arch, &red)
        .arg("--force")
        .assert()
        .success();
    assert!(red.join("report.html").exists());
    assert_eq!(std::fs::read(red.join("report.md")).unwrap(), report);
    // a merge of the same reduction's shards over the single run
    let mut shards = Vec::new();
    for i in 1..=2 {
        let s = dir.path().join(format!("shard{i}"));
        reduce_cmd("defocus-scan.toml", &arch, &s)
            .arg("--shard")
            .arg(format!("{i}/2"))
            .assert()
            .success();
        shards.push(s);
    }
    let single = names(&red);
    assert!(single.contains(&"focus_fit.json".to_string()), "{single:?}");
    let merge = || {
        let mut c = cmws();
        c.arg("merge").args(&shards).arg("--out").arg(&red);
        c
    };
    merge().assert().code(2).stderr(
        predicate::str::contains("focus_fit.json").and(predicate::str::contains("--force")),
    );
    assert_eq!(names(&red), single, "refused whole");
    merge().arg("--force").assert().success();
    let merged = names(&red);
    assert!(
        !merged.contains(&"focus_fit.json".to_string()),
        "{merged:?}"
    );
    assert!(merged.contains(&"report.md".to_string()), "{merged:?}");
}

#[test]
fn report_refuses_what_is_not_a_reduction_and_outputs_make_their_folders() {
    let dir = tempfile::tempdir().unwrap();
    design_product(dir.path());
    cmws()
        .arg("report")
        .arg(dir.path().join("z6"))
        .assert()
        .code(2)
        .stderr(predicate::str::contains(
            "a cmws design product, not a reduction",
        ));
    assert!(!dir.path().join("z6/report.html").exists());
    cmws()
        .arg("report")
        .arg(dir.path())
        .assert()
        .code(2)
        .stderr(predicate::str::contains("not a finished reduction"));
    // every single-file output makes its folder, and no message shows a temporary name
    let deep = dir.path().join("a/b");
    noll(&deep.join("noll.csv")).success();
    stats(&deep.join("stats.csv")).success();
    curve(&deep.join("c/curve.csv"), &deep.join("d/curve.png")).success();
    for f in ["noll.csv", "stats.csv", "c/curve.csv", "d/curve.png"] {
        assert!(deep.join(f).is_file(), "{f}");
    }
    let blocked = dir.path().join("file-not-folder");
    std::fs::write(&blocked, "x").unwrap();
    let out = noll(&blocked.join("noll.csv")).code(1);
    let err = String::from_utf8_lossy(&out.get_output().stderr).into_owned();
    assert!(
        err.contains("file-not-folder") && !err.contains(".tmp-"),
        "{err}"
    );
}

#[test]
fn a_picture_is_png_or_svg_and_every_stats_flag_is_described() {
    let dir = tempfile::tempdir().unwrap();
    curve(&dir.path().join("c.csv"), &dir.path().join("c.jpg"))
        .code(2)
        .stderr(predicate::str::contains(
            "PNG (.png) or SVG (.svg), not `.jpg`",
        ));
    assert!(!dir.path().join("c.jpg").exists() && !dir.path().join("c.csv").exists());
    let help = cmws()
        .args(["atmosphere", "stats", "--help"])
        .assert()
        .success();
    let text = String::from_utf8_lossy(&help.get_output().stdout).into_owned();
    for flag in [
        "--d-over-r0",
        "--screens",
        "--max-j",
        "--seed",
        "--grid-px",
        "--out",
    ] {
        let line = text
            .lines()
            .find(|l| l.trim_start().starts_with(flag))
            .unwrap();
        // `--flag <VALUE>  what it is [default: ...]`: words after the placeholder
        let after = line.split_once('>').map_or("", |(_, d)| d.trim());
        assert!(
            !after.is_empty() && !after.starts_with('['),
            "{flag} is undescribed: {line}"
        );
    }
}
