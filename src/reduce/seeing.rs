//! The sensor's reading of a static aberration under seeing. Atmospheric phase added to
//! every copy spreads light into a halo that both apertures of a pair collect, so the
//! normalised difference of a seeing-limited frame responds more weakly than the
//! diffraction-limited response curve says. The design model reproduces this with an
//! ensemble of Kolmogorov screens (tip and tilt removed: the mask follows the star) of the
//! residual RMS the frames themselves show (their Marechal error `sigma_S`).

use crate::design::Sensor;
use crate::optics::atmosphere::{PhaseScreen, ScreenSpec};
use crate::optics::modes::ModeBasis;
use crate::sensing::ResponseMatrix;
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
    let w = &sensor.aperture;
    let wsum = w.sum();
    let var = out.iter().map(|p| (&(p * p) * w).sum() / wsum).sum::<f64>() / out.len() as f64;
    let k = if var > 0.0 {
        sigma_rad / var.sqrt()
    } else {
        0.0
    };
    for p in &mut out {
        p.mapv_inplace(|v| v * k);
    }
    out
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
    let mode = sensor.modal_phase(&c);
    // collected in order and summed serially: a parallel float sum's order (and so its last
    // bits) would depend on the thread count
    let readings: Vec<f64> = screens
        .par_iter()
        .map(|s| rm.reconstruct(&sensor.metric(Some(&(s + &mode))))[k])
        .collect();
    readings.iter().sum::<f64>() / screens.len() as f64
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
        let var = sc
            .iter()
            .map(|p| (&(p * p) * w).sum() / w.sum())
            .sum::<f64>()
            / 16.0;
        assert!((var.sqrt() - 0.8).abs() < 1e-9, "{}", var.sqrt());
        assert_eq!(sc, screens(&s, 0.8, 16, 3), "seeded");
        // 0.3 rad of defocus: read 1:1 without seeing (within 5 %), clearly less under
        // 0.8 rad of residual turbulence (the halo dilutes both apertures)
        let clean = mean_reading(&s, &rm, 0, 0.3, &[Array2::zeros(w.dim())]);
        let seeing = mean_reading(&s, &rm, 0, 0.3, &sc);
        assert!((clean / 0.3 - 1.0).abs() < 0.05, "{clean}");
        assert!(seeing < 0.9 * clean && seeing > 0.0, "{seeing} vs {clean}");
    }
}
