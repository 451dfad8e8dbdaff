//! The convergence map (paper Fig. 6): closed loops over a grid of initial amplitudes per
//! mode and gains, run in parallel; the result does not depend on the thread count.

use super::closed_loop::{self, LoopRun};
use crate::sensing::ResponseMatrix;
use crate::sensing::Sensor;
use rayon::prelude::*;

/// One cell of the map.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    pub amplitude: f64,
    pub gain: f64,
    /// First converged iteration, or the iteration budget when it never converged.
    pub iterations: usize,
    pub converged: bool,
    pub final_residual: f64,
}

/// Runs every (amplitude, gain) pair with the same signs; `tick` is called per cell.
pub fn map(
    sensor: &Sensor,
    rm: &ResponseMatrix,
    amplitudes: &[f64],
    gains: &[f64],
    signs: &[f64],
    iterations: usize,
    tick: &(dyn Fn() + Sync),
) -> Vec<Cell> {
    let jobs: Vec<(f64, f64)> = amplitudes
        .iter()
        .flat_map(|&a| gains.iter().map(move |&g| (a, g)))
        .collect();
    jobs.par_iter()
        .map(|&(a, g)| {
            let run: LoopRun = closed_loop::run(
                sensor,
                rm,
                &closed_loop::equal_amplitudes(a, signs),
                g,
                iterations,
            );
            tick();
            Cell {
                amplitude: a,
                gain: g,
                iterations: run.converged_at.unwrap_or(iterations),
                converged: run.converged_at.is_some(),
                final_residual: run.final_residual(),
            }
        })
        .collect()
}

/// The smallest amplitude at which no gain converges.
pub fn failure_amplitude(amplitudes: &[f64], cells: &[Cell]) -> Option<f64> {
    amplitudes.iter().copied().find(|&a| {
        cells
            .iter()
            .filter(|c| c.amplitude == a)
            .all(|c| !c.converged)
    })
}
