//! `cmws response-curve DESIGN.toml --mode J --amplitudes A0:A1:N --out curve.csv [--plot curve.png]`.

use super::args::{parse_range, Range};
use super::CliResult;
use super::{progress, Context, UsageError};
use crate::design::Design;
use crate::io::atomic::{check_file_out, OutFile, PICTURE};
use crate::products::response_curve;
use crate::sensing::Sensor;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ResponseCurveArgs {
    /// The design file (TOML).
    design: PathBuf,
    /// The aberrated mode: Noll j for Zernike designs, or a Fourier label such as f1s.
    #[arg(long)]
    mode: String,
    /// Amplitude range in radians RMS, `A0:A1:N` (N >= 2 evenly spaced values).
    #[arg(long, value_parser = parse_range, allow_hyphen_values = true)]
    amplitudes: Range,
    /// Output CSV: `amplitude`, then `a_<j>` for every sensed mode.
    #[arg(long)]
    out: PathBuf,
    /// Optional picture (PNG, or SVG by extension).
    #[arg(long)]
    plot: Option<PathBuf>,
}

/// An earlier response-curve table, by its header.
const CURVE_TABLE: OutFile = OutFile {
    what: "response-curve table",
    earlier: Some(|head| head.starts_with(b"amplitude,a_")),
};

pub fn run(args: ResponseCurveArgs, ctx: &Context) -> CliResult {
    // a file that is not an earlier curve (the design itself, notes) is never replaced
    check_file_out(&args.out, "--out", CURVE_TABLE)?;
    if let Some(plot) = &args.plot {
        if plot == &args.out {
            return Err(UsageError(format!("--plot {}: is also --out", plot.display())).into());
        }
        check_file_out(plot, "--plot", PICTURE)?;
        let ext = plot.extension().and_then(|e| e.to_str()).unwrap_or("");
        if !matches!(ext, "png" | "svg") {
            return Err(UsageError(format!(
                "--plot {}: a picture is written as PNG (.png) or SVG (.svg), not `.{ext}`",
                plot.display()
            ))
            .into());
        }
    }
    let design = Design::from_file(&args.design)?;
    let mode = design
        .modes
        .iter()
        .position(|m| m.label() == args.mode || m.to_string() == args.mode)
        .ok_or_else(|| {
            let known: Vec<String> = design.modes.iter().map(|m| m.label()).collect();
            UsageError(format!(
                "--mode {}: not a sensed mode of {} (sensed: {})",
                args.mode,
                design.name,
                known.join(", ")
            ))
        })?;
    let sensor = Sensor::build(&design)?;
    let rm = sensor.calibrate();
    let amps = args.amplitudes.values();
    let pb = progress::bar(amps.len() as u64, "response curve", ctx.progress);
    let curve = crate::sensing::response_curve::compute(&sensor, &rm, mode, &amps, &|| pb.inc(1));
    pb.finish_and_clear();
    response_curve::write_table(&sensor, &curve, &args.out)?;
    if let Some(plot) = &args.plot {
        response_curve::write_plot(&sensor, &curve, plot)?;
    }
    println!(
        "{} amplitudes of {} -> {}",
        amps.len(),
        design.modes[mode],
        args.out.display()
    );
    Ok(())
}
