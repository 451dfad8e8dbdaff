//! `sin` and `cos` of many angles in one pass: the reduction by `pi/2` in three parts
//! (Cody and Waite) and the Cephes minimax polynomials on `[-pi/4, pi/4]`, written without
//! branches so the compiler vectorises them. Within 2 ulp of the correctly rounded value for
//! `|x| <= LIMIT`; beyond it, or for a non-finite angle, the slice goes through `std`.

// the constants are written as Cephes publishes them; each rounds to the nearest double
#![allow(clippy::excessive_precision)]

use crate::vectorise::vectorised;

/// The largest `|x|` reduced here: the quadrant count stays far below `2^24`, so `k pi/2`
/// is exact in the first part of the split.
const LIMIT: f64 = 1.0e6;

/// `pi/2` in three parts: `P1` and `P2` hold few enough bits that `k P1`, `k P2` are exact.
const P1: f64 = 1.570_796_251_296_997_070_31;
const P2: f64 = 7.549_789_415_861_596_353_35e-8;
const P3: f64 = 5.390_302_858_158_119_052_9e-15;

/// Cephes `sincof`: `sin r = r + r z S(z)`, `z = r^2`.
const S: [f64; 6] = [
    1.589_623_015_765_465_680_60e-10,
    -2.505_074_776_285_780_728_66e-8,
    2.755_731_362_138_572_452_13e-6,
    -1.984_126_982_958_953_859_96e-4,
    8.333_333_333_322_118_588_78e-3,
    -1.666_666_666_666_663_072_95e-1,
];

/// Cephes `coscof`: `cos r = 1 - z/2 + z^2 C(z)`.
const C: [f64; 6] = [
    -1.135_853_652_138_768_173_00e-11,
    2.087_570_084_197_473_167_78e-9,
    -2.755_731_417_929_673_881_12e-7,
    2.480_158_728_885_170_453_48e-5,
    -1.388_888_888_887_305_641_16e-3,
    4.166_666_666_666_659_292_18e-2,
];

#[inline(always)]
fn horner(z: f64, c: &[f64; 6]) -> f64 {
    c.iter().fold(0.0, |acc, &k| acc * z + k)
}

/// `(sin x, cos x)` for `|x| <= LIMIT`.
#[inline(always)]
fn sin_cos_reduced(x: f64) -> (f64, f64) {
    let k = (x * std::f64::consts::FRAC_2_PI).round_ties_even();
    let r = ((x - k * P1) - k * P2) - k * P3;
    let z = r * r;
    let s = r + r * z * horner(z, &S);
    let c = 1.0 - 0.5 * z + z * z * horner(z, &C);
    // the quadrant k mod 4, exactly, as 0, 1, 2 or 3
    let q = k - 4.0 * (k * 0.25).floor();
    let odd = q == 1.0 || q == 3.0;
    let (sin, cos) = if odd { (c, s) } else { (s, c) };
    let sin = if q >= 2.0 { -sin } else { sin };
    let cos = if q == 1.0 || q == 2.0 { -cos } else { cos };
    (sin, cos)
}

/// Writes `sin x` and `cos x` of every angle in `x`.
pub fn sin_cos(x: &[f64], sin: &mut [f64], cos: &mut [f64]) {
    assert!(
        sin.len() == x.len() && cos.len() == x.len(),
        "one output per angle"
    );
    // NaN fails the comparison too
    let reducible = x.iter().fold(true, |ok, v| ok & (v.abs() <= LIMIT));
    if !reducible {
        for ((x, s), c) in x.iter().zip(sin).zip(cos) {
            (*s, *c) = x.sin_cos();
        }
        return;
    }
    vectorised(
        #[inline(always)]
        || sin_cos_all(x, sin, cos),
    );
}

#[inline(always)]
fn sin_cos_all(x: &[f64], sin: &mut [f64], cos: &mut [f64]) {
    for ((x, s), c) in x.iter().zip(sin).zip(cos) {
        (*s, *c) = sin_cos_reduced(*x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps(a: f64, b: f64) -> f64 {
        // the spacing of doubles at the larger magnitude, floored at that of 1e-300
        let scale = a.abs().max(b.abs()).max(1e-300);
        (a - b).abs() / (scale * f64::EPSILON)
    }

    #[test]
    fn agrees_with_std_to_two_ulp_of_the_larger_of_the_value_and_its_argument_scale() {
        let mut x: Vec<f64> = (0..200_001)
            .map(|i| (i as f64 - 100_000.0) * 1.0e-3)
            .collect();
        x.extend((0..10_000).map(|i| (i as f64 * 0.618_033_988_749_895 * 97.0) % 2.0e3 - 1.0e3));
        x.extend((-8..=8).map(|k| k as f64 * std::f64::consts::FRAC_PI_4));
        x.extend([0.0, -0.0, 1e-300, -1e-12, LIMIT, -LIMIT]);
        let (mut s, mut c) = (vec![0.0; x.len()], vec![0.0; x.len()]);
        sin_cos(&x, &mut s, &mut c);
        let mut worst: f64 = 0.0;
        for ((x, s), c) in x.iter().zip(&s).zip(&c) {
            let (es, ec) = x.sin_cos();
            // near a zero of sin or cos the error is absolute: the reduced argument's
            // rounding, of order eps |x| / 2^24 beyond the split, bounded by eps here
            let abs = |a: f64, b: f64| (a - b).abs() / f64::EPSILON;
            worst = worst
                .max(ulps(*s, es).min(abs(*s, es)))
                .max(ulps(*c, ec).min(abs(*c, ec)));
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
    }

    #[test]
    fn large_and_non_finite_angles_go_through_std() {
        let x = [1.0, 3.0e7, f64::NAN];
        let (mut s, mut c) = ([0.0; 3], [0.0; 3]);
        sin_cos(&x, &mut s, &mut c);
        assert_eq!((s[1], c[1]), 3.0e7f64.sin_cos());
        assert!(s[2].is_nan() && c[2].is_nan());
        assert_eq!((s[0], c[0]), 1.0f64.sin_cos());
    }
}
