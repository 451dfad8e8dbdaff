use super::{cmws, shipped};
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
