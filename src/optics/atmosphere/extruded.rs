//! Non-periodic von Karman screens of any length by column extrusion (Assemat et al. 2006,
//! "infinite" phase screens). A periodic FFT screen long along the wind but a few pupils
//! across is anisotropic: its coarse frequency step across the wind puts the power of a
//! whole cell at zero cross-wind frequency, and the pupil's path revisits the same strip
//! every screen length. Here each new column `X` is drawn from a stencil `Z` of earlier
//! samples as `X = A Z + B beta`, `A = C_xz C_zz^-1`, `B B^T = C_xx - A C_zx`, `beta` white,
//! with the exact von Karman phase covariance, so the screen's statistics hold at every
//! separation up to the stencil's reach and it never repeats within its length.
//!
//! Stencil: the two previous columns in full, then columns 4, 8, ... up to
//! [`STENCIL_REACH_PX`] back, their rows thinned to every `d/2`-th sample. The first
//! [`STENCIL_REACH_PX`] columns come from a square periodic FFT screen with subharmonics.

use super::{PhaseScreen, ScreenSpec};
use crate::optics::noll::ln_gamma;
use nalgebra::{DMatrix, DVector};
use ndarray::{s, Array2, ShapeBuilder};
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;
use std::collections::HashMap;
use std::f64::consts::PI;

/// How far back (samples) the stencil reaches, and the side of the starting FFT screen.
pub const STENCIL_REACH_PX: usize = 1024;
/// An infinite outer scale is taken as this many metres (the covariance needs a finite
/// one; at 1 km the low orders of a metre-class pupil differ from Kolmogorov by < 1 %).
const KOLMOGOROV_OUTER_SCALE_M: f64 = 1000.0;

/// The von Karman phase covariance (rad^2) at separation `r` (m).
struct Covariance {
    scale: f64,
    k: f64,
}

impl Covariance {
    fn new(r0_m: f64, outer_scale_m: f64) -> Self {
        let l0 = if outer_scale_m.is_finite() {
            outer_scale_m
        } else {
            KOLMOGOROV_OUTER_SCALE_M
        };
        let g = |x: f64| ln_gamma(x).exp();
        // (L0/r0)^(5/3) 2^(-5/6) Gamma(11/6) / pi^(8/3) (24/5 Gamma(6/5))^(5/6)
        let scale = (l0 / r0_m).powf(5.0 / 3.0) * 2f64.powf(-5.0 / 6.0) * g(11.0 / 6.0)
            / PI.powf(8.0 / 3.0)
            * (24.0 / 5.0 * g(6.0 / 5.0)).powf(5.0 / 6.0);
        Self {
            scale,
            k: 2.0 * PI / l0,
        }
    }

    /// `scale x^(5/6) K_(5/6)(x)`, `x = 2 pi r / L0`; at `r = 0` its limit
    /// `2^(-1/6) Gamma(5/6)`.
    fn at(&self, r: f64) -> f64 {
        let x = self.k * r;
        if x == 0.0 {
            return self.scale * 2f64.powf(-1.0 / 6.0) * ln_gamma(5.0 / 6.0).exp();
        }
        self.scale * x.powf(5.0 / 6.0) * bessel_k(5.0 / 6.0, x)
    }
}

/// The modified Bessel function `K_nu(x)`, `x > 0`, from `int_0^inf exp(-x cosh t) cosh(nu t)
/// dt` by the trapezoid rule, which for this smooth, even, decaying integrand converges
/// geometrically in the step (0.01 gives ~1e-12 relative).
fn bessel_k(nu: f64, x: f64) -> f64 {
    const STEP: f64 = 0.01;
    let mut sum = 0.5 * (-x).exp();
    let mut t = STEP;
    loop {
        let term = (-x * t.cosh()).exp() * (nu * t).cosh();
        sum += term;
        if x * t.cosh() > 60.0 {
            break;
        }
        t += STEP;
    }
    sum * STEP
}

/// One stencil sample: columns back from the new one, and its row.
type Point = (usize, usize);

fn stencil(ny: usize, reach: usize) -> Vec<Point> {
    let mut pts: Vec<Point> = (1..=2).flat_map(|d| (0..ny).map(move |y| (d, y))).collect();
    let mut d = 4;
    while d <= reach {
        let step = (d / 2).min(ny.max(2) - 1).max(1);
        let mut rows: Vec<usize> = (0..ny).step_by(step).collect();
        if rows.last() != Some(&(ny - 1)) {
            rows.push(ny - 1);
        }
        pts.extend(rows.into_iter().map(|y| (d, y)));
        d *= 2;
    }
    pts
}

/// The extrusion operators `A` (ny x stencil) and `B` (ny x ny), row-major.
struct Extruder {
    stencil: Vec<Point>,
    a: Vec<f64>,
    b: Vec<f64>,
    ny: usize,
}

impl Extruder {
    fn new(ny: usize, dx_m: f64, cov: &Covariance, reach: usize) -> Self {
        let stencil = stencil(ny, reach);
        let mut memo: HashMap<(usize, usize), f64> = HashMap::new();
        let mut c = |dx: usize, dy: usize| -> f64 {
            *memo
                .entry((dx, dy))
                .or_insert_with(|| cov.at(dx_m * ((dx * dx + dy * dy) as f64).sqrt()))
        };
        let ns = stencil.len();
        let czz = DMatrix::from_fn(ns, ns, |i, j| {
            let (p, q) = (stencil[i], stencil[j]);
            c(p.0.abs_diff(q.0), p.1.abs_diff(q.1))
        });
        // the new column sits 0 columns back
        let czx = DMatrix::from_fn(ns, ny, |i, y| {
            let p = stencil[i];
            c(p.0, p.1.abs_diff(y))
        });
        let cxx = DMatrix::from_fn(ny, ny, |i, j| c(0, i.abs_diff(j)));
        // A^T = C_zz^-1 C_zx (C_zz is symmetric)
        let at = match czz.clone().cholesky() {
            Some(ch) => ch.solve(&czx),
            None => czz
                .lu()
                .solve(&czx)
                .unwrap_or_else(|| DMatrix::zeros(ns, ny)),
        };
        let bbt = &cxx - at.transpose() * &czx;
        let bbt = (&bbt + bbt.transpose()) * 0.5;
        let eig = bbt.symmetric_eigen();
        let sqrt_l = DVector::from_iterator(ny, eig.eigenvalues.iter().map(|l| l.max(0.0).sqrt()));
        let b = &eig.eigenvectors * DMatrix::from_diagonal(&sqrt_l);
        let a: Vec<f64> = (0..ny)
            .flat_map(|y| (0..ns).map(move |i| (y, i)))
            .map(|(y, i)| at[(i, y)])
            .collect();
        let b: Vec<f64> = (0..ny)
            .flat_map(|y| (0..ny).map(move |j| (y, j)))
            .map(|(y, j)| b[(y, j)])
            .collect();
        Self { stencil, a, b, ny }
    }

    /// Appends column `x` to the column-major `data` (columns `0..x` present).
    fn extrude(&self, data: &mut Vec<f64>, x: usize, rng: &mut impl Rng) {
        let ny = self.ny;
        let z: Vec<f64> = self
            .stencil
            .iter()
            .map(|&(d, y)| data[(x - d) * ny + y])
            .collect();
        let beta: Vec<f64> = (0..ny).map(|_| rng.sample(StandardNormal)).collect();
        let ns = z.len();
        for y in 0..ny {
            let a = &self.a[y * ns..(y + 1) * ns];
            let b = &self.b[y * ny..(y + 1) * ny];
            let v = a.iter().zip(&z).map(|(a, z)| a * z).sum::<f64>()
                + b.iter().zip(&beta).map(|(b, e)| b * e).sum::<f64>();
            data.push(v);
        }
    }
}

/// A screen of `spec.nx` columns (along the wind) by `spec.ny` rows, extruded past a square
/// periodic start; it wraps after `nx` columns like any [`PhaseScreen`], but with a seam.
pub fn extruded(spec: &ScreenSpec, rng: &mut impl Rng) -> PhaseScreen {
    let (nx, ny) = (spec.nx, spec.ny);
    let reach = STENCIL_REACH_PX.min(nx);
    let start = PhaseScreen::generate(
        &ScreenSpec {
            nx: reach,
            ny: reach.max(ny),
            ..spec.clone()
        },
        rng,
    );
    let mut data: Vec<f64> = Vec::with_capacity(nx * ny);
    let block = start.phase.slice(s![..ny, ..]);
    for x in 0..reach {
        data.extend(block.column(x).iter());
    }
    if nx > reach {
        let cov = Covariance::new(spec.r0_m, spec.outer_scale_m);
        let ex = Extruder::new(ny, spec.dx_m, &cov, reach);
        for x in reach..nx {
            ex.extrude(&mut data, x, rng);
        }
    }
    let phase = Array2::from_shape_vec((ny, nx).f(), data).expect("nx * ny samples");
    PhaseScreen {
        phase,
        dx_m: spec.dx_m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_covariance_gives_von_karman_structure_inside_the_outer_scale() {
        // D(r) = 2 (C(0) - C(r)) = 6.88 (r/r0)^(5/3) (1 - 1.485 (r/L0)^(1/3) + O((r/L0)^2));
        // at r/L0 = 1e-4 the bracket is 0.931, the next term ~1e-7
        let cov = Covariance::new(0.1, 100.0);
        let r = 0.01;
        let d = 2.0 * (cov.at(0.0) - cov.at(r));
        let expected =
            6.88 * (r / 0.1f64).powf(5.0 / 3.0) * (1.0 - 1.485 * 1e-4f64.powf(1.0 / 3.0));
        // 6.88 is itself rounded (6.8839): 0.1 %
        assert!((d / expected - 1.0).abs() < 0.003, "{d} vs {expected}");
    }

    #[test]
    fn extruded_screens_are_isotropic_and_follow_noll() {
        use crate::optics::{aperture, grid::PupilGrid, modes::ModeBasis, noll::Noll};
        use rand::SeedableRng;
        let n = 32;
        let grid = PupilGrid::new(n);
        let ap = aperture::circular(&grid);
        let js: Vec<usize> = (2..=9).collect();
        let basis = ModeBasis::zernike(&grid, &js).orthonormalised(&ap);
        let spec = ScreenSpec {
            nx: 4096,
            ny: n + 2,
            dx_m: 1.0 / n as f64,
            r0_m: 1.0, // D/r0 = 1
            outer_scale_m: f64::INFINITY,
            subharmonic_levels: 3,
        };
        let (mut sums, mut count) = (vec![0.0; js.len()], 0.0);
        for seed in 0..8 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let screen = extruded(&spec, &mut rng);
            // pupils a diameter apart along the extruded part only
            for k in (STENCIL_REACH_PX / n)..(spec.nx / n - 1) {
                let p = screen.patch(n, k as f64, 0.0);
                for (s, c) in sums.iter_mut().zip(basis.project(&p, &ap)) {
                    *s += c * c;
                }
                count += 1.0;
            }
        }
        let var: Vec<f64> = sums.iter().map(|s| s / count).collect();
        let noll = Noll::new(crate::optics::noll::PSD_CONSTANT);
        // 720 pupils, neighbours correlated in the low orders: a variance is known to about
        // 10 % per mode, the mean ratio over Noll 4-9 to about 5 %; the outer scale of
        // 1 km takes < 1 %
        let ratio: f64 = (2..8).map(|m| var[m] / noll.variance(js[m])).sum::<f64>() / 6.0;
        assert!((ratio - 1.0).abs() < 0.12, "Noll 4-9 over Noll: {ratio}");
        // tip against tilt: a wrapped FFT screen of 4 D across gave 0.56
        assert!(
            (var[0] / var[1] - 1.0).abs() < 0.3,
            "tip {} tilt {}",
            var[0],
            var[1]
        );
    }

    #[test]
    fn bessel_k_matches_closed_forms() {
        // K_(1/2)(x) = sqrt(pi / 2x) e^-x
        for x in [0.01, 0.5, 3.0] {
            let exact = (PI / (2.0 * x)).sqrt() * (-x).exp();
            assert!((bessel_k(0.5, x) / exact - 1.0).abs() < 1e-9, "x = {x}");
        }
    }
}
