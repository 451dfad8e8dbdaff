//! `cmws convergence-map DESIGN.toml --amplitudes A0:A1:N --gains G0:G1:M [--iterations 20] --out DIR`.

use super::args::{build_sensor, parse_range, Range, SignArgs};
use super::closed_loop::check_loop;
use super::CliResult;
use super::{progress, Context};
use crate::products::closed_loop::{self, MapSetup};
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ConvergenceMapArgs {
    /// The design file (TOML).
    design: PathBuf,
    /// Initial amplitudes per mode, `A0:A1:N` (radians RMS).
    #[arg(long, value_parser = parse_range, allow_hyphen_values = true)]
    amplitudes: Range,
    /// Loop gains, `G0:G1:M`.
    #[arg(long, value_parser = parse_range, allow_hyphen_values = true)]
    gains: Range,
    /// Iterations per loop.
    #[arg(long, default_value_t = 20)]
    iterations: usize,
    #[command(flatten)]
    signs: SignArgs,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: ConvergenceMapArgs, ctx: &Context) -> CliResult {
    let amps = args.amplitudes.values();
    let gains = args.gains.values();
    for &a in &amps {
        for &g in &gains {
            check_loop(a, g, args.iterations)?;
        }
    }
    let sensor = build_sensor(&args.design, ctx.progress)?;
    let signs = args.signs.resolve(sensor.basis.len())?;
    let rm = sensor.calibrate();
    let pb = progress::bar(
        (amps.len() * gains.len()) as u64,
        "convergence map",
        ctx.progress,
    );
    let setup = MapSetup {
        amplitudes: amps,
        gains,
        iterations: args.iterations,
        signs,
        seed: args.signs.seed,
    };
    let (cells, dir) = closed_loop::map_product(&sensor, &rm, &setup, &args.out, &|| pb.inc(1))?;
    pb.finish_and_clear();
    println!(
        "{}: {} of {} loops converged; smallest amplitude failing at every gain: {} -> {}",
        sensor.design.name,
        cells.iter().filter(|c| c.converged).count(),
        cells.len(),
        crate::sim::convergence::failure_amplitude(&setup.amplitudes, &cells)
            .map_or("none".into(), |a| format!("{a:.2} rad")),
        dir.display()
    );
    Ok(())
}
