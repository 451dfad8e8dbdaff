use super::{cmws, shipped};
use cmws::io::json::{from_text, to_text};
use cmws::products::schema::{LoopJson, MapJson};
use predicates::prelude::*;

#[test]
fn response_curve_writes_the_table_and_the_picture() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("curve.csv");
    let png = dir.path().join("curve.png");
    cmws()
        .arg("response-curve")
        .arg(shipped("hmws-zernike6.toml"))
        .args(["--mode", "4", "--amplitudes", "-0.2:0.2:5", "--out"])
        .arg(&csv)
        .arg("--plot")
        .arg(&png)
        .assert()
        .success();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next().unwrap(), "amplitude,a_4,a_5,a_6,a_7,a_8,a_9");
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 5);
    for r in &rows {
        // linear range: the calibrated defocus estimate follows the input within 5 %
        assert!((r[1] - r[0]).abs() <= 0.05 * r[0].abs() + 1e-9, "{r:?}");
    }
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
}

#[test]
fn response_curve_never_replaces_a_file_that_is_not_an_earlier_curve() {
    let dir = tempfile::tempdir().unwrap();
    let notes = dir.path().join("notes.txt");
    std::fs::write(&notes, "observing log\n").unwrap();
    let design = dir.path().join("design.toml");
    std::fs::copy(shipped("hmws-zernike6.toml"), &design).unwrap();
    let csv = dir.path().join("curve.csv");
    let run = |out: &std::path::Path, plot: &std::path::Path| {
        let mut c = cmws();
        c.arg("response-curve")
            .arg(&design)
            .args(["--mode", "4", "--amplitudes", "-0.1:0.1:3", "--out"])
            .arg(out)
            .arg("--plot")
            .arg(plot);
        c.assert()
    };
    let png = dir.path().join("curve.png");
    // the design itself, or notes, as the table or the picture: refused, left as they were
    for (out, plot) in [(&design, &png), (&notes, &png), (&csv, &notes)] {
        run(out, plot)
            .code(2)
            .stderr(predicate::str::contains("not a cmws"));
    }
    assert_eq!(std::fs::read_to_string(&notes).unwrap(), "observing log\n");
    assert_eq!(
        std::fs::read(&design).unwrap(),
        std::fs::read(shipped("hmws-zernike6.toml")).unwrap()
    );
    // an earlier curve and its picture are replaced
    run(&csv, &png).success();
    run(&csv, &png).success();
}

#[test]
fn an_unsensed_mode_is_refused_with_the_list_of_sensed_ones() {
    let dir = tempfile::tempdir().unwrap();
    cmws()
        .arg("response-curve")
        .arg(shipped("hmws-zernike6.toml"))
        .args(["--mode", "11", "--amplitudes", "0:1:3", "--out"])
        .arg(dir.path().join("c.csv"))
        .assert()
        .code(2)
        .stderr(predicates::str::contains("--mode 11").and(predicates::str::contains("4, 5, 6")));
    assert!(!dir.path().join("c.csv").exists());
}

#[test]
fn closed_loop_and_convergence_map_write_their_products() {
    let dir = tempfile::tempdir().unwrap();
    let design = shipped("hmws-zernike6.toml");
    cmws()
        .arg("closed-loop")
        .arg(&design)
        .args([
            "--amplitude",
            "0.3",
            "--gain",
            "1",
            "--iterations",
            "6",
            "--signs=+,-,+,-,+,-",
            "--out",
        ])
        .arg(dir.path().join("loop"))
        .assert()
        .success()
        .stdout(predicate::str::contains("converged at iteration"));
    let text = std::fs::read_to_string(dir.path().join("loop/loop.csv")).unwrap();
    assert!(
        text.starts_with("iteration,residual_rms,strehl,a_4,"),
        "{text}"
    );
    assert_eq!(text.lines().count(), 8);
    for f in [
        "psf_aberrated.png",
        "psf_corrected.png",
        "radial_profiles.png",
        "strehl.png",
        "residual.png",
        "loop.json",
    ] {
        assert!(dir.path().join("loop").join(f).exists(), "{f}");
    }
    cmws()
        .arg("convergence-map")
        .arg(&design)
        .args([
            "--amplitudes",
            "0.2:0.4:2",
            "--gains",
            "0.5:1:2",
            "--iterations",
            "5",
            "--out",
        ])
        .arg(dir.path().join("map"))
        .assert()
        .success();
    let map = std::fs::read_to_string(dir.path().join("map/map.csv")).unwrap();
    assert!(map.starts_with("amplitude,gain,iterations,converged,final_residual\n"));
    assert_eq!(map.lines().count(), 5);
    // the JSON summaries read back into their types and write out as the same text
    let text = std::fs::read_to_string(dir.path().join("loop/loop.json")).unwrap();
    let summary: LoopJson = from_text(&text).unwrap();
    assert_eq!(to_text(&summary), text);
    assert_eq!((summary.iterations, summary.signs.len()), (6, 6));
    assert!(summary.converged_at.is_some() && summary.final_residual_rms < 0.01);
    let text = std::fs::read_to_string(dir.path().join("map/map.json")).unwrap();
    let summary: MapJson = from_text(&text).unwrap();
    assert_eq!(to_text(&summary), text);
    assert_eq!(summary.cells, 4);
    // wrong sign count: bad input, exit 2, nothing written
    cmws()
        .arg("closed-loop")
        .arg(&design)
        .args(["--amplitude", "0.3", "--gain", "1", "--signs=+,-", "--out"])
        .arg(dir.path().join("bad"))
        .assert()
        .code(2)
        .stderr(predicate::str::contains("--signs has 2 entries"));
    assert!(!dir.path().join("bad").exists());
}
