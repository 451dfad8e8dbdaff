use super::*;

const GOOD: &str = r#"
name = "scan"
design = "../data/designs/wht-hmws-zernike6.toml"
inputs = ["../reports/demo/archives/defocus-scan"]

[[stage]]
kind = "detrend"
offset = 64.1

[[stage]]
kind = "register"
method = "centroid"

[[stage]]
kind = "photometry"

[[stage]]
label = "per-focus"
kind = "stack"
by = "FOCUSPOS"
"#;

fn parse(text: &str, o: &Overrides) -> Result<PipelineConfig, PipelineError> {
    PipelineConfig::from_toml(text, "p.toml", Path::new("/x/pipelines"), o)
}

#[test]
fn a_good_file_parses_with_defaults_and_resolved_paths() {
    let c = parse(GOOD, &Overrides::default()).unwrap();
    assert_eq!(c.stages.len(), 4);
    assert_eq!(c.stages[3].label, "per-focus");
    assert_eq!(
        c.design,
        Path::new("/x/pipelines/../data/designs/wht-hmws-zernike6.toml")
    );
    assert_eq!(c.chunk_frames, 32);
    let r = c.params::<RegisterParams>().unwrap();
    assert_eq!((r.radius_lod, r.geometry_frames), (1.5, 16));
}

#[test]
fn command_line_settings_win_and_are_checked_like_the_file() {
    let o = Overrides {
        set: vec![("register".into(), "method".into(), "xcorr".into())],
        skip: vec!["per-focus".into()],
    };
    let c = parse(GOOD, &o).unwrap();
    let r = c.params::<RegisterParams>().unwrap();
    assert_eq!(
        r.method,
        crate::reduce::stages::register::ShiftMethod::Xcorr
    );
    assert!(c.stage("stack").is_none());
    let o = Overrides {
        set: vec![("register".into(), "method".into(), "guess".into())],
        skip: vec![],
    };
    let e = parse(GOOD, &o).unwrap_err().to_string();
    assert!(e.contains("register.method") && e.contains("guess"), "{e}");
    let o = Overrides {
        set: vec![("nosuch".into(), "a".into(), "1".into())],
        skip: vec![],
    };
    assert!(parse(GOOD, &o)
        .unwrap_err()
        .to_string()
        .contains("no stage has this label"));
}

#[test]
fn unknown_stages_keys_and_bad_orders_are_named() {
    let e = parse(
        &GOOD.replace("kind = \"stack\"", "kind = \"stacker\""),
        &Overrides::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("p.toml") && e.contains("stacker") && e.contains("unknown stage kind"),
        "{e}"
    );
    let e = parse(
        &GOOD.replace("method = \"centroid\"", "methd = \"centroid\""),
        &Overrides::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("methd") && e.contains("register"), "{e}");
    // photometry moved in front of register
    let swapped = GOOD
        .replace("[[stage]]\nkind = \"photometry\"\n", "")
        .replace(
            "[[stage]]\nkind = \"register\"",
            "[[stage]]\nkind = \"photometry\"\n\n[[stage]]\nkind = \"register\"",
        );
    let e = parse(&swapped, &Overrides::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("must run in the order"), "{e}");
    let e = parse(
        &GOOD.replace("by = \"FOCUSPOS\"", ""),
        &Overrides::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("exactly one of"), "{e}");
    let e = parse(&format!("colour = 1\n{GOOD}"), &Overrides::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown key `colour`"), "{e}");
}

/// [`GOOD`] with `extra` added to its register stage.
fn with_register(extra: &str) -> Result<PipelineConfig, PipelineError> {
    parse(
        &GOOD.replace(
            "method = \"centroid\"",
            &format!("method = \"centroid\"\n{extra}"),
        ),
        &Overrides::default(),
    )
}

#[test]
fn a_known_geometry_is_read_and_checked() {
    let c =
        with_register("geometry = { scale_px_per_lod = 4.1, offset_px = [127.5, 128.0] }").unwrap();
    let r = c.params::<RegisterParams>().unwrap();
    assert_eq!(
        r.geometry,
        Some(KnownGeometry {
            scale_px_per_lod: 4.1,
            rotation_deg: 0.0,
            offset_px: Some([127.5, 128.0]),
            frame_px: None,
        })
    );
    let e = with_register("geometry = { scale_px_per_lod = -4.0, offset_px = [128.0, 128.0] }")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("register.geometry.scale_px_per_lod") && e.contains("-4"),
        "{e}"
    );
    let e = with_register("geometry = { scale_px_per_lod = 4.0, offset_px = [128.0, nan] }")
        .unwrap_err()
        .to_string();
    assert!(e.contains("register.geometry.offset_px"), "{e}");
    // a misspelt key is named, not ignored
    let e = with_register("geometry = { scale = 4.0, offset_px = [128.0, 128.0] }")
        .unwrap_err()
        .to_string();
    assert!(e.contains("scale"), "{e}");
}

#[test]
fn a_geometry_is_taken_from_an_earlier_reduction() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("geometry.json");
    std::fs::write(
        &good,
        r#"{"scale_px_per_lod": 4.01, "rotation_deg": 0.09, "offset_px": [127.2, 128.0]}"#,
    )
    .unwrap();
    let c = with_register(&format!("geometry_from = {:?}", good.display().to_string())).unwrap();
    let r = c.params::<RegisterParams>().unwrap();
    // the earlier run's offset is not this run's: it is left to the co-add
    assert_eq!(
        r.geometry,
        Some(KnownGeometry {
            scale_px_per_lod: 4.01,
            rotation_deg: 0.09,
            offset_px: None,
            frame_px: None,
        })
    );
    // a file without the scale is named, with the key
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, r#"{"rotation_deg": 0.0}"#).unwrap();
    let e = with_register(&format!("geometry_from = {:?}", bad.display().to_string()))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("bad.json") && e.contains("scale_px_per_lod"),
        "{e}"
    );
    let e = with_register("geometry_from = \"missing.json\"")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/x/pipelines/missing.json") && e.contains("cannot read"),
        "{e}"
    );
    // a geometry given twice is refused
    let e = with_register(&format!(
        "geometry_from = {:?}\ngeometry = {{ scale_px_per_lod = 4.0 }}",
        good.display().to_string()
    ))
    .unwrap_err()
    .to_string();
    assert!(e.contains("not both"), "{e}");
}

#[test]
fn a_ghost_to_leave_out_must_lie_beside_the_star() {
    let c = with_register("exclude_lod = [[3.0, 0.0]]").unwrap();
    let r = c.params::<RegisterParams>().unwrap();
    assert_eq!(
        (r.exclude_lod.clone(), r.exclude_radius_lod),
        (vec![[3.0, 0.0]], 1.5)
    );
    // a hole over the star itself would take the star out of its own centroid
    let e = with_register("exclude_lod = [[1.0, 0.5]]")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("register.exclude_lod") && e.contains("[1, 0.5]") && e.contains("further"),
        "{e}"
    );
    let e = with_register("exclude_lod = [[3.0, 0.0]]\nexclude_radius_lod = -1")
        .unwrap_err()
        .to_string();
    assert!(e.contains("register.exclude_radius_lod"), "{e}");
}

#[test]
fn the_focus_fit_static_aberration_is_sensed_or_none() {
    let with = |v: &str| {
        parse(
            &format!("{GOOD}\n[[stage]]\nkind = \"focus-fit\"\nstatic_aberration = \"{v}\"\n"),
            &Overrides::default(),
        )
    };
    assert!(with("none").is_ok() && with("sensed").is_ok());
    let e = with("guess").unwrap_err().to_string();
    assert!(
        e.contains("static_aberration") && e.contains("guess") && e.contains("sensed"),
        "{e}"
    );
}
