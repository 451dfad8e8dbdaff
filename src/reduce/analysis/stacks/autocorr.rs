//! Honest standard errors for correlated frames. Consecutive 20 ms frames see overlapping
//! stretches of frozen-flow turbulence, so a stack of N frames holds fewer than N
//! independent readings. [`LaggedMoments`] keeps, in bounded memory while the frames stream
//! past, each series' sums and its lagged products; the integrated autocorrelation time
//! `tau = 1 + 2 sum_l rho_l` (Geyer's initial positive sequence, which stops where the
//! estimated autocorrelation turns to noise) gives the standard error of the mean as
//! `s sqrt(tau / N)`.

use std::collections::VecDeque;

/// The longest lag kept: 0.64 s at 50 Hz, some 12 pupil crossings at 8 m/s for a 42 cm
/// pupil, far beyond where the readings of a frozen-flow atmosphere decorrelate.
pub const MAX_LAG: usize = 32;

/// Running sums of several series sampled together, with their products at lags
/// `1..=MAX_LAG`.
#[derive(Debug, Clone)]
pub struct LaggedMoments {
    count: usize,
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
    /// `lagged[l - 1][k] = sum_t x_t[k] x_(t+l)[k]`.
    lagged: Vec<Vec<f64>>,
    first: Vec<Vec<f64>>,
    recent: VecDeque<Vec<f64>>,
}

impl LaggedMoments {
    pub fn new(series: usize) -> Self {
        Self {
            count: 0,
            sum: vec![0.0; series],
            sum_sq: vec![0.0; series],
            lagged: vec![vec![0.0; series]; MAX_LAG],
            first: Vec::new(),
            recent: VecDeque::new(),
        }
    }

    /// Adds the next sample of every series.
    pub fn push(&mut self, x: &[f64]) {
        debug_assert_eq!(x.len(), self.sum.len());
        for (l, before) in self.recent.iter().rev().enumerate() {
            for ((s, a), b) in self.lagged[l].iter_mut().zip(before).zip(x) {
                *s += a * b;
            }
        }
        for (k, v) in x.iter().enumerate() {
            self.sum[k] += v;
            self.sum_sq[k] += v * v;
        }
        if self.first.len() < MAX_LAG {
            self.first.push(x.to_vec());
        }
        if self.recent.len() == MAX_LAG {
            self.recent.pop_front();
        }
        self.recent.push_back(x.to_vec());
        self.count += 1;
    }

    pub fn count(&self) -> usize {
        self.count
    }

    /// The mean of series `k` (NaN without samples).
    pub fn mean(&self, k: usize) -> f64 {
        self.sum[k] / self.count as f64
    }

    /// The sample standard deviation of series `k` (NaN under two samples).
    pub fn std(&self, k: usize) -> f64 {
        let n = self.count as f64;
        if self.count < 2 {
            return f64::NAN;
        }
        let m = self.mean(k);
        ((self.sum_sq[k] - n * m * m) / (n - 1.0)).max(0.0).sqrt()
    }

    /// The autocovariance of series `k` at lag `l` (`1/N` normalised, as is usual: the
    /// sequence then stays positive definite).
    fn autocovariance(&self, k: usize, l: usize) -> f64 {
        let n = self.count;
        let m = self.mean(k);
        if l == 0 {
            return (self.sum_sq[k] / n as f64 - m * m).max(0.0);
        }
        // sums of the first n - l and of the last n - l samples
        let (total, tail, head) = (
            self.sum[k],
            self.recent.iter().rev().take(l).map(|x| x[k]).sum::<f64>(),
            self.first.iter().take(l).map(|x| x[k]).sum::<f64>(),
        );
        let (early, late) = (total - tail, total - head);
        (self.lagged[l - 1][k] - m * (early + late) + (n - l) as f64 * m * m) / n as f64
    }

    /// The integrated autocorrelation time of series `k` in samples (at least 1): Geyer's
    /// initial positive sequence, summing pairs `rho_2m + rho_2m+1` while they are positive,
    /// over the lags this many samples and [`MAX_LAG`] allow.
    pub fn integrated_time(&self, k: usize) -> f64 {
        let n = self.count;
        let g0 = if n >= 2 {
            self.autocovariance(k, 0)
        } else {
            0.0
        };
        if g0 <= 0.0 || !g0.is_finite() {
            return 1.0;
        }
        let max_lag = MAX_LAG.min(n.saturating_sub(1));
        let rho = |l: usize| self.autocovariance(k, l) / g0;
        let mut tau = -1.0;
        let mut m = 0;
        while 2 * m < max_lag {
            let pair = rho(2 * m) + rho(2 * m + 1);
            if pair <= 0.0 {
                break;
            }
            tau += 2.0 * pair;
            m += 1;
        }
        tau.max(1.0)
    }

    /// The standard error of series `k`'s mean, allowing for its autocorrelation.
    pub fn standard_error(&self, k: usize) -> f64 {
        self.std(k) * (self.integrated_time(k) / self.count as f64).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    /// An AR(1) series `x_t = phi x_(t-1) + e_t`, whose integrated time is
    /// `(1 + phi) / (1 - phi)`.
    fn ar1(phi: f64, n: usize, seed: u64) -> Vec<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut x = 0.0;
        (0..n)
            .map(|_| {
                let e: f64 = StandardNormal.sample(&mut rng);
                x = phi * x + e;
                x
            })
            .collect()
    }

    fn moments(series: &[Vec<f64>]) -> LaggedMoments {
        let mut m = LaggedMoments::new(series.len());
        for t in 0..series[0].len() {
            let x: Vec<f64> = series.iter().map(|s| s[t]).collect();
            m.push(&x);
        }
        m
    }

    #[test]
    fn the_integrated_time_of_white_and_of_correlated_noise() {
        let n = 40_000;
        let m = moments(&[ar1(0.0, n, 1), ar1(0.5, n, 2), ar1(0.8, n, 3)]);
        // tau = 1, 3 and 9; the estimator's own spread over 40,000 samples is ~2-5 %
        // (Sokal: var(tau)/tau^2 ~ 4 M / N for a window of M lags)
        for (k, want) in [(0, 1.0), (1, 3.0), (2, 9.0)] {
            let tau = m.integrated_time(k);
            assert!(
                (tau / want - 1.0).abs() < 0.1,
                "series {k}: tau {tau}, want {want}"
            );
        }
        // the standard error grows by sqrt(tau) over the naive one
        let naive = m.std(2) / (n as f64).sqrt();
        assert!((m.standard_error(2) / naive - 3.0).abs() < 0.15);
    }

    #[test]
    fn streamed_autocovariances_equal_the_direct_sums() {
        let x = ar1(0.6, 100, 9);
        let m = moments(std::slice::from_ref(&x));
        let n = x.len();
        let mean = x.iter().sum::<f64>() / n as f64;
        for l in [0, 1, 5, MAX_LAG] {
            let direct: f64 = (0..n - l)
                .map(|t| (x[t] - mean) * (x[t + l] - mean))
                .sum::<f64>()
                / n as f64;
            let streamed = m.autocovariance(0, l);
            // the same sums in another order: rounding only
            assert!(
                (streamed - direct).abs() < 1e-12,
                "lag {l}: {streamed} vs {direct}"
            );
        }
    }

    #[test]
    fn short_and_constant_series_fall_back_to_independent_samples() {
        let mut m = LaggedMoments::new(1);
        m.push(&[1.0]);
        assert_eq!(m.integrated_time(0), 1.0);
        assert!(m.standard_error(0).is_nan(), "no spread from one sample");
        for _ in 0..10 {
            m.push(&[1.0]);
        }
        assert_eq!(m.integrated_time(0), 1.0);
        assert_eq!(m.standard_error(0), 0.0);
    }
}
