//! The optimiser's best start refined on the physics: the annealing screen weighs terms by
//! their kind's strength and copies by fitted halos, so its ranking and the built sensor's
//! disagree near the end (a term's real strength depends on the modes' shapes, the loop on
//! more than distance). Here every carrier in turn is tried a step away in each of eight
//! directions; each trial is built and judged as the candidates are (its terms, then its
//! loops: [`Judged::rank`]); the best trial that ranks above the layout is taken, and when
//! none does the step is halved, from 1/2 down to 1/8 lambda/D. Trials are judged in
//! parallel but chosen by rank and then by their place in the fixed trial order, so the
//! result does not depend on the thread count. Judged on the hologram alone, as the
//! candidates are.

use super::merit::{judge, Judged, LoopBar};
use crate::design::optimise::{admissible, Constraints, KindStrengths};
use crate::design::{ConfigError, Design};
use rayon::prelude::*;

/// The first and the last step of the refinement (lambda0/D).
const FIRST_STEP_LOD: f64 = 0.5;
const LAST_STEP_LOD: f64 = 0.125;

/// `start` (carriers and their figures) refined for up to `rounds` rounds under `c`'s hard
/// constraints (see the module's docs); `tick` is told each round.
pub fn refine(
    design: &Design,
    strengths: &KindStrengths,
    c: &Constraints,
    bar: LoopBar,
    start: (Vec<(f64, f64)>, Judged),
    rounds: usize,
    tick: &(dyn Fn() + Sync),
) -> Result<(Vec<(f64, f64)>, Judged), ConfigError> {
    let (mut u, mut at) = start;
    let mut step = FIRST_STEP_LOD;
    for _ in 0..rounds {
        let trials: Vec<Vec<(f64, f64)>> = (0..u.len())
            .flat_map(|k| (0..8).map(move |d| (k, d)))
            .filter_map(|(k, d)| {
                let t = std::f64::consts::FRAC_PI_4 * d as f64;
                let mut v = u.clone();
                let p = (u[k].0 + step * t.cos(), u[k].1 + step * t.sin());
                // a point below the axis is its twin's mirror
                v[k] = if p.1 < 0.0 { (-p.0, -p.1) } else { p };
                admissible(&v, strengths, c, design.grid_px).then_some(v)
            })
            .collect();
        let judged = trials
            .par_iter()
            .map(|v| judge(design, v, c.term_clearance_lod, bar.map))
            .collect::<Result<Vec<_>, _>>()?;
        tick();
        log::info!(
            "refining at {step} lambda/D: {} trials, the best {:?}",
            trials.len(),
            judged
                .iter()
                .min_by(|a, b| a.rank(b, bar.start))
                .map(Judged::summary)
        );
        let best = judged
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.rank(b.1, bar.start).then(a.0.cmp(&b.0)));
        match best {
            Some((i, f)) if f.rank(&at, bar.start).is_lt() => {
                u = trials[i].clone();
                at = f.clone();
            }
            _ if step > LAST_STEP_LOD => step *= 0.5,
            _ => break,
        }
    }
    Ok((u, at))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::layout;
    use crate::design::optimise::kind_strengths;
    use crate::sim::layout::merit::{plain, LoopMap};

    #[test]
    fn a_round_of_refinement_ranks_no_worse_keeps_the_constraints_and_ignores_the_thread_count() {
        let d = plain(&crate::test_support::design("hmws-zernike6.toml"));
        let start = layout::carrier_positions(&d.layout, 6);
        let strengths = kind_strengths(&d, &start).unwrap();
        let c = Constraints {
            max_radius_lod: 12.5,
            term_clearance_lod: 3.5,
            ..Constraints::default()
        };
        let map = LoopMap::coarse();
        let at = judge(&d, &start, c.term_clearance_lod, &map).unwrap();
        let reference = at.loop_figures.clone();
        let run = |threads| {
            crate::test_support::on_threads(threads, || {
                refine(
                    &d,
                    &strengths,
                    &c,
                    LoopBar {
                        map: &map,
                        start: &reference,
                    },
                    (start.clone(), at.clone()),
                    1,
                    &|| {},
                )
            })
            .unwrap()
        };
        let (one, two) = (run(1), run(2));
        assert_eq!(one.0, two.0);
        assert_eq!(format!("{:?}", one.1), format!("{:?}", two.1));
        // the circle (21 terms above 2 % within 3.5 lambda/D) has a better neighbour a
        // half lambda/D away: fewer terms, and no worse in the loop than itself
        assert!(
            one.1.rank(&at, &reference).is_lt(),
            "{:?} vs {:?}",
            one.1,
            at
        );
        assert!(one.1.figures.terms_above_2_percent < at.figures.terms_above_2_percent);
        assert!(
            !one.1.loop_figures.worse_anywhere_than(&reference),
            "{:?}",
            one.1
        );
        assert!(admissible(&one.0, &strengths, &c, d.grid_px));
        assert_ne!(one.0, start);
    }
}
