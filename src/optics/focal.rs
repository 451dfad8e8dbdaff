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
    fn disc_weights_sum_to_the_disc_area() {
        let g = FocalGrid::patch(4.0, (5.13, -2.71), 1.22);
        let w = g.disc_weights((5.13, -2.71), 1.22, 16);
        let area = w.sum() * g.pixel_area();
        let exact = std::f64::consts::PI * 1.22 * 1.22;
        // sub-pixel estimate of the boundary: error well under 1 % at 16 x 16 sub-samples
        assert!((area / exact - 1.0).abs() < 0.01, "{area} vs {exact}");
    }
}
