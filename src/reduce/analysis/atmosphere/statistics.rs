//! Atmospheric statistics of a seeing run (paper Sec. 4.4, PHYSICS.md Sec. 8): the Pearson
//! correlation of two per-frame error series with its confidence interval and the
//! least-squares line; the Kolmogorov share of the tip-tilt-removed variance that a set of
//! sensed Noll modes carries; the one-scale fit of measured modal variances to Noll's
//! spectrum, `var_j = (D/r0)^(5/3) Noll_j`; and Welch's temporal power spectrum.

use crate::io::json::nan_from_null;

use crate::optics::noll::Noll;
use rustfft::num_complex::Complex64;
use rustfft::FftPlanner;

/// Pearson `rho` of `(x, y)` with its 95 % interval (Fisher's z), over the finite pairs.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Correlation {
    #[serde(deserialize_with = "nan_from_null")]
    pub rho: f64,
    #[serde(deserialize_with = "nan_from_null")]
    pub low: f64,
    #[serde(deserialize_with = "nan_from_null")]
    pub high: f64,
    pub pairs: usize,
    /// The least-squares line `y = intercept + slope x`.
    #[serde(deserialize_with = "nan_from_null")]
    pub slope: f64,
    #[serde(deserialize_with = "nan_from_null")]
    pub intercept: f64,
}

pub fn correlation(x: &[f64], y: &[f64]) -> Option<Correlation> {
    let pts: Vec<(f64, f64)> = x
        .iter()
        .zip(y)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(a, b)| (*a, *b))
        .collect();
    let n = pts.len();
    if n < 4 {
        return None;
    }
    let nf = n as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / nf,
        pts.iter().map(|p| p.1).sum::<f64>() / nf,
    );
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for (a, b) in &pts {
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
        sxy += (a - mx) * (b - my);
    }
    if sxx <= 0.0 || syy <= 0.0 {
        return None;
    }
    let rho = sxy / (sxx * syy).sqrt();
    let z = rho.clamp(-0.999_999_999, 0.999_999_999).atanh();
    let half = 1.959_963_985 / (nf - 3.0).sqrt();
    let slope = sxy / sxx;
    Some(Correlation {
        rho,
        low: (z - half).tanh(),
        high: (z + half).tanh(),
        pairs: n,
        slope,
        intercept: my - slope * mx,
    })
}

/// Unbiased sample variance (`n - 1` in the denominator, at least 1).
pub fn sample_variance(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
    v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len().max(2) - 1) as f64
}

/// The Kolmogorov variance (in (D/r0)^(5/3) rad^2) of each Noll mode in `modes` (`j >= 2`).
pub fn noll_variances(modes: &[usize]) -> Vec<f64> {
    let noll = Noll::new(crate::optics::noll::NOLL_TABLE_CONSTANT);
    modes.iter().map(|&j| noll.variance(j)).collect()
}

/// The share of the tip-tilt-removed Kolmogorov phase RMS that the modes `modes` carry:
/// `sqrt(sum_j Noll_j / Delta_3)`. This is the expected ratio `sigma_cMWS / sigma` of a
/// perfect sensor of those modes (for Noll 4-9: 0.81; PHYSICS.md Sec. 8 on the paper's 45 %).
pub fn sensed_share(modes: &[usize]) -> f64 {
    let noll = Noll::new(crate::optics::noll::NOLL_TABLE_CONSTANT);
    let delta_3 = noll.residuals(3)[2];
    (noll_variances(modes).iter().sum::<f64>() / delta_3).sqrt()
}

/// The least-squares scale `c` of `measured = c model` (through the origin), i.e.
/// `(D/r0)^(5/3)` when `model` is Noll's spectrum; and the RMS of the residuals' log ratio.
pub fn spectrum_scale(measured: &[f64], model: &[f64]) -> (f64, f64) {
    let num: f64 = measured.iter().zip(model).map(|(m, n)| m * n).sum();
    let den: f64 = model.iter().map(|n| n * n).sum();
    let c = num / den;
    let log_rms = (measured
        .iter()
        .zip(model)
        .map(|(m, n)| (m / (c * n)).ln().powi(2))
        .sum::<f64>()
        / measured.len() as f64)
        .sqrt();
    (c, log_rms)
}

/// Welch's one-sided power spectral density of `x` sampled at `rate_hz`: Hann-windowed
/// segments of `segment` samples overlapping by half, mean removed per segment; returns
/// `(frequency_hz, power per Hz)` from 0 to Nyquist. Integrates to the variance.
pub fn welch(x: &[f64], segment: usize, rate_hz: f64) -> Vec<(f64, f64)> {
    let seg = segment.min(x.len());
    if seg < 8 {
        return Vec::new();
    }
    let window: Vec<f64> = (0..seg)
        .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / seg as f64).cos())
        .collect();
    let norm: f64 = window.iter().map(|w| w * w).sum::<f64>() * rate_hz;
    let fft = FftPlanner::<f64>::new().plan_fft_forward(seg);
    let mut power = vec![0.0; seg / 2 + 1];
    let mut count = 0usize;
    let mut start = 0;
    while start + seg <= x.len() {
        let part = &x[start..start + seg];
        let mean = part.iter().sum::<f64>() / seg as f64;
        let mut buf: Vec<Complex64> = part
            .iter()
            .zip(&window)
            .map(|(v, w)| Complex64::new((v - mean) * w, 0.0))
            .collect();
        fft.process(&mut buf);
        for (k, p) in power.iter_mut().enumerate() {
            let two = if k == 0 || (seg % 2 == 0 && k == seg / 2) {
                1.0
            } else {
                2.0
            };
            *p += two * buf[k].norm_sqr() / norm;
        }
        count += 1;
        start += seg / 2;
    }
    power
        .into_iter()
        .enumerate()
        .map(|(k, p)| (k as f64 * rate_hz / seg as f64, p / count as f64))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn correlation_of_a_noisy_line_has_its_interval_and_slope() {
        let x: Vec<f64> = (0..400).map(|i| (i as f64 * 0.37).sin()).collect();
        let y: Vec<f64> = x
            .iter()
            .enumerate()
            .map(|(i, v)| 2.0 * v + 0.5 + 0.3 * (i as f64 * 1.93).cos())
            .collect();
        let c = correlation(&x, &y).unwrap();
        assert!(
            c.rho > 0.9 && c.low < c.rho && c.rho < c.high && c.high < 1.0,
            "{c:?}"
        );
        // the "noise" is deterministic and nearly uncorrelated with x: slope within 2 %
        assert!(
            (c.slope - 2.0).abs() < 0.04 && (c.intercept - 0.5).abs() < 0.02,
            "{c:?}"
        );
    }

    #[test]
    fn noll_4_to_9_carry_81_percent_of_the_tip_tilt_removed_rms() {
        // PHYSICS.md Sec. 8: sqrt((Delta_3 - Delta_9) / Delta_3) = 0.81 from the table
        let s = sensed_share(&[4, 5, 6, 7, 8, 9]);
        assert!((s - 0.81).abs() < 0.01, "{s}");
        let (c, r) = spectrum_scale(&[2.0, 4.0, 6.0], &[1.0, 2.0, 3.0]);
        assert!((c - 2.0).abs() < 1e-12 && r < 1e-12);
    }

    #[test]
    fn welch_finds_a_sinusoid_and_integrates_to_the_variance() {
        let rate = 50.0;
        let x: Vec<f64> = (0..4096)
            .map(|i| (2.0 * std::f64::consts::PI * 5.0 * i as f64 / rate).sin())
            .collect();
        let p = welch(&x, 256, rate);
        let peak = p
            .iter()
            .copied()
            .fold((0.0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
        // 5 Hz on a 50/256 Hz grid
        assert!((peak.0 - 5.0).abs() <= 50.0 / 256.0, "{peak:?}");
        let df = rate / 256.0;
        let var: f64 = p.iter().map(|q| q.1 * df).sum();
        // a unit sine has variance 1/2; Hann leakage stays inside the band
        assert!((var - 0.5).abs() < 0.02, "{var}");
    }
}
