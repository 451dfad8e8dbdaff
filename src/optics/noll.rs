//! Kolmogorov statistics of Zernike coefficients (Noll 1976), computed from the theory.
//!
//! For the phase PSD `Phi(f) = c r0^(-5/3) f^(-11/3)` (f in cycles per metre), the variance
//! of a Noll-normalised Zernike of radial order `n` on a pupil of diameter D is
//!
//! `<a_j^2> = K c (n + 1) Gamma(n - 5/6) / (Gamma(17/6)^2 Gamma(n + 23/6)) (D/r0)^(5/3)`,
//! `K = 8 pi^(8/3) Gamma(14/3) / 2^(14/3)`,
//!
//! from the Weber-Schafheitlin integral of `J_(n+1)^2(x) x^(-14/3)`. The piston-removed
//! variance `Delta_1` is the sum over every mode (radial order n holds n + 1 modes), evaluated
//! to n = 10^6 (the tail beyond is below 1e-10); `Delta_J = Delta_1 - sum_(j=2..J) <a_j^2>`.
//! With `c = 0.02284` this reproduces Noll's Table IV; the von Karman screens of cmws use 0.023.

use super::zernike::noll_to_nm;
use std::f64::consts::PI;

/// The constant that reproduces Noll's Table IV.
pub const NOLL_TABLE_CONSTANT: f64 = 0.02284;
/// The phase-PSD constant of PHYSICS.md Sec. 7 (used by the screens).
pub const PSD_CONSTANT: f64 = 0.023;

/// ln Gamma(x) for x > 0 (`libm`'s `lgamma`, the C library's algorithm).
pub fn ln_gamma(x: f64) -> f64 {
    libm::lgamma(x)
}

/// Kolmogorov statistics for one PSD constant.
#[derive(Debug, Clone, Copy)]
pub struct Noll {
    constant: f64,
}

impl Noll {
    pub fn new(psd_constant: f64) -> Self {
        Self {
            constant: psd_constant,
        }
    }

    /// Variance of any mode of radial order `n >= 1`, in (D/r0)^(5/3) rad^2.
    pub fn order_variance(&self, n: usize) -> f64 {
        let k = 8.0 * PI.powf(8.0 / 3.0) * ln_gamma(14.0 / 3.0).exp() / 2f64.powf(14.0 / 3.0);
        let n_f = n as f64;
        let ratio =
            (ln_gamma(n_f - 5.0 / 6.0) - 2.0 * ln_gamma(17.0 / 6.0) - ln_gamma(n_f + 23.0 / 6.0))
                .exp();
        k * self.constant * (n_f + 1.0) * ratio
    }

    /// Variance of Noll mode `j >= 2`, in (D/r0)^(5/3) rad^2 (piston has no finite variance).
    pub fn variance(&self, j: usize) -> f64 {
        assert!(j >= 2, "piston has no finite Kolmogorov variance");
        self.order_variance(noll_to_nm(j).0)
    }

    /// `Delta_1`: the piston-removed phase variance.
    pub fn delta_1(&self) -> f64 {
        (1..=1_000_000)
            .map(|n| (n as f64 + 1.0) * self.order_variance(n))
            .sum()
    }

    /// `Delta_J` for J = 1..=max_j: the variance left after removing the first J modes.
    pub fn residuals(&self, max_j: usize) -> Vec<f64> {
        let mut d = self.delta_1();
        let mut out = vec![d];
        for j in 2..=max_j {
            d -= self.variance(j);
            out.push(d);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_matches_known_values() {
        // Gamma(1/2) = sqrt(pi), Gamma(5) = 24, Gamma(1/6) = 5.566316001780235
        assert!((ln_gamma(0.5) - PI.sqrt().ln()).abs() < 1e-13);
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-13);
        assert!((ln_gamma(1.0 / 6.0) - 5.566_316_001_780_235f64.ln()).abs() < 1e-12);
    }

    #[test]
    fn table_iv_is_reproduced_to_one_percent() {
        // Noll (1976) Table IV, as printed in PHYSICS.md
        let table = [
            1.0299, 0.582, 0.134, 0.111, 0.0880, 0.0648, 0.0587, 0.0525, 0.0463, 0.0401, 0.0377,
            0.0352, 0.0328, 0.0304, 0.0279, 0.0267, 0.0255, 0.0243, 0.0232, 0.0220, 0.0208,
        ];
        let ours = Noll::new(NOLL_TABLE_CONSTANT).residuals(21);
        for (j, (t, o)) in table.iter().zip(&ours).enumerate() {
            assert!((o / t - 1.0).abs() < 0.01, "Delta_{} = {o} vs {t}", j + 1);
        }
    }

    #[test]
    fn the_papers_constant_gives_1_0371_and_the_asymptote_holds() {
        let n = Noll::new(PSD_CONSTANT);
        assert!((n.delta_1() - 1.0371).abs() < 1e-4);
        // Delta_J ~ 0.2944 J^(-sqrt(3)/2) for large J (Noll's fit, a few per cent)
        let r = Noll::new(NOLL_TABLE_CONSTANT).residuals(200);
        let fit = 0.2944 * 200f64.powf(-(3f64.sqrt()) / 2.0);
        assert!((r[199] / fit - 1.0).abs() < 0.05, "{} vs {fit}", r[199]);
    }
}
