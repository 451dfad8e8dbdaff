//! Layouts judged by the sensor they make: a candidate layout built into a sensor and measured
//! on its propagated PSF and calibrated response ([`LayoutFigures`]), and the search of
//! `cmws design optimise` that anneals seeded starts ([`crate::design::optimise`]), judges
//! them in parallel and refines the best on the physics ([`refine`]).
//! `products::layout_optimise` writes the result.

pub mod refine;

use crate::design::optimise::{self, Constraints, Infeasible};
use crate::design::{hologram, layout, Design};
use crate::io::IoError;
use crate::sensing::Sensor;
use rayon::prelude::*;
use serde::Serialize;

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
    /// The strongest term near a copy, as a person reads it: its strength, distance and name,
    /// or that there is none within the clearance.
    pub fn worst_term_text(&self) -> String {
        if self.worst_term.is_empty() {
            return format!("none within {} lambda/D", self.clearance_lod);
        }
        format!(
            "{:.1} % of a copy peak at {:.2} lambda/D ({})",
            100.0 * self.worst_term_relative,
            self.worst_term_distance_lod,
            self.worst_term
        )
    }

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

impl OptimiseError {
    /// Bad input (exit code 2): a design or constraint that cannot be met, or an `--out`
    /// refused; a failure while writing is not.
    pub fn is_bad_input(&self) -> bool {
        match self {
            Self::Io(e) => e.is_bad_input(),
            Self::Design(_) | Self::Infeasible { .. } => true,
        }
    }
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
            .map(|spec| crate::sensing::dark_hole::measure(sensor, spec, None).mean_cmws),
    }
}

/// The search's result: the optimised design, its figures and the starting one's, and both
/// sensors (for their pictures).
pub struct Optimised {
    pub design: Design,
    pub before: LayoutFigures,
    pub after: LayoutFigures,
    pub original: Sensor,
    pub sensor: Sensor,
}

/// Optimises `design`'s layout under `c` from `restarts` seeds (`c.seed`, `c.seed + 1`, ...)
/// and refines the best start for up to `refine_rounds` rounds on the built sensor; `tick`
/// is told each step of the work.
pub fn optimise(
    design: &Design,
    c: &Constraints,
    restarts: usize,
    refine_rounds: usize,
    tick: &(dyn Fn(&str) + Sync),
) -> Result<Optimised, OptimiseError> {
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
    let plain = refine::plain(design);
    let judged: Vec<(Vec<(f64, f64)>, LayoutFigures)> = feasible
        .par_iter()
        .map(|o| {
            let f = refine::judge(&plain, &o.carriers, c.term_clearance_lod)?;
            tick("judged a candidate");
            Ok((o.carriers.clone(), f))
        })
        .collect::<Result<_, crate::design::ConfigError>>()?;
    let (start, start_figures) = judged
        .into_iter()
        .min_by(|a, b| a.1.rank(&b.1))
        .expect("at least one candidate");
    let refined = refine::refine(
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
    Ok(Optimised {
        design: best,
        before,
        after,
        original,
        sensor,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_parallel_starts_and_judging_give_the_same_layout_on_one_or_two_threads() {
        // three starts annealed and judged in parallel (rayon), no refinement: the same
        // layout and figures whatever the pool and whichever start finishes first
        let d = crate::test_support::design("hmws-zernike6.toml");
        let c = Constraints {
            max_radius_lod: 12.0,
            term_clearance_lod: 3.5,
            moves_per_mode: 300,
            ..Constraints::default()
        };
        let run = |threads| {
            crate::test_support::on_threads(threads, || optimise(&d, &c, 3, 0, &|_| {}).unwrap())
        };
        let (one, two) = (run(1), run(2));
        assert_eq!(one.design.layout, two.design.layout);
        assert_eq!(format!("{:?}", one.after), format!("{:?}", two.after));
        // and the starts differ, so the judging chose among candidates: a fourth seed moves it
        let other = optimise(
            &d,
            &Constraints {
                seed: c.seed + 7,
                ..c.clone()
            },
            1,
            0,
            &|_| {},
        )
        .unwrap();
        assert_ne!(other.design.layout, one.design.layout);
    }
}
