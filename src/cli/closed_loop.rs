//! `cmws closed-loop DESIGN.toml --amplitude A --gain G [--iterations 20] [--seed S | --signs ..] --out DIR`.

use super::args::{build_sensor, SignArgs};
use super::CliResult;
use super::{Context, UsageError};
use crate::products::closed_loop::{self, LoopSetup};
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ClosedLoopArgs {
    /// The design file (TOML).
    design: PathBuf,
    /// Initial aberration per mode (radians RMS).
    #[arg(long)]
    amplitude: f64,
    /// Loop gain.
    #[arg(long)]
    gain: f64,
    /// Iterations to run.
    #[arg(long, default_value_t = 20)]
    iterations: usize,
    #[command(flatten)]
    signs: SignArgs,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
}

/// Rejects non-finite or out-of-range loop settings.
pub fn check_loop(amplitude: f64, gain: f64, iterations: usize) -> Result<(), UsageError> {
    if !amplitude.is_finite() || amplitude < 0.0 {
        return Err(UsageError(format!(
            "--amplitude {amplitude}: must be a finite, non-negative number of radians"
        )));
    }
    if !gain.is_finite() || gain <= 0.0 || gain > 2.0 {
        return Err(UsageError(format!("--gain {gain}: must be in (0, 2]")));
    }
    if iterations == 0 || iterations > 10_000 {
        return Err(UsageError(format!(
            "--iterations {iterations}: must be between 1 and 10000"
        )));
    }
    Ok(())
}

pub fn run(args: ClosedLoopArgs, ctx: &Context) -> CliResult {
    check_loop(args.amplitude, args.gain, args.iterations)?;
    let sensor = build_sensor(&args.design, ctx.progress)?;
    let signs = args.signs.resolve(sensor.basis.len())?;
    let rm = sensor.calibrate();
    let setup = LoopSetup {
        amplitude: args.amplitude,
        gain: args.gain,
        iterations: args.iterations,
        signs,
        seed: args.signs.seed,
    };
    let (run, dir) = closed_loop::loop_product(&sensor, &rm, &setup, &args.out)?;
    let name = &sensor.design.name;
    match run.converged_at {
        Some(i) => println!(
            "{name}: converged at iteration {i}; final residual {:.2e} rad -> {}",
            run.final_residual(),
            dir.display()
        ),
        None => println!(
            "{name}: not converged in {} iterations; final residual {:.2e} rad -> {}",
            args.iterations,
            run.final_residual(),
            dir.display()
        ),
    }
    Ok(())
}
