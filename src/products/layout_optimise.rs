//! `cmws design optimise`: a design's copy layout re-placed by the optimiser
//! ([`crate::design::optimise`]) from several seeded starts, each candidate built and judged
//! on its propagated PSF and calibrated response, the best refined there
//! ([`super::layout_refine`]); written as an explicit-layout design beside a before/after
//! table (`comparison.csv`, `.json`, `.md`) and both PSFs with their copies and nearby terms.

use crate::design::optimise::{self, Constraints, Infeasible};
use crate::design::{hologram, layout, Design, Optics, Sensor};
use crate::io::atomic::{self, ProductKind, StagedDir};
use crate::io::IoError;
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// What a layout gives, measured on the built sensor.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LayoutFigures {
    pub layout: String,
    pub max_radius_lod: f64,
    pub min_separation_lod: f64,
    /// The strongest term within `clearance_lod` of a copy, relative to the copy peak of its
    /// own modes (`Sensor::nearby_terms`), its name and distance.
    pub worst_term_relative: f64,
    pub worst_term: String,
    pub worst_term_distance_lod: f64,
    /// Terms above 2 % of a copy peak within `clearance_lod` of a copy.
    pub terms_above_2_percent: usize,
    pub clearance_lod: f64,
    /// The largest `|G_ij / G_jj|`, `i != j`.
    pub crosstalk: f64,
    pub condition_number: f64,
    pub zeroth_order_transmission: f64,
    /// With an APP: the mean contrast over the dark hole, hologram included (of the zeroth
    /// order's peak).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dark_hole_mean_contrast: Option<f64>,
}

impl LayoutFigures {
    /// How a candidate ranks, better first: fewest terms above 2 % of a copy peak near a
    /// copy, then the least crosstalk, then the best conditioned.
    pub fn rank(&self, other: &Self) -> std::cmp::Ordering {
        self.terms_above_2_percent
            .cmp(&other.terms_above_2_percent)
            .then(self.crosstalk.total_cmp(&other.crosstalk))
            .then(self.condition_number.total_cmp(&other.condition_number))
    }
}

/// Why the optimisation did not run.
#[derive(Debug, thiserror::Error)]
pub enum OptimiseError {
    #[error(transparent)]
    Design(#[from] crate::design::ConfigError),
    #[error("{file}: {why}")]
    Infeasible { file: String, why: Infeasible },
    #[error(transparent)]
    Io(#[from] IoError),
}

/// The figures of `sensor`, terms counted within `clearance` lambda/D of a copy.
pub fn figures(sensor: &Sensor, label: &str, clearance: f64) -> LayoutFigures {
    let rm = sensor.calibrate();
    let near: Vec<_> = sensor
        .nearby_terms()
        .into_iter()
        .filter(|t| t.distance_lod <= clearance)
        .collect();
    let worst = near.first();
    let g = &rm.g;
    let mut crosstalk: f64 = 0.0;
    for (i, row) in g.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            if i != j {
                crosstalk = crosstalk.max((v / g[j][j]).abs());
            }
        }
    }
    LayoutFigures {
        layout: label.into(),
        max_radius_lod: sensor
            .carriers
            .iter()
            .map(|p| p.0.hypot(p.1))
            .fold(0.0, f64::max),
        min_separation_lod: layout::min_separation(&sensor.copies),
        worst_term_relative: worst.map_or(0.0, |t| t.relative_to_copy_peak),
        worst_term: worst.map_or_else(String::new, |t| {
            format!("{} near {}", t.term, t.nearest_copy)
        }),
        worst_term_distance_lod: worst.map_or(f64::NAN, |t| t.distance_lod),
        terms_above_2_percent: near
            .iter()
            .filter(|t| t.relative_to_copy_peak > 0.02)
            .count(),
        clearance_lod: clearance,
        crosstalk,
        condition_number: rm.condition_number,
        zeroth_order_transmission: hologram::zeroth_order_transmission(
            sensor.pupil_phase(),
            &sensor.aperture,
        ),
        dark_hole_mean_contrast: sensor
            .design
            .app
            .as_ref()
            .map(|spec| super::contrast::measure(sensor, spec, None).mean_cmws),
    }
}

/// The outcome: the optimised design and the figures before and after.
pub struct Outcome {
    pub design: Design,
    pub before: LayoutFigures,
    pub after: LayoutFigures,
    pub dir: PathBuf,
}

/// Optimises `design`'s layout under `c` from `restarts` seeds (`c.seed`, `c.seed + 1`, ...),
/// refines the best start for up to `refine_rounds` rounds on the built sensor, and writes
/// the result into `out`; `tick` is told each step of the work.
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
    let start = layout::carrier_positions(&design.layout, design.modes.len());
    tick("measuring the grating's terms");
    let strengths = optimise::kind_strengths(design, &start)?;
    log::info!(
        "term strengths (90th percentile, of a copy peak): {:?}",
        strengths.0
    );
    let runs: Vec<Result<optimise::Optimised, Infeasible>> = (0..restarts.max(1))
        .into_par_iter()
        .map(|r| {
            let cr = Constraints {
                seed: c.seed + r as u64,
                ..c.clone()
            };
            let o = optimise::optimise(&start, &strengths, &cr, design.grid_px, &|_| {});
            tick("annealed a start");
            o
        })
        .collect();
    let feasible: Vec<optimise::Optimised> = runs.iter().filter_map(|r| r.clone().ok()).collect();
    if feasible.is_empty() {
        let why = runs
            .into_iter()
            .filter_map(Result::err)
            .reduce(Infeasible::nearer)
            .expect("at least one start");
        return Err(OptimiseError::Infeasible {
            file: design.source.clone(),
            why,
        });
    }
    let name = format!("{}-optimised", design.name);
    let note = format!(
        "layout optimised by cmws design optimise (max_radius_lod {}, min_separation_lod {}, term_clearance_lod {}, seed {})",
        c.max_radius_lod, c.min_separation_lod, c.term_clearance_lod, c.seed
    );
    // each candidate judged on its own hologram's sensor (an APP's phase does not move the
    // grating's terms, and designing it for each candidate would cost minutes)
    let plain = super::layout_refine::plain(design);
    let judged: Vec<(Vec<(f64, f64)>, LayoutFigures)> = feasible
        .par_iter()
        .map(|o| {
            let f = super::layout_refine::judge(&plain, &o.carriers, c.term_clearance_lod)?;
            tick("judged a candidate");
            Ok((o.carriers.clone(), f))
        })
        .collect::<Result<_, crate::design::ConfigError>>()?;
    let (start, start_figures) = judged
        .into_iter()
        .min_by(|a, b| a.1.rank(&b.1))
        .expect("at least one candidate");
    let refined = super::layout_refine::refine(
        &plain,
        &strengths,
        c,
        (start, start_figures),
        refine_rounds,
        &|| tick("refined on the PSF"),
    )?;
    let best = design.with_carriers(&refined.0, &name, &note);
    let sensor = Sensor::build(&best)?;
    let after = figures(&sensor, "optimised", c.term_clearance_lod);
    let original = Sensor::build(design)?;
    let before = figures(&original, "before", c.term_clearance_lod);
    write(&stage, &best, &before, &after, &original, &sensor)?;
    let dir = stage.commit()?;
    Ok(Outcome {
        design: best,
        before,
        after,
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
        super::pictures::psf_picture(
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
        page.push_str(&format!(
            "| {} | {:.2} | {:.2} | {:.1} % at {:.2} ({}) | {} | {:.3} | {:.2} | {:.3} | {} |\n",
            f.layout,
            f.max_radius_lod,
            f.min_separation_lod,
            100.0 * f.worst_term_relative,
            f.worst_term_distance_lod,
            f.worst_term,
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
