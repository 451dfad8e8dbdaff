//! The search of `cmws design optimise`: seeded starts annealed on the geometric screen
//! ([`crate::design::optimise`], its copies kept apart by the halos of the design's own
//! aberrated PSFs), each judged in parallel on the sensor it builds and on that sensor's
//! closed loops ([`merit`]), the best refined on the same judgement ([`refine`]).
//! `products::layout_optimise` writes the result.

pub mod merit;
pub mod refine;

pub use merit::{Judged, LoopFigures, LoopMap};

use crate::design::optimise::{self, Constraints, Infeasible, Wings};
use crate::design::{layout, Design};
use crate::io::IoError;
use crate::sensing::layout::figures;
use crate::sensing::Sensor;
use rayon::prelude::*;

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

/// How hard to search, and by what the candidates are judged.
#[derive(Debug, Clone, PartialEq)]
pub struct Search {
    /// Seeded starts (`c.seed`, `c.seed + 1`, ...).
    pub restarts: usize,
    /// Rounds of refinement of the best start on the built sensor (0: none).
    pub refine_rounds: usize,
    /// The measured halos' weight in the annealing screen ([`Wings`]; 0: none).
    pub wing_weight: f64,
    /// The loops every candidate is judged on.
    pub map: LoopMap,
}

impl Default for Search {
    fn default() -> Self {
        Self {
            restarts: 4,
            refine_rounds: 0,
            wing_weight: 1.0,
            map: LoopMap::default(),
        }
    }
}

/// The search's result: the optimised design, its figures and the starting one's, and both
/// sensors (for their pictures).
pub struct Optimised {
    pub design: Design,
    pub before: Judged,
    pub after: Judged,
    /// The halos the screen weighed copies by.
    pub wings: Wings,
    pub original: Sensor,
    pub sensor: Sensor,
}

impl Optimised {
    /// Whether the result is worse than its start in the loop ([`LoopFigures::worse_anywhere_than`]).
    pub fn worse_in_the_loop(&self) -> bool {
        self.after
            .loop_figures
            .worse_anywhere_than(&self.before.loop_figures)
    }
}

/// Optimises `design`'s layout under `c` as `search` says: the halos of its aberrated copies
/// and zeroth order measured ([`Wings::measure`], every mode at its mean bias), seeded
/// starts annealed and judged in parallel on the built sensor and its loops ([`Judged`]),
/// the best refined; `tick` is told each step of the work.
pub fn optimise(
    design: &Design,
    c: &Constraints,
    search: &Search,
    tick: &(dyn Fn(&str) + Sync),
) -> Result<Optimised, OptimiseError> {
    let start = layout::carrier_positions(&design.layout, design.modes.len());
    tick("measuring the grating's terms and the halos");
    let strengths = optimise::kind_strengths(design, &start)?;
    log::info!(
        "term strengths (90th percentile, of a copy peak): {:?}",
        strengths.0
    );
    let bias = design.biases_rad.iter().sum::<f64>() / design.biases_rad.len() as f64;
    let wings = Wings {
        weight: search.wing_weight,
        ..Wings::measure(
            design,
            &start,
            bias,
            (c.min_separation_lod, 2.0 * c.max_radius_lod),
        )?
    };
    log::info!("halos at {bias} rad per mode: {wings:?}");
    let c = &Constraints { wings, ..c.clone() };
    let runs: Vec<Result<optimise::Optimised, Infeasible>> = (0..search.restarts.max(1))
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
    let plain = merit::plain(design);
    let judged: Vec<(Vec<(f64, f64)>, Judged)> = feasible
        .par_iter()
        .map(|o| {
            let j = merit::judge(&plain, &o.carriers, c.term_clearance_lod, &search.map)?;
            tick("judged a candidate");
            Ok((o.carriers.clone(), j))
        })
        .collect::<Result<_, crate::design::ConfigError>>()?;
    // the layout it started from, judged the same way: the loop's bar for every candidate
    let reference = merit::judge(&plain, &start, c.term_clearance_lod, &search.map)?;
    log::info!("the start: {}", reference.summary());
    for (k, (_, j)) in judged.iter().enumerate() {
        log::info!("start {k}: {}", j.summary());
    }
    let reference = reference.loop_figures;
    let first = judged
        .into_iter()
        .enumerate()
        .min_by(|a, b| a.1 .1.rank(&b.1 .1, &reference).then(a.0.cmp(&b.0)))
        .map(|(_, j)| j)
        .expect("at least one candidate");
    let refined = refine::refine(
        &plain,
        &strengths,
        c,
        merit::LoopBar {
            map: &search.map,
            start: &reference,
        },
        first,
        search.refine_rounds,
        &|| tick("refined on the PSF and the loop"),
    )?;
    let best = design.with_carriers(&refined.0, &name, &note);
    let measure = |s: &Sensor, label: &str| Judged {
        figures: figures(s, label, c.term_clearance_lod),
        loop_figures: LoopFigures::measure(s, &search.map),
    };
    let sensor = Sensor::build(&best)?;
    let after = measure(&sensor, "optimised");
    let original = Sensor::build(design)?;
    let before = measure(&original, "before");
    Ok(Optimised {
        design: best,
        before,
        after,
        wings,
        original,
        sensor,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_parallel_starts_and_judging_give_the_same_layout_on_one_or_two_threads() {
        // three starts annealed and judged on their loops in parallel (rayon), no
        // refinement: the same layout and figures whatever the pool and whichever start
        // finishes first
        let d = crate::test_support::design("hmws-zernike6.toml");
        let search = Search {
            restarts: 3,
            map: LoopMap::coarse(),
            ..Search::default()
        };
        let c = Constraints {
            max_radius_lod: 12.0,
            term_clearance_lod: 3.5,
            moves_per_mode: 300,
            ..Constraints::default()
        };
        let run = |threads| {
            crate::test_support::on_threads(threads, || optimise(&d, &c, &search, &|_| {}).unwrap())
        };
        let (one, two) = (run(1), run(2));
        assert_eq!(one.design.layout, two.design.layout);
        assert_eq!(format!("{:?}", one.after), format!("{:?}", two.after));
        assert_eq!(format!("{:?}", one.wings), format!("{:?}", two.wings));
        // and the starts differ, so the judging chose among candidates: a fourth seed moves it
        let other = optimise(
            &d,
            &Constraints {
                seed: c.seed + 7,
                ..c.clone()
            },
            &Search {
                restarts: 1,
                ..search.clone()
            },
            &|_| {},
        )
        .unwrap();
        assert_ne!(other.design.layout, one.design.layout);
    }
}
