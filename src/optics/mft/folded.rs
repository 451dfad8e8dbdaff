//! The MFT's forward products folded about the axis.
//!
//! Pupil pixel centres are symmetric (`x` and `-x`, `y` and `-y`), and `u`, `-u` share
//! their twiddles up to the sign of the sine. So each separable product is two real
//! products of half the length: `P(x) + P(-x)` against `cos` and `P(x) - P(-x)` against
//! `sin`, on the distinct `|u|` only. The field is folded over rows and columns at once into
//! four quarter-size parts; the column products then take an eighth of the complex product's
//! arithmetic, the row products per patch half. Work buffers are kept per thread.

use super::twiddle;
use crate::optics::focal::FocalGrid;
use crate::optics::grid::PupilGrid;
use crate::optics::scratch::with_taken;
use crate::vectorise::{fused, vectorised};
use ndarray::linalg::general_mat_mul;
use ndarray::{s, Array2, ArrayView2, ArrayViewMut2, Axis};
use num_complex::Complex64;
use rayon::prelude::*;
use std::cell::RefCell;

/// The folded plan: pupil rows or columns in pairs `j <-> (n - pairs + j, pairs - 1 - j)` at
/// `x_j > 0`, then the centre of an odd grid (`x = 0`) as the last slot.
#[derive(Clone)]
pub(super) struct Folded {
    n: usize,
    pairs: usize,
    odd: bool,
    /// `slots x Na`: `cos(2 pi s |u| x_j)` and `sin(2 pi s |u| x_j)`.
    cos_x: Array2<f64>,
    sin_x: Array2<f64>,
    /// Per union column: its `|u|` index and the sign of `u`.
    columns: Vec<(usize, f64)>,
    patches: Vec<FoldedPatch>,
}

#[derive(Clone)]
struct FoldedPatch {
    col_offset: usize,
    nx: usize,
    /// `ny x slots`: `cos(2 pi s |v| y_j)`, `sin(2 pi s |v| y_j)`; the sign of each row's `v`.
    cos_y: Array2<f64>,
    sin_y: Array2<f64>,
    signs: Vec<f64>,
}

/// Per-thread work buffers: the four folded parts of the field, their products with the
/// column twiddles, and the row-even and row-odd column spectra.
#[derive(Default)]
struct Scratch {
    parts: [Vec<f64>; 4],
    products: [Vec<f64>; 4],
    even: Vec<f64>,
    odd: Vec<f64>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::default();
}

/// A `shape` view of a reused buffer, holding what it last held: the caller writes every
/// element.
fn reused(buf: &mut Vec<f64>, shape: (usize, usize)) -> ArrayViewMut2<'_, f64> {
    let len = shape.0 * shape.1;
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
    ArrayViewMut2::from_shape(shape, &mut buf[..len]).expect("length matches shape")
}

/// A zeroed `shape` view of a reused buffer.
fn zeroed(buf: &mut Vec<f64>, shape: (usize, usize)) -> ArrayViewMut2<'_, f64> {
    let mut view = reused(buf, shape);
    view.fill(0.0);
    view
}

/// Row `r` of a row-major view.
fn row(x: ArrayView2<'_, f64>, r: usize) -> &[f64] {
    x.index_axis_move(Axis(0), r)
        .to_slice()
        .expect("standard layout")
}

/// Writes `v` at column `i` of a part's real and imaginary rows.
#[inline(always)]
fn put((re, im): &mut (&mut [f64], &mut [f64]), i: usize, v: Complex64) {
    re[i] = v.re;
    im[i] = v.im;
}

/// The cosines and sines of `shape`'s twiddles `(cos, -sin)` from `twiddle(row, column)`,
/// each twiddle evaluated once.
fn cos_sin(
    shape: (usize, usize),
    twiddle: impl Fn(usize, usize) -> Complex64,
) -> (Array2<f64>, Array2<f64>) {
    let values = Array2::from_shape_fn(shape, |(r, c)| twiddle(r, c));
    (values.mapv(|t| t.re), values.mapv(|t| -t.im))
}

fn sign(k: i64) -> f64 {
    if k < 0 {
        -1.0
    } else {
        1.0
    }
}

impl Folded {
    /// `cols` is the sorted union of the patches' columns.
    pub(super) fn new(
        pupil: &PupilGrid,
        cols: &[i64],
        grids: &[FocalGrid],
        q: f64,
        scale: f64,
    ) -> Self {
        let n = pupil.n();
        let pairs = n / 2;
        let odd = n % 2 == 1;
        let xs: Vec<f64> = (0..pairs)
            .map(|j| pupil.coord(n - pairs + j))
            .chain(odd.then_some(0.0))
            .collect();
        let mut magnitudes: Vec<i64> = cols.iter().map(|c| c.abs()).collect();
        magnitudes.sort_unstable();
        magnitudes.dedup();
        // twiddle = cos - i sin of the plain product's angle
        let at = |k: i64, x: f64| twiddle(k.abs() as f64 / q, x, scale);
        let patches = grids
            .iter()
            .map(|g| {
                let rows: Vec<i64> = (0..g.ny as i64).map(|j| g.y0 + j).collect();
                let (cos_y, sin_y) = cos_sin((g.ny, xs.len()), |j, i| at(rows[j], xs[i]));
                FoldedPatch {
                    col_offset: cols.binary_search(&g.x0).expect("patch column in union"),
                    nx: g.nx,
                    cos_y,
                    sin_y,
                    signs: rows.iter().map(|&k| sign(k)).collect(),
                }
            })
            .collect();
        let (cos_x, sin_x) = cos_sin((xs.len(), magnitudes.len()), |j, k| {
            at(magnitudes[k], xs[j])
        });
        Self {
            n,
            pairs,
            odd,
            cos_x,
            sin_x,
            columns: cols
                .iter()
                .map(|c| {
                    let k = magnitudes.binary_search(&c.abs()).expect("listed");
                    (k, sign(*c))
                })
                .collect(),
            patches,
        }
    }

    fn slots(&self) -> usize {
        self.pairs + usize::from(self.odd)
    }

    /// The pupil rows (or columns) folded into slot `j`: `(x_j, -x_j)`, or the centre twice.
    fn pair(&self, j: usize) -> (usize, usize) {
        if j < self.pairs {
            (self.n - self.pairs + j, self.pairs - 1 - j)
        } else {
            (self.pairs, self.pairs)
        }
    }

    /// The focal field on every patch, as [`super::Mft::forward`].
    pub(super) fn forward(&self, field: &Array2<Complex64>) -> Vec<Array2<Complex64>> {
        assert_eq!(field.dim(), (self.n, self.n), "field on the planned grid");
        with_taken(&SCRATCH, |scratch| {
            let Scratch {
                parts,
                products,
                even,
                odd,
            } = scratch;
            vectorised(
                #[inline(always)]
                || self.fold(field, parts),
            );
            let m = self.slots();
            let (part, product) = ((2 * m, m), (2 * m, self.cos_x.ncols()));
            let twiddles = [&self.cos_x, &self.sin_x, &self.cos_x, &self.sin_x];
            for ((f, p), w) in parts.iter_mut().zip(products.iter_mut()).zip(twiddles) {
                // zeroed: the product adds to what is there
                general_mat_mul(1.0, &reused(f, part), w, 0.0, &mut zeroed(p, product));
            }
            let [ae, be, ao, bo] = products.each_mut().map(|p| reused(p, product));
            let even = self.columns_spectrum(ae.view(), be.view(), even);
            let odd = self.columns_spectrum(ao.view(), bo.view(), odd);
            self.patches.iter().map(|p| p.field(even, odd)).collect()
        })
    }

    /// The field folded over rows, then columns: with `a = P(y, x)`, `b = P(y, -x)`,
    /// `c = P(-y, x)`, `d = P(-y, -x)` for slots `(j, i)`, the parts `a+b+c+d`, `a-b+c-d`,
    /// `a+b-c-d` and `a-b-c+d`, each `2 slots x slots` with the real parts in the first
    /// `slots` rows. A centre row or column has no partner: its partner's terms are zero.
    #[inline(always)]
    fn fold(&self, field: &Array2<Complex64>, parts: &mut [Vec<f64>; 4]) {
        let (m, pairs) = (self.slots(), self.pairs);
        let zeros = vec![Complex64::ZERO; self.n];
        let [ee, eo, oe, oo] = parts.each_mut().map(|p| reused(p, (2 * m, m)));
        let mut outs = [ee, eo, oe, oo];
        for j in 0..m {
            let (yr, yl) = self.pair(j);
            let row = |y: usize| field.row(y).to_slice().expect("standard layout");
            let (top, bottom) = (row(yr), if yl == yr { &zeros[..] } else { row(yl) });
            // x_i > 0 runs right from the centre, -x_i left
            let (right, left) = (&top[self.n - pairs..], &top[..pairs]);
            let (right2, left2) = (&bottom[self.n - pairs..], &bottom[..pairs]);
            let [mut ee, mut eo, mut oe, mut oo] = outs.each_mut().map(|o| {
                let (re, im) = o.multi_slice_mut((s![j, ..], s![m + j, ..]));
                (
                    re.into_slice().expect("row of a standard array"),
                    im.into_slice().expect("row of a standard array"),
                )
            });
            for i in 0..pairs {
                let (a, b, c, d) = (
                    right[i],
                    left[pairs - 1 - i],
                    right2[i],
                    left2[pairs - 1 - i],
                );
                let (e_r, e_l, o_r, o_l) = (a + c, b + d, a - c, b - d);
                put(&mut ee, i, e_r + e_l);
                put(&mut eo, i, e_r - e_l);
                put(&mut oe, i, o_r + o_l);
                put(&mut oo, i, o_r - o_l);
            }
            if self.odd {
                // the centre column, unpaired: its odd parts are zero
                let (a, c) = (top[pairs], bottom[pairs]);
                put(&mut ee, pairs, a + c);
                put(&mut eo, pairs, Complex64::ZERO);
                put(&mut oe, pairs, a - c);
                put(&mut oo, pairs, Complex64::ZERO);
            }
        }
    }

    /// `t(j, u) = A(j, |u|) - i sign(u) B(j, |u|)` for every union column, from a part
    /// against `cos` (`A`) and its partner against `sin` (`B`): `slots x 2 Nu`, re and im
    /// interleaved per column, each row [`ROW_PAD`] values longer than it needs.
    fn columns_spectrum<'s>(
        &self,
        a: ArrayView2<f64>,
        b: ArrayView2<f64>,
        buf: &'s mut Vec<f64>,
    ) -> Operand<'s> {
        let (m, cols) = (self.slots(), 2 * self.columns.len());
        let stride = cols + ROW_PAD;
        if buf.len() < m * stride {
            buf.resize(m * stride, 0.0);
        }
        let values = &mut buf[..m * stride];
        for (j, out) in values.chunks_exact_mut(stride).enumerate() {
            let (ar, ai, br, bi) = (row(a, j), row(a, m + j), row(b, j), row(b, m + j));
            for (pair, &(k, sg)) in out[..cols].chunks_exact_mut(2).zip(&self.columns) {
                pair[0] = ar[k] + sg * bi[k];
                pair[1] = ai[k] - sg * br[k];
            }
        }
        Operand { values, stride }
    }
}

/// The padding of a column spectrum's rows: one cache line. Rows of 512 values lie 4 KiB
/// apart, all in one set of the L1 cache, and a tile of the patch products reads its
/// columns down every row: without the padding each read misses.
const ROW_PAD: usize = 8;

impl FoldedPatch {
    /// `E(v, u) = X - i sign(v) Y` with `X = cos_y . te` and `Y = sin_y . to` on this patch's
    /// columns. The products are small (a patch's rows by the slots by twice its columns):
    /// each element is accumulated over the slots in order by fused multiply-adds from zero,
    /// which is what the matrix-product kernels compute for such a product (the same bits,
    /// up to 256 slots: a pupil of 512 px) without their packing of the operands.
    fn field(&self, te: Operand, to: Operand) -> Array2<Complex64> {
        let (lo, len) = (2 * self.col_offset, 2 * self.nx);
        let rows = self.signs.len();
        // a detector-sized patch in strips of rows, so that the products' buffers stay
        // small and in cache instead of megabytes of fresh pages; the strips run in
        // parallel (each element is the same chain of operations on any thread)
        let strip = rows.clamp(1, STRIP_ROWS);
        let mut out = Array2::<Complex64>::zeros((rows, self.nx));
        let fill = |(r0, mut rows_out): (usize, ArrayViewMut2<'_, Complex64>)| {
            let r1 = r0 + rows_out.nrows();
            let (mut x, mut y) = (vec![0.0; (r1 - r0) * len], vec![0.0; (r1 - r0) * len]);
            fused(
                #[inline(always)]
                || {
                    product(self.cos_y.slice(s![r0..r1, ..]), te, lo, &mut x);
                    product(self.sin_y.slice(s![r0..r1, ..]), to, lo, &mut y);
                },
            );
            for (((x, y), &sg), mut o) in x
                .chunks_exact(len)
                .zip(y.chunks_exact(len))
                .zip(&self.signs[r0..r1])
                .zip(rows_out.rows_mut())
            {
                for ((x, y), o) in x.chunks_exact(2).zip(y.chunks_exact(2)).zip(o.iter_mut()) {
                    *o = Complex64::new(x[0] + sg * y[1], x[1] - sg * y[0]);
                }
            }
        };
        let strips = out.axis_chunks_iter_mut(Axis(0), strip);
        if rows > strip {
            strips
                .into_par_iter()
                .enumerate()
                .for_each(|(i, o)| fill((i * strip, o)));
        } else {
            strips.enumerate().for_each(|(i, o)| fill((i * strip, o)));
        }
        out
    }
}

/// Rows of a patch's field computed at a time.
const STRIP_ROWS: usize = 16;

/// `out = w . t[:, lo..lo + out.len() / w.nrows()]`, each element a chain of fused
/// multiply-adds over `w`'s columns in order, from zero. Tiles of four rows (then two, one)
/// by eight columns (then four, two, one) are accumulated in registers: independent chains,
/// so the adds' latency overlaps.
#[inline(always)]
fn product(w: ArrayView2<f64>, t: Operand, lo: usize, out: &mut [f64]) {
    let rows = w.nrows();
    let len = out.len() / rows.max(1);
    let w = w.as_slice().expect("standard layout");
    let slots = w.len() / rows.max(1);
    let mut r = 0;
    while r < rows {
        let mut block = Block {
            w: &w[r * slots..],
            slots,
            t,
            lo,
            out: &mut out[r * len..],
            len,
        };
        r += match rows - r {
            4.. => row_block::<4>(&mut block),
            2 | 3 => row_block::<2>(&mut block),
            _ => row_block::<1>(&mut block),
        };
    }
}

/// A row-major matrix's values and row length.
#[derive(Clone, Copy)]
struct Operand<'a> {
    values: &'a [f64],
    stride: usize,
}

/// Rows of a product from the first of a block: their weights (`slots` to a row), the
/// operand with its first column `lo`, and their output (`len` to a row).
struct Block<'a> {
    w: &'a [f64],
    slots: usize,
    t: Operand<'a>,
    lo: usize,
    out: &'a mut [f64],
    len: usize,
}

/// Rows `0..R` of `block`; returns `R`.
#[inline(always)]
fn row_block<const R: usize>(block: &mut Block) -> usize {
    let len = block.len;
    let mut at = 0;
    while len - at >= 8 {
        tile::<R, 8>(block, at);
        at += 8;
    }
    for width in [4, 2, 1] {
        if len - at >= width {
            match width {
                4 => tile::<R, 4>(block, at),
                2 => tile::<R, 2>(block, at),
                _ => tile::<R, 1>(block, at),
            }
            at += width;
        }
    }
    R
}

/// An `R x W` tile of a product: output columns `at..at + W` of the block's first `R` rows,
/// from the operand's columns `lo + at..lo + at + W`. Whole groups of four columns go
/// through the 256-bit kernel where the CPU has FMA (the same fused operations lane by
/// lane, so the same bits).
#[inline(always)]
fn tile<const R: usize, const W: usize>(b: &mut Block, at: usize) {
    #[cfg(target_arch = "x86_64")]
    if W % 4 == 0 && b.slots > 0 && wide::available() {
        wide::tile::<R, W>(b, at);
        return;
    }
    let (slots, col) = (b.slots, b.lo + at);
    let mut acc = [[0.0; W]; R];
    for j in 0..slots {
        let at_j = j * b.t.stride + col;
        let tr: &[f64; W] = b.t.values[at_j..at_j + W].try_into().expect("W columns");
        for (r, acc) in acc.iter_mut().enumerate() {
            let c = b.w[r * slots + j];
            for (a, &v) in acc.iter_mut().zip(tr) {
                *a = c.mul_add(v, *a);
            }
        }
    }
    for (r, acc) in acc.iter().enumerate() {
        b.out[r * b.len + at..r * b.len + at + W].copy_from_slice(acc);
    }
}

/// [`tile`] in AVX2 registers with FMA, four columns to a register.
#[cfg(target_arch = "x86_64")]
mod wide {
    use super::Block;
    use std::arch::x86_64::{
        _mm256_fmadd_pd, _mm256_loadu_pd, _mm256_set1_pd, _mm256_setzero_pd, _mm256_storeu_pd,
    };

    /// Whether the CPU has AVX2 and FMA (the answer is cached by the standard library).
    #[inline(always)]
    pub(super) fn available() -> bool {
        crate::vectorise::wide_allowed()
            && std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
    }

    /// [`super::tile`] for `W` a multiple of four, on a CPU that [`available`] says has the
    /// instructions.
    #[inline(always)]
    pub(super) fn tile<const R: usize, const W: usize>(b: &mut Block, at: usize) {
        assert!(W == 4 || W == 8, "one or two registers of columns");
        // every element the kernel reads or writes lies in its slice
        let slots = b.slots;
        assert!(slots > 0 && b.w.len() >= (R - 1) * slots + slots);
        assert!(b.t.values.len() >= (slots - 1) * b.t.stride + b.lo + at + W);
        assert!(b.out.len() >= (R - 1) * b.len + at + W);
        // the CPU's (not the portable test's switch, which another thread may flip meanwhile)
        assert!(
            std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
        );
        // SAFETY: the CPU has AVX2 and FMA, and the bounds were checked above
        unsafe { kernel::<R, W>(b, at) }
    }

    /// The tile's fused multiply-adds, from raw pointers into the slices.
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA, and every element the tile reads or writes lies in its
    /// slice (as [`tile`] checks).
    #[target_feature(enable = "avx2,fma")]
    unsafe fn kernel<const R: usize, const W: usize>(b: &mut Block, at: usize) {
        let (slots, stride, col, len) = (b.slots, b.t.stride, b.lo + at, b.len);
        let lanes = W / 4;
        let mut acc = [[_mm256_setzero_pd(); 2]; R];
        let (wp, tp, op) = (b.w.as_ptr(), b.t.values.as_ptr(), b.out.as_mut_ptr());
        for j in 0..slots {
            let row = tp.add(j * stride + col);
            let mut tv = [_mm256_setzero_pd(); 2];
            for (v, x) in tv.iter_mut().enumerate().take(lanes) {
                *x = _mm256_loadu_pd(row.add(4 * v));
            }
            for (r, acc) in acc.iter_mut().enumerate() {
                let c = _mm256_set1_pd(*wp.add(r * slots + j));
                for (a, &x) in acc.iter_mut().zip(&tv).take(lanes) {
                    *a = _mm256_fmadd_pd(c, x, *a);
                }
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            for (v, &a) in acc.iter().enumerate().take(lanes) {
                _mm256_storeu_pd(op.add(r * len + at + 4 * v), a);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_patch_product_is_the_matrix_product() {
        // every tile shape: rows 4 + 2 + 1, columns 8 + 4 + 2 + 1
        let (rows, slots, cols, lo) = (7, 19, 15, 3);
        let value = |k: usize| ((k * 7919) % 1013) as f64 / 1013.0 - 0.5;
        let w = Array2::from_shape_fn((rows, slots), |(i, j)| value(i * slots + j));
        let t = Array2::from_shape_fn((slots, cols + lo + 2), |(j, c)| value(5 + j * 41 + c));
        let mut out = vec![0.0; rows * cols];
        let operand = Operand {
            values: t.as_slice().expect("standard layout"),
            stride: t.ncols(),
        };
        fused(|| product(w.view(), operand, lo, &mut out));
        let expected = w.dot(&t.slice(s![.., lo..lo + cols]));
        for (got, want) in out.iter().zip(&expected) {
            // a different order of the same 19 products could differ by a few ulps
            assert!((got - want).abs() < 1e-14, "{got} vs {want}");
            // where the matrix-product kernel fuses its multiply-adds, as every x86 CPU with
            // FMA has it do, the chains are the same: the same bits
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("fma") {
                assert_eq!(got.to_bits(), want.to_bits());
            }
        }
    }
}
