//! Physics of the shipped `hmws-zernike6` design.

use super::*;
use crate::optics::metrics::disc_flux;
use std::path::PathBuf;

fn shipped(name: &str) -> Design {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("data/designs")
        .join(name);
    Design::from_file(&p).unwrap()
}

fn zernike6() -> Sensor {
    Sensor::build(&shipped("hmws-zernike6.toml")).unwrap()
}

#[test]
fn zeroth_order_transmission_is_one_half_at_s_pi_over_2() {
    let s = zernike6();
    let psf = s.psf(None, &FocalGrid::centred(4.0, 0.5), Optics::Full);
    let t = psf[[2, 2]];
    // the bound; cos^2(s/2) = 0.5 for an exactly half-filled grating
    assert!((t - 0.50).abs() < 0.02, "zeroth-order transmission {t}");
}

fn defocus_curve(s: &Sensor, rm: &ResponseMatrix, amps: &[f64]) -> Vec<Vec<f64>> {
    amps.iter()
        .map(|&a| rm.reconstruct(&s.metric_for_modes(&[a, 0.0, 0.0, 0.0, 0.0, 0.0])))
        .collect()
}

#[test]
fn defocus_response_is_linear_then_saturates_and_turns_over_near_2b() {
    let s = zernike6();
    let rm = s.calibrate();
    assert!(
        !rm.pseudo_inverse && rm.condition_number < 10.0,
        "{}",
        rm.condition_number
    );
    let linear: Vec<f64> = (-5..=5)
        .filter(|&i| i != 0)
        .map(|i| 0.05 * i as f64)
        .collect();
    for (a, est) in linear.iter().zip(defocus_curve(&s, &rm, &linear)) {
        // 1:1 within 5 % (the bound) for |a| <= 0.25
        assert!(
            (est[0] / a - 1.0).abs() < 0.05,
            "a = {a}: estimate {}",
            est[0]
        );
        for (k, e) in est.iter().enumerate().skip(1) {
            // crosstalk is second order in a: well under 10 % of the input here
            assert!(e.abs() < 0.1 * a.abs(), "a = {a}: mode {k} reads {e}");
        }
    }
    let big = [0.6, 0.8, 1.0];
    for (a, est) in big.iter().zip(defocus_curve(&s, &rm, &big)) {
        assert!(est[0] < *a && est[0] > 0.0, "a = {a}: {}", est[0]);
    }
    let scan: Vec<f64> = (1..=60).map(|i| 0.05 * i as f64).collect();
    let curve = defocus_curve(&s, &rm, &scan);
    let (imax, _) = curve
        .iter()
        .enumerate()
        .max_by(|a, b| a.1[0].total_cmp(&b.1[0]))
        .unwrap();
    let turnover = scan[imax];
    // Booth's argument places the turnover at a = 2b = 1.4 rad for a point detector; finite
    // apertures and the other copies move it a little: accept 2b +- 0.3
    assert!((turnover - 1.4).abs() <= 0.3, "turnover at {turnover}");
}

/// Peak over the flux inside 1.22 lambda/D: the same for any Airy pattern, lower for an
/// aberrated PSF.
fn compactness(s: &Sensor, opd: Option<&Array2<f64>>, centre: (f64, f64), optics: bool) -> f64 {
    let g = FocalGrid::patch(8.0, centre, 2.0);
    let psf = s.psf(opd, &g, if optics { Optics::Full } else { Optics::None });
    let peak = psf.iter().copied().fold(0.0, f64::max);
    peak / disc_flux(&psf, &g, centre, 1.22)
}

#[test]
fn the_opposite_copy_collapses_to_an_airy_core_when_the_bias_is_applied() {
    let s = zernike6();
    let airy = compactness(&s, None, (0.0, 0.0), false);
    let b = s.design.biases_rad[0];
    for (applied, collapsing) in [(b, -1), (-b, 1)] {
        let opd = s.modal_phase(&[applied, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let copy = s
            .copies
            .iter()
            .find(|c| c.mode == 0 && c.sign == collapsing)
            .unwrap();
        let twin = s
            .copies
            .iter()
            .find(|c| c.mode == 0 && c.sign == -collapsing)
            .unwrap();
        let c = compactness(&s, Some(&opd), copy.position_lod, true);
        let t = compactness(&s, Some(&opd), twin.position_lod, true);
        // the collapsed copy is an Airy core up to light from the other copies' wings and
        // cross terms (a few per cent); its twin carries 2b = 1.4 rad of defocus
        assert!(
            (c / airy - 1.0).abs() < 0.05,
            "applied {applied}: collapsed copy {}",
            c / airy
        );
        assert!(t / airy < 0.6, "applied {applied}: twin {}", t / airy);
    }
}

#[test]
fn fluxes_of_modes_on_the_lit_pixels_equal_those_of_the_whole_phase_map() {
    let s = zernike6();
    let c = [0.3, -0.2, 0.0, 0.15, -0.4, 0.05];
    // the same sums in the same order on the lit pixels: the same bits
    assert_eq!(s.fluxes_for_modes(&c), s.fluxes(Some(&s.modal_phase(&c))));
    // the cache follows the coronagraph phase multiplexed in afterwards
    let phi_c = s.grid.map(|x, y| 0.3 * (x * x - y * y));
    let s = s.with_coronagraph(phi_c);
    assert_eq!(s.fluxes_for_modes(&c), s.fluxes(Some(&s.modal_phase(&c))));
}
