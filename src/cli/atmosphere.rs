//! `cmws noll --max-j J --out noll.csv` and
//! `cmws atmosphere stats --d-over-r0 X --screens K --max-j J [--seed S] --out stats.csv`.

use super::CliResult;
use super::UsageError;
use crate::io::atomic::{check_file_out, OutFile};
use crate::io::table::{write_csv, Table};
use crate::optics::atmosphere::zernike_variances;
use crate::optics::noll::{Noll, NOLL_TABLE_CONSTANT, PSD_CONSTANT};
use crate::optics::zernike::noll_to_nm;
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct NollArgs {
    /// Highest Noll index.
    #[arg(long)]
    max_j: usize,
    /// Phase-PSD constant (0.02284 reproduces Noll's Table IV; the screens use 0.023).
    #[arg(long, default_value_t = NOLL_TABLE_CONSTANT)]
    psd_constant: f64,
    /// Output CSV: `j, n, m, variance, residual` in units of (D/r0)^(5/3) rad^2
    /// (`variance` is NaN for piston, whose Kolmogorov variance diverges).
    #[arg(long)]
    out: PathBuf,
}

/// An earlier `noll` table, by its header.
const NOLL_TABLE: OutFile = OutFile {
    what: "Noll table",
    earlier: Some(|head| head.starts_with(b"j,n,m,variance,residual")),
};

/// An earlier `atmosphere stats` table, by its header.
const STATS_TABLE: OutFile = OutFile {
    what: "atmosphere stats table",
    earlier: Some(|head| head.starts_with(b"j,measured_variance,noll_variance,ratio")),
};

pub fn noll(args: NollArgs) -> CliResult {
    if !(1..=5000).contains(&args.max_j) {
        return Err(UsageError(format!(
            "--max-j {}: must be between 1 and 5000",
            args.max_j
        ))
        .into());
    }
    if !(args.psd_constant.is_finite() && args.psd_constant > 0.0) {
        return Err(UsageError(format!(
            "--psd-constant {}: must be positive",
            args.psd_constant
        ))
        .into());
    }
    check_file_out(&args.out, "--out", NOLL_TABLE)?;
    let theory = Noll::new(args.psd_constant);
    let js: Vec<usize> = (1..=args.max_j).collect();
    let mut df = Table::new()
        .i64("j", js.iter().map(|&j| j as i64).collect())
        .i64("n", js.iter().map(|&j| noll_to_nm(j).0 as i64).collect())
        .i64("m", js.iter().map(|&j| noll_to_nm(j).1).collect())
        .f64(
            "variance",
            js.iter()
                .map(|&j| if j == 1 { f64::NAN } else { theory.variance(j) })
                .collect(),
        )
        .f64("residual", theory.residuals(args.max_j))
        .frame();
    write_csv(&mut df, &args.out)?;
    println!(
        "Noll variances and residuals to j = {} -> {}",
        args.max_j,
        args.out.display()
    );
    Ok(())
}

#[derive(Debug, Args)]
pub struct AtmosphereArgs {
    #[command(subcommand)]
    command: AtmosphereCommand,
}

#[derive(Debug, Subcommand)]
enum AtmosphereCommand {
    /// Zernike variances of independent Kolmogorov screens against Noll.
    Stats {
        /// Telescope diameter over Fried's parameter, D/r0, of the screens.
        #[arg(long)]
        d_over_r0: f64,
        /// Independent screens, each 4 D across and read as 16 disjoint pupils.
        #[arg(long)]
        screens: usize,
        /// Highest Noll index measured (2-231).
        #[arg(long)]
        max_j: usize,
        /// Seed of the screens' random draws (the same seed gives the same table).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Pupil pixels across D.
        #[arg(long, default_value_t = 64)]
        grid_px: usize,
        /// Output CSV: `j, measured_variance, noll_variance, ratio` (rad^2).
        #[arg(long)]
        out: PathBuf,
    },
}

pub fn atmosphere(args: AtmosphereArgs) -> CliResult {
    let AtmosphereCommand::Stats {
        d_over_r0,
        screens,
        max_j,
        seed,
        grid_px,
        out,
    } = args.command;
    if !(d_over_r0.is_finite() && d_over_r0 > 0.0) {
        return Err(UsageError(format!("--d-over-r0 {d_over_r0}: must be positive")).into());
    }
    if !(2..=231).contains(&max_j) || screens == 0 || !(16..=1024).contains(&grid_px) {
        return Err(UsageError(format!("--max-j {max_j} (2-231), --screens {screens} (>= 1), --grid-px {grid_px} (16-1024): out of range")).into());
    }
    check_file_out(&out, "--out", STATS_TABLE)?;
    let measured = zernike_variances(d_over_r0, screens, max_j, seed, grid_px);
    let theory = Noll::new(PSD_CONSTANT);
    let scale = d_over_r0.powf(5.0 / 3.0);
    let js: Vec<usize> = (2..=max_j).collect();
    let noll: Vec<f64> = js.iter().map(|&j| theory.variance(j) * scale).collect();
    let ratio: Vec<f64> = measured.iter().zip(&noll).map(|(m, n)| m / n).collect();
    let mut df = Table::new()
        .i64("j", js.iter().map(|&j| j as i64).collect())
        .f64("measured_variance", measured)
        .f64("noll_variance", noll)
        .f64("ratio", ratio.clone())
        .frame();
    write_csv(&mut df, &out)?;
    let worst = ratio.iter().map(|r| (r - 1.0).abs()).fold(0.0, f64::max);
    println!("{screens} screens at D/r0 = {d_over_r0}: worst |ratio - 1| = {worst:.3} over Noll 2-{max_j} -> {}", out.display());
    Ok(())
}
