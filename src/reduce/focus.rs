//! The focus-scan analysis (paper Sec. 4.2, Fig. 9): the sensor's theoretical response to
//! pure defocus, `r(a)` (what the linear reconstruction reads for `a` rad RMS of the mode),
//! fitted to the measured stack means against focus position as `y = r(s (x - x0))`, giving
//! the mm-to-radian scale `s` and the focus zero point `x0`; and the inversion of `r` that
//! turns each stack's reading into a recovered amplitude.

use serde::Serialize;

/// A response curve tabulated on an even grid of input amplitudes, kept only over its
/// monotonic branch through zero (beyond the turnover a reading is ambiguous).
#[derive(Debug, Clone, Serialize)]
pub struct ResponseCurve {
    pub inputs: Vec<f64>,
    pub readings: Vec<f64>,
}

impl ResponseCurve {
    /// `reading(a)` sampled at `n` points over `[-reach, reach]`, cut to the monotonic
    /// branch around zero.
    pub fn tabulate(reach: f64, n: usize, reading: impl Fn(f64) -> f64 + Sync) -> Self {
        use rayon::prelude::*;
        let inputs: Vec<f64> = (0..n)
            .map(|i| -reach + 2.0 * reach * i as f64 / (n - 1) as f64)
            .collect();
        let readings: Vec<f64> = inputs.par_iter().map(|&a| reading(a)).collect();
        let centre = n / 2;
        let rising = readings[centre + 1] > readings[centre - 1];
        let up = |i: usize| (readings[i + 1] > readings[i]) == rising;
        let mut hi = centre;
        while hi + 1 < n && up(hi) {
            hi += 1;
        }
        let mut lo = centre;
        while lo > 0 && up(lo - 1) {
            lo -= 1;
        }
        Self {
            inputs: inputs[lo..=hi].to_vec(),
            readings: readings[lo..=hi].to_vec(),
        }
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

fn interpolate(xs: &[f64], ys: &[f64], x: f64) -> Option<f64> {
    if !(xs[0]..=*xs.last()?).contains(&x) {
        return None;
    }
    let i = xs.partition_point(|&v| v <= x).clamp(1, xs.len() - 1);
    let t = (x - xs[i - 1]) / (xs[i] - xs[i - 1]);
    Some(ys[i - 1] + t * (ys[i] - ys[i - 1]))
}

/// The fitted scan.
#[derive(Debug, Clone, Serialize)]
pub struct FocusFit {
    pub rad_per_mm: f64,
    pub rad_per_mm_error: f64,
    pub zero_mm: f64,
    pub zero_mm_error: f64,
    /// RMS of the fit residuals (rad).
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
