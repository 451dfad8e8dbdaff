//! The idealised closed loop (paper Sec. 3): a perfect deformable mirror in the sensing
//! basis, `Phi_DM,i = Phi_DM,i-1 - g sum_k a_k M_k`, no noise, monochromatic.
//!
//! The residual wavefront stays in the span of the sensed modes, so it is tracked by its
//! coefficients; its RMS is their quadrature sum (the basis is orthonormal on the aperture).
//! Every iteration measures the residual, reconstructs it and applies the correction; the
//! loop runs all iterations and records the first at which the residual falls below the
//! threshold.

use crate::sensing::ResponseMatrix;
use crate::sensing::Sensor;

/// Convergence threshold on the residual RMS (radians), as in the paper.
pub const CONVERGED_RAD: f64 = 1e-2;

/// One row of `loop.csv`: the state after `iteration` corrections.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopStep {
    pub iteration: usize,
    pub residual_rms: f64,
    /// Science-PSF Strehl relative to the unaberrated sensor.
    pub strehl: f64,
    /// The true residual coefficients.
    pub residual: Vec<f64>,
    /// The sensor's estimates measured in this state.
    pub estimates: Vec<f64>,
}

/// A whole loop.
#[derive(Debug, Clone)]
pub struct LoopRun {
    pub steps: Vec<LoopStep>,
    /// First iteration with residual below [`CONVERGED_RAD`].
    pub converged_at: Option<usize>,
}

impl LoopRun {
    pub fn final_residual(&self) -> f64 {
        self.steps
            .last()
            .expect("at least the initial state")
            .residual_rms
    }
}

/// The integrator of every loop: `state_k+1 = state_k + g a_k` for each mode, `a_k` the
/// sensor's estimates. A mirror integrates its command at gain `g`; the residual that
/// command leaves falls by the same amount, at `-g` (the same bits as subtracting).
pub fn integrate(state: &mut [f64], gain: f64, estimates: impl Iterator<Item = f64>) {
    for (x, a) in state.iter_mut().zip(estimates) {
        *x += gain * a;
    }
}

/// Runs `iterations` corrections from `initial` coefficients at gain `gain`.
pub fn run(
    sensor: &Sensor,
    rm: &ResponseMatrix,
    initial: &[f64],
    gain: f64,
    iterations: usize,
) -> LoopRun {
    let reference_peak = sensor.fluxes(None).zeroth_peak;
    let mut residual = initial.to_vec();
    let mut steps = Vec::with_capacity(iterations + 1);
    for iteration in 0..=iterations {
        let fluxes = sensor.fluxes_for_modes(&residual);
        let estimates = rm.reconstruct(&sensor.metric_from_fluxes(&fluxes));
        let residual_rms = residual.iter().map(|r| r * r).sum::<f64>().sqrt();
        steps.push(LoopStep {
            iteration,
            residual_rms,
            strehl: fluxes.zeroth_peak / reference_peak,
            residual: residual.clone(),
            estimates: estimates.clone(),
        });
        if iteration < iterations {
            // the residual falls by what the mirror's command rises by
            integrate(&mut residual, -gain, estimates.iter().copied());
        }
    }
    let converged_at = steps
        .iter()
        .find(|s| s.residual_rms < CONVERGED_RAD)
        .map(|s| s.iteration);
    LoopRun {
        steps,
        converged_at,
    }
}

/// Equal amplitude `a` in every mode with the given signs (+1/-1).
pub fn equal_amplitudes(a: f64, signs: &[f64]) -> Vec<f64> {
    signs.iter().map(|s| a * s.signum()).collect()
}

/// Reproducible signs for `n` modes from `seed` (SplitMix64; the same seed gives the same
/// signs on every platform and thread count).
pub fn seeded_signs(n: usize, seed: u64) -> Vec<f64> {
    let mut state = seed;
    (0..n)
        .map(|_| {
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            if z >> 63 == 0 {
                1.0
            } else {
                -1.0
            }
        })
        .collect()
}
