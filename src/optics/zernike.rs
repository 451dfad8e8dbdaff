//! Zernike polynomials with Noll (1976) indexing and normalisation.
//!
//! `j >= 1`; for `m != 0` even `j` carries `cos(m theta)` and odd `j` carries `sin(m theta)`;
//! the normalisation is `sqrt(n + 1)` for `m = 0` and `sqrt(2 (n + 1))` otherwise, so every
//! polynomial has unit RMS over the unit disc.

/// Radial order `n` and signed azimuthal order `m` of Noll index `j` (`m < 0` means sine).
pub fn noll_to_nm(j: usize) -> (usize, i64) {
    assert!(j >= 1, "Noll indices start at 1");
    let mut n = 0usize;
    while (n + 1) * (n + 2) / 2 < j {
        n += 1;
    }
    let p = j - n * (n + 1) / 2 - 1; // position within the radial order, 0-based
    let m_abs = if n % 2 == 0 {
        2 * p.div_ceil(2)
    } else {
        2 * (p / 2) + 1
    } as i64;
    let m = if m_abs == 0 || j % 2 == 0 {
        m_abs
    } else {
        -m_abs
    };
    (n, m)
}

/// The radial polynomial `R_n^|m|(rho)`.
pub fn radial(n: usize, m_abs: usize, rho: f64) -> f64 {
    radial_sum(&radial_terms(n, m_abs), rho)
}

/// The terms `(coefficient, power)` of `R_n^|m|`, highest power first.
fn radial_terms(n: usize, m_abs: usize) -> Vec<(f64, i32)> {
    debug_assert!(m_abs <= n && (n - m_abs) % 2 == 0);
    (0..=(n - m_abs) / 2)
        .map(|s| {
            let num = factorial(n - s);
            let den =
                factorial(s) * factorial((n + m_abs) / 2 - s) * factorial((n - m_abs) / 2 - s);
            let sign = if s % 2 == 0 { 1.0 } else { -1.0 };
            (sign * num / den, (n - 2 * s) as i32)
        })
        .collect()
}

fn radial_sum(terms: &[(f64, i32)], rho: f64) -> f64 {
    terms
        .iter()
        .fold(0.0, |sum, &(c, power)| sum + c * rho.powi(power))
}

fn factorial(k: usize) -> f64 {
    (1..=k).map(|i| i as f64).product()
}

/// Noll-normalised Zernike `Z_j` at polar coordinates `(rho, theta)` on the unit disc.
pub fn zernike(j: usize, rho: f64, theta: f64) -> f64 {
    Polynomial::new(j).at(rho, theta)
}

/// `Z_j` with its order, normalisation and radial coefficients worked out once, for
/// evaluating at many points ([`zernike`] evaluates it at one).
#[derive(Debug, Clone)]
pub struct Polynomial {
    m: i64,
    norm: f64,
    terms: Vec<(f64, i32)>,
}

impl Polynomial {
    pub fn new(j: usize) -> Self {
        let (n, m) = noll_to_nm(j);
        let norm = if m == 0 {
            ((n + 1) as f64).sqrt()
        } else {
            (2.0 * (n + 1) as f64).sqrt()
        };
        Self {
            m,
            norm,
            terms: radial_terms(n, m.unsigned_abs() as usize),
        }
    }

    /// The value at polar coordinates `(rho, theta)`.
    pub fn at(&self, rho: f64, theta: f64) -> f64 {
        let r = radial_sum(&self.terms, rho);
        if self.m == 0 {
            self.norm * r
        } else {
            let angle = self.m.unsigned_abs() as f64 * theta;
            self.norm * r * if self.m > 0 { angle.cos() } else { angle.sin() }
        }
    }
}

/// A short human name for the low orders (used in plot labels), else `Z<j>`.
pub fn name(j: usize) -> String {
    let known = [
        "piston",
        "tip",
        "tilt",
        "defocus",
        "oblique astigmatism",
        "vertical astigmatism",
        "vertical coma",
        "horizontal coma",
        "vertical trefoil",
        "oblique trefoil",
        "primary spherical",
    ];
    known
        .get(j.wrapping_sub(1))
        .map_or_else(|| format!("Z{j}"), |s| s.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn noll_ordering_matches_the_published_table() {
        let table = [
            (1, (0, 0)),
            (2, (1, 1)),
            (3, (1, -1)),
            (4, (2, 0)),
            (5, (2, -2)),
            (6, (2, 2)),
            (7, (3, -1)),
            (8, (3, 1)),
            (9, (3, -3)),
            (10, (3, 3)),
            (11, (4, 0)),
            (12, (4, 2)),
            (13, (4, -2)),
            (14, (4, 4)),
            (15, (4, -4)),
            (16, (5, 1)),
            (17, (5, -1)),
            (22, (6, 0)),
            (65, (10, -10)),
            (66, (10, 10)),
        ];
        for (j, nm) in table {
            assert_eq!(noll_to_nm(j), nm, "j = {j}");
        }
    }

    #[test]
    fn low_orders_match_the_analytic_noll_forms() {
        // Noll (1976) Table I, written out by hand.
        type Form = fn(f64, f64) -> f64;
        let forms: [(usize, Form); 8] = [
            (2, |r, t| 2.0 * r * t.cos()),
            (4, |r, _| 3f64.sqrt() * (2.0 * r * r - 1.0)),
            (5, |r, t| 6f64.sqrt() * r * r * (2.0 * t).sin()),
            (6, |r, t| 6f64.sqrt() * r * r * (2.0 * t).cos()),
            (7, |r, t| {
                8f64.sqrt() * (3.0 * r.powi(3) - 2.0 * r) * t.sin()
            }),
            (9, |r, t| 8f64.sqrt() * r.powi(3) * (3.0 * t).sin()),
            (11, |r, _| {
                5f64.sqrt() * (6.0 * r.powi(4) - 6.0 * r * r + 1.0)
            }),
            (16, |r, t| {
                12f64.sqrt() * (10.0 * r.powi(5) - 12.0 * r.powi(3) + 3.0 * r) * t.cos()
            }),
        ];
        for (j, f) in forms {
            for &(r, t) in &[(0.0, 0.0), (0.3, 0.7), (0.8, 2.5), (1.0, -1.2)] {
                // exact polynomials: only floating-point rounding separates them
                assert!(
                    (zernike(j, r, t) - f(r, t)).abs() < 1e-12,
                    "j = {j} at ({r}, {t})"
                );
            }
        }
    }

    /// Gauss-Legendre nodes and weights on [0, 1] (Newton on P_n), exact for polynomials of
    /// degree < 2n.
    fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
        (0..n)
            .map(|i| {
                let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
                let mut dp = 0.0;
                for _ in 0..100 {
                    let (mut p0, mut p1) = (1.0, x);
                    for k in 2..=n {
                        let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                        p0 = p1;
                        p1 = p2;
                    }
                    dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
                    let dx = p1 / dp;
                    x -= dx;
                    if dx.abs() < 1e-15 {
                        break;
                    }
                }
                let w = 2.0 / ((1.0 - x * x) * dp * dp);
                (0.5 * (x + 1.0), 0.5 * w)
            })
            .collect()
    }

    #[test]
    fn every_mode_up_to_66_is_orthonormal_on_the_disc() {
        // Gauss-Legendre in r (16 nodes: exact to degree 31 >= 2 n + 1 = 21) and the
        // trapezoid rule in theta (exact for harmonics below 128): exact up to rounding.
        let radial = gauss_legendre(16);
        let nt = 128;
        let inner = |a: usize, b: usize| {
            let mut s = 0.0;
            for &(r, w) in &radial {
                for it in 0..nt {
                    let t = 2.0 * PI * it as f64 / nt as f64;
                    s += w * r * zernike(a, r, t) * zernike(b, r, t);
                }
            }
            s * 2.0 / nt as f64 // divide by the disc area pi, times 2 pi / nt
        };
        for j in 1..=66 {
            assert!(
                (inner(j, j) - 1.0).abs() < 1e-10,
                "j = {j}: {}",
                inner(j, j)
            );
            for k in [j + 1, j + 2, j + 7] {
                assert!(inner(j, k).abs() < 1e-10, "<Z{j}, Z{k}> = {}", inner(j, k));
            }
        }
    }
}
