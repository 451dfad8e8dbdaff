use super::*;
use crate::optics::aperture;
use crate::optics::grid::PupilGrid;
use crate::optics::modes::ModeBasis;
use crate::optics::noll::Noll;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn seeing_and_r0_conversions() {
    // 1 arcsec at 500 nm: r0 = 0.98 * 500e-9 / 4.848e-6 = 0.1011 m
    assert!((r0_from_seeing(1.0, 500e-9) - 0.10107).abs() < 1e-4);
    assert!((r0_at(0.1, 500e-9, 1000e-9) - 0.1 * 2f64.powf(1.2)).abs() < 1e-12);
}

#[test]
fn zernike_variances_of_500_screens_follow_noll_within_10_percent() {
    let n = 64;
    let grid = PupilGrid::new(n);
    let ap = aperture::circular(&grid);
    let noll_js: Vec<usize> = (2..=21).collect();
    let basis = ModeBasis::zernike(&grid, &noll_js).orthonormalised(&ap);
    let d = 1.0;
    let spec = ScreenSpec {
        nx: 4 * n,
        ny: 4 * n,
        dx_m: d / n as f64,
        r0_m: d / 4.0, // D/r0 = 4
        outer_scale_m: f64::INFINITY,
        subharmonic_levels: 3,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(20170101);
    let screens = 500;
    let mut var = vec![0.0; noll_js.len()];
    for s in 0..screens {
        let screen = PhaseScreen::generate(&spec, &mut rng);
        // the 16 disjoint pupils of a 4D x 4D screen: more samples per screen (nearly
        // independent for all but the lowest orders)
        let _ = s;
        for (px, py) in (0..4).flat_map(|a| (0..4).map(move |b| (a, b))) {
            let patch = screen.patch(n, px as f64 * d, py as f64 * d);
            for (v, c) in var.iter_mut().zip(basis.project(&patch, &ap)) {
                *v += c * c / (16 * screens) as f64;
            }
        }
    }
    let theory = Noll::new(crate::optics::noll::PSD_CONSTANT);
    let scale = 4f64.powf(5.0 / 3.0);
    for (k, j) in noll_js.iter().enumerate() {
        let expected = theory.variance(*j) * scale;
        let ratio = var[k] / expected;
        // 500 screens x 16 pupils: the variance of a high order is known to ~2 %, of tip and
        // tilt (correlated across a screen) to ~6 %; the bound is 10 %
        assert!(
            (ratio - 1.0).abs() < 0.10,
            "Z{j}: measured {:.4}, Noll {expected:.4}, ratio {ratio:.3}",
            var[k]
        );
    }
}
