//! `cmws design build DESIGN.toml --out DIR`.

use super::{progress, Context};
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

pub fn run(args: DesignArgs, ctx: &Context) -> anyhow::Result<()> {
    match args.command {
        DesignCommand::Build { design, out } => {
            let d = Design::from_file(&design)?;
            let total =
                d.app
                    .as_ref()
                    .map_or(0, |a| a.iterations + a.compensate_iterations) as u64;
            let pb = progress::bar(total, "APP design", ctx.progress && total > 0);
            let (summary, dir) = design_build::build(&d, &out, &mut |it| {
                pb.set_position(it.iteration as u64 + 1);
                let stage = if it.through_hologram {
                    "through hologram "
                } else {
                    ""
                };
                pb.set_message(format!("APP {stage}{:.1e}", it.mean_contrast));
                log::debug!(
                    "APP iteration {}: mean contrast {:.3e}",
                    it.iteration,
                    it.mean_contrast
                );
            })?;
            pb.finish_and_clear();
            if let (Some(a), Some(c)) = (
                summary.dark_hole_mean_contrast_app,
                summary.dark_hole_mean_contrast_cmws,
            ) {
                println!(
                    "{}: mean dark-hole contrast {a:.2e} (APP alone), {c:.2e} (with hologram)",
                    summary.design
                );
            }
            if let Some(k) = summary.dark_hole_mean_contrast_cmws_compensated {
                println!(
                    "{}: mean dark-hole contrast {k:.2e} with the APP re-optimised through the hologram",
                    summary.design
                );
            }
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
