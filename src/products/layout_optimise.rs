//! `cmws design optimise`'s product: the layout found by [`crate::sensing::layout::optimise`]
//! written as an explicit-layout design beside a before/after table (`comparison.csv`,
//! `.json`, `.md`) and both PSFs with their copies and nearby terms.

use crate::design::optimise::{Constraints, Wings};
use crate::design::Design;
use crate::io::atomic::{self, ProductKind, StagedDir};
use crate::io::IoError;
use crate::sensing::layout::LayoutFigures;
use crate::sensing::{Optics, Sensor};
use crate::sim::layout::{optimise, Judged, LoopFigures, OptimiseError, Search};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The outcome: the optimised design, the figures before and after, and whether the result
/// is worse than its start in the loop (then every summary says so).
pub struct Outcome {
    pub design: Design,
    pub before: Judged,
    pub after: Judged,
    pub worse_in_the_loop: bool,
    pub verdict: String,
    pub dir: PathBuf,
}

/// Optimises `design`'s layout under `c` as `search` says ([`crate::sim::layout::optimise`])
/// and writes the result into `out`; `tick` is told each step of the work.
pub fn run(
    design: &Design,
    c: &Constraints,
    search: &Search,
    out: &Path,
    tick: &(dyn Fn(&str) + Sync),
) -> Result<Outcome, OptimiseError> {
    let stage = StagedDir::new(
        out,
        ProductKind::LayoutOptimisation,
        &[Path::new(&design.source)],
    )?;
    let o = optimise(design, c, search, tick)?;
    let verdict = verdict(&o.before.loop_figures, &o.after.loop_figures);
    write(&stage, &o.design, &o.before, &o.after, &o.wings, &verdict)?;
    for (s, file) in [
        (&o.original, "psf_before.png"),
        (&o.sensor, "psf_after.png"),
    ] {
        psf(&stage, s, file)?;
    }
    let dir = stage.commit()?;
    Ok(Outcome {
        worse_in_the_loop: o.worse_in_the_loop(),
        design: o.design,
        before: o.before,
        after: o.after,
        verdict,
        dir,
    })
}

/// What the loop says of the result against its start, in a sentence; a result worse in
/// either map or in dynamic range is called worse, plainly.
pub fn verdict(before: &LoopFigures, after: &LoopFigures) -> String {
    let figures = |l: &LoopFigures| {
        format!(
            "{} + {} of {} + {} loops converged (signs +, signs of seed {}), failing at every gain from {} / {}",
            l.converged_all_positive,
            l.converged_seeded,
            l.loops,
            l.loops,
            l.sign_seed,
            LoopFigures::failing_text(l.failing_all_positive_rad),
            LoopFigures::failing_text(l.failing_seeded_rad)
        )
    };
    let word = if after.worse_anywhere_than(before) {
        "WORSE in the loop than the starting layout; keep the start unless its terms matter more"
    } else if after.rank(before).is_lt() {
        "better in the loop than the starting layout"
    } else {
        "no better in the loop than the starting layout"
    };
    format!(
        "The optimised layout is {word}: {} against {}.",
        figures(after),
        figures(before)
    )
}

/// `comparison.json`: both layouts' figures, the halos the screen used, the verdict.
#[derive(Serialize)]
struct Comparison<'a> {
    before: &'a Judged,
    after: &'a Judged,
    halos: HalosJson,
    verdict: &'a str,
}

/// The screen's halos as written: each a power law of distance, relative to a copy peak.
#[derive(Serialize)]
struct HalosJson {
    amplitude_rad: f64,
    weight: f64,
    copy_level: f64,
    copy_slope: f64,
    zeroth_level: f64,
    zeroth_slope: f64,
    reference_lod: f64,
}

fn write(
    stage: &StagedDir,
    best: &Design,
    before: &Judged,
    after: &Judged,
    wings: &Wings,
    verdict: &str,
) -> Result<(), IoError> {
    atomic::write_file(
        &stage.path(&format!("{}.toml", best.name)),
        best.to_toml().as_bytes(),
    )?;
    let json = serde_json::to_string_pretty(&Comparison {
        before,
        after,
        halos: HalosJson {
            amplitude_rad: wings.amplitude_rad,
            weight: wings.weight,
            copy_level: wings.copy.level,
            copy_slope: wings.copy.slope,
            zeroth_level: wings.zeroth.level,
            zeroth_slope: wings.zeroth.slope,
            reference_lod: wings.copy.reference_lod,
        },
        verdict,
    })
    .expect("figures serialise");
    atomic::write_file(&stage.path("comparison.json"), json.as_bytes())?;
    let mut csv = String::from("layout,max_radius_lod,min_separation_lod,worst_term_relative,worst_term_distance_lod,terms_above_2_percent,crosstalk,condition_number,zeroth_order_transmission,dark_hole_mean_contrast,loops,converged_all_positive,converged_seeded,failing_all_positive_rad,failing_seeded_rad,reconstruction_crosstalk\n");
    let opt = |v: Option<f64>| v.map_or(String::new(), |c| c.to_string());
    for j in [before, after] {
        let (f, l) = (&j.figures, &j.loop_figures);
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            f.layout,
            f.max_radius_lod,
            f.min_separation_lod,
            f.worst_term_relative,
            f.worst_term_distance_lod,
            f.terms_above_2_percent,
            f.crosstalk,
            f.condition_number,
            f.zeroth_order_transmission,
            opt(f.dark_hole_mean_contrast),
            l.loops,
            l.converged_all_positive,
            l.converged_seeded,
            opt(l.failing_all_positive_rad),
            opt(l.failing_seeded_rad),
            l.reconstruction_crosstalk
        ));
    }
    atomic::write_file(
        &stage.path("comparison.md"),
        comparison_page(best, before, after, verdict).as_bytes(),
    )?;
    atomic::write_file(&stage.path("comparison.csv"), csv.as_bytes())
}

fn psf(stage: &StagedDir, s: &Sensor, file: &str) -> Result<(), IoError> {
    let grid = s.picture_grid();
    let psf = s.psf(None, &grid, Optics::Full);
    crate::products::pictures::psf_picture(
        s,
        &psf,
        &grid,
        &format!("{}: PSF (log10)", s.design.name),
        &stage.path(file),
    )
}

/// The verdict, the loop's table, the sensor's table and the two PSFs, as a Markdown page.
fn comparison_page(best: &Design, before: &Judged, after: &Judged, verdict: &str) -> String {
    let dark = |f: &LayoutFigures| {
        f.dark_hole_mean_contrast
            .map_or("-".to_string(), |c| format!("{c:.2e}"))
    };
    let l = &before.loop_figures;
    let mut page = format!(
        "# {}\n\n{}\n\n{verdict}\n\n## In the loop\n\nClosed loops (paper Sec. 3) of {} iterations over an amplitude x gain map of {} loops, every sign positive and with the signs of seed {}; the calibrated reconstruction's crosstalk with each mode alone at up to 0.5 rad.\n\n| layout | converged (signs +) | failing at every gain from (signs +) | converged (seed {}) | failing at every gain from (seed {}) | reconstruction crosstalk |\n|---|---|---|---|---|---|\n",
        best.name, best.description, l.iterations, l.loops, l.sign_seed, l.sign_seed, l.sign_seed
    );
    for j in [before, after] {
        let l = &j.loop_figures;
        page.push_str(&format!(
            "| {} | {} / {} | {} | {} / {} | {} | {:.3} |\n",
            j.figures.layout,
            l.converged_all_positive,
            l.loops,
            LoopFigures::failing_text(l.failing_all_positive_rad),
            l.converged_seeded,
            l.loops,
            LoopFigures::failing_text(l.failing_seeded_rad),
            l.reconstruction_crosstalk
        ));
    }
    page.push_str(&format!(
        "\n## On the sensor\n\n| layout | max radius (lambda/D) | min separation (lambda/D) | worst term near a copy (of its peak, at lambda/D) | terms above 2 % within {} lambda/D | crosstalk max \\|G_ij/G_jj\\| | condition number | zeroth-order transmission | dark-hole mean contrast |\n|---|---|---|---|---|---|---|---|---|\n",
        after.figures.clearance_lod
    ));
    for f in [&before.figures, &after.figures] {
        page.push_str(&format!(
            "| {} | {:.2} | {:.2} | {} | {} | {:.3} | {:.2} | {:.3} | {} |\n",
            f.layout,
            f.max_radius_lod,
            f.min_separation_lod,
            f.worst_term_text(),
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
    fn a_six_mode_layout_is_judged_in_the_loop_written_with_its_verdict_and_rebuilds_from_its_file()
    {
        let d = crate::test_support::design("hmws-zernike6.toml");
        let dir = tempfile::tempdir().unwrap();
        let c = Constraints {
            max_radius_lod: 12.0,
            term_clearance_lod: 3.5,
            ..Constraints::default()
        };
        let search = Search {
            restarts: 2,
            ..Search::default()
        };
        let o = run(&d, &c, &search, &dir.path().join("out"), &|_| {}).unwrap();
        // the circle of radius 12: 21 terms above 2 % of a copy peak within 3.5 lambda/D,
        // 93 + 114 of 150 + 150 loops converged (reports/VALIDATION.md)
        assert!(
            o.before.figures.terms_above_2_percent > 10,
            "{:?}",
            o.before
        );
        assert_eq!(o.before.loop_figures.converged(), 93 + 114);
        let f = &o.after.figures;
        assert!(
            f.max_radius_lod <= 12.0 && f.min_separation_lod >= 5.0,
            "{f:?}"
        );
        // the verdict is the loop's, and the page and the table carry it
        assert_eq!(
            o.worse_in_the_loop,
            o.after
                .loop_figures
                .worse_anywhere_than(&o.before.loop_figures)
        );
        assert_eq!(o.worse_in_the_loop, o.verdict.contains("WORSE"));
        let page = std::fs::read_to_string(o.dir.join("comparison.md")).unwrap();
        assert!(
            page.contains(&o.verdict) && page.contains("## In the loop"),
            "{page}"
        );
        let csv = std::fs::read_to_string(o.dir.join("comparison.csv")).unwrap();
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let before: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
        let k = header
            .iter()
            .position(|h| *h == "converged_all_positive")
            .unwrap();
        assert_eq!(before[k], "93");
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(o.dir.join("comparison.json")).unwrap()).unwrap();
        assert_eq!(json["before"]["loop"]["converged_seeded"], 114);
        assert!(json["halos"]["zeroth_level"].as_f64().unwrap() > 0.0);
        let file = o.dir.join("hmws-zernike6-optimised.toml");
        let rebuilt = Design::from_file(&file).unwrap();
        assert_eq!(rebuilt.layout, o.design.layout);
    }

    #[test]
    fn a_layout_worse_than_its_start_in_either_map_or_in_range_is_called_worse() {
        let start = LoopFigures {
            loops: 150,
            iterations: 20,
            converged_all_positive: 93,
            converged_seeded: 114,
            sign_seed: 1,
            failing_all_positive_rad: Some(1.4),
            failing_seeded_rad: None,
            reconstruction_crosstalk: 0.052,
        };
        let with = |f: &dyn Fn(&mut LoopFigures)| {
            let mut l = start.clone();
            f(&mut l);
            verdict(&start, &l)
        };
        // the screen-only layout of VALIDATION: fewer loops in both maps
        let fewer = with(&|l| {
            l.converged_all_positive = 76;
            l.converged_seeded = 110;
            l.failing_all_positive_rad = Some(1.1);
        });
        assert!(
            fewer.contains("WORSE") && fewer.contains("76 + 110"),
            "{fewer}"
        );
        // more loops in total but fewer in one map, or a narrower range, is still worse
        assert!(with(&|l| {
            l.converged_all_positive = 110;
            l.converged_seeded = 113;
        })
        .contains("WORSE"));
        assert!(with(&|l| l.failing_seeded_rad = Some(1.5)).contains("WORSE"));
        assert!(with(&|l| l.converged_seeded = 118).contains("is better"));
        assert!(with(&|_| {}).contains("no better"));
    }
}
