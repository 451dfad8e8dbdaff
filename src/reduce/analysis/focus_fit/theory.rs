//! The focus-scan analysis (paper Sec. 4.2, Fig. 9): the sensor's theoretical response to
//! pure defocus, `r(a)` (what the linear reconstruction reads for `a` rad RMS of the mode),
//! fitted to the measured stack means against focus position as `y = r(s (x - x0))`, giving
//! the mm-to-radian scale `s` and the focus zero point `x0`; and the inversion of `r` that
//! turns each stack's reading into a recovered amplitude.

use crate::io::json::nan_from_null;
use serde::{Deserialize, Serialize};

/// A response curve tabulated on an even grid of input amplitudes, kept only over its
/// monotonic branch through zero (beyond the turnover a reading is ambiguous).
#[derive(Debug, Clone, Serialize)]
pub struct ResponseCurve {
    pub inputs: Vec<f64>,
    pub readings: Vec<f64>,
    /// Each reading's standard error: zero for a deterministic model, a Monte-Carlo error
    /// for one averaged over a finite ensemble of turbulence.
    pub errors: Vec<f64>,
}

impl ResponseCurve {
    /// `reading(a)` sampled at `n` points over `[-reach, reach]`, cut to the monotonic
    /// branch around zero.
    pub fn tabulate(reach: f64, n: usize, reading: impl Fn(f64) -> f64 + Sync) -> Self {
        Self::tabulate_with_errors(reach, n, |a| (reading(a), 0.0))
    }

    /// As [`ResponseCurve::tabulate`], for `reading(a) = (reading, its standard error)`.
    /// The grid is evaluated outward from zero, a few points a side at a time, and each
    /// side stops at its turnover: a costly reading (an ensemble of turbulence) is not
    /// paid for where the curve is cut anyway.
    pub fn tabulate_with_errors(
        reach: f64,
        n: usize,
        reading: impl Fn(f64) -> (f64, f64) + Sync,
    ) -> Self {
        use rayon::prelude::*;
        const BATCH: usize = 4;
        let input = |i: usize| -reach + 2.0 * reach * i as f64 / (n - 1) as f64;
        let mut values: Vec<Option<(f64, f64)>> = vec![None; n];
        let evaluate = |idx: Vec<usize>, values: &mut [Option<(f64, f64)>]| {
            let got: Vec<(usize, (f64, f64))> =
                idx.par_iter().map(|&i| (i, reading(input(i)))).collect();
            for (i, v) in got {
                values[i] = Some(v);
            }
        };
        let centre = n / 2;
        evaluate(vec![centre - 1, centre, centre + 1], &mut values);
        let (lo, hi) = loop {
            let r: Vec<Option<f64>> = values.iter().map(|v| v.map(|v| v.0)).collect();
            let rising = r[centre + 1] > r[centre - 1];
            let (hi, hi_done) = branch_end(&r, centre, true, rising);
            let (lo, lo_done) = branch_end(&r, centre, false, rising);
            if hi_done && lo_done {
                break (lo, hi);
            }
            let mut todo = Vec::new();
            if !hi_done {
                todo.extend((hi + 1..n).take(BATCH));
            }
            if !lo_done {
                todo.extend((0..lo).rev().take(BATCH));
            }
            evaluate(todo, &mut values);
        };
        let branch: Vec<(f64, f64)> = (lo..=hi).map(|i| values[i].expect("evaluated")).collect();
        Self {
            inputs: (lo..=hi).map(input).collect(),
            readings: branch.iter().map(|v| v.0).collect(),
            errors: branch.iter().map(|v| v.1).collect(),
        }
    }

    /// Whether input `a` lies on the tabulated branch.
    pub fn covers(&self, a: f64) -> bool {
        (self.inputs[0]..=self.inputs[self.inputs.len() - 1]).contains(&a)
    }

    /// The reading for input `a` (linear interpolation; `None` outside the branch).
    pub fn reading(&self, a: f64) -> Option<f64> {
        interpolate(&self.inputs, &self.readings, a)
    }

    /// The input that reads `y` (`None` beyond the turnover).
    pub fn invert(&self, y: f64) -> Option<f64> {
        if self.readings[0] <= *self.readings.last()? {
            interpolate(&self.readings, &self.inputs, y)
        } else {
            let r: Vec<f64> = self.readings.iter().rev().copied().collect();
            let i: Vec<f64> = self.inputs.iter().rev().copied().collect();
            interpolate(&r, &i, y)
        }
    }
}

impl ResponseCurve {
    /// The input that reads `y`, and its standard error for a reading known to `y_error`:
    /// both that and the curve's own error at the point, through the curve's local slope.
    /// (Near the turnover the slope vanishes and the error grows without bound, as it
    /// should.)
    pub fn invert_with_error(&self, y: f64, y_error: f64) -> Option<(f64, f64)> {
        let a = self.invert(y)?;
        let i = self
            .inputs
            .partition_point(|&v| v <= a)
            .clamp(1, self.inputs.len() - 1);
        let slope =
            (self.readings[i] - self.readings[i - 1]) / (self.inputs[i] - self.inputs[i - 1]);
        let curve_error = interpolate(&self.inputs, &self.errors, a)?;
        Some((a, y_error.hypot(curve_error) / slope.abs()))
    }
}

/// How far the monotonic branch reaches from `from` over the readings evaluated so far
/// (upward in input, or downward), and whether it ends there: at its turnover, or at the
/// grid's end. `rising`: whether the reading grows with the input on the branch.
fn branch_end(r: &[Option<f64>], from: usize, upward: bool, rising: bool) -> (usize, bool) {
    let mut at = from;
    loop {
        let next = if upward { at + 1 } else { at.wrapping_sub(1) };
        if next >= r.len() {
            return (at, true);
        }
        let (Some(a), Some(b)) = (r[at], r[next]) else {
            return (at, false);
        };
        // the higher input's reading above the lower's, as on a rising branch
        let (low, high) = if upward { (a, b) } else { (b, a) };
        if (high > low) != rising {
            return (at, true);
        }
        at = next;
    }
}

fn interpolate(xs: &[f64], ys: &[f64], x: f64) -> Option<f64> {
    if !(xs[0]..=*xs.last()?).contains(&x) {
        return None;
    }
    let i = xs.partition_point(|&v| v <= x).clamp(1, xs.len() - 1);
    let t = (x - xs[i - 1]) / (xs[i] - xs[i - 1]);
    Some(ys[i - 1] + t * (ys[i] - ys[i - 1]))
}

/// The fitted scan.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FocusFit {
    #[serde(deserialize_with = "nan_from_null")]
    pub rad_per_mm: f64,
    #[serde(deserialize_with = "nan_from_null")]
    pub rad_per_mm_error: f64,
    #[serde(deserialize_with = "nan_from_null")]
    pub zero_mm: f64,
    #[serde(deserialize_with = "nan_from_null")]
    pub zero_mm_error: f64,
    /// RMS of the fit residuals (rad).
    #[serde(deserialize_with = "nan_from_null")]
    pub residual_rms_rad: f64,
    /// Positions used (within the curve's monotonic branch).
    pub used: usize,
}

/// Least-squares fit of `y_i = r(s (x_i - x0))` (Gauss-Newton from the linear estimate).
/// `None` with fewer than three usable points or a flat scan.
pub fn fit(curve: &ResponseCurve, points: &[(f64, f64)]) -> Option<FocusFit> {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect();
    if pts.len() < 3 {
        return None;
    }
    let gain = (curve.reading(0.05)? - curve.reading(-0.05)?) / 0.1;
    // linear start: y = gain s (x - x0)
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx <= 0.0 || sxy == 0.0 {
        return None;
    }
    let mut s = sxy / sxx / gain;
    let mut x0 = mx - my / (gain * s);
    let (lo, hi) = (curve.inputs[0], *curve.inputs.last()?);
    let mut used: Vec<(f64, f64)> = Vec::new();
    let h = 1e-3;
    for _ in 0..50 {
        used = pts
            .iter()
            .copied()
            .filter(|p| (lo + h..hi - h).contains(&(s * (p.0 - x0))))
            .collect();
        if used.len() < 3 {
            return None;
        }
        let (mut jtj, mut jtr) = (
            nalgebra::Matrix2::<f64>::zeros(),
            nalgebra::Vector2::zeros(),
        );
        for &(x, y) in &used {
            let a = s * (x - x0);
            let r = curve.reading(a)?;
            let slope = (curve.reading(a + h)? - curve.reading(a - h)?) / (2.0 * h);
            let j = nalgebra::Vector2::new(slope * (x - x0), -slope * s);
            jtj += j * j.transpose();
            jtr += j * (y - r);
        }
        let step = jtj.lu().solve(&jtr)?;
        s += step[0];
        x0 += step[1];
        if step[0].abs() < 1e-10 * s.abs().max(1.0) && step[1].abs() < 1e-10 {
            break;
        }
    }
    let residuals: Vec<f64> = used
        .iter()
        .map(|&(x, y)| curve.reading(s * (x - x0)).map_or(f64::NAN, |r| y - r))
        .collect();
    let m = residuals.len() as f64;
    let rss: f64 = residuals.iter().map(|r| r * r).sum();
    let mut jtj = nalgebra::Matrix2::<f64>::zeros();
    for &(x, _) in &used {
        let a = s * (x - x0);
        let slope = (curve.reading(a + h)? - curve.reading(a - h)?) / (2.0 * h);
        let j = nalgebra::Vector2::new(slope * (x - x0), -slope * s);
        jtj += j * j.transpose();
    }
    let cov = jtj.try_inverse()? * (rss / (m - 2.0).max(1.0));
    Some(FocusFit {
        rad_per_mm: s,
        rad_per_mm_error: cov[(0, 0)].sqrt(),
        zero_mm: x0,
        zero_mm_error: cov[(1, 1)].sqrt(),
        residual_rms_rad: (rss / m).sqrt(),
        used: used.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve() -> ResponseCurve {
        // a sensor that reads sin(a) for input a: turns over at +-pi/2
        ResponseCurve::tabulate(3.0, 601, f64::sin)
    }

    #[test]
    fn the_curve_is_cut_at_its_turnover_and_inverts() {
        let c = curve();
        assert!((c.inputs[0] + std::f64::consts::FRAC_PI_2).abs() < 0.011);
        assert!((c.inputs.last().unwrap() - std::f64::consts::FRAC_PI_2).abs() < 0.011);
        let a = c.invert(0.5f64.sin()).unwrap();
        // linear interpolation on 0.01 steps of a smooth curve: error ~ h^2 f''/8
        assert!((a - 0.5).abs() < 1e-4, "{a}");
        assert!(c.invert(1.2).is_none());
    }

    #[test]
    fn an_inverted_reading_carries_its_own_and_the_curves_error_through_the_slope() {
        // a curve reading a / 2, known to 0.01 everywhere
        let c = ResponseCurve::tabulate_with_errors(1.0, 21, |a| (0.5 * a, 0.01));
        let (a, e) = c.invert_with_error(0.2, 0.03).unwrap();
        // linear: exact to rounding
        assert!((a - 0.4).abs() < 1e-12, "{a}");
        assert!((e - 0.03f64.hypot(0.01) / 0.5).abs() < 1e-12, "{e}");
        // a deterministic curve adds nothing, and the slope of sin sets the error: at 1.005,
        // mid-way along a 0.01 step, the chord's slope is cos(1.005) to ~h^2/24 and the
        // interpolated input is off by ~h^2 f''/(8 f') = 2e-5
        let (a, e) = curve().invert_with_error(1.005f64.sin(), 0.01).unwrap();
        assert!((a - 1.005).abs() < 1e-4, "{a}");
        assert!((e * 1.005f64.cos() / 0.01 - 1.0).abs() < 1e-3, "{e}");
        assert!(
            curve().invert_with_error(1.2, 0.01).is_none(),
            "beyond the turnover"
        );
    }

    #[test]
    fn a_scan_through_a_nonlinear_response_gives_back_its_scale_and_zero() {
        let c = curve();
        let (s, x0) = (1.3, 0.12);
        let pts: Vec<(f64, f64)> = (-4..=4)
            .map(|i| {
                let x = i as f64 * 0.25;
                // a deterministic +-0.01 rad "noise"
                (x, (s * (x - x0)).sin() + 0.01 * (i as f64 * 2.1).sin())
            })
            .collect();
        let f = fit(&c, &pts).unwrap();
        // 9 points with 0.01 rad scatter over a +-1.4 rad swing: the scale to ~1 %
        assert!((f.rad_per_mm / s - 1.0).abs() < 0.02, "{f:?}");
        assert!((f.zero_mm - x0).abs() < 0.02, "{f:?}");
        assert!(
            f.residual_rms_rad < 0.012 && f.rad_per_mm_error > 0.0,
            "{f:?}"
        );
        assert_eq!(f.used, 9);
    }
}
