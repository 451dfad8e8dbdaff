//! Argument mix-ups get the right form shown: an archive or a FITS file where the pipeline
//! goes, the pipeline swallowed by `--input` or given after the inputs, a `--set` without its
//! `=`, an unknown stage label (the labels listed), a `--set` value the stage cannot take
//! (blamed on `--set`, not the file). Each exits 2 and writes nothing.

use super::{cmws, repo, simulate_scan};
use predicates::prelude::*;

const FORM: &str = "cmws reduce PIPELINE.toml --input ARCHIVE... --out DIR";

#[test]
fn mixed_up_reduce_arguments_are_told_the_form_they_take() {
    let dir = tempfile::tempdir().unwrap();
    let scan = dir.path().join("scan");
    simulate_scan(&scan, 1).success();
    let out = dir.path().join("out");
    let pipeline = repo("pipelines/defocus-scan.toml");
    let run = |args: &[&std::ffi::OsStr], needles: &[&str]| {
        let mut pred = predicate::str::contains(FORM).boxed();
        for n in needles {
            pred = pred.and(predicate::str::contains(*n)).boxed();
        }
        cmws()
            .arg("reduce")
            .args(args)
            .assert()
            .code(2)
            .stderr(pred);
        assert!(!out.exists(), "nothing written for {args:?}");
    };
    let (p, s, o) = (pipeline.as_os_str(), scan.as_os_str(), out.as_os_str());
    let fits = scan.join("focus_04.fits");
    let flag = |f: &'static str| std::ffi::OsStr::new(f);
    run(
        &[s, flag("--out"), o],
        &["is a folder, not a pipeline file"],
    );
    run(
        &[fits.as_os_str(), flag("--out"), o],
        &["a FITS file, not a pipeline file"],
    );
    run(
        &[flag("--input"), s, p, flag("--out"), o],
        &["--input takes every path"],
    );
    run(&[p, s, flag("--out"), o], &["unexpected argument"]);
    run(
        &[
            p,
            flag("--input"),
            s,
            flag("--out"),
            o,
            flag("--set"),
            flag("detrend.border_px"),
            flag("4"),
        ],
        &["joined with `=`"],
    );
    // the errors that are not the parser's
    let reduce = |extra: &[&str]| {
        cmws()
            .arg("reduce")
            .arg(&pipeline)
            .arg("--input")
            .arg(&scan)
            .arg("--out")
            .arg(&out)
            .args(extra)
            .assert()
            .code(2)
    };
    reduce(&["--set", "detrend.border_px"])
        .stderr(predicate::str::contains("--set detrend.border_px=VALUE"));
    reduce(&["--set", "nosuch.border_px=4"]).stderr(predicate::str::contains(
        "no stage has this label (labels: detrend, register, photometry",
    ));
    reduce(&["--skip", "nosuch"]).stderr(predicate::str::contains("(labels: detrend"));
    reduce(&["--set", "detrend.border_px=abc"]).stderr(
        predicate::str::starts_with("Error: --set detrend.border_px=abc: ")
            .and(predicate::str::contains("defocus-scan.toml")),
    );
    assert!(!out.exists());
}
