use super::*;

fn stage_with(target: &Path, kind: ProductKind, file: &str) -> Result<PathBuf, IoError> {
    let d = StagedDir::new(target, kind, &[])?;
    std::fs::write(d.path(file), file).unwrap();
    d.commit()
}

/// A process id that has just exited (the recovery treats its leftovers as abandoned).
fn dead_pid() -> u32 {
    let mut child = std::process::Command::new("true").spawn().unwrap();
    let pid = child.id();
    child.wait().unwrap();
    pid
}

fn names(dir: &Path) -> Vec<String> {
    let mut n: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    n.sort();
    n
}

#[test]
fn uncommitted_directories_vanish_and_committed_ones_replace() {
    let root = tempfile::tempdir().unwrap();
    let target = root.path().join("out");
    {
        let d = StagedDir::new(&target, ProductKind::Design, &[]).unwrap();
        std::fs::write(d.path("a.txt"), "x").unwrap();
    }
    assert!(!target.exists());
    assert_eq!(std::fs::read_dir(root.path()).unwrap().count(), 0);
    stage_with(&target, ProductKind::Design, "b.txt").unwrap();
    stage_with(&target, ProductKind::Design, "b.txt").unwrap();
    assert_eq!(names(&target), ["b.txt", "log.json", "manifest.json"]);
    let d = StagedDir::new(&target, ProductKind::Design, &[])
        .unwrap()
        .with_force(true);
    std::fs::write(d.path("c.txt"), "c.txt").unwrap();
    d.commit().unwrap();
    assert_eq!(names(&target), ["c.txt", "log.json", "manifest.json"]);
    assert_eq!(
        names(root.path()),
        ["out"],
        "no old product or staging left"
    );
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(target.join("manifest.json")).unwrap())
            .unwrap();
    assert_eq!(manifest["product"], "design");
    assert_eq!(manifest["files"]["c.txt"], 5);
    assert_eq!(product_kind(&target), Some(ProductKind::Design));
}

#[test]
fn a_folder_that_is_not_a_product_is_refused_and_left_whole() {
    let root = tempfile::tempdir().unwrap();
    let target = root.path().join("v");
    std::fs::create_dir(&target).unwrap();
    std::fs::write(target.join("notes.txt"), "x").unwrap();
    let e = StagedDir::new(&target, ProductKind::Reduction, &[])
        .err()
        .unwrap();
    assert!(matches!(e, IoError::Refused { .. }), "{e}");
    assert!(e.to_string().contains("not a cmws reduction"), "{e}");
    assert_eq!(names(&target), ["notes.txt"]);
    assert_eq!(names(root.path()), ["v"], "no staging folder left");
    // a manifest.json that names no kind is not a product either
    std::fs::write(target.join("manifest.json"), "{\"x\": 1}").unwrap();
    assert!(StagedDir::new(&target, ProductKind::Reduction, &[]).is_err());
    assert_eq!(names(&target), ["manifest.json", "notes.txt"]);
}

#[test]
fn a_product_of_another_kind_a_file_and_a_link_are_refused() {
    let root = tempfile::tempdir().unwrap();
    let design = root.path().join("design");
    stage_with(&design, ProductKind::Design, "summary.json").unwrap();
    let e = StagedDir::new(&design, ProductKind::Archive, &[])
        .err()
        .unwrap();
    assert!(e.to_string().contains("holds a cmws design product"), "{e}");
    let file = root.path().join("f.txt");
    std::fs::write(&file, "keep").unwrap();
    let e = StagedDir::new(&file, ProductKind::Design, &[])
        .err()
        .unwrap();
    assert!(e.to_string().contains("is an existing file"), "{e}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep");
    let link = root.path().join("link");
    std::os::unix::fs::symlink(&design, &link).unwrap();
    let e = StagedDir::new(&link, ProductKind::Design, &[])
        .err()
        .unwrap();
    assert!(e.to_string().contains("symbolic link"), "{e}");
    assert_eq!(names(root.path()), ["design", "f.txt", "link"]);
}

#[test]
fn an_empty_folder_and_an_older_reduction_may_be_replaced() {
    let root = tempfile::tempdir().unwrap();
    let target = root.path().join("out");
    std::fs::create_dir(&target).unwrap();
    stage_with(&target, ProductKind::Archive, "a.fits").unwrap();
    let old = root.path().join("old-reduction");
    std::fs::create_dir(&old).unwrap();
    std::fs::write(
        old.join("manifest.json"),
        r#"{"fingerprint": "abc", "products": {"frames.parquet": 3}}"#,
    )
    .unwrap();
    assert_eq!(product_kind(&old), Some(ProductKind::Reduction));
    stage_with(&old, ProductKind::Reduction, "frames.parquet").unwrap();
}

#[test]
fn the_input_or_a_folder_holding_it_is_refused() {
    let root = tempfile::tempdir().unwrap();
    let v = root.path().join("v");
    stage_with(&v, ProductKind::Reduction, "focus_04.fits").unwrap();
    let input = v.join("focus_04.fits");
    for (inputs, says) in [
        (vec![input.clone()], "holds the input"),
        (vec![v.clone()], "is the input"),
        (vec![v.join("*.fits")], "is the input"),
    ] {
        let refs: Vec<&Path> = inputs.iter().map(PathBuf::as_path).collect();
        let e = StagedDir::new(&v, ProductKind::Reduction, &refs)
            .err()
            .unwrap();
        assert!(e.to_string().contains(says), "{e}");
    }
    assert!(input.exists());
    // a folder beside the input is fine
    let refs = [input.as_path()];
    stage_with(&root.path().join("w"), ProductKind::Reduction, "x")
        .and_then(|_| StagedDir::new(&root.path().join("w"), ProductKind::Reduction, &refs))
        .unwrap();
}

#[test]
fn the_rename_fallback_replaces_and_a_kill_between_its_renames_is_undone() {
    let root = tempfile::tempdir().unwrap();
    let target = root.path().join("out");
    stage_with(&target, ProductKind::Design, "one.txt").unwrap();
    let staging = root.path().join("new");
    std::fs::create_dir(&staging).unwrap();
    std::fs::write(staging.join("two.txt"), "2").unwrap();
    replace_by_renames(&staging, &target).unwrap();
    assert_eq!(names(&target), ["two.txt"]);
    assert_eq!(names(root.path()), ["out"]);

    // a run killed after moving the old product aside: no product at `out`
    let pid = dead_pid();
    let parked = root.path().join(format!(".out.old-{pid}"));
    std::fs::rename(&target, &parked).unwrap();
    std::fs::create_dir(root.path().join(format!(".out.partial-{pid}"))).unwrap();
    recover_abandoned(&target);
    assert_eq!(names(&target), ["two.txt"], "the old product is back");
    assert_eq!(names(root.path()), ["out"], "the staging folder is gone");

    // killed after the second rename: the new product stays, the parked one goes
    std::fs::create_dir(&parked).unwrap();
    recover_abandoned(&target);
    assert_eq!(names(root.path()), ["out"]);
}

#[test]
fn leftovers_of_a_live_run_are_left_alone() {
    let root = tempfile::tempdir().unwrap();
    let target = root.path().join("out");
    let mut live = std::process::Command::new("sleep")
        .arg("30")
        .spawn()
        .unwrap();
    let busy = root.path().join(format!(".out.partial-{}", live.id()));
    std::fs::create_dir(&busy).unwrap();
    recover_abandoned(&target);
    assert!(
        busy.exists(),
        "another run's staging folder is not ours to remove"
    );
    live.kill().unwrap();
    live.wait().unwrap();
    recover_abandoned(&target);
    assert!(!busy.exists());
}

#[test]
fn a_file_write_removes_what_a_killed_writer_left() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report.html");
    let dead = dir.path().join(format!(".report.html.tmp-{}", dead_pid()));
    let alive = dir.path().join(format!(
        ".report.html.tmp-{}",
        std::os::unix::process::parent_id()
    ));
    std::fs::write(&dead, "half a page").unwrap();
    write_file(&report, b"<html></html>").unwrap();
    assert_eq!(
        names(dir.path()),
        ["report.html"],
        "the dead writer's file is gone"
    );
    // a live writer's temporary is its own business
    std::fs::write(&alive, "being written").unwrap();
    write_file(&report, b"<html></html>").unwrap();
    assert!(alive.exists());
}

#[test]
fn the_generic_manifest_is_typed_and_names_every_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = stage_with(
        &dir.path().join("map"),
        ProductKind::ConvergenceMap,
        "map.csv",
    )
    .unwrap();
    let text = std::fs::read_to_string(out.join("manifest.json")).unwrap();
    let m: ProductManifest = serde_json::from_str(&text).unwrap();
    assert_eq!(m.product, "convergence-map");
    assert_eq!(m.files.get("map.csv"), Some(&7), "{text}");
    assert_eq!(product_kind(&out), Some(ProductKind::ConvergenceMap));
}

/// A staged `kind` product at `target` holding `files` (and `folders`), committed.
fn commit_with(
    target: &Path,
    kind: ProductKind,
    files: &[&str],
    force: Option<bool>,
) -> Result<PathBuf, IoError> {
    let mut d = StagedDir::new(target, kind, &[])?;
    if let Some(f) = force {
        d = d.with_force(f);
    }
    for f in files {
        match f.strip_suffix('/') {
            Some(folder) => std::fs::create_dir(d.path(folder)).unwrap(),
            None => std::fs::write(d.path(f), format!("new {f}")).unwrap(),
        }
    }
    d.commit()
}

#[test]
fn a_rebuild_carries_over_what_its_product_did_not_write_and_names_it() {
    let root = tempfile::tempdir().unwrap();
    let target = root.path().join("z6");
    commit_with(&target, ProductKind::Design, &["psf.fits", "fig/"], None).unwrap();
    std::fs::write(target.join("defocus.csv"), "amplitude,a_4\n").unwrap();
    std::fs::create_dir_all(target.join("notes/deep")).unwrap();
    std::fs::write(target.join("notes/deep/log.txt"), "night 1").unwrap();
    commit_with(&target, ProductKind::Design, &["psf.fits", "fig/"], None).unwrap();
    assert_eq!(
        names(&target),
        [
            "defocus.csv",
            "fig",
            "log.json",
            "manifest.json",
            "notes",
            "psf.fits"
        ]
    );
    assert_eq!(
        std::fs::read_to_string(target.join("defocus.csv")).unwrap(),
        "amplitude,a_4\n"
    );
    assert_eq!(
        std::fs::read_to_string(target.join("notes/deep/log.txt")).unwrap(),
        "night 1"
    );
    // still the user's after the rebuild: not listed as the product's, so carried again
    let m: ProductManifest =
        serde_json::from_str(&std::fs::read_to_string(target.join("manifest.json")).unwrap())
            .unwrap();
    assert_eq!(m.files.keys().collect::<Vec<_>>(), ["psf.fits"]);
    assert_eq!(m.folders, ["fig"]);
    commit_with(&target, ProductKind::Design, &["psf.fits", "fig/"], None).unwrap();
    assert!(target.join("notes/deep/log.txt").exists());
    assert_eq!(names(root.path()), ["z6"], "no staging or old product left");
}

#[test]
fn a_run_that_would_overwrite_a_users_file_or_drop_a_products_is_refused_whole() {
    let root = tempfile::tempdir().unwrap();
    let target = root.path().join("red");
    commit_with(
        &target,
        ProductKind::Reduction,
        &["frames.parquet", "focus_fit.json"],
        Some(false),
    )
    .unwrap();
    std::fs::write(target.join("report.html"), "mine").unwrap();
    let before = names(&target);
    // the new product would write report.html over the user's
    let e = commit_with(
        &target,
        ProductKind::Reduction,
        &["frames.parquet", "focus_fit.json", "report.html"],
        Some(true),
    )
    .unwrap_err();
    assert!(
        matches!(e, IoError::Refused { .. }) && e.to_string().contains("holds report.html"),
        "{e}"
    );
    // the new product does not write focus_fit.json: refused without --force, naming it
    let e = commit_with(
        &target,
        ProductKind::Reduction,
        &["frames.parquet"],
        Some(false),
    )
    .unwrap_err();
    let said = e.to_string();
    assert!(
        said.contains("focus_fit.json") && said.contains("--force"),
        "{said}"
    );
    assert_eq!(names(&target), before, "the earlier product as it was");
    assert_eq!(
        std::fs::read_to_string(target.join("focus_fit.json")).unwrap(),
        "new focus_fit.json"
    );
    assert_eq!(names(root.path()), ["red"], "no staging folder left");
    // with --force the product's own file goes and the user's stays
    commit_with(
        &target,
        ProductKind::Reduction,
        &["frames.parquet"],
        Some(true),
    )
    .unwrap();
    assert_eq!(
        names(&target),
        ["frames.parquet", "log.json", "manifest.json", "report.html"]
    );
}

#[test]
fn a_manifest_written_before_folders_were_listed_owns_its_folders() {
    let root = tempfile::tempdir().unwrap();
    let target = root.path().join("paper");
    std::fs::create_dir_all(target.join("fig2")).unwrap();
    std::fs::write(target.join("index.md"), "x").unwrap();
    std::fs::write(
        target.join("manifest.json"),
        r#"{"cmws_version": "0", "files": {"index.md": 1}, "product": "paper"}"#,
    )
    .unwrap();
    commit_with(&target, ProductKind::Paper, &["index.md", "fig2/"], None).unwrap();
    assert_eq!(
        names(&target),
        ["fig2", "index.md", "log.json", "manifest.json"]
    );
}

#[test]
fn a_products_log_is_replaced_and_a_users_file_of_that_name_is_not() {
    let root = tempfile::tempdir().unwrap();
    let target = root.path().join("z6");
    crate::io::runlog::record_warning("seeing poor".into());
    commit_with(&target, ProductKind::Design, &["psf.fits"], None).unwrap();
    let log: crate::io::runlog::ProcessingLog =
        serde_json::from_str(&std::fs::read_to_string(target.join("log.json")).unwrap()).unwrap();
    assert_eq!(log.product, "design");
    assert!(log.run_s >= 0.0 && log.threads >= 1);
    assert!(
        log.warnings.iter().any(|w| w == "seeing poor"),
        "{:?}",
        log.warnings
    );
    // the product's own log is replaced by the rebuild's
    commit_with(&target, ProductKind::Design, &["psf.fits"], None).unwrap();
    assert_eq!(names(&target), ["log.json", "manifest.json", "psf.fits"]);
    // a user's file of that name is not the product's: the rebuild refuses to replace it
    std::fs::write(target.join("log.json"), "night 1: clouds").unwrap();
    let e = commit_with(&target, ProductKind::Design, &["psf.fits"], None).unwrap_err();
    assert!(e.to_string().contains("log.json"), "{e}");
    assert_eq!(
        std::fs::read_to_string(target.join("log.json")).unwrap(),
        "night 1: clouds"
    );
}
