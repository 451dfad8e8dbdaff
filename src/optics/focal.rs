//! Focal-plane sampling: lattice-aligned rectangular grids in units of `lambda0/D`.
//!
//! Every grid at sampling `q` (pixels per lambda0/D) puts its samples on the lattice
//! `u = k/q` for integer `k`, so patches around different PSF copies share columns and a
//! full field of view is just a large patch. Arrays are indexed `[row, col] = [v, u]`.

use ndarray::Array2;

/// `nx x ny` samples at `u = (x0 + i)/q`, `v = (y0 + j)/q` (lambda0/D).
#[derive(Debug, Clone, PartialEq)]
pub struct FocalGrid {
    pub q: f64,
    pub x0: i64,
    pub y0: i64,
    pub nx: usize,
    pub ny: usize,
}

impl FocalGrid {
    /// A square grid centred on the optical axis covering `[-half_width, half_width]`.
    pub fn centred(q: f64, half_width_lod: f64) -> Self {
        let h = (half_width_lod * q).ceil() as i64;
        Self {
            q,
            x0: -h,
            y0: -h,
            nx: (2 * h + 1) as usize,
            ny: (2 * h + 1) as usize,
        }
    }

    /// A whole detector of `dims` (rows, columns) at `q` pixels per lambda0/D, the optical
    /// axis at pixel `axis_px` (x, y) rounded to the nearest pixel.
    pub fn detector(q: f64, axis_px: (f64, f64), dims: (usize, usize)) -> Self {
        Self {
            q,
            x0: -(axis_px.0.round() as i64),
            y0: -(axis_px.1.round() as i64),
            nx: dims.1,
            ny: dims.0,
        }
    }

    /// The grid an FFT of an `m`-point padded array produces (`u = (i - m/2)/q`).
    pub fn fft_layout(q: f64, m: usize) -> Self {
        let h = (m / 2) as i64;
        Self {
            q,
            x0: -h,
            y0: -h,
            nx: m,
            ny: m,
        }
    }

    /// The smallest lattice patch holding a disc of `radius_lod` around `centre` plus one
    /// sample of margin.
    pub fn patch(q: f64, centre: (f64, f64), radius_lod: f64) -> Self {
        let h = (radius_lod * q).ceil() as i64 + 1;
        let cx = (centre.0 * q).round() as i64;
        let cy = (centre.1 * q).round() as i64;
        Self {
            q,
            x0: cx - h,
            y0: cy - h,
            nx: (2 * h + 1) as usize,
            ny: (2 * h + 1) as usize,
        }
    }

    pub fn u(&self, i: usize) -> f64 {
        (self.x0 + i as i64) as f64 / self.q
    }

    pub fn v(&self, j: usize) -> f64 {
        (self.y0 + j as i64) as f64 / self.q
    }

    /// Lattice column indices `k` of this grid.
    pub fn columns(&self) -> std::ops::Range<i64> {
        self.x0..self.x0 + self.nx as i64
    }

    /// Area of one sample in (lambda0/D)^2.
    pub fn pixel_area(&self) -> f64 {
        1.0 / (self.q * self.q)
    }

    /// Index `(row, col)` of the sample nearest to `(u, v)`, if inside.
    pub fn index_of(&self, u: f64, v: f64) -> Option<(usize, usize)> {
        let i = (u * self.q).round() as i64 - self.x0;
        let j = (v * self.q).round() as i64 - self.y0;
        (i >= 0 && j >= 0 && (i as usize) < self.nx && (j as usize) < self.ny)
            .then_some((j as usize, i as usize))
    }

    /// Fractional overlap of every sample's square pixel with a disc of `radius_lod` at
    /// `centre`, estimated on a `sub x sub` sub-grid per pixel (area error ~ 1/sub per edge
    /// pixel).
    pub fn disc_weights(&self, centre: (f64, f64), radius_lod: f64, sub: usize) -> Array2<f64> {
        Array2::from_shape_fn((self.ny, self.nx), |(j, i)| {
            let (du, dv) = (
                (self.u(i) - centre.0) * self.q,
                (self.v(j) - centre.1) * self.q,
            );
            pixel_coverage(du, dv, radius_lod * self.q, sub)
        })
    }
}

/// Fraction of a unit square pixel whose centre sits at `(dx, dy)` (pixels) from a disc's
/// centre that lies inside the disc of `radius_px`, estimated on a `sub x sub` sub-grid
/// (`sub` at most [`MAX_SUB`]).
pub fn pixel_coverage(dx: f64, dy: f64, radius_px: f64, sub: usize) -> f64 {
    wholly(dx, dy, radius_px).unwrap_or_else(|| partial(dx, &half_chords(dy, radius_px, sub), sub))
}

/// The largest sub-grid [`pixel_coverage`] takes.
pub const MAX_SUB: usize = 16;

/// [`pixel_coverage`] along one row of pixels (one `dy`): the sub-rows' chords through the
/// disc are found once for the row, and every pixel's coverage is the very value
/// [`pixel_coverage`] gives.
pub struct RowCoverage {
    dy: f64,
    radius_px: f64,
    sub: usize,
    halves: [f64; MAX_SUB],
}

impl RowCoverage {
    pub fn new(dy: f64, radius_px: f64, sub: usize) -> Self {
        Self {
            dy,
            radius_px,
            sub,
            halves: half_chords(dy, radius_px, sub),
        }
    }

    /// The coverage of the pixel `dx` from the disc's centre along this row.
    #[inline]
    pub fn at(&self, dx: f64) -> f64 {
        wholly(dx, self.dy, self.radius_px).unwrap_or_else(|| partial(dx, &self.halves, self.sub))
    }

    /// The coverage of a pixel that [`Self::spans`] put on the disc's edge (in `outer`, not
    /// in `inner`): [`Self::at`]'s value, without its test for wholly inside or outside.
    #[inline]
    pub fn at_edge(&self, dx: f64) -> f64 {
        partial(dx, &self.halves, self.sub)
    }

    /// [`Self::at`] of every pixel `x` in `lo..=hi` along this row, the disc centred at
    /// column `centre` (each pixel at `dx = x - centre`), the same values with only the
    /// rim's pixels given their sub-samples ([`Self::spans`]).
    pub fn along(&self, centre: f64, lo: i64, hi: i64) -> impl Iterator<Item = f64> + '_ {
        let spans = self.spans(centre, lo, hi);
        let (a, b) = spans.outer.unwrap_or((hi + 1, hi));
        let (i, j) = spans.inner.unwrap_or((b + 1, b));
        (lo..=hi).map(move |x| {
            if x < a || x > b {
                0.0
            } else if (i..=j).contains(&x) {
                1.0
            } else {
                self.at_edge(x as f64 - centre)
            }
        })
    }

    /// Of the pixels `x` in `lo..=hi` along this row, the disc centred at column `centre`
    /// (each pixel at `dx = x - centre`), the columns whose coverage [`Self::at`] may make
    /// non-zero (`outer`, all others are exactly 0) and the columns it makes exactly 1
    /// (`inner`, within `outer`). Both are decided by the very test `at` makes, started
    /// from the chords' analytic ends and moved a pixel at a time.
    pub fn spans(&self, centre: f64, lo: i64, hi: i64) -> RowSpans {
        let (r, ay) = (self.radius_px, self.dy.abs());
        let outside = |x: i64| wholly(x as f64 - centre, self.dy, r) == Some(0.0);
        let inside = |x: i64| wholly(x as f64 - centre, self.dy, r) == Some(1.0);
        let near_y = (ay - 0.5).max(0.0);
        if near_y >= r || lo > hi {
            return RowSpans::EMPTY;
        }
        // outer: the nearest point within the radius, |dx| < sqrt(r^2 - near_y^2) + 1/2
        let reach = (r * r - near_y * near_y).sqrt() + 0.5;
        let Some(outer) = span_where(&|x| !outside(x), centre, reach, lo, hi) else {
            return RowSpans::EMPTY;
        };
        // inner: the farthest corner within it, |dx| <= sqrt(r^2 - (ay + 1/2)^2) - 1/2
        let far_y = ay + 0.5;
        let inner = if far_y < r {
            let reach = (r * r - far_y * far_y).sqrt() - 0.5;
            span_where(&inside, centre, reach, outer.0, outer.1)
        } else {
            None
        };
        RowSpans {
            outer: Some(outer),
            inner,
        }
    }
}

/// Per row of a row-major `side`-wide block of weights, the columns from its first to its
/// last non-zero weight (`start..end`; `(0, 0)` for a row without one).
pub fn weighted_spans<T: Copy + PartialOrd + Default>(
    weights: &[T],
    side: usize,
) -> Vec<(usize, usize)> {
    let zero = T::default();
    weights
        .chunks_exact(side)
        .map(|w| match w.iter().position(|&v| v > zero) {
            Some(a) => (
                a,
                side - w.iter().rev().position(|&v| v > zero).unwrap_or(0),
            ),
            None => (0, 0),
        })
        .collect()
}

/// Where along a row a disc's pixels are partly or wholly inside: inclusive column ranges.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RowSpans {
    /// Columns whose coverage may be non-zero.
    pub outer: Option<(i64, i64)>,
    /// Columns wholly inside (coverage exactly 1).
    pub inner: Option<(i64, i64)>,
}

impl RowSpans {
    const EMPTY: Self = Self {
        outer: None,
        inner: None,
    };
}

/// The columns in `lo..=hi` where `holds` is true, `holds` being true on one run of
/// columns about `centre` (a disc's chord): started from `centre -+ reach` and moved a column
/// at a time until `holds` says where the run ends.
fn span_where(
    holds: &dyn Fn(i64) -> bool,
    centre: f64,
    reach: f64,
    lo: i64,
    hi: i64,
) -> Option<(i64, i64)> {
    if reach.is_nan() || reach < 0.0 {
        return None;
    }
    // the column nearest the centre (either, at a tie), then the chord's analytic ends
    let mid = floor_small((centre + 0.5).clamp(lo as f64, hi as f64)).clamp(lo, hi);
    if !holds(mid) {
        return None;
    }
    let mut a = ceil_small((centre - reach).clamp(lo as f64, mid as f64)).clamp(lo, mid);
    while a < mid && !holds(a) {
        a += 1;
    }
    while a > lo && holds(a - 1) {
        a -= 1;
    }
    let mut b = floor_small((centre + reach).clamp(mid as f64, hi as f64)).clamp(mid, hi);
    while b > mid && !holds(b) {
        b -= 1;
    }
    while b < hi && holds(b + 1) {
        b += 1;
    }
    Some((a, b))
}

/// 1 or 0 for a pixel wholly inside or outside the disc (its farthest corner inside, its
/// nearest point outside), found without a square root; `None` for a pixel on the edge. On
/// such pixels every sub-sample is inside (outside) by at least half a sub-sample, so the
/// count [`partial`] would make is exactly all (none) of them.
#[inline]
fn wholly(dx: f64, dy: f64, radius_px: f64) -> Option<f64> {
    let (ax, ay) = (dx.abs(), dy.abs());
    let r2 = radius_px * radius_px;
    let (nx, ny) = ((ax - 0.5).max(0.0), (ay - 0.5).max(0.0));
    if nx * nx + ny * ny >= r2 {
        return Some(0.0);
    }
    let (fx, fy) = (ax + 0.5, ay + 0.5);
    (fx * fx + fy * fy <= r2).then_some(1.0)
}

/// The half-width of the disc's chord along each of a pixel row's `sub` sub-rows (NaN where
/// the sub-row misses the disc).
fn half_chords(dy: f64, radius_px: f64, sub: usize) -> [f64; MAX_SUB] {
    assert!(
        sub <= MAX_SUB,
        "at most {MAX_SUB} sub-samples per pixel side"
    );
    let r2 = radius_px * radius_px;
    let n = sub as f64;
    let mut halves = [f64::NAN; MAX_SUB];
    for (b, h) in halves.iter_mut().enumerate().take(sub) {
        let py = dy - 0.5 + (b as f64 + 0.5) / n;
        let rest = r2 - py * py;
        if rest >= 0.0 {
            *h = rest.sqrt();
        }
    }
    halves
}

/// The share of a pixel's `sub x sub` sub-samples inside the disc: per sub-row, those inside
/// the chord |px| <= half, counted directly: px_a = dx - 0.5 + (a + 0.5) / sub lies in
/// [-half, half] for a in [lo, hi].
#[inline]
fn partial(dx: f64, halves: &[f64; MAX_SUB], sub: usize) -> f64 {
    let n = sub as f64;
    let mut inside = 0i64;
    for &half in &halves[..sub] {
        if half.is_nan() {
            continue;
        }
        // clamped to [-1, sub] first, so the integer floor and ceiling below are exact
        // (and need no libm call)
        let lo = ((-half - dx + 0.5) * n - 0.5).clamp(-1.0, n);
        let hi = ((half - dx + 0.5) * n - 0.5).clamp(-1.0, n);
        let lo = ceil_small(lo).max(0);
        let hi = floor_small(hi).min(sub as i64 - 1);
        if hi >= lo {
            inside += hi - lo + 1;
        }
    }
    inside as f64 / (sub * sub) as f64
}

/// `floor` of a small finite value by integer conversion.
fn floor_small(v: f64) -> i64 {
    let t = v as i64;
    if (t as f64) > v {
        t - 1
    } else {
        t
    }
}

/// `ceil` of a small finite value by integer conversion.
fn ceil_small(v: f64) -> i64 {
    let t = v as i64;
    if (t as f64) < v {
        t + 1
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centred_grid_has_a_sample_on_axis() {
        let g = FocalGrid::centred(4.0, 3.0);
        assert_eq!(g.nx, 25);
        assert_eq!(g.index_of(0.0, 0.0), Some((12, 12)));
        assert_eq!(g.u(0), -3.0);
    }

    #[test]
    fn row_spans_hold_exactly_the_pixels_the_coverage_does() {
        // every row of discs of several radii and centres: outside the outer span the
        // coverage is 0, inside the inner span 1, and the spans are as wide as they can be
        for &(r, cx, cy) in &[
            (16.0, 128.3, 127.61),
            (4.88, 10.5, 10.5),
            (0.7, 3.2, 3.9),
            (2.0, 0.1, 0.0),
            (6.25, 7.0, 251.0),
        ] {
            for y in (cy as i64 - 20)..=(cy as i64 + 20) {
                let row = RowCoverage::new(y as f64 - cy, r, 4);
                let (lo, hi) = (0, 255);
                let spans = row.spans(cx, lo, hi);
                let test = |x: i64| wholly(x as f64 - cx, y as f64 - cy, r);
                let covered: Vec<i64> = (lo..=hi).filter(|&x| test(x) != Some(0.0)).collect();
                let whole: Vec<i64> = (lo..=hi).filter(|&x| test(x) == Some(1.0)).collect();
                let (o, i) = (spans.outer, spans.inner);
                for x in lo..=hi {
                    let w = row.at(x as f64 - cx);
                    let in_outer = o.is_some_and(|(a, b)| (a..=b).contains(&x));
                    let in_inner = i.is_some_and(|(a, b)| (a..=b).contains(&x));
                    assert!(in_outer || w == 0.0, "r {r} y {y} x {x}: {w} outside {o:?}");
                    assert!(!in_inner || w == 1.0, "r {r} y {y} x {x}: {w} inside {i:?}");
                    assert!(!in_inner || in_outer, "inner within outer");
                }
                // as wide as the test allows: the first and last pixels it finds wholly
                // inside end the inner span, the first and last not wholly outside the outer
                let ends = |v: &[i64]| v.first().map(|&a| (a, *v.last().unwrap()));
                assert_eq!(i, ends(&whole), "r {r} y {y}");
                assert_eq!(o, ends(&covered), "r {r} y {y}");
                let walked: Vec<f64> = row.along(cx, lo, hi).collect();
                let each: Vec<f64> = (lo..=hi).map(|x| row.at(x as f64 - cx)).collect();
                assert_eq!(walked, each, "r {r} y {y}: along is at, pixel by pixel");
            }
        }
    }

    #[test]
    fn disc_weights_sum_to_the_disc_area() {
        let g = FocalGrid::patch(4.0, (5.13, -2.71), 1.22);
        let w = g.disc_weights((5.13, -2.71), 1.22, 16);
        let area = w.sum() * g.pixel_area();
        let exact = std::f64::consts::PI * 1.22 * 1.22;
        // sub-pixel estimate of the boundary: error well under 1 % at 16 x 16 sub-samples
        assert!((area / exact - 1.0).abs() < 0.01, "{area} vs {exact}");
    }
}
