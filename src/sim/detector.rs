//! The camera: quantum efficiency, photon (Poisson) noise, dark current, hot and cold
//! pixels, cosmic rays at a rate, read noise, gain (e-/ADU), bias, and an n-bit ADC that
//! saturates. Photons in, unsigned ADU out.

use ndarray::{Array2, Zip};
use rand::{Rng, RngExt};
use rand_distr::{Distribution, Normal, Poisson};

/// Detector settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Detector {
    pub quantum_efficiency: f64,
    pub gain_e_per_adu: f64,
    pub read_noise_e: f64,
    pub bias_adu: f64,
    pub bit_depth: u32,
    pub dark_e_per_s: f64,
    /// Fraction of pixels that are hot (dark current `hot_dark_e_per_s`) and cold (dead).
    pub hot_pixel_fraction: f64,
    pub hot_dark_e_per_s: f64,
    pub cold_pixel_fraction: f64,
    /// Cosmic-ray hits per second over the whole region of interest.
    pub cosmic_ray_rate_hz: f64,
    /// Electrons deposited by one hit (spread over a pixel and its right neighbour).
    pub cosmic_ray_e: f64,
}

/// The fixed pattern of hot and cold pixels of one detector, drawn once.
#[derive(Debug, Clone)]
pub struct PixelMap {
    /// Dark current per pixel (e-/s).
    pub dark: Array2<f64>,
    /// Relative response per pixel (0 for cold pixels).
    pub response: Array2<f64>,
}

/// What happened in one exposure besides the signal.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ExposureEvents {
    pub cosmic_rays: usize,
    pub saturated_pixels: usize,
}

impl Detector {
    /// Saturation level in ADU.
    pub fn max_adu(&self) -> u16 {
        ((1u32 << self.bit_depth.min(16)) - 1) as u16
    }

    /// Draws the hot/cold pixel pattern of an `ny x nx` region.
    pub fn pixel_map(&self, ny: usize, nx: usize, rng: &mut impl Rng) -> PixelMap {
        let mut dark = Array2::from_elem((ny, nx), self.dark_e_per_s);
        let mut response = Array2::from_elem((ny, nx), 1.0);
        Zip::from(&mut dark).and(&mut response).for_each(|d, r| {
            let u: f64 = rng.random();
            if u < self.hot_pixel_fraction {
                *d = self.hot_dark_e_per_s;
            } else if u < self.hot_pixel_fraction + self.cold_pixel_fraction {
                *r = 0.0;
            }
        });
        PixelMap { dark, response }
    }

    /// Reads out one exposure of `exposure_s` seconds of `photons` (expected photons per
    /// pixel).
    pub fn expose(
        &self,
        photons: &Array2<f64>,
        exposure_s: f64,
        map: &PixelMap,
        rng: &mut impl Rng,
    ) -> (Array2<u16>, ExposureEvents) {
        let (ny, nx) = photons.dim();
        let mut electrons = Array2::<f64>::zeros((ny, nx));
        Zip::from(&mut electrons)
            .and(photons)
            .and(&map.dark)
            .and(&map.response)
            .for_each(|e, &p, &d, &r| {
                let mean = p * self.quantum_efficiency * r + d * exposure_s;
                *e = poisson(mean, rng);
            });
        let hits = poisson(self.cosmic_ray_rate_hz * exposure_s, rng) as usize;
        for _ in 0..hits {
            let (y, x) = (rng.random_range(0..ny), rng.random_range(0..nx));
            let share: f64 = rng.random_range(0.5..1.0);
            electrons[[y, x]] += share * self.cosmic_ray_e;
            electrons[[y, (x + 1) % nx]] += (1.0 - share) * self.cosmic_ray_e;
        }
        let read = Normal::new(0.0, self.read_noise_e.max(0.0)).expect("finite read noise");
        let max = self.max_adu();
        let mut saturated = 0;
        let adu = electrons.mapv(|e| {
            let v = (self.bias_adu + (e + read.sample(rng)) / self.gain_e_per_adu).round();
            if v >= max as f64 {
                saturated += 1;
                max
            } else {
                v.max(0.0) as u16
            }
        });
        (
            adu,
            ExposureEvents {
                cosmic_rays: hits,
                saturated_pixels: saturated,
            },
        )
    }
}

/// Below this mean `rand_distr`'s `Poisson` uses Knuth's method.
const KNUTH_BELOW: f64 = 12.0;

/// A Poisson deviate of `mean`. Below [`KNUTH_BELOW`] Knuth's multiplication of uniforms,
/// written out as `rand_distr` 0.6 does it (the same draws, the same numbers) without
/// building a distribution per pixel: most of a coronagraphic frame's pixels see a small
/// fraction of a photon, and the set-up cost more than the draw.
fn poisson(mean: f64, rng: &mut impl Rng) -> f64 {
    if mean <= 0.0 {
        0.0
    } else if mean < KNUTH_BELOW {
        let mut p: f64 = rng.random();
        // `1 - mean <= exp(-mean)`: a first uniform below it, with a few ulps for the
        // rounding of both, is below the limit too, and the draw is 0 without the exp (most
        // pixels of a coronagraphic frame, whose means are a small fraction of a photon;
        // the same draws and numbers as computing the limit)
        if p < 1.0 - mean - 4.0 * f64::EPSILON {
            return 0.0;
        }
        let limit = (-mean).exp();
        let mut result = 1.0;
        while p > limit {
            p *= rng.random::<f64>();
            result += 1.0;
        }
        result - 1.0
    } else {
        Poisson::new(mean).map_or(mean, |p| p.sample(rng))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn camera() -> Detector {
        Detector {
            quantum_efficiency: 0.6,
            gain_e_per_adu: 2.0,
            read_noise_e: 8.0,
            bias_adu: 100.0,
            bit_depth: 12,
            dark_e_per_s: 50.0,
            hot_pixel_fraction: 0.0,
            hot_dark_e_per_s: 0.0,
            cold_pixel_fraction: 0.0,
            cosmic_ray_rate_hz: 0.0,
            cosmic_ray_e: 5000.0,
        }
    }

    #[test]
    fn the_poisson_draws_are_knuths_with_or_without_the_limits_exp() {
        // Knuth's multiplication of uniforms with the limit always computed, as `rand_distr`
        // writes it: the short cut must consume the same uniforms and give the same counts
        let knuth = |mean: f64, rng: &mut ChaCha8Rng| {
            let limit = (-mean).exp();
            let (mut result, mut p) = (1.0, rng.random::<f64>());
            while p > limit {
                p *= rng.random::<f64>();
                result += 1.0;
            }
            result - 1.0
        };
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(3));
        let mut nonzero = 0;
        for k in 0..200_000 {
            // means from 1e-12 to 11, most of them small, as a dark hole's pixels
            let mean = 11.0 * ((k % 997) as f64 / 996.0).powi(6) + 1e-12;
            let (x, y) = (poisson(mean, &mut a), knuth(mean, &mut b));
            assert_eq!(x, y, "draw {k}, mean {mean}");
            nonzero += usize::from(x > 0.0);
        }
        assert!(nonzero > 10_000, "{nonzero}");
        assert_eq!(
            a.random::<u64>(),
            b.random::<u64>(),
            "the same uniforms consumed"
        );
    }

    #[test]
    fn flat_field_mean_and_variance_follow_gain_photon_and_read_noise() {
        let d = camera();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let map = d.pixel_map(256, 256, &mut rng);
        let photons = Array2::from_elem((256, 256), 1000.0);
        let (img, ev) = d.expose(&photons, 0.02, &map, &mut rng);
        assert_eq!(ev.saturated_pixels, 0);
        let v: Vec<f64> = img.iter().map(|&a| a as f64).collect();
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / (n - 1.0);
        let signal_e = 1000.0 * 0.6 + 50.0 * 0.02;
        let want_mean = 100.0 + signal_e / 2.0;
        // photon + dark shot noise, read noise, and 1/12 ADU^2 of quantisation
        let want_var = (signal_e + 64.0) / 4.0 + 1.0 / 12.0;
        // 65536 samples: the mean is known to ~0.05 ADU, the variance to sqrt(2/n) = 0.6 %
        assert!((mean - want_mean).abs() < 0.2, "mean {mean} vs {want_mean}");
        assert!(
            (var / want_var - 1.0).abs() < 0.03,
            "variance {var} vs {want_var}"
        );
    }

    #[test]
    fn saturation_clips_at_the_bit_depth() {
        let d = camera();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let map = d.pixel_map(8, 8, &mut rng);
        let (img, ev) = d.expose(&Array2::from_elem((8, 8), 1e6), 0.02, &map, &mut rng);
        assert!(img.iter().all(|&a| a == 4095));
        assert_eq!(ev.saturated_pixels, 64);
    }

    #[test]
    fn cosmic_rays_arrive_at_the_set_rate_and_defects_follow_their_fractions() {
        let d = Detector {
            cosmic_ray_rate_hz: 5.0,
            hot_pixel_fraction: 0.01,
            hot_dark_e_per_s: 1e4,
            cold_pixel_fraction: 0.02,
            ..camera()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let map = d.pixel_map(200, 200, &mut rng);
        let hot = map.dark.iter().filter(|&&v| v > 1e3).count() as f64 / 4e4;
        let cold = map.response.iter().filter(|&&v| v == 0.0).count() as f64 / 4e4;
        // binomial fractions from 40000 pixels: 1-sigma 0.05 % and 0.07 %
        assert!(
            (hot - 0.01).abs() < 0.002 && (cold - 0.02).abs() < 0.002,
            "{hot} {cold}"
        );
        let small = d.pixel_map(16, 16, &mut rng);
        let frames = 2000;
        let total: usize = (0..frames)
            .map(|_| {
                d.expose(&Array2::zeros((16, 16)), 0.02, &small, &mut rng)
                    .1
                    .cosmic_rays
            })
            .sum();
        // expected 5 Hz x 0.02 s x 2000 = 200 hits; Poisson 1-sigma 14, bound 4 sigma
        assert!((total as f64 - 200.0).abs() < 56.0, "{total} hits");
    }
}
