//! The sensor's reading of a static aberration under seeing. Atmospheric phase added to
//! every copy spreads light into a halo that both apertures of a pair collect, so the
//! normalised difference of a seeing-limited frame responds more weakly than the
//! diffraction-limited response curve says. The design model reproduces this with an
//! ensemble of Kolmogorov screens (tip and tilt removed: the mask follows the star) of the
//! residual RMS the frames themselves show (their Marechal error `sigma_S`).

use crate::optics::atmosphere::{PhaseScreen, ScreenSpec};
use crate::optics::modes::ModeBasis;
use crate::sensing::ResponseMatrix;
use crate::sensing::Sensor;
use ndarray::Array2;
use rand::SeedableRng;
use rayon::prelude::*;

/// Noll's tip-tilt-removed Kolmogorov variance coefficient: `Delta_3 (D/r0)^(5/3)` rad^2.
const NOLL_DELTA_3: f64 = 0.134;

/// `count` tip-tilt-free Kolmogorov screens over the sensor's pupil (rounded up to an even
/// number), scaled together so that their mean variance over the aperture is `sigma_rad^2`.
/// They come in antithetic pairs `(p, -p)` from disjoint patches, so the ensemble's mean
/// coefficient of every mode is exactly zero: a handful of screens would otherwise carry a
/// random net defocus of order `0.4 / sqrt(count)` rad into the curve. Seeded, so the same
/// arguments give the same screens.
pub fn screens(sensor: &Sensor, sigma_rad: f64, count: usize, seed: u64) -> Vec<Array2<f64>> {
    let d_over_r0 = (sigma_rad * sigma_rad / NOLL_DELTA_3).powf(0.6).max(0.1);
    let mut out = kolmogorov_screens(sensor, d_over_r0, count, seed);
    scale_to_rms(sensor, &mut out, sigma_rad);
    out
}

/// `count` (rounded up to even) tip-tilt-free Kolmogorov screens of unit mean variance over
/// the aperture, for curves to be scaled to any seeing: half of them independent
/// ([`independent_kolmogorov_screens`], so the ensemble's statistics are well sampled), the
/// other half their negatives (so its mean coefficient of every mode is exactly zero); and
/// the ensemble's mean square of each of the low orders [`MATCHED_NOLL`] set to Noll's
/// share of the unit variance, the rest of it to the remainder ([`match_low_orders`]).
pub fn unit_screens(sensor: &Sensor, count: usize, seed: u64) -> Vec<Array2<f64>> {
    let half = independent_kolmogorov_screens(sensor, 1.0, count.div_ceil(2), seed);
    let mut out: Vec<Array2<f64>> = half.iter().flat_map(|p| [p.clone(), -p]).collect();
    match_low_orders(sensor, &mut out);
    out
}

/// The Noll modes whose ensemble mean squares [`unit_screens`] sets exactly: defocus to
/// spherical, 72 % of a tip-tilt-free Kolmogorov phase's variance. A few hundred
/// screens otherwise carry their own realisation of how strong these are, and the
/// readings of a curve drawn through them follow it (at 1 rad of defocus under 0.9 rad of
/// turbulence, 256 screens' curves spread by 0.0035 from seed to seed; matched, 0.0017).
pub const MATCHED_NOLL: std::ops::RangeInclusive<usize> = 4..=11;

/// Sets the ensemble mean square of each mode in [`MATCHED_NOLL`] to its Kolmogorov share
/// `Noll_j / Delta_3` of a unit tip-tilt-free variance, and that of the rest of the phase to
/// the remaining share, by scaling each part across all screens alike (antithetic pairs
/// stay pairs, and every mode's mean stays zero). The mean variance is then exactly one.
fn match_low_orders(sensor: &Sensor, screens: &mut [Array2<f64>]) {
    if screens.is_empty() {
        return;
    }
    let w = &sensor.aperture;
    let (basis, targets) = matched_modes(sensor);
    let coeffs: Vec<Vec<f64>> = screens.iter().map(|p| basis.project(p, w)).collect();
    let n = screens.len() as f64;
    let mean_square = |i: usize| coeffs.iter().map(|c| c[i] * c[i]).sum::<f64>() / n;
    let gains: Vec<f64> = (0..targets.len())
        .map(|i| match mean_square(i) {
            m if m > 0.0 => (targets[i] / m).sqrt(),
            _ => 1.0,
        })
        .collect();
    // the rest is orthogonal to the matched modes, so its mean square is what they leave
    let total = mean_variance(w, screens);
    let rest_var = total - (0..targets.len()).map(mean_square).sum::<f64>();
    let rest_target = (1.0 - targets.iter().sum::<f64>()).max(0.0);
    let rest_gain = if rest_var > 0.0 {
        (rest_target / rest_var).sqrt()
    } else {
        0.0
    };
    // p = low + rest becomes g low + q rest = q p + (g - q) low, in place
    for (p, c) in screens.iter_mut().zip(&coeffs) {
        let shift: Vec<f64> = c
            .iter()
            .zip(&gains)
            .map(|(c, g)| c * (g - rest_gain))
            .collect();
        p.mapv_inplace(|v| v * rest_gain);
        *p += &basis.phase(&shift);
    }
}

/// The [`MATCHED_NOLL`] modes orthonormal over the sensor's aperture, and Kolmogorov's share
/// `Noll_j / Delta_3` of a unit tip-tilt-free variance in each.
fn matched_modes(sensor: &Sensor) -> (ModeBasis, Vec<f64>) {
    use crate::optics::noll::{Noll, NOLL_TABLE_CONSTANT};
    let ids: Vec<usize> = MATCHED_NOLL.collect();
    let basis = ModeBasis::zernike(&sensor.grid, &ids).orthonormalised(&sensor.aperture);
    let noll = Noll::new(NOLL_TABLE_CONSTANT);
    let delta_3 = noll.residuals(3)[2];
    let shares = ids.iter().map(|&j| noll.variance(j) / delta_3).collect();
    (basis, shares)
}

/// The screens' mean variance over the aperture `w` (rad^2).
fn mean_variance(w: &Array2<f64>, screens: &[Array2<f64>]) -> f64 {
    let wsum = w.sum();
    screens
        .iter()
        .map(|p| (&(p * p) * w).sum() / wsum)
        .sum::<f64>()
        / screens.len() as f64
}

/// Scales `screens` together so that their mean variance over the aperture is `sigma_rad^2`.
fn scale_to_rms(sensor: &Sensor, screens: &mut [Array2<f64>], sigma_rad: f64) {
    let var = mean_variance(&sensor.aperture, screens);
    let k = if var > 0.0 {
        sigma_rad / var.sqrt()
    } else {
        0.0
    };
    for p in screens {
        p.mapv_inplace(|v| v * k);
    }
}

/// The residual turbulence RMS (rad) under which `unit` screens, scaled and added to the
/// `static_opd` the frames carry, give back the frames' RMS Marechal error `measured_rad` as
/// the Strehl stage measures it (`sigma_s(opd, i)` models the stage for screen `i`). Zero
/// when the static aberration alone already accounts for it. Bisection to 1e-4 rad: the
/// modelled error grows monotonically with the turbulence.
pub fn turbulence_for_marechal(
    unit: &[Array2<f64>],
    static_opd: &Array2<f64>,
    measured_rad: f64,
    sigma_s: impl Fn(&Array2<f64>, usize) -> f64 + Sync,
) -> f64 {
    let modelled = |sigma: f64| {
        let sq: Vec<f64> = unit
            .par_iter()
            .enumerate()
            .map(|(i, u)| sigma_s(&(u * sigma + static_opd), i).powi(2))
            .collect();
        (sq.iter().sum::<f64>() / sq.len() as f64).sqrt()
    };
    if !measured_rad.is_finite() || modelled(0.0) >= measured_rad {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0, 2.0 * measured_rad);
    while modelled(hi) < measured_rad && hi < 16.0 * measured_rad {
        (lo, hi) = (hi, 2.0 * hi);
    }
    while hi - lo > 1e-4 {
        let mid = 0.5 * (lo + hi);
        if modelled(mid) < measured_rad {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// As [`screens`], but at `d_over_r0` as the Kolmogorov spectrum sets it (no rescaling to a
/// total variance): the statistics of every mode follow the spectrum, not a sum over them.
pub fn kolmogorov_screens(
    sensor: &Sensor,
    d_over_r0: f64,
    count: usize,
    seed: u64,
) -> Vec<Array2<f64>> {
    let pairs = count.div_ceil(2);
    let n = sensor.grid.n();
    let side = (pairs as f64).sqrt().ceil() as usize;
    let spec = ScreenSpec {
        nx: (side * n).next_power_of_two(),
        ny: (side * n).next_power_of_two(),
        dx_m: 1.0 / n as f64,
        r0_m: 1.0 / d_over_r0,
        outer_scale_m: f64::INFINITY,
        subharmonic_levels: 3,
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let screen = PhaseScreen::generate(&spec, &mut rng);
    let clean = TiltFree::new(sensor);
    (0..pairs)
        .flat_map(|i| {
            let (x, y) = ((i % side) as f64, (i / side) as f64);
            let p = clean.patch(&screen, x, y);
            let m = -&p;
            [p, m]
        })
        .collect()
}

/// `count` independent tip-tilt-free Kolmogorov screens at `d_over_r0`, for statistics of
/// the readings' spread: each 8 D square screen (its own seed, drawn in parallel) yields 16
/// patches 2 D apart, where adjacent pupils of one screen would share much of their low-order
/// phase, and there are no antithetic twins, which repeat a screen's variance.
pub fn independent_kolmogorov_screens(
    sensor: &Sensor,
    d_over_r0: f64,
    count: usize,
    seed: u64,
) -> Vec<Array2<f64>> {
    const SIDE_D: usize = 8;
    const SPACING_D: usize = 2;
    let per_screen = (SIDE_D / SPACING_D).pow(2);
    let n = sensor.grid.n();
    let spec = ScreenSpec {
        nx: SIDE_D * n,
        ny: SIDE_D * n,
        dx_m: 1.0 / n as f64,
        r0_m: 1.0 / d_over_r0,
        outer_scale_m: f64::INFINITY,
        subharmonic_levels: 3,
    };
    let clean = TiltFree::new(sensor);
    let per: Vec<Vec<Array2<f64>>> = (0..count.div_ceil(per_screen))
        .into_par_iter()
        .map(|k| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed.wrapping_add(k as u64));
            let screen = PhaseScreen::generate(&spec, &mut rng);
            (0..per_screen)
                .map(|i| {
                    let side = SIDE_D / SPACING_D;
                    let (x, y) = ((i % side * SPACING_D) as f64, (i / side * SPACING_D) as f64);
                    clean.patch(&screen, x, y)
                })
                .collect()
        })
        .collect();
    per.into_iter().flatten().take(count).collect()
}

/// Cuts a pupil from a screen and takes out its tip, tilt and piston over the aperture.
struct TiltFree<'a> {
    n: usize,
    aperture: &'a Array2<f64>,
    tilt: ModeBasis,
}

impl<'a> TiltFree<'a> {
    fn new(sensor: &'a Sensor) -> Self {
        let w = &sensor.aperture;
        Self {
            n: sensor.grid.n(),
            aperture: w,
            tilt: ModeBasis::zernike(&sensor.grid, &[2, 3]).orthonormalised(w),
        }
    }

    /// The patch whose corner sits `(x, y)` pupil diameters into `screen`.
    fn patch(&self, screen: &PhaseScreen, x: f64, y: f64) -> Array2<f64> {
        let w = self.aperture;
        let mut p = screen.patch(self.n, x, y);
        p -= &self.tilt.phase(&self.tilt.project(&p, w));
        let mean = (&p * w).sum() / w.sum();
        p -= mean;
        p
    }
}

/// The reading of mode `k` for `a` rad RMS of it under `screens`, averaged over them.
pub fn mean_reading(
    sensor: &Sensor,
    rm: &ResponseMatrix,
    k: usize,
    a: f64,
    screens: &[Array2<f64>],
) -> f64 {
    let mut c = vec![0.0; sensor.basis.len()];
    c[k] = a;
    mean_readings(sensor, rm, &sensor.modal_phase(&c), screens)[k]
}

/// Every mode's reading for the static OPD `opd` under `screens`, averaged over them (the
/// design model's own reading when there are none).
pub fn mean_readings(
    sensor: &Sensor,
    rm: &ResponseMatrix,
    opd: &Array2<f64>,
    screens: &[Array2<f64>],
) -> Vec<f64> {
    if screens.is_empty() {
        return rm.reconstruct(&sensor.metric(Some(opd)));
    }
    let each = readings_per_screen(sensor, rm, opd, screens);
    // summed serially in screen order: a parallel float sum's order (and so its last bits)
    // would depend on the thread count
    let mut sum = vec![0.0; each[0].len()];
    for e in &each {
        sum.iter_mut().zip(e).for_each(|(s, v)| *s += v);
    }
    sum.iter().map(|s| s / screens.len() as f64).collect()
}

/// Every mode's reading for `opd` under each of `screens`, in their order.
fn readings_per_screen(
    sensor: &Sensor,
    rm: &ResponseMatrix,
    opd: &Array2<f64>,
    screens: &[Array2<f64>],
) -> Vec<Vec<f64>> {
    screens
        .par_iter()
        .map(|s| rm.reconstruct(&sensor.metric(Some(&(s + opd)))))
        .collect()
}

/// Screens in consecutive antithetic pairs `(p, -p)`, as [`unit_screens`] makes them (a
/// static aberration added to both alike), with the mean squares the ensemble holds fixed
/// in each pair (each [`MATCHED_NOLL`] mode's, and the whole phase's), for readings with
/// their Monte-Carlo errors. The held mean squares do not depend on the reading asked for,
/// so they are found once.
pub struct PairedEnsemble {
    screens: Vec<Array2<f64>>,
    held: Vec<Vec<f64>>,
}

impl PairedEnsemble {
    pub fn new(sensor: &Sensor, screens: Vec<Array2<f64>>) -> Self {
        let w = &sensor.aperture;
        let (basis, _) = matched_modes(sensor);
        let matched = basis.len();
        let wsum = w.sum();
        let held = screens
            .chunks(2)
            .map(|pair| {
                let mut squares = vec![0.0; matched + 1];
                for p in pair {
                    let c = basis.project(p, w);
                    for (q, c) in squares.iter_mut().zip(&c) {
                        *q += c * c / pair.len() as f64;
                    }
                    squares[matched] += (&(p * p) * w).sum() / wsum / pair.len() as f64;
                }
                squares
            })
            .collect();
        Self { screens, held }
    }

    /// [`mean_reading`] over the ensemble, with its Monte-Carlo standard error: each pair's
    /// mean one independent sample, and the error that of the pairs' readings less their
    /// regression on the held mean squares (control variates: without them the error would
    /// be overstated). A curve drawn from a few hundred screens carries this much of its
    /// own ensemble's realisation at every point. The error is zero without screens, and
    /// NaN with too few pairs.
    pub fn reading_and_error(
        &self,
        sensor: &Sensor,
        rm: &ResponseMatrix,
        k: usize,
        a: f64,
    ) -> (f64, f64) {
        let mut c = vec![0.0; sensor.basis.len()];
        c[k] = a;
        let opd = sensor.modal_phase(&c);
        if self.screens.is_empty() {
            return (rm.reconstruct(&sensor.metric(Some(&opd)))[k], 0.0);
        }
        let each = readings_per_screen(sensor, rm, &opd, &self.screens);
        let mean = each.iter().map(|r| r[k]).sum::<f64>() / each.len() as f64;
        let pairs: Vec<f64> = each
            .chunks(2)
            .map(|r| r.iter().map(|r| r[k]).sum::<f64>() / r.len() as f64)
            .collect();
        (mean, control_variate_error(&pairs, &self.held))
    }
}

/// The standard error of the mean of `y` over samples whose means of the regressors `x`
/// are held fixed: the spread of `y` less its least-squares fit on `x` (with a constant),
/// over `n - p - 1` degrees of freedom for `p` regressors. NaN without a degree of freedom
/// left or when the fit fails.
fn control_variate_error(y: &[f64], x: &[Vec<f64>]) -> f64 {
    let n = y.len();
    let p = x.first().map_or(0, Vec::len);
    if n < p + 2 {
        return f64::NAN;
    }
    let a = nalgebra::DMatrix::from_fn(n, p + 1, |i, j| if j == 0 { 1.0 } else { x[i][j - 1] });
    let b = nalgebra::DVector::from_column_slice(y);
    let Ok(beta) = a.clone().svd(true, true).solve(&b, 1e-12) else {
        return f64::NAN;
    };
    let rss = (&b - &a * beta).norm_squared();
    (rss / (n - p - 1) as f64 / n as f64).sqrt()
}

/// Fixed-point steps of [`static_for_readings`]: each leaves `1 - slope` of the error, and
/// seeing's dilution puts the slope near 0.6, so eight leave under 0.1 % of it.
const STATIC_STEPS: usize = 8;

/// The static aberration (rad RMS per mode) whose mean reading under `screens` is
/// `readings`. Seeing dilutes every reading (the focus scan's 0.2 rad of astigmatism reads
/// 0.12 under its 1" seeing), so the readings themselves understate it. Steps
/// `c += readings - reading(c)`, which converge while the diluted slope is between 0 and 2.
pub fn static_for_readings(
    sensor: &Sensor,
    rm: &ResponseMatrix,
    readings: &[f64],
    screens: &[Array2<f64>],
) -> Vec<f64> {
    let mut c = readings.to_vec();
    for _ in 0..STATIC_STEPS {
        let now = mean_readings(sensor, rm, &sensor.modal_phase(&c), screens);
        c.iter_mut()
            .zip(readings.iter().zip(&now))
            .for_each(|(c, (want, got))| *c += want - got);
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::Design;
    use std::path::PathBuf;

    #[test]
    fn screens_have_the_asked_rms_and_seeing_weakens_the_response() {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/designs/hmws-zernike6.toml");
        let s = Sensor::build(&Design::from_file(&p).unwrap()).unwrap();
        let rm = s.calibrate();
        let sc = screens(&s, 0.8, 16, 3);
        let w = &s.aperture;
        let var = mean_variance(w, &sc);
        assert!((var.sqrt() - 0.8).abs() < 1e-9, "{}", var.sqrt());
        assert_eq!(sc, screens(&s, 0.8, 16, 3), "seeded");
        // 0.3 rad of defocus: read 1:1 without seeing (within 5 %), clearly less under
        // 0.8 rad of residual turbulence (the halo dilutes both apertures)
        let clean = mean_reading(&s, &rm, 0, 0.3, &[Array2::zeros(w.dim())]);
        let seeing = mean_reading(&s, &rm, 0, 0.3, &sc);
        assert!((clean / 0.3 - 1.0).abs() < 0.05, "{clean}");
        assert!(seeing < 0.9 * clean && seeing > 0.0, "{seeing} vs {clean}");
    }

    #[test]
    fn the_mean_of_readings_tied_to_fixed_mean_squares_has_the_error_of_their_residuals() {
        // readings wholly explained by two held regressors: no error is left
        let x: Vec<Vec<f64>> = (0..12)
            .map(|i| vec![i as f64, ((i * 7) % 5) as f64])
            .collect();
        let tied: Vec<f64> = x.iter().map(|x| 0.3 - 0.2 * x[0] + 0.05 * x[1]).collect();
        assert!(control_variate_error(&tied, &x) < 1e-12);
        // readings of +-1 whatever one regressor does (a line through alternating signs at
        // each of its values is flat): their standard error over n - 2 degrees of freedom,
        // sqrt(n / (n - 2)) / sqrt(n)
        let x: Vec<Vec<f64>> = (0..10).map(|i| vec![(i / 2) as f64]).collect();
        let free: Vec<f64> = (0..10)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let e = control_variate_error(&free, &x);
        assert!(
            (e - (10.0f64 / 8.0).sqrt() / 10.0f64.sqrt()).abs() < 1e-12,
            "{e}"
        );
        assert!(control_variate_error(&free[..2], &x[..2]).is_nan());
    }

    #[test]
    fn unit_screens_hold_noll_shares_of_the_low_orders_exactly() {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/designs/hmws-zernike6.toml");
        let s = Sensor::build(&Design::from_file(&p).unwrap()).unwrap();
        let unit = unit_screens(&s, 64, 5);
        let w = &s.aperture;
        let (basis, shares) = matched_modes(&s);
        assert_eq!(shares.len(), MATCHED_NOLL.count());
        // Noll's table IV: (Delta_3 - Delta_11) / Delta_3 = (0.134 - 0.0377) / 0.134 = 0.719
        // in Noll 4-11, to the table's three figures
        let total: f64 = shares.iter().sum();
        assert!((total - 0.719).abs() < 0.003, "{total} {shares:?}");
        let coeffs: Vec<Vec<f64>> = unit.iter().map(|p| basis.project(p, w)).collect();
        for (i, want) in shares.iter().enumerate() {
            let m = coeffs.iter().map(|c| c[i] * c[i]).sum::<f64>() / coeffs.len() as f64;
            // set exactly: rounding only
            assert!((m / want - 1.0).abs() < 1e-9, "mode {i}: {m} for {want}");
        }
        assert!((mean_variance(w, &unit) - 1.0).abs() < 1e-9);
        // still antithetic pairs
        assert!(unit
            .chunks(2)
            .all(|p| (&p[0] + &p[1]).iter().all(|v| v.abs() < 1e-12)));
    }

    #[test]
    fn the_turbulence_behind_a_marechal_error_is_found_by_modelling_the_strehl_stage() {
        use crate::reduce::stages::strehl::reference::{ModelledStrehl, ReferenceTable};
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/designs/hmws-zernike6.toml");
        let s = Sensor::build(&Design::from_file(&p).unwrap()).unwrap();
        let detector = crate::optics::focal::FocalGrid::detector(4.0, (64.0, 64.0), (129, 129));
        let total = s
            .psf(None, &detector, crate::sensing::sensor::Optics::Full)
            .sum();
        let table = ReferenceTable::new(&s, 4.0, 6.0, 4, total);
        let model = ModelledStrehl::new(&s, &table);
        let unit = unit_screens(&s, 32, 7);
        assert_eq!(unit.len(), 32);
        let w = &s.aperture;
        let mean_var = mean_variance(w, &unit);
        // unit mean variance, and antithetic: the ensemble's mean phase is exactly zero
        assert!((mean_var - 1.0).abs() < 1e-9, "{mean_var}");
        let total: Array2<f64> = unit.iter().fold(Array2::zeros(w.dim()), |a, u| a + u);
        assert!(total.iter().all(|v| v.abs() < 1e-9));
        let flat = Array2::zeros(w.dim());
        let rms = |sigma: f64| {
            let sq: f64 = unit
                .iter()
                .map(|u| model.estimate(&(u * sigma), (0.25, 0.6)).1.powi(2))
                .sum();
            (sq / unit.len() as f64).sqrt()
        };
        // Marechal's sqrt(-ln S) follows the RMS phase to ~10 % up to 1 rad; the peak pixel
        // of a speckled core, not its on-axis value, is what the stage reads
        let measured = rms(0.8);
        assert!((measured / 0.8 - 1.0).abs() < 0.1, "{measured}");
        assert!(rms(0.4) < measured && measured < rms(1.0));
        let found = turbulence_for_marechal(&unit, &flat, measured, |opd, _| {
            model.estimate(opd, (0.25, 0.6)).1
        });
        // bisection to 1e-4 on the same screens: the inversion is exact to that
        assert!((found - 0.8).abs() < 1e-3, "{found}");
        // 0.3 rad of static defocus alone reads more than a 0.1 rad measurement: no seeing
        let mut c = vec![0.0; s.basis.len()];
        c[0] = 0.3;
        let defocus = s.modal_phase(&c);
        let none = turbulence_for_marechal(&unit, &defocus, 0.1, |opd, _| {
            model.estimate(opd, (0.25, 0.6)).1
        });
        assert_eq!(none, 0.0);
    }
}
