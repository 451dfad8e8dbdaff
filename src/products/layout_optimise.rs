//! `cmws design optimise`'s product: the layout found by [`crate::sensing::layout::optimise`]
//! written as an explicit-layout design beside a before/after table (`comparison.csv`,
//! `.json`, `.md`) and both PSFs with their copies and nearby terms.

use crate::design::optimise::Constraints;
use crate::design::Design;
use crate::io::atomic::{self, ProductKind, StagedDir};
use crate::io::IoError;
use crate::sensing::layout::{optimise, LayoutFigures, OptimiseError};
use crate::sensing::{Optics, Sensor};
use std::path::{Path, PathBuf};

/// The outcome: the optimised design and the figures before and after.
pub struct Outcome {
    pub design: Design,
    pub before: LayoutFigures,
    pub after: LayoutFigures,
    pub dir: PathBuf,
}

/// Optimises `design`'s layout under `c` from `restarts` seeds (`c.seed`, `c.seed + 1`, ...),
/// refines the best start for up to `refine_rounds` rounds on the built sensor
/// ([`crate::sensing::layout::optimise`]), and writes the result into `out`; `tick` is told
/// each step of the work.
pub fn run(
    design: &Design,
    c: &Constraints,
    restarts: usize,
    refine_rounds: usize,
    out: &Path,
    tick: &(dyn Fn(&str) + Sync),
) -> Result<Outcome, OptimiseError> {
    let stage = StagedDir::new(
        out,
        ProductKind::LayoutOptimisation,
        &[Path::new(&design.source)],
    )?;
    let o = optimise(design, c, restarts, refine_rounds, tick)?;
    write(
        &stage,
        &o.design,
        &o.before,
        &o.after,
        &o.original,
        &o.sensor,
    )?;
    let dir = stage.commit()?;
    Ok(Outcome {
        design: o.design,
        before: o.before,
        after: o.after,
        dir,
    })
}

fn write(
    stage: &StagedDir,
    best: &Design,
    before: &LayoutFigures,
    after: &LayoutFigures,
    original: &Sensor,
    sensor: &Sensor,
) -> Result<(), IoError> {
    atomic::write_file(
        &stage.path(&format!("{}.toml", best.name)),
        best.to_toml().as_bytes(),
    )?;
    let json = serde_json::to_string_pretty(&[before, after]).expect("figures serialise");
    atomic::write_file(&stage.path("comparison.json"), json.as_bytes())?;
    let mut csv = String::from("layout,max_radius_lod,min_separation_lod,worst_term_relative,worst_term_distance_lod,terms_above_2_percent,crosstalk,condition_number,zeroth_order_transmission,dark_hole_mean_contrast\n");
    for f in [before, after] {
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{}\n",
            f.layout,
            f.max_radius_lod,
            f.min_separation_lod,
            f.worst_term_relative,
            f.worst_term_distance_lod,
            f.terms_above_2_percent,
            f.crosstalk,
            f.condition_number,
            f.zeroth_order_transmission,
            f.dark_hole_mean_contrast
                .map_or(String::new(), |c| c.to_string())
        ));
    }
    atomic::write_file(
        &stage.path("comparison.md"),
        comparison_page(best, before, after).as_bytes(),
    )?;
    atomic::write_file(&stage.path("comparison.csv"), csv.as_bytes())?;
    for (s, file) in [(original, "psf_before.png"), (sensor, "psf_after.png")] {
        let grid = s.picture_grid();
        let psf = s.psf(None, &grid, Optics::Full);
        crate::products::pictures::psf_picture(
            s,
            &psf,
            &grid,
            &format!("{}: PSF (log10)", s.design.name),
            &stage.path(file),
        )?;
    }
    Ok(())
}

/// The before/after table and the two PSFs, as a Markdown page.
fn comparison_page(best: &Design, before: &LayoutFigures, after: &LayoutFigures) -> String {
    let dark = |f: &LayoutFigures| {
        f.dark_hole_mean_contrast
            .map_or("-".to_string(), |c| format!("{c:.2e}"))
    };
    let mut page = format!(
        "# {}\n\n{}\n\n| layout | max radius (lambda/D) | min separation (lambda/D) | worst term near a copy (of its peak, at lambda/D) | terms above 2 % within {} lambda/D | crosstalk max \\|G_ij/G_jj\\| | condition number | zeroth-order transmission | dark-hole mean contrast |\n|---|---|---|---|---|---|---|---|---|\n",
        best.name, best.description, after.clearance_lod
    );
    for f in [before, after] {
        let worst = f.worst_term_text();
        page.push_str(&format!(
            "| {} | {:.2} | {:.2} | {} | {} | {:.3} | {:.2} | {:.3} | {} |\n",
            f.layout,
            f.max_radius_lod,
            f.min_separation_lod,
            worst,
            f.terms_above_2_percent,
            f.crosstalk,
            f.condition_number,
            f.zeroth_order_transmission,
            dark(f)
        ));
    }
    page.push_str("\n| before | after |\n|---|---|\n| ![before](psf_before.png) | ![after](psf_after.png) |\n");
    page
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_six_mode_layout_keeps_its_terms_off_the_apertures_and_rebuilds_from_its_file() {
        let d = crate::test_support::design("hmws-zernike6.toml");
        let dir = tempfile::tempdir().unwrap();
        let c = Constraints {
            max_radius_lod: 12.0,
            term_clearance_lod: 3.5,
            ..Constraints::default()
        };
        let o = run(&d, &c, 2, 1, &dir.path().join("out"), &|_| {}).unwrap();
        // the circle of radius 12 has 21 terms above 2 % of a copy peak within 3.5 lambda/D
        // (the worst 9.7 %, 3.2 lambda/D from Z7-), crosstalk 0.147, condition 2.56
        assert!(o.before.terms_above_2_percent > 10, "{:?}", o.before);
        assert_eq!(o.after.terms_above_2_percent, 0, "{:?}", o.after);
        assert!(o.after.max_radius_lod <= 12.0 && o.after.min_separation_lod >= 5.0);
        assert!(o.after.crosstalk < o.before.crosstalk, "{:?}", o.after);
        // the response no worse conditioned, to the calibration's own precision
        assert!(o.after.condition_number <= o.before.condition_number * 1.01);
        let file = o.dir.join("hmws-zernike6-optimised.toml");
        let rebuilt = Design::from_file(&file).unwrap();
        assert_eq!(rebuilt.layout, o.design.layout);
    }
}
