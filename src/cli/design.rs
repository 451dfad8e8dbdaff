//! `cmws design build DESIGN.toml --out DIR`.

use super::Context;
use crate::design::Design;
use crate::products::design_build;
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct DesignArgs {
    #[command(subcommand)]
    command: DesignCommand,
}

#[derive(Debug, Subcommand)]
enum DesignCommand {
    /// Build a design: pupil, modes, copies, response matrix, PSF, pictures, summary.json.
    Build {
        /// The design file (TOML).
        design: PathBuf,
        /// Output directory (replaced only once the build has succeeded).
        #[arg(long)]
        out: PathBuf,
    },
}

pub fn run(args: DesignArgs, _ctx: &Context) -> anyhow::Result<()> {
    match args.command {
        DesignCommand::Build { design, out } => {
            let d = Design::from_file(&design)?;
            let (summary, dir) = design_build::build(&d, &out)?;
            println!(
                "{}: zeroth-order transmission {:.3}, min copy separation {:.2} lambda/D, response condition number {:.2} -> {}",
                summary.design,
                summary.zeroth_order_transmission,
                summary.min_copy_separation_lod,
                summary.response_condition_number,
                dir.display()
            );
            Ok(())
        }
    }
}
