use super::*;
use crate::test_support::design;

#[test]
fn term_kinds_cover_every_combination_to_third_order_with_both_signs() {
    let defs = term_defs(3);
    let count = |k| defs.iter().filter(|d| d.kind == k).count();
    // per mode 2u and 3u, both signs; ordered pairs 4 signs for 2u_i +- u_j; unordered pairs
    // 4 signs for u_i +- u_j; the one triple 8 signs
    assert_eq!(count(TermKind::Double), 6);
    assert_eq!(count(TermKind::Triple), 6);
    assert_eq!(count(TermKind::DoublePlusOne), 24);
    assert_eq!(count(TermKind::Pair), 12);
    assert_eq!(count(TermKind::Three), 8);
    // wrapping keeps a term in the grid's field
    assert_eq!(wrap((70.0, -65.0), 128.0), (-58.0, 63.0));
}

#[test]
fn too_many_copies_for_the_radius_is_named_with_the_best_found() {
    let d = design("hmws-zernike14.toml");
    let start = layout::carrier_positions(&d.layout, 14);
    let strengths = KindStrengths(vec![(TermKind::DoublePlusOne, 0.05)]);
    let c = Constraints {
        max_radius_lod: 9.0,
        moves_per_mode: 300,
        ..Constraints::default()
    };
    let e = optimise(&start, &strengths, &c, d.grid_px, &|_| {}).unwrap_err();
    assert_eq!(e.constraint.key(), "min_separation_lod");
    // 28 copies and the zeroth order in a 9 lambda/D disc: no two 5 apart
    assert!(e.best < 5.0 && e.best > 0.0, "{e}");
    assert!(e.to_string().contains("best layout found"), "{e}");
}

#[test]
fn the_same_seed_gives_the_same_layout_on_one_or_two_threads_and_a_lower_cost() {
    let d = design("hmws-zernike6.toml");
    let start = layout::carrier_positions(&d.layout, 6);
    let strengths = kind_strengths(&d, &start).unwrap();
    let c = Constraints {
        max_radius_lod: 12.0,
        term_clearance_lod: 3.5,
        moves_per_mode: 1500,
        ..Constraints::default()
    };
    let run = |threads| {
        crate::test_support::on_threads(threads, || {
            optimise(&start, &strengths, &c, d.grid_px, &|_| {}).unwrap()
        })
    };
    let (one, two) = (run(1), run(2));
    assert_eq!(one.carriers, two.carriers);
    assert!(one.min_separation_lod >= 5.0 && one.max_radius_lod <= 12.0);
    let screen = Screen::new(6, &strengths, &c, d.grid_px);
    let circular = screen.total(&start);
    assert!(
        one.cost < circular,
        "{} vs the circle's {circular}",
        one.cost
    );
}

#[test]
fn a_detector_window_and_an_app_dark_hole_keep_copies_and_strong_terms_where_they_belong() {
    let d = design("cmws-zernike6-app180.toml");
    let spec = d.app.clone().expect("an APP design");
    let start = layout::carrier_positions(&d.layout, 6);
    let strengths = kind_strengths(&d, &start).unwrap();
    let c = Constraints {
        max_radius_lod: 14.0,
        term_clearance_lod: 2.2,
        moves_per_mode: 3000,
        field_of_view_lod: Some((36.0, 26.0)),
        aperture_radius_lod: d.aperture_radius_lod,
        dark_hole: Some(DarkHole {
            spec: spec.clone(),
            // the three-mode terms (about 6 % of a copy peak) kept off
            term_limit: 0.02,
        }),
        ..Constraints::default()
    };
    let o = optimise(&start, &strengths, &c, d.grid_px, &|_| {}).unwrap();
    let r = d.aperture_radius_lod;
    // every aperture inside the 36 x 26 lambda/D window, to the lattice's exactness
    for p in layout::copies(&o.carriers).iter().map(|c| c.position_lod) {
        assert!(
            p.0.abs() <= 18.0 - r + 1e-9 && p.1.abs() <= 13.0 - r + 1e-9,
            "{p:?}"
        );
        // no copy within an aperture radius of the dark hole: its centre and rim are outside
        assert!(!spec.in_dark_hole(p.0, p.1), "{p:?}");
        assert!(!c.touches_dark_hole(p), "{p:?}");
    }
    // and no term stronger than the limit on it, by the terms' own positions
    let screen = Screen::new(6, &strengths, &c, d.grid_px);
    assert_eq!(screen.terms_on_dark_hole(&o.carriers), 0);
    assert!(admissible(&o.carriers, &strengths, &c, d.grid_px));
    // the circle of radius 12 puts copies in the dark hole's margin and terms on it
    assert!(!admissible(&start, &strengths, &c, d.grid_px));
}

#[test]
fn a_window_too_small_for_any_copy_is_named() {
    let d = design("hmws-zernike6.toml");
    let start = layout::carrier_positions(&d.layout, 6);
    let strengths = KindStrengths(vec![(TermKind::DoublePlusOne, 0.05)]);
    let c = Constraints {
        field_of_view_lod: Some((8.0, 8.0)),
        moves_per_mode: 10,
        ..Constraints::default()
    };
    // a copy at least 5 lambda/D out with its 1.22 lambda/D aperture does not fit 4 each way
    let e = optimise(&start, &strengths, &c, d.grid_px, &|_| {}).unwrap_err();
    assert_eq!(e.constraint.key(), "max_radius_lod");
    assert!(e.to_string().contains("no carrier position"), "{e}");
}
