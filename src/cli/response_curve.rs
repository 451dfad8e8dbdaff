//! `cmws response-curve DESIGN.toml --mode J --amplitudes A0:A1:N --out curve.csv [--plot curve.png]`.

use super::{progress, Context, UsageError};
use crate::design::{Design, Sensor};
use crate::products::response_curve;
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
    #[arg(long, value_parser = parse_range)]
    amplitudes: Range,
    /// Output CSV: `amplitude`, then `a_<j>` for every sensed mode.
    #[arg(long)]
    out: PathBuf,
    /// Optional picture (PNG, or SVG by extension).
    #[arg(long)]
    plot: Option<PathBuf>,
}

/// `A0:A1:N`.
#[derive(Debug, Clone)]
pub struct Range {
    pub start: f64,
    pub end: f64,
    pub count: usize,
}

impl Range {
    pub fn values(&self) -> Vec<f64> {
        (0..self.count)
            .map(|i| self.start + (self.end - self.start) * i as f64 / (self.count - 1) as f64)
            .collect()
    }
}

/// Parses `A0:A1:N`.
pub fn parse_range(s: &str) -> Result<Range, String> {
    let parts: Vec<&str> = s.split(':').collect();
    let [a, b, n] = parts.as_slice() else {
        return Err(format!("`{s}` is not A0:A1:N"));
    };
    let num = |t: &str| t.trim().parse::<f64>().ok().filter(|v| v.is_finite());
    let (Some(start), Some(end)) = (num(a), num(b)) else {
        return Err(format!("`{s}`: A0 and A1 must be finite numbers"));
    };
    let count = n
        .trim()
        .parse::<usize>()
        .map_err(|_| format!("`{s}`: N must be a whole number"))?;
    if count < 2 || start == end {
        return Err(format!("`{s}`: needs N >= 2 and A0 != A1"));
    }
    Ok(Range { start, end, count })
}

pub fn run(args: ResponseCurveArgs, ctx: &Context) -> anyhow::Result<()> {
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
    let curve = response_curve::compute(&sensor, &rm, mode, &amps, &|| pb.inc(1));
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_parse_and_reject_nonsense() {
        assert_eq!(
            parse_range("-1:1:5").unwrap().values(),
            vec![-1.0, -0.5, 0.0, 0.5, 1.0]
        );
        for bad in ["1:2", "a:1:3", "0:1:1", "0:0:4", "0:1:x", "0:inf:3"] {
            assert!(parse_range(bad).is_err(), "{bad}");
        }
    }
}
