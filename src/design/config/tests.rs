use super::*;

const MINIMAL: &str = r#"
name = "t"
wavelength_nm = 633.0
[pupil]
grid_px = 64
[modes]
sensed = ["Z4", "defocus"]
bias_rad = 0.7
[hologram]
grating_amplitude_pi = 0.5
layout = "circular"
radius_lod = 12.0
"#;

fn err(text: &str) -> String {
    Design::from_toml(text, "x.toml").unwrap_err().to_string()
}

#[test]
fn duplicate_modes_are_named() {
    let e = err(MINIMAL);
    assert!(
        e.contains("modes.sensed[1]") && e.contains("defocus") && e.contains("twice"),
        "{e}"
    );
}

#[test]
fn typos_negative_radii_and_unknown_modes_name_key_and_value() {
    let ok = MINIMAL.replace("\"defocus\"", "\"Z5\"");
    assert!(Design::from_toml(&ok, "x.toml").is_ok());
    let e = err(&ok.replace("radius_lod", "radus_lod"));
    assert!(e.contains("x.toml") && e.contains("radus_lod"), "{e}");
    let e = err(&ok.replace("radius_lod = 12.0", "radius_lod = -3.0"));
    assert!(e.contains("hologram.radius_lod") && e.contains("-3"), "{e}");
    let e = err(&ok.replace("\"Z5\"", "\"astigmatizm\""));
    assert!(
        e.contains("modes.sensed[1]") && e.contains("astigmatizm"),
        "{e}"
    );
    let e = err(&ok.replace("grating_amplitude_pi = 0.5", "grating_amplitude_pi = 1.5"));
    assert!(
        e.contains("hologram.grating_amplitude_pi") && e.contains("1.5"),
        "{e}"
    );
    let app = "\n[app]\ninner_lod = 2.7\nouter_lod = 6.0\nopening_deg = 180.0\n";
    assert!(Design::from_toml(&format!("{ok}{app}compensate_iterations = 50\n"), "x.toml").is_ok());
    let e = err(&format!("{ok}{app}compensate_iterations = 1000000\n"));
    assert!(
        e.contains("app.compensate_iterations") && e.contains("1000000"),
        "{e}"
    );
}

#[test]
fn fourier_modes_need_their_points() {
    let f = MINIMAL
        .replace("[\"Z4\", \"defocus\"]", "[\"F1S\", \"F1C\", \"F2S\"]")
        .replace(
            "bias_rad = 0.7",
            "bias_rad = 0.7\nfourier_points_lod = [[3.5, 0.0]]",
        );
    let e = err(&f);
    assert!(
        e.contains("modes.sensed[2]") && e.contains("F2S") && e.contains("1 points"),
        "{e}"
    );
}

#[test]
fn the_used_configuration_round_trips_with_defaults_filled() {
    let ok = MINIMAL.replace("\"defocus\"", "\"Z5\"");
    let d = Design::from_toml(&ok, "x.toml").unwrap();
    let again = Design::from_toml(&d.to_toml(), "y.toml").unwrap();
    assert_eq!(again.aperture_radius_lod, 1.22);
    assert_eq!(
        again.calibration_amplitudes_rad,
        d.calibration_amplitudes_rad
    );
    assert_eq!(again.modes, d.modes);
}

#[test]
fn an_optimised_layout_is_the_optimisers_input_only() {
    let two = MINIMAL.replace("\"defocus\"", "\"Z5\"");
    let optimised = two.replace(
        "layout = \"circular\"",
        "layout = \"optimised\"\nmax_radius_lod = 14.0",
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("o.toml");
    std::fs::write(&path, &optimised).unwrap();
    let d = Design::to_optimise(&path).unwrap();
    let keys = d.optimise.expect("the constraints");
    assert_eq!(keys.max_radius_lod, 14.0);
    assert_eq!(keys.term_clearance_lod, DEFAULT_TERM_CLEARANCE_LOD);
    assert_eq!(
        (keys.field_of_view_lod, keys.dark_hole_term_limit),
        (None, None)
    );
    // a detector window is read; a dark hole's limit needs a dark hole
    let windowed = optimised.replace(
        "max_radius_lod = 14.0",
        "max_radius_lod = 14.0\nfield_of_view_lod = [30.0, 20.0]",
    );
    let d = Design::from_toml(&windowed, "w.toml").unwrap();
    assert_eq!(d.optimise.unwrap().field_of_view_lod, Some((30.0, 20.0)));
    let limited = optimised.replace(
        "max_radius_lod = 14.0",
        "max_radius_lod = 14.0\ndark_hole_term_limit = 0.01",
    );
    let e = Design::from_toml(&limited, "l.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("l.toml") && e.contains("hologram.dark_hole_term_limit") && e.contains("[app]"),
        "{e}"
    );
    let flat = optimised.replace(
        "max_radius_lod = 14.0",
        "max_radius_lod = 14.0\nfield_of_view_lod = [30.0, -1.0]",
    );
    let e = Design::from_toml(&flat, "f.toml").unwrap_err().to_string();
    assert!(e.contains("hologram.field_of_view_lod[1]"), "{e}");
    // it starts from the circle of radius_lod
    assert_eq!(
        d.layout,
        LayoutSpec::Circular {
            radius_lod: 12.0,
            start_angle_deg: 45.0
        }
    );
    // every other command refuses it, saying what to run
    let e = Design::from_file(&path).unwrap_err().to_string();
    assert!(
        e.contains("hologram.layout")
            && e.contains("\"optimised\"")
            && e.contains("design optimise"),
        "{e}"
    );
    // the design the optimiser writes is an explicit one, which every command takes
    let placed = d.with_carriers(&[(10.0, 2.0), (-3.0, 9.0)], "t-placed", "placed");
    assert!(placed.optimise.is_none());
    let back = Design::from_toml(&placed.to_toml(), "placed.toml").unwrap();
    assert!(back.optimise.is_none());
    assert_eq!(
        back.layout,
        LayoutSpec::Explicit(vec![(10.0, 2.0), (-3.0, 9.0)])
    );
    // its constraints are required where they belong, and only there
    let e = err(&optimised.replace("max_radius_lod = 14.0", ""));
    assert!(
        e.contains("hologram.max_radius_lod") && e.contains("required"),
        "{e}"
    );
    let e = err(&two.replace(
        "radius_lod = 12.0",
        "radius_lod = 12.0\nterm_clearance_lod = 3.0",
    ));
    assert!(
        e.contains("hologram.term_clearance_lod") && e.contains("\"optimised\" only"),
        "{e}"
    );
}
