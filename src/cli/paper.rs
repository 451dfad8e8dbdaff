//! `cmws paper [--designs DIR] --out DIR`: the paper's simulated figures and their index.

use super::CliResult;
use super::Context;
use crate::products::paper;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct PaperArgs {
    /// Folder holding the shipped designs.
    #[arg(long, default_value = "data/designs")]
    designs: PathBuf,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: PaperArgs, ctx: &Context) -> CliResult {
    let progress = ctx.progress;
    let (_, dir) = paper::run(&args.designs, &args.out, &|step| {
        if progress {
            eprintln!("{step}");
        }
    })?;
    println!(
        "paper figures and index -> {}",
        dir.join("index.md").display()
    );
    Ok(())
}
