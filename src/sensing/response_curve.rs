//! Response curves (paper Fig. 2): the calibrated estimate of every sensed mode while one
//! mode alone is aberrated over a range of amplitudes. `products::response_curve`
//! writes them.

use crate::sensing::{ResponseMatrix, Sensor};
use rayon::prelude::*;

/// `estimates[p][k]`: estimate of mode `k` at amplitude `amplitudes[p]` of mode `mode`.
pub struct ResponseCurve {
    pub mode: usize,
    pub amplitudes: Vec<f64>,
    pub estimates: Vec<Vec<f64>>,
}

/// Computes the curve in parallel; `tick` is called once per amplitude.
pub fn compute(
    sensor: &Sensor,
    rm: &ResponseMatrix,
    mode: usize,
    amplitudes: &[f64],
    tick: &(dyn Fn() + Sync),
) -> ResponseCurve {
    let n = sensor.basis.len();
    let estimates = amplitudes
        .par_iter()
        .map(|&a| {
            let mut c = vec![0.0; n];
            c[mode] = a;
            let est = rm.reconstruct(&sensor.metric_for_modes(&c));
            tick();
            est
        })
        .collect();
    ResponseCurve {
        mode,
        amplitudes: amplitudes.to_vec(),
        estimates,
    }
}
