//! Mode bases on a pupil grid: Noll Zernikes, Fourier modes, pixel-weighted Gram-Schmidt
//! re-orthonormalisation on any aperture, and projection of phase maps onto a basis.
//!
//! Coefficients are radians RMS: after [`ModeBasis::orthonormalised`] every mode has zero
//! mean and unit RMS on the aperture it is used with.

use super::grid::PupilGrid;
use super::zernike;
use ndarray::{Array2, Zip};
use rayon::prelude::*;
use std::fmt;

/// Which function a mode is.
#[derive(Debug, Clone, PartialEq)]
pub enum ModeId {
    /// Zernike polynomial, Noll index.
    Zernike(usize),
    /// `cos(2 pi (nx x + ny y)/D + c)`, `c = 0` (cosine) or `pi/2` (sine); `point` numbers the
    /// focal-plane point `(nx, ny) lambda/D` the mode probes.
    Fourier {
        point: usize,
        nx: f64,
        ny: f64,
        sine: bool,
    },
}

impl ModeId {
    /// Short column-safe label: the Noll index (`4`) or `f<point><s|c>` (`f1s`).
    pub fn label(&self) -> String {
        match self {
            ModeId::Zernike(j) => j.to_string(),
            ModeId::Fourier { point, sine, .. } => {
                format!("f{point}{}", if *sine { 's' } else { 'c' })
            }
        }
    }

    /// Noll index for Zernike modes, else the 1-based position `fallback`.
    pub fn number(&self, fallback: usize) -> usize {
        match self {
            ModeId::Zernike(j) => *j,
            ModeId::Fourier { .. } => fallback,
        }
    }
}

impl fmt::Display for ModeId {
    /// Plot label: `Z4` (Noll) or `F1S` / `F1C` as in the paper's Fig. 5.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModeId::Zernike(j) => write!(f, "Z{j}"),
            ModeId::Fourier { point, sine, .. } => {
                write!(f, "F{point}{}", if *sine { 'S' } else { 'C' })
            }
        }
    }
}

/// An ordered set of modes sampled on one pupil grid.
#[derive(Debug, Clone)]
pub struct ModeBasis {
    ids: Vec<ModeId>,
    maps: Vec<Array2<f64>>,
}

/// Every pixel centre of a pupil grid in polar coordinates on the unit disc inscribed in it
/// (`rho = 2 r / D`), for the Zernikes evaluated there.
struct Polar {
    n: usize,
    rho_theta: Vec<(f64, f64)>,
}

impl Polar {
    fn of(grid: &PupilGrid) -> Self {
        let c = grid.coords();
        let rho_theta = c
            .iter()
            .flat_map(|&y| c.iter().map(move |&x| (2.0 * x.hypot(y), y.atan2(x))))
            .collect();
        Self {
            n: grid.n(),
            rho_theta,
        }
    }

    /// The Noll Zernike `Z_j` at every pixel.
    fn zernike(&self, j: usize) -> Array2<f64> {
        let z = zernike::Polynomial::new(j);
        let values = self.rho_theta.iter().map(|&(r, t)| z.at(r, t)).collect();
        Array2::from_shape_vec((self.n, self.n), values).expect("n x n pixels")
    }
}

impl ModeBasis {
    /// Zernikes on the unit disc inscribed in the grid, as analytic Noll forms (not yet
    /// orthonormalised on a pixelated aperture).
    pub fn zernike(grid: &PupilGrid, noll: &[usize]) -> Self {
        let ids = noll.iter().map(|&j| ModeId::Zernike(j)).collect();
        let polar = Polar::of(grid);
        let maps = noll.par_iter().map(|&j| polar.zernike(j)).collect();
        Self { ids, maps }
    }

    /// Fourier modes, each `sqrt(2) cos(2 pi (nx x + ny y) + c)` so the RMS is near 1.
    pub fn fourier(grid: &PupilGrid, ids: Vec<ModeId>) -> Self {
        let polar = std::cell::OnceCell::new();
        let maps = ids
            .iter()
            .map(|id| match *id {
                ModeId::Fourier { nx, ny, sine, .. } => {
                    let c = if sine {
                        std::f64::consts::FRAC_PI_2
                    } else {
                        0.0
                    };
                    grid.map(|x, y| {
                        std::f64::consts::SQRT_2
                            * (std::f64::consts::TAU * (nx * x + ny * y) + c).cos()
                    })
                }
                ModeId::Zernike(j) => polar.get_or_init(|| Polar::of(grid)).zernike(j),
            })
            .collect();
        Self { ids, maps }
    }

    /// Builds a basis from explicit maps.
    pub fn from_maps(ids: Vec<ModeId>, maps: Vec<Array2<f64>>) -> Self {
        assert_eq!(ids.len(), maps.len());
        Self { ids, maps }
    }

    pub fn len(&self) -> usize {
        self.maps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.maps.is_empty()
    }

    pub fn ids(&self) -> &[ModeId] {
        &self.ids
    }

    pub fn maps(&self) -> &[Array2<f64>] {
        &self.maps
    }

    pub fn map(&self, k: usize) -> &Array2<f64> {
        &self.maps[k]
    }

    /// Pixel-weighted modified Gram-Schmidt on `weights` (an aperture mask or grey-level
    /// pupil), in basis order so low orders keep their shape. Piston is removed first, so every
    /// mode ends with zero mean and unit RMS on the aperture; outside it the modes are zero.
    /// Two passes keep the result orthonormal to rounding error.
    pub fn orthonormalised(&self, weights: &Array2<f64>) -> Self {
        let total = weights.sum();
        let inner = |a: &Array2<f64>, b: &Array2<f64>| weighted_dot(a, b, weights) / total;
        let piston = weights.mapv(|w| if w > 0.0 { 1.0 } else { 0.0 });
        let mut done: Vec<Array2<f64>> = Vec::with_capacity(self.len());
        for m in &self.maps {
            let mut v = m * &piston;
            for _pass in 0..2 {
                let mean = inner(&v, &piston);
                v.scaled_add(-mean, &piston);
                for u in &done {
                    let c = inner(&v, u);
                    v.scaled_add(-c, u);
                }
            }
            let rms = inner(&v, &v).sqrt();
            v.mapv_inplace(|x| x / rms);
            done.push(v);
        }
        Self {
            ids: self.ids.clone(),
            maps: done,
        }
    }

    /// Weighted inner products `<M_i, M_j>` on `weights` (the identity for an orthonormal basis).
    pub fn gram(&self, weights: &Array2<f64>) -> Vec<Vec<f64>> {
        let total = weights.sum();
        self.maps
            .iter()
            .map(|a| {
                self.maps
                    .iter()
                    .map(|b| weighted_dot(a, b, weights) / total)
                    .collect()
            })
            .collect()
    }

    /// Coefficients of `phase` on each mode: `<phase, M_k>` on `weights` (exact for an
    /// orthonormal basis).
    pub fn project(&self, phase: &Array2<f64>, weights: &Array2<f64>) -> Vec<f64> {
        let total = weights.sum();
        self.maps
            .iter()
            .map(|m| weighted_dot(phase, m, weights) / total)
            .collect()
    }

    /// The phase map `sum_k c_k M_k`.
    pub fn phase(&self, coeffs: &[f64]) -> Array2<f64> {
        assert_eq!(coeffs.len(), self.len());
        let mut out = Array2::zeros(self.maps[0].raw_dim());
        for (c, m) in coeffs.iter().zip(&self.maps) {
            if *c != 0.0 {
                out.scaled_add(*c, m);
            }
        }
        out
    }
}

fn weighted_dot(a: &Array2<f64>, b: &Array2<f64>, w: &Array2<f64>) -> f64 {
    let mut s = 0.0;
    Zip::from(a)
        .and(b)
        .and(w)
        .for_each(|&x, &y, &w| s += x * y * w);
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optics::aperture::{self, Telescope};

    fn max_off_identity(g: &[Vec<f64>]) -> f64 {
        let mut worst: f64 = 0.0;
        for (i, row) in g.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                let target = if i == j { 1.0 } else { 0.0 };
                worst = worst.max((v - target).abs());
            }
        }
        worst
    }

    #[test]
    fn gram_schmidt_is_orthonormal_on_the_obscured_wht_pupil() {
        let grid = PupilGrid::new(128);
        let wht = aperture::telescope(&grid, &Telescope::wht());
        let noll: Vec<usize> = (2..=66).collect();
        let raw = ModeBasis::zernike(&grid, &noll);
        // the raw Zernikes are far from orthogonal on an obscured pupil ...
        assert!(max_off_identity(&raw.gram(&wht)) > 0.1);
        let on = raw.orthonormalised(&wht);
        // ... and orthonormal to rounding after re-orthonormalisation (the issue asks 1e-10)
        assert!(max_off_identity(&on.gram(&wht)) < 1e-10);
        for m in on.maps() {
            let mean = (m * &wht).sum() / wht.sum();
            assert!(mean.abs() < 1e-12);
        }
    }

    #[test]
    fn a_basis_holds_each_zernike_at_each_pixel_centre_bit_for_bit() {
        // the polar coordinates and radial coefficients are worked out once per basis; the
        // values must be those of the point-by-point definition exactly
        let grid = PupilGrid::new(37);
        let noll: Vec<usize> = (1..=28).collect();
        let basis = ModeBasis::zernike(&grid, &noll);
        let ids: Vec<ModeId> = noll.iter().map(|&j| ModeId::Zernike(j)).collect();
        let mixed = ModeBasis::fourier(&grid, ids);
        for (k, &j) in noll.iter().enumerate() {
            let direct = grid.map(|x, y| zernike::zernike(j, 2.0 * x.hypot(y), y.atan2(x)));
            assert!(basis
                .map(k)
                .iter()
                .zip(&direct)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
            assert_eq!(mixed.map(k), &direct, "Z{j} among Fourier modes");
        }
    }

    #[test]
    fn low_orders_keep_their_shape_after_orthonormalisation() {
        let grid = PupilGrid::new(128);
        let circ = aperture::circular(&grid);
        let raw = ModeBasis::zernike(&grid, &[4, 5, 6, 7]);
        let on = raw.orthonormalised(&circ);
        for k in 0..4 {
            let corr = weighted_dot(raw.map(k), on.map(k), &circ)
                / (weighted_dot(raw.map(k), raw.map(k), &circ).sqrt()
                    * weighted_dot(on.map(k), on.map(k), &circ).sqrt());
            // on an unobscured disc the analytic modes are nearly orthonormal already
            assert!(corr > 0.999, "mode {k}: {corr}");
        }
    }

    #[test]
    fn projection_recovers_the_coefficients_of_a_synthesised_phase() {
        let grid = PupilGrid::new(96);
        let circ = aperture::circular(&grid);
        let basis = ModeBasis::zernike(&grid, &(4..=15).collect::<Vec<_>>()).orthonormalised(&circ);
        let coeffs: Vec<f64> = (0..basis.len()).map(|k| 0.1 * k as f64 - 0.4).collect();
        let back = basis.project(&basis.phase(&coeffs), &circ);
        for (a, b) in coeffs.iter().zip(back) {
            assert!((a - b).abs() < 1e-12);
        }
    }

    #[test]
    fn fourier_modes_have_unit_rms_and_labels() {
        let grid = PupilGrid::new(128);
        let circ = aperture::circular(&grid);
        let ids = vec![
            ModeId::Fourier {
                point: 1,
                nx: 3.5,
                ny: 0.0,
                sine: true,
            },
            ModeId::Fourier {
                point: 1,
                nx: 3.5,
                ny: 0.0,
                sine: false,
            },
        ];
        let b = ModeBasis::fourier(&grid, ids).orthonormalised(&circ);
        assert!(max_off_identity(&b.gram(&circ)) < 1e-10);
        assert_eq!(b.ids()[0].label(), "f1s");
        assert_eq!(b.ids()[1].to_string(), "F1C");
    }
}
