//! The multiplexed binary computer-generated hologram (paper Eqs. 2-8).
//!
//! `H(x) = sum_k 2 cos(2 pi u_k . x/D + b_k M_k(x))` and `phi_h = s` where `H < 0`, else 0.
//! With the forward transform `E(u) = sum P exp(-2 pi i u . x)` used throughout cmws, the
//! term `exp(i (2 pi u_k . x + b_k M_k))` lands at `+u_k` carrying `+b_k`, its conjugate at
//! `-u_k` carrying `-b_k`. (This is Eq. 5 with the carrier written as `-u_k`; only the sign
//! convention of which copy is called `+` depends on it.)

use crate::optics::grid::PupilGrid;
use ndarray::{Array2, Zip};
use std::f64::consts::TAU;

/// The continuous multiplexed interferogram `H` (mean zero) on the grid.
pub fn interferogram(
    grid: &PupilGrid,
    carriers_lod: &[(f64, f64)],
    biases_rad: &[f64],
    modes: &[Array2<f64>],
) -> Array2<f64> {
    let xs = grid.coords();
    let mut h = Array2::<f64>::zeros((grid.n(), grid.n()));
    for ((&(ux, uy), &b), m) in carriers_lod.iter().zip(biases_rad).zip(modes) {
        Zip::indexed(&mut h).and(m).for_each(|(iy, ix), h, &m| {
            *h += 2.0 * (TAU * (ux * xs[ix] + uy * xs[iy]) + b * m).cos();
        });
    }
    h
}

/// The binary phase-only hologram: `s` where `H < 0`, 0 elsewhere, zero outside the aperture.
pub fn binary_phase(h: &Array2<f64>, aperture: &Array2<f64>, s_rad: f64) -> Array2<f64> {
    let mut phi = Array2::zeros(h.raw_dim());
    Zip::from(&mut phi)
        .and(h)
        .and(aperture)
        .for_each(|p, &h, &a| {
            if a > 0.0 && h < 0.0 {
                *p = s_rad;
            }
        });
    phi
}

/// Expected zeroth-order (science) transmission `|<exp(i phi_h)>|^2` over the aperture.
pub fn zeroth_order_transmission(phi_h: &Array2<f64>, aperture: &Array2<f64>) -> f64 {
    let (mut re, mut im, mut w) = (0.0, 0.0, 0.0);
    Zip::from(phi_h).and(aperture).for_each(|&p, &a| {
        re += a * p.cos();
        im += a * p.sin();
        w += a;
    });
    (re * re + im * im) / (w * w)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optics::aperture;

    #[test]
    fn half_filled_grating_transmits_cos_squared_of_half_s() {
        let grid = PupilGrid::new(128);
        let ap = aperture::circular(&grid);
        let flat = vec![Array2::zeros((128, 128))];
        let h = interferogram(&grid, &[(10.3, 4.1)], &[0.0], &flat);
        for s in [0.25, 0.5, 0.75] {
            let s = s * std::f64::consts::PI;
            let t = zeroth_order_transmission(&binary_phase(&h, &ap, s), &ap);
            // a pixelated half-filled grating: fill factor deviates from 1/2 by ~1/N
            assert!((t - (s / 2.0).cos().powi(2)).abs() < 0.02, "s = {s}: {t}");
        }
    }
}
