use super::*;
use crate::optics::noll::Noll;

#[test]
fn seeing_and_r0_conversions() {
    // 1 arcsec at 500 nm: r0 = 0.98 * 500e-9 / 4.848e-6 = 0.1011 m
    assert!((r0_from_seeing(1.0, 500e-9) - 0.10107).abs() < 1e-4);
    assert!((r0_at(0.1, 500e-9, 1000e-9) - 0.1 * 2f64.powf(1.2)).abs() < 1e-12);
}

#[test]
fn zernike_variances_of_500_screens_follow_noll_within_10_percent() {
    let measured = zernike_variances(4.0, 500, 21, 20170101, 64);
    let theory = Noll::new(crate::optics::noll::PSD_CONSTANT);
    let scale = 4f64.powf(5.0 / 3.0);
    for (k, m) in measured.iter().enumerate() {
        let j = k + 2;
        let expected = theory.variance(j) * scale;
        let ratio = m / expected;
        // 500 screens x 16 pupils: the variance of a high order is known to ~2 %, of tip and
        // tilt (correlated across a screen) to ~6 %; the bound is 10 %
        assert!(
            (ratio - 1.0).abs() < 0.10,
            "Z{j}: measured {m:.4}, Noll {expected:.4}, ratio {ratio:.3}"
        );
    }
}
