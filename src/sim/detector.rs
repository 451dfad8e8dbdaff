//! The camera: quantum efficiency, photon (Poisson) noise, dark current, hot and cold
//! pixels, cosmic rays at a rate, read noise, gain (e-/ADU), bias, and an n-bit ADC that
//! saturates. Photons in, unsigned ADU out.

use crate::vectorise::vectorised;
use ndarray::{s, Array2, Axis, Zip};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Poisson};
use rayon::prelude::*;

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
    /// pixel). The frame is read in bands of [`BAND_ROWS`] rows, each with its own random
    /// stream seeded from `rng` in order, so the bands run in parallel and the frame's bytes
    /// do not depend on the thread count; the cosmic rays are drawn from `rng` after.
    pub fn expose(
        &self,
        photons: &Array2<f64>,
        exposure_s: f64,
        map: &PixelMap,
        rng: &mut impl Rng,
    ) -> (Array2<u16>, ExposureEvents) {
        let (ny, nx) = photons.dim();
        let bands = ny.div_ceil(BAND_ROWS);
        let seeds: Vec<u64> = (0..bands).map(|_| rng.random()).collect();
        let hits = poisson(self.cosmic_ray_rate_hz * exposure_s, rng) as usize;
        let rays: Vec<(usize, usize, f64)> = (0..hits)
            .map(|_| {
                let (y, x) = (rng.random_range(0..ny), rng.random_range(0..nx));
                (y, x, rng.random_range(0.5..1.0))
            })
            .collect();
        let read = Normal::new(0.0, self.read_noise_e.max(0.0)).expect("finite read noise");
        let mut adu = Array2::<u16>::zeros((ny, nx));
        let saturated: usize = adu
            .axis_chunks_iter_mut(Axis(0), BAND_ROWS)
            .into_par_iter()
            .zip(seeds)
            .enumerate()
            .map(|(b, (mut out, seed))| {
                let rows = b * BAND_ROWS..b * BAND_ROWS + out.nrows();
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let means = Zip::from(photons.slice(s![rows.clone(), ..]))
                    .and(map.dark.slice(s![rows.clone(), ..]))
                    .and(map.response.slice(s![rows.clone(), ..]))
                    .map_collect(|&p, &d, &r| p * self.quantum_efficiency * r + d * exposure_s);
                let counts = poisson_counts(means.as_slice().expect("a new array"), &mut rng);
                let mut electrons =
                    Array2::from_shape_vec(means.dim(), counts).expect("one count a pixel");
                for &(y, x, share) in rays.iter().filter(|r| rows.contains(&r.0)) {
                    let y = y - rows.start;
                    electrons[[y, x]] += share * self.cosmic_ray_e;
                    electrons[[y, (x + 1) % nx]] += (1.0 - share) * self.cosmic_ray_e;
                }
                let mut saturated = 0;
                Zip::from(&mut out).and(&electrons).for_each(|o, &e| {
                    let v = self.bias_adu + (e + read.sample(&mut rng)) / self.gain_e_per_adu;
                    let (level, full) = to_adu(v, self.max_adu());
                    *o = level;
                    saturated += usize::from(full);
                });
                saturated
            })
            .sum();
        (
            adu,
            ExposureEvents {
                cosmic_rays: hits,
                saturated_pixels: saturated,
            },
        )
    }
}

/// Rows of the frame read with one random stream (a frame of 256 rows: 16 bands).
pub const BAND_ROWS: usize = 16;

/// The ADC: `v` (ADU) rounded to the nearest level, half up, and clipped to `0..=max`;
/// whether it saturated. `v + 0.5` truncated is the rounding for `v >= -0.5` (the cast
/// takes a negative value to 0), without a call to `round`.
fn to_adu(v: f64, max: u16) -> (u16, bool) {
    if v >= max as f64 - 0.5 {
        (max, true)
    } else {
        ((v + 0.5) as u16, false)
    }
}

/// Below this mean a Poisson deviate is drawn by inverting its distribution function.
const INVERT_BELOW: f64 = 24.0;

/// A Poisson deviate of `mean`. Below [`INVERT_BELOW`] one uniform `u` and the smallest
/// count whose cumulative probability reaches it (one uniform and one `exp` per pixel, where
/// Knuth's method takes one uniform per photon); above, `rand_distr`'s PTRS.
fn poisson(mean: f64, rng: &mut impl Rng) -> f64 {
    match first_draw(mean, rng) {
        Draw::Count(count) => count,
        Draw::Search(u) => search(&[Pending { at: 0, mean, u }])[0],
    }
}

/// [`poisson`] of every mean in order, the same counts: each pixel takes its draws from
/// `rng` in pixel order, and the inversions' searches, which draw nothing, run after, four
/// at a time in independent chains (a pixel's search is a count-long chain of dependent
/// multiplications ending in a mispredicted branch; four side by side share the branch and
/// overlap their latencies).
fn poisson_counts(means: &[f64], rng: &mut impl Rng) -> Vec<f64> {
    let mut counts = vec![0.0; means.len()];
    let mut pending = Vec::new();
    for (at, &mean) in means.iter().enumerate() {
        match first_draw(mean, rng) {
            Draw::Count(count) => counts[at] = count,
            Draw::Search(u) => pending.push(Pending { at, mean, u }),
        }
    }
    vectorised(
        #[inline(always)]
        || {
            for group in pending.chunks(LANES) {
                for (p, count) in group.iter().zip(search(group)) {
                    counts[p.at] = count;
                }
            }
        },
    );
    counts
}

/// A deviate's first step: its count, or the uniform whose inversion is still to search.
enum Draw {
    Count(f64),
    Search(f64),
}

/// An inversion to search: the pixel, its mean and its uniform.
#[derive(Clone, Copy)]
struct Pending {
    at: usize,
    mean: f64,
    u: f64,
}

fn first_draw(mean: f64, rng: &mut impl Rng) -> Draw {
    if mean <= 0.0 {
        return Draw::Count(0.0);
    }
    if mean >= INVERT_BELOW {
        return Draw::Count(Poisson::new(mean).map_or(mean, |p| p.sample(rng)));
    }
    let u: f64 = rng.random();
    // `1 - m + m^2/2 - m^3/6 <= exp(-m)` (Taylor's remainder, `m^4/24 exp(-x)`, is
    // positive): a uniform below it, with a few ulps for the rounding of both, is a count
    // of 0 without the exp (most pixels of a dark hole, and most zeros up to m ~ 1.5)
    if u < 1.0 - mean * (1.0 - mean * (0.5 - mean / 6.0)) - 8.0 * f64::EPSILON {
        return Draw::Count(0.0);
    }
    Draw::Search(u)
}

/// Searches run side by side.
const LANES: usize = 4;

/// The smallest count whose cumulative probability reaches each of up to [`LANES`]
/// inversions' uniforms (the rest of the lanes idle). Every lane runs the scalar chain's
/// operations in its order (`p *= mean / k`, then `cumulative += p`), so the counts are
/// what one search at a time gives; a lane that has stopped keeps its values, and a lane
/// still going is at the step's count, so the lanes share `1 / k` and step without branches
/// (in AVX registers where the CPU has them).
#[inline(always)]
fn search(group: &[Pending]) -> [f64; LANES] {
    // an idle lane: a uniform below any probability stops it at once
    let (mut mean, mut u) = ([0.0; LANES], [-1.0; LANES]);
    for (i, p) in group.iter().take(LANES).enumerate() {
        (mean[i], u[i]) = (p.mean, p.u);
    }
    let lanes = Lanes::new(mean, u);
    #[cfg(target_arch = "x86_64")]
    if crate::vectorise::wide_allowed() && std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU has AVX
        return unsafe { lanes.search_avx() };
    }
    lanes.search()
}

/// The searches' inputs, a lane each: the mean, the uniform, `exp(-mean)` and the last
/// count.
#[derive(Clone, Copy)]
struct Lanes {
    mean: [f64; LANES],
    u: [f64; LANES],
    p: [f64; LANES],
    last: [f64; LANES],
}

impl Lanes {
    fn new(mean: [f64; LANES], u: [f64; LANES]) -> Self {
        Self {
            mean,
            u,
            p: mean.map(|m| (-m).exp()),
            // the terms past ~mean + 12 sqrt(mean) + 30 are below 1e-30: a uniform the
            // sum's rounding left above it stops there
            last: mean.map(|m| f64::from((m + 12.0 * m.sqrt() + 30.0) as u32)),
        }
    }

    fn search(self) -> [f64; LANES] {
        let Lanes {
            mean,
            u,
            mut p,
            last,
        } = self;
        let (mut cumulative, mut count) = (p, [0.0; LANES]);
        for reciprocal in &RECIPROCALS[1..] {
            let mut going = false;
            for i in 0..LANES {
                if u[i] >= cumulative[i] && count[i] < last[i] {
                    going = true;
                    p[i] *= mean[i] * reciprocal;
                    cumulative[i] += p[i];
                    count[i] += 1.0;
                }
            }
            if !going {
                break;
            }
        }
        count
    }

    /// [`Lanes::search`] in one AVX register a quantity: the same operations lane by lane.
    ///
    /// # Safety
    /// The CPU has AVX.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    unsafe fn search_avx(self) -> [f64; LANES] {
        use std::arch::x86_64::*;
        let load = |a: &[f64; LANES]| _mm256_loadu_pd(a.as_ptr());
        let (mean, u, mut p, last) = (
            load(&self.mean),
            load(&self.u),
            load(&self.p),
            load(&self.last),
        );
        let (mut cumulative, mut count, one) = (p, _mm256_setzero_pd(), _mm256_set1_pd(1.0));
        for &reciprocal in &RECIPROCALS[1..] {
            let going = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_GE_OQ>(u, cumulative),
                _mm256_cmp_pd::<_CMP_LT_OQ>(count, last),
            );
            if _mm256_movemask_pd(going) == 0 {
                break;
            }
            let term = _mm256_mul_pd(p, _mm256_mul_pd(mean, _mm256_set1_pd(reciprocal)));
            p = _mm256_blendv_pd(p, term, going);
            cumulative = _mm256_blendv_pd(cumulative, _mm256_add_pd(cumulative, term), going);
            count = _mm256_add_pd(count, _mm256_and_pd(going, one));
        }
        let mut out = [0.0; LANES];
        _mm256_storeu_pd(out.as_mut_ptr(), count);
        out
    }
}

/// `1 / k` for the counts the inversion reaches (below `24 + 12 sqrt(24) + 30 = 113`): a
/// multiplication in the search's chain where a division would take several times as long.
const RECIPROCALS: [f64; 128] = {
    let mut r = [0.0; 128];
    let mut k = 1;
    while k < 128 {
        r[k] = 1.0 / k as f64;
        k += 1;
    }
    r
};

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

    /// The inversion as written without the zero short cut: the exp always computed.
    fn inverted(mean: f64, rng: &mut ChaCha8Rng) -> f64 {
        let u: f64 = rng.random();
        let (mut k, mut p) = (0.0, (-mean).exp());
        let mut cumulative = p;
        while u >= cumulative {
            k += 1.0;
            p *= mean * RECIPROCALS[k as usize];
            cumulative += p;
        }
        k
    }

    #[test]
    fn the_zero_short_cut_gives_the_inversions_draws() {
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(3));
        let mut nonzero = 0;
        for k in 0..200_000 {
            // means from 1e-12 to 23, most of them small, as a dark hole's pixels
            let mean = 23.0 * ((k % 997) as f64 / 996.0).powi(6) + 1e-12;
            let (x, y) = (poisson(mean, &mut a), inverted(mean, &mut b));
            assert_eq!(x, y, "draw {k}, mean {mean}");
            nonzero += usize::from(x > 0.0);
        }
        assert!(nonzero > 10_000, "{nonzero}");
        assert_eq!(a.random::<u64>(), b.random::<u64>(), "one uniform a draw");
    }

    #[test]
    fn the_searches_side_by_side_give_one_at_a_times_counts() {
        // means from 0 to 60 (PTRS above 24 draws a variable number of uniforms) in runs
        // whose lengths leave groups of one to four inversions
        let means: Vec<f64> = (0..50_000)
            .map(|k| match k % 13 {
                0 => 0.0,
                1 => 24.0 + (k % 37) as f64,
                _ => 23.9 * ((k % 991) as f64 / 990.0).powi(3),
            })
            .collect();
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(5), ChaCha8Rng::seed_from_u64(5));
        let together = poisson_counts(&means, &mut a);
        let alone: Vec<f64> = means.iter().map(|&m| inverted_or_ptrs(m, &mut b)).collect();
        assert_eq!(together, alone);
        assert_eq!(a.random::<u64>(), b.random::<u64>(), "the same draws taken");
        assert!(together.iter().filter(|&&c| c > 5.0).count() > 10_000);
    }

    /// [`poisson`] with the reference inversion below the limit.
    fn inverted_or_ptrs(mean: f64, rng: &mut ChaCha8Rng) -> f64 {
        match mean {
            m if m <= 0.0 => 0.0,
            m if m >= INVERT_BELOW => poisson(m, rng),
            m => inverted(m, rng),
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_avx_search_is_the_portable_one() {
        if !std::arch::is_x86_feature_detected!("avx") {
            return;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for k in 0..20_000 {
            let mean = [0.3, 2.0, 11.0, 23.9].map(|m| m * (1.0 + (k % 7) as f64 / 7.0) % 24.0);
            let lanes = Lanes::new(mean, mean.map(|_| rng.random()));
            // SAFETY: the CPU has AVX (checked above)
            let avx = unsafe { lanes.search_avx() };
            assert_eq!(lanes.search(), avx, "means {mean:?}");
        }
    }

    #[test]
    fn the_counts_follow_poissons_law_on_both_sides_of_the_inversions_limit() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let draws = 200_000;
        for mean in [0.05, 0.7, 3.0, 11.0, 23.5, 24.5, 60.0] {
            let mut counts = vec![0usize; 200];
            for _ in 0..draws {
                counts[(poisson(mean, &mut rng) as usize).min(199)] += 1;
            }
            // the law's own probabilities, from logarithms (not the recursion drawn with)
            let ln_fact = |k: usize| (1..=k).map(|i| (i as f64).ln()).sum::<f64>();
            let pmf = |k: usize| (k as f64 * mean.ln() - mean - ln_fact(k)).exp();
            let (mut chi2, mut bins) = (0.0, 0);
            for (k, &c) in counts.iter().enumerate() {
                let want = pmf(k) * draws as f64;
                if want >= 20.0 {
                    chi2 += (c as f64 - want).powi(2) / want;
                    bins += 1;
                }
            }
            // chi-square of `bins - 1` degrees of freedom: mean dof, sd sqrt(2 dof); the
            // bound is 6 sd above (a correct sampler fails it with odds below 1e-6)
            let dof = (bins - 1).max(1) as f64;
            assert!(
                chi2 < dof + 6.0 * (2.0 * dof).sqrt(),
                "mean {mean}: chi2 {chi2:.1} over {bins} bins"
            );
        }
    }

    #[test]
    fn the_frames_bytes_do_not_depend_on_the_thread_count() {
        let d = Detector {
            cosmic_ray_rate_hz: 200.0,
            hot_pixel_fraction: 0.01,
            hot_dark_e_per_s: 1e4,
            cold_pixel_fraction: 0.01,
            ..camera()
        };
        // a ramp of means from 0 to 100 photons over 70 rows (five bands, the last short)
        let photons = Array2::from_shape_fn((70, 40), |(y, x)| (y * 40 + x) as f64 / 28.0);
        let read = |threads| {
            crate::test_support::on_threads(threads, || {
                let mut rng = ChaCha8Rng::seed_from_u64(5);
                let map = d.pixel_map(70, 40, &mut rng);
                d.expose(&photons, 0.02, &map, &mut rng)
            })
        };
        let (one, two) = (read(1), read(2));
        assert_eq!(one, two);
        assert!(one.1.cosmic_rays > 0, "the rays are drawn: {:?}", one.1);
    }

    #[test]
    fn the_adc_rounds_half_up_and_clips() {
        assert_eq!(to_adu(-3.0, 4095), (0, false));
        assert_eq!(to_adu(-0.4, 4095), (0, false));
        assert_eq!(to_adu(0.5, 4095), (1, false));
        assert_eq!(to_adu(101.49, 4095), (101, false));
        assert_eq!(to_adu(101.5, 4095), (102, false));
        assert_eq!(to_adu(4094.49, 4095), (4094, false));
        assert_eq!(to_adu(4094.5, 4095), (4095, true));
        assert_eq!(to_adu(1e9, 4095), (4095, true));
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
