//! Von Karman / Kolmogorov phase screens by the FFT method with subharmonics (Lane et al.
//! 1992) restoring the low-order power, seeing and r0 conversions, and frozen-flow sampling.
//!
//! PSD `Phi(f) = 0.023 r0^(-5/3) (f^2 + 1/L0^2)^(-11/6)` (f in cycles per metre; `L0 = inf`
//! is Kolmogorov). A screen is in radians at the wavelength its r0 refers to; since
//! `r0 ∝ lambda^(6/5)`, the phase at another wavelength scales as `lambda_ref/lambda`.
//! Screens are periodic: frozen flow wraps around after one screen length. Measured on 500
//! screens of 4 D (3 subharmonic levels): Noll 4-21 within 3 % of Noll, tip and tilt 5-7 %
//! low (the power below the last subharmonic level is missing).

use super::noll::PSD_CONSTANT;
use ndarray::Array2;
use num_complex::Complex64;
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;
use rustfft::FftPlanner;
use std::f64::consts::TAU;

/// Seeing FWHM (arcsec) to r0 (m) at `lambda_m`: `eps = 0.98 lambda / r0`.
pub fn r0_from_seeing(seeing_arcsec: f64, lambda_m: f64) -> f64 {
    0.98 * lambda_m / (seeing_arcsec / 206_264.806_247)
}

/// r0 scaled from `from_m` to `to_m` wavelength (`r0 ∝ lambda^(6/5)`).
pub fn r0_at(r0: f64, from_m: f64, to_m: f64) -> f64 {
    r0 * (to_m / from_m).powf(1.2)
}

/// What a screen is made of.
#[derive(Debug, Clone, PartialEq)]
pub struct ScreenSpec {
    /// Samples along x (the wind direction) and y.
    pub nx: usize,
    pub ny: usize,
    /// Sample pitch (m).
    pub dx_m: f64,
    /// Fried parameter (m) at the screen's wavelength.
    pub r0_m: f64,
    /// Outer scale (m); `f64::INFINITY` for Kolmogorov.
    pub outer_scale_m: f64,
    /// Subharmonic levels (0 = plain FFT screen; 3 is usual).
    pub subharmonic_levels: usize,
}

impl ScreenSpec {
    fn psd(&self, fx: f64, fy: f64) -> f64 {
        let l0 = if self.outer_scale_m.is_finite() {
            1.0 / (self.outer_scale_m * self.outer_scale_m)
        } else {
            0.0
        };
        let f2 = fx * fx + fy * fy + l0;
        if f2 == 0.0 {
            return 0.0;
        }
        PSD_CONSTANT * self.r0_m.powf(-5.0 / 3.0) * f2.powf(-11.0 / 6.0)
    }

    /// Power in a subharmonic cell of size `dfx x dfy` centred on `(fx, fy)`: the cell
    /// integral of the PSD (8 x 8 midpoint rule). Point values there underestimate the
    /// tip/tilt power because the PSD is steep and convex near zero (the flaw of plain
    /// subharmonics that Johansson & Gavel 1994 pointed out). The main FFT grid keeps point
    /// values: integrating its first ring too would put low-frequency power at the ring's
    /// centre frequency and over-weight defocus (measured: +11 %).
    fn cell_power(&self, fx: f64, fy: f64, dfx: f64, dfy: f64) -> f64 {
        const SUB: usize = 8;
        let mut sum = 0.0;
        for a in 0..SUB {
            for b in 0..SUB {
                let ux = fx + dfx * ((a as f64 + 0.5) / SUB as f64 - 0.5);
                let uy = fy + dfy * ((b as f64 + 0.5) / SUB as f64 - 0.5);
                sum += self.psd(ux, uy);
            }
        }
        sum * dfx * dfy / (SUB * SUB) as f64
    }
}

/// A periodic phase screen (radians), indexed `[y, x]`.
#[derive(Debug, Clone)]
pub struct PhaseScreen {
    pub phase: Array2<f64>,
    pub dx_m: f64,
}

impl PhaseScreen {
    /// Draws a screen from `rng`.
    pub fn generate(spec: &ScreenSpec, rng: &mut impl Rng) -> Self {
        let (nx, ny) = (spec.nx, spec.ny);
        let (dfx, dfy) = (1.0 / (nx as f64 * spec.dx_m), 1.0 / (ny as f64 * spec.dx_m));
        let freq = |k: usize, n: usize, df: f64| {
            if k <= n / 2 {
                k as f64 * df
            } else {
                (k as f64 - n as f64) * df
            }
        };
        let mut c = Array2::<Complex64>::zeros((ny, nx));
        for ((j, i), v) in c.indexed_iter_mut() {
            let (fx, fy) = (freq(i, nx, dfx), freq(j, ny, dfy));
            if fx == 0.0 && fy == 0.0 {
                continue; // the central cell is left to the subharmonics
            }
            *v = gaussian(rng) * (spec.psd(fx, fy) * dfx * dfy).sqrt();
        }
        let mut planner = FftPlanner::new();
        let (row, col) = (planner.plan_fft_inverse(nx), planner.plan_fft_inverse(ny));
        for mut lane in c.rows_mut() {
            let mut v: Vec<Complex64> = lane.to_vec();
            row.process(&mut v);
            lane.iter_mut().zip(v).for_each(|(d, s)| *d = s);
        }
        for mut lane in c.columns_mut() {
            let mut v: Vec<Complex64> = lane.to_vec();
            col.process(&mut v);
            lane.iter_mut().zip(v).for_each(|(d, s)| *d = s);
        }
        let mut phase = c.mapv(|z| z.re);
        add_subharmonics(&mut phase, spec, dfx, dfy, rng);
        let mean = phase.mean().unwrap_or(0.0);
        phase.mapv_inplace(|p| p - mean);
        Self {
            phase,
            dx_m: spec.dx_m,
        }
    }

    /// An `n x n` pupil of pitch `pitch_m` centred at `(x_m, y_m)` on the screen, its axes
    /// rotated by `angle_rad`, bilinearly interpolated and wrapping periodically.
    pub fn sample(
        &self,
        n: usize,
        pitch_m: f64,
        centre_m: (f64, f64),
        angle_rad: f64,
    ) -> Array2<f64> {
        let (ny, nx) = self.phase.dim();
        let (s, c) = angle_rad.sin_cos();
        let half = 0.5 * (n as f64 - 1.0);
        Array2::from_shape_fn((n, n), |(j, i)| {
            let (px, py) = ((i as f64 - half) * pitch_m, (j as f64 - half) * pitch_m);
            let fx = (centre_m.0 + c * px - s * py) / self.dx_m;
            let fy = (centre_m.1 + s * px + c * py) / self.dx_m;
            self.bilinear(fx, fy, nx, ny)
        })
    }

    fn bilinear(&self, fx: f64, fy: f64, nx: usize, ny: usize) -> f64 {
        let (ix, iy) = (fx.floor(), fy.floor());
        let (tx, ty) = (fx - ix, fy - iy);
        let x0 = (ix as i64).rem_euclid(nx as i64) as usize;
        let y0 = (iy as i64).rem_euclid(ny as i64) as usize;
        let (x1, y1) = ((x0 + 1) % nx, (y0 + 1) % ny);
        let p = &self.phase;
        (1.0 - ty) * ((1.0 - tx) * p[[y0, x0]] + tx * p[[y0, x1]])
            + ty * ((1.0 - tx) * p[[y1, x0]] + tx * p[[y1, x1]])
    }

    /// The `n x n` patch whose lower-left sample sits at `(x_m, y_m)`, bilinearly
    /// interpolated, wrapping periodically.
    pub fn patch(&self, n: usize, x_m: f64, y_m: f64) -> Array2<f64> {
        let (ny, nx) = self.phase.dim();
        let (fx, fy) = (x_m / self.dx_m, y_m / self.dx_m);
        let (ix, iy) = (fx.floor(), fy.floor());
        let (tx, ty) = (fx - ix, fy - iy);
        let wrap = |v: f64, n: usize| (v as i64).rem_euclid(n as i64) as usize;
        Array2::from_shape_fn((n, n), |(j, i)| {
            let x0 = wrap(ix + i as f64, nx);
            let y0 = wrap(iy + j as f64, ny);
            let (x1, y1) = ((x0 + 1) % nx, (y0 + 1) % ny);
            let p = &self.phase;
            (1.0 - ty) * ((1.0 - tx) * p[[y0, x0]] + tx * p[[y0, x1]])
                + ty * ((1.0 - tx) * p[[y1, x0]] + tx * p[[y1, x1]])
        })
    }
}

fn gaussian(rng: &mut impl Rng) -> Complex64 {
    Complex64::new(rng.sample(StandardNormal), rng.sample(StandardNormal))
}

/// Lane et al. (1992): 3 x 3 grids of frequencies `df/3^p` around zero, `p = 1..levels`.
/// Each term is separable in x and y, so it costs one complex product per sample.
fn add_subharmonics(
    phase: &mut Array2<f64>,
    spec: &ScreenSpec,
    dfx: f64,
    dfy: f64,
    rng: &mut impl Rng,
) {
    let (ny, nx) = phase.dim();
    let wave = |f: f64, n: usize| -> Vec<Complex64> {
        (0..n)
            .map(|k| Complex64::from_polar(1.0, TAU * f * k as f64 * spec.dx_m))
            .collect()
    };
    for p in 1..=spec.subharmonic_levels {
        let s = 3f64.powi(p as i32);
        let (ddx, ddy) = (dfx / s, dfy / s);
        for a in -1i32..=1 {
            for b in -1i32..=1 {
                if a == 0 && b == 0 {
                    continue;
                }
                let (fx, fy) = (a as f64 * ddx, b as f64 * ddy);
                let c = gaussian(rng) * spec.cell_power(fx, fy, ddx, ddy).sqrt();
                let (ex, ey) = (wave(fx, nx), wave(fy, ny));
                for ((j, i), v) in phase.indexed_iter_mut() {
                    *v += (c * ex[i] * ey[j]).re;
                }
            }
        }
    }
}

/// Measured Zernike variances (rad^2) of Noll 2..=`max_j` over `screens` Kolmogorov screens
/// at `d_over_r0`: each screen is 4 D square (3 subharmonic levels) and yields its 16 disjoint
/// pupils of `n_px` pixels. Screens are drawn in parallel, each from its own seed, and summed
/// in order, so the result does not depend on the thread count.
pub fn zernike_variances(
    d_over_r0: f64,
    screens: usize,
    max_j: usize,
    seed: u64,
    n_px: usize,
) -> Vec<f64> {
    use super::{aperture, grid::PupilGrid, modes::ModeBasis};
    use rand::SeedableRng;
    use rayon::prelude::*;
    let grid = PupilGrid::new(n_px);
    let ap = aperture::circular(&grid);
    let js: Vec<usize> = (2..=max_j).collect();
    let basis = ModeBasis::zernike(&grid, &js).orthonormalised(&ap);
    let spec = ScreenSpec {
        nx: 4 * n_px,
        ny: 4 * n_px,
        dx_m: 1.0 / n_px as f64,
        r0_m: 1.0 / d_over_r0,
        outer_scale_m: f64::INFINITY,
        subharmonic_levels: 3,
    };
    let per_screen: Vec<Vec<f64>> = (0..screens)
        .into_par_iter()
        .map(|k| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed.wrapping_add(k as u64));
            let screen = PhaseScreen::generate(&spec, &mut rng);
            let mut sums = vec![0.0; js.len()];
            for (px, py) in (0..4).flat_map(|a| (0..4).map(move |b| (a, b))) {
                let patch = screen.patch(n_px, px as f64, py as f64);
                for (s, c) in sums.iter_mut().zip(basis.project(&patch, &ap)) {
                    *s += c * c;
                }
            }
            sums
        })
        .collect();
    let n = (16 * screens) as f64;
    (0..js.len())
        .map(|m| per_screen.iter().map(|s| s[m]).sum::<f64>() / n)
        .collect()
}

pub mod extruded;

#[cfg(test)]
mod tests;
