//! The matrix Fourier transform (Soummer et al. 2007) from a pupil grid to any set of
//! lattice-aligned focal patches at any sampling and field of view.
//!
//! `E(u, v) = sum_{x,y} P(x, y) exp(-2 pi i s (u x + v y))`, with `x, y` in D, `u, v` in
//! lambda0/D and `s = lambda0/lambda`. The transform is separable: one product of the pupil
//! with the union of all patches' columns, then one small product per patch. A plan holds
//! the twiddle matrices for one (pupil grid, focal patches, wavelength) and is reused.
//! The forward transform is computed folded about the axis ([`folded`]); the plain complex
//! twiddles serve the adjoint and the tests, and are made the first time they are needed.

mod folded;

use super::focal::FocalGrid;
use super::grid::PupilGrid;
use folded::Folded;
use ndarray::{s, Array2};
use num_complex::Complex64;
use std::f64::consts::TAU;
use std::sync::OnceLock;

#[derive(Clone)]
struct PatchPlan {
    col_offset: usize,
    /// `ny x N`: rows of the patch against pupil rows.
    wy: Array2<Complex64>,
}

/// The plain complex twiddles: pupil columns against the union of patch columns (`N x Nu`)
/// and each patch's rows against pupil rows.
#[derive(Clone)]
struct Plain {
    wx_t: Array2<Complex64>,
    patches: Vec<PatchPlan>,
}

/// A cached matrix-Fourier-transform plan.
#[derive(Clone)]
pub struct Mft {
    grids: Vec<FocalGrid>,
    pupil: PupilGrid,
    /// The sorted union of the patches' columns.
    cols: Vec<i64>,
    scale: f64,
    folded: Folded,
    /// Made the first time the adjoint needs them: the forward transform never does.
    plain: OnceLock<Plain>,
}

fn twiddle(freq: f64, x: f64, scale: f64) -> Complex64 {
    Complex64::from_polar(1.0, -TAU * scale * freq * x)
}

impl Mft {
    /// Plans the transform from `pupil` to `grids` (all at one sampling q) at
    /// `scale = lambda0 / lambda`.
    pub fn new(pupil: &PupilGrid, grids: &[FocalGrid], scale: f64) -> Self {
        assert!(!grids.is_empty(), "an MFT needs at least one focal patch");
        let q = grids[0].q;
        assert!(
            grids.iter().all(|g| g.q == q),
            "all patches share one sampling"
        );
        let mut cols: Vec<i64> = grids.iter().flat_map(|g| g.columns()).collect();
        cols.sort_unstable();
        cols.dedup();
        Self {
            grids: grids.to_vec(),
            pupil: *pupil,
            folded: Folded::new(pupil, &cols, grids, q, scale),
            cols,
            scale,
            plain: OnceLock::new(),
        }
    }

    fn plain(&self) -> &Plain {
        self.plain.get_or_init(|| {
            let (xs, n, scale) = (self.pupil.coords(), self.pupil.n(), self.scale);
            let q = self.grids[0].q;
            let cols = &self.cols;
            Plain {
                wx_t: Array2::from_shape_fn((n, cols.len()), |(ix, c)| {
                    twiddle(cols[c] as f64 / q, xs[ix], scale)
                }),
                patches: self
                    .grids
                    .iter()
                    .map(|g| PatchPlan {
                        col_offset: cols.binary_search(&g.x0).expect("patch column in union"),
                        wy: Array2::from_shape_fn((g.ny, n), |(j, iy)| {
                            twiddle(g.v(j), xs[iy], scale)
                        }),
                    })
                    .collect(),
            }
        })
    }

    pub fn grids(&self) -> &[FocalGrid] {
        &self.grids
    }

    /// The (unnormalised) focal field on every patch.
    pub fn forward(&self, pupil_field: &Array2<Complex64>) -> Vec<Array2<Complex64>> {
        self.folded.forward(pupil_field)
    }

    /// [`Mft::forward`] as the plain complex products, for the tests.
    #[cfg(test)]
    fn forward_plain(&self, pupil_field: &Array2<Complex64>) -> Vec<Array2<Complex64>> {
        let plain = self.plain();
        let t = pupil_field.dot(&plain.wx_t);
        plain
            .patches
            .iter()
            .zip(&self.grids)
            .map(|(p, g)| {
                let block = t.slice(s![.., p.col_offset..p.col_offset + g.nx]);
                p.wy.dot(&block)
            })
            .collect()
    }

    /// The adjoint (conjugate transpose) of [`Mft::forward`]: `sum_p Wy_p^H E_p Wx_p^H`,
    /// the unnormalised inverse transform restricted to the patches.
    pub fn adjoint(&self, fields: &[Array2<Complex64>]) -> Array2<Complex64> {
        let plain = self.plain();
        let n = plain.wx_t.nrows();
        let mut t = Array2::<Complex64>::zeros((n, plain.wx_t.ncols()));
        for ((p, g), e) in plain.patches.iter().zip(&self.grids).zip(fields) {
            let block = p.wy.t().mapv(|c| c.conj()).dot(e);
            let mut dst = t.slice_mut(s![.., p.col_offset..p.col_offset + g.nx]);
            dst += &block;
        }
        t.dot(&plain.wx_t.t().mapv(|c| c.conj()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adjoint_satisfies_the_inner_product_identity() {
        let pupil = PupilGrid::new(24);
        let grids = [
            FocalGrid::centred(2.0, 3.0),
            FocalGrid::patch(2.0, (5.0, 1.0), 1.0),
        ];
        let mft = Mft::new(&pupil, &grids, 0.9);
        let x = Array2::from_shape_fn((24, 24), |(y, x)| {
            Complex64::new((x * y) as f64 % 7.0, x as f64 - 3.0)
        });
        let ys: Vec<Array2<Complex64>> = grids
            .iter()
            .map(|g| {
                Array2::from_shape_fn((g.ny, g.nx), |(j, i)| {
                    Complex64::new(i as f64 - 1.0, (j * i) as f64 % 3.0)
                })
            })
            .collect();
        let fx = mft.forward(&x);
        let lhs: Complex64 = fx
            .iter()
            .zip(&ys)
            .map(|(a, b)| (a * &b.mapv(|c| c.conj())).sum())
            .sum();
        let rhs: Complex64 = (&x * &mft.adjoint(&ys).mapv(|c| c.conj())).sum();
        // <F x, y> = <x, F^H y>: equal to rounding
        assert!((lhs - rhs).norm() < 1e-9 * lhs.norm());
    }

    #[test]
    fn the_folded_transform_equals_the_plain_one_for_even_and_odd_grids() {
        for n in [16, 17] {
            let pupil = PupilGrid::new(n);
            let grids = [
                FocalGrid::patch(3.0, (2.4, -1.7), 1.22),
                FocalGrid::patch(3.0, (-2.4, 1.7), 1.22),
                FocalGrid::patch(3.0, (0.0, 4.0), 1.0),
            ];
            let mft = Mft::new(&pupil, &grids, 0.85);
            let field = Array2::from_shape_fn((n, n), |(y, x)| {
                Complex64::new((x * 7 + y * 3) as f64 % 5.0 - 2.0, (x * y) as f64 % 3.0)
            });
            let plain = mft.forward_plain(&field);
            let folded = mft.forward(&field);
            for (p, f) in plain.iter().zip(&folded) {
                assert_eq!(p.dim(), f.dim());
                let scale = p.iter().map(|c| c.norm()).fold(0.0, f64::max);
                for (p, f) in p.iter().zip(f) {
                    // sums of n^2 terms reordered: rounding of order n eps of the largest
                    assert!((p - f).norm() < 1e-13 * scale, "n = {n}: {p} vs {f}");
                }
            }
        }
    }

    #[test]
    fn patches_equal_the_matching_part_of_a_full_grid() {
        let pupil = PupilGrid::new(32);
        let field = Array2::from_shape_fn((32, 32), |(y, x)| {
            Complex64::from_polar(1.0, 0.1 * x as f64 - 0.05 * (y * y) as f64)
        });
        let full = FocalGrid::centred(3.0, 8.0);
        let patch = FocalGrid::patch(3.0, (2.4, -1.7), 1.22);
        let whole = &Mft::new(&pupil, std::slice::from_ref(&full), 1.0).forward(&field)[0];
        let part = &Mft::new(&pupil, &[FocalGrid::centred(3.0, 1.0), patch.clone()], 1.0)
            .forward(&field)[1];
        for j in 0..patch.ny {
            for i in 0..patch.nx {
                let (r, c) = full.index_of(patch.u(i), patch.v(j)).unwrap();
                assert!((whole[[r, c]] - part[[j, i]]).norm() < 1e-9);
            }
        }
    }
}
