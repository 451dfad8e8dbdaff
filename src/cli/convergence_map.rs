//! `cmws convergence-map DESIGN.toml --amplitudes A0:A1:N --gains G0:G1:M [--iterations 20] --out DIR`.

use super::args::{build_sensor, parse_range, parse_signs, resolve_signs, Range};
use super::closed_loop::check_loop;
use super::{progress, Context};
use crate::io::atomic::{self, StagedDir};
use crate::products::closed_loop;
use crate::sim::convergence;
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
    /// Draw the per-mode signs from this seed (default: all positive).
    #[arg(long, conflicts_with = "signs")]
    seed: Option<u64>,
    /// Explicit per-mode signs, e.g. `+,-,+,+,-,-`.
    #[arg(long, value_parser = parse_signs, allow_hyphen_values = true)]
    signs: Option<Vec<f64>>,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: ConvergenceMapArgs, ctx: &Context) -> anyhow::Result<()> {
    let amps = args.amplitudes.values();
    let gains = args.gains.values();
    for &a in &amps {
        for &g in &gains {
            check_loop(a, g, args.iterations)?;
        }
    }
    let sensor = build_sensor(&args.design, ctx.progress)?;
    let signs = resolve_signs(args.signs, args.seed, sensor.basis.len())?;
    let rm = sensor.calibrate();
    let pb = progress::bar(
        (amps.len() * gains.len()) as u64,
        "convergence map",
        ctx.progress,
    );
    let cells = convergence::map(
        &sensor,
        &rm,
        &amps,
        &gains,
        &signs,
        args.iterations,
        &|| pb.inc(1),
    );
    pb.finish_and_clear();
    let stage = StagedDir::new(&args.out)?;
    closed_loop::write_map_table(&cells, &stage)?;
    closed_loop::write_map_pictures(
        &sensor.design.name,
        &amps,
        &gains,
        &cells,
        args.iterations,
        &stage,
    )?;
    let failure = amps.iter().find(|&&a| {
        cells
            .iter()
            .filter(|c| c.amplitude == a)
            .all(|c| !c.converged)
    });
    let summary = serde_json::json!({
        "cmws_version": crate::VERSION,
        "design": sensor.design.name,
        "iterations": args.iterations,
        "signs": signs,
        "seed": args.seed,
        "cells": cells.len(),
        "converged_cells": cells.iter().filter(|c| c.converged).count(),
        "smallest_amplitude_failing_at_every_gain": failure,
    });
    atomic::write_file(
        &stage.path("map.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    let dir = stage.commit()?;
    println!(
        "{}: {} of {} loops converged; smallest amplitude failing at every gain: {} -> {}",
        sensor.design.name,
        cells.iter().filter(|c| c.converged).count(),
        cells.len(),
        failure.map_or("none".into(), |a| format!("{a:.2} rad")),
        dir.display()
    );
    Ok(())
}
