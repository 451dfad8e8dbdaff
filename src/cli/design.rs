//! `cmws design build DESIGN.toml --out DIR` and `cmws design optimise DESIGN.toml --out DIR`.

use super::CliResult;
use super::{progress, Context, UsageError};
use crate::design::config::{
    OptimiseKeys, DEFAULT_DARK_HOLE_TERM_LIMIT, DEFAULT_TERM_CLEARANCE_LOD,
};
use crate::design::optimise::{Constraints, DarkHole};
use crate::design::Design;
use crate::products::{design_build, layout_optimise};
use crate::sim::layout::Search;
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
    /// Re-place a design's copies so the grating's own terms stay off the apertures: writes
    /// the optimised design (explicit positions), a before/after table and both PSFs.
    Optimise {
        /// The design file (TOML).
        design: PathBuf,
        /// Output directory (replaced only once the optimisation has succeeded).
        #[arg(long)]
        out: PathBuf,
        /// Copies within this radius of the zeroth order (lambda0/D; default: the design's
        /// `max_radius_lod` for `layout = "optimised"`, else 20).
        #[arg(long)]
        max_radius_lod: Option<f64>,
        /// Least copy-copy and copy-zeroth-order distance (lambda0/D; default: the design's
        /// `min_separation_lod`).
        #[arg(long)]
        min_separation_lod: Option<f64>,
        /// Terms closer than this to a copy count against a layout (lambda0/D; default: the
        /// design's `term_clearance_lod` for `layout = "optimised"`, else 2.2).
        #[arg(long)]
        term_clearance_lod: Option<f64>,
        /// Seeded starts (seed, seed + 1, ...); the best on the physical PSF is kept.
        #[arg(long, default_value_t = 4)]
        restarts: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Annealing moves per mode.
        #[arg(long, default_value_t = 6000)]
        moves_per_mode: usize,
        /// Weight of the halos of aberrated copies and of the aberrated zeroth order in the
        /// annealing cost, as measured on the design's own PSFs at its mean bias (1: as
        /// measured; 0: no halo penalty, only the least separation).
        #[arg(long, default_value_t = 1.0)]
        wing_weight: f64,
        /// Rounds of refinement of the best start on the built sensor and its loops (0: none;
        /// each round builds and judges up to 16 trials per mode, each with two convergence
        /// maps: tens of seconds for 6 modes, minutes for 14).
        #[arg(long, default_value_t = 0)]
        refine_rounds: usize,
    },
}

pub fn run(args: DesignArgs, ctx: &Context) -> CliResult {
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
        DesignCommand::Optimise {
            design,
            out,
            max_radius_lod,
            min_separation_lod,
            term_clearance_lod,
            restarts,
            seed,
            moves_per_mode,
            wing_weight,
            refine_rounds,
        } => {
            let d = Design::to_optimise(&design)?;
            let keys = d.optimise.unwrap_or(OptimiseKeys {
                max_radius_lod: Constraints::default().max_radius_lod,
                term_clearance_lod: DEFAULT_TERM_CLEARANCE_LOD,
                field_of_view_lod: None,
                dark_hole_term_limit: d.app.as_ref().map(|_| DEFAULT_DARK_HOLE_TERM_LIMIT),
            });
            let dark_hole = d.app.clone().map(|spec| DarkHole {
                spec,
                term_limit: keys
                    .dark_hole_term_limit
                    .unwrap_or(DEFAULT_DARK_HOLE_TERM_LIMIT),
            });
            let c = Constraints {
                max_radius_lod: positive(
                    "--max-radius-lod",
                    max_radius_lod.unwrap_or(keys.max_radius_lod),
                )?,
                min_separation_lod: positive(
                    "--min-separation-lod",
                    min_separation_lod.unwrap_or(d.min_separation_lod),
                )?,
                term_clearance_lod: positive(
                    "--term-clearance-lod",
                    term_clearance_lod.unwrap_or(keys.term_clearance_lod),
                )?,
                moves_per_mode,
                seed,
                field_of_view_lod: keys.field_of_view_lod,
                aperture_radius_lod: d.aperture_radius_lod,
                dark_hole,
                ..Constraints::default()
            };
            if restarts == 0 {
                return Err(UsageError("--restarts 0: at least one start".into()).into());
            }
            if !(wing_weight.is_finite() && wing_weight >= 0.0) {
                return Err(UsageError(format!(
                    "--wing-weight {wing_weight}: must be a number of 0 or more"
                ))
                .into());
            }
            let search = Search {
                restarts,
                refine_rounds,
                wing_weight,
                ..Search::default()
            };
            // the terms, each start's annealing, each candidate's judgement, the refinement
            let pb = progress::bar(
                1 + 2 * restarts as u64 + refine_rounds as u64,
                "layout",
                ctx.progress,
            );
            let o = layout_optimise::run(&d, &c, &search, &out, &|what| {
                pb.set_message(what.to_string());
                pb.inc(1);
            })?;
            pb.finish_and_clear();
            for j in [&o.before, &o.after] {
                let f = &j.figures;
                println!(
                    "{:>9}: R {:.1} lambda/D, copies {:.2} apart, worst term {} ({} above 2 % within {}), crosstalk {:.3}, condition {:.2}, zeroth order {:.3}",
                    f.layout,
                    f.max_radius_lod,
                    f.min_separation_lod,
                    f.worst_term_text(),
                    f.terms_above_2_percent,
                    f.clearance_lod,
                    f.crosstalk,
                    f.condition_number,
                    f.zeroth_order_transmission
                );
                if let Some(k) = f.dark_hole_mean_contrast {
                    println!("{:>9}  mean dark-hole contrast {k:.2e}", "");
                }
            }
            if o.worse_in_the_loop {
                log::warn!("{}", o.verdict);
            } else {
                println!("{}", o.verdict);
            }
            println!("{} -> {}", o.design.name, o.dir.display());
            Ok(())
        }
    }
}

fn positive(flag: &str, v: f64) -> Result<f64, UsageError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(UsageError(format!("{flag} {v}: must be a positive number")))
    }
}
