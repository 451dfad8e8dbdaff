//! The loop's figure of merit for a layout: what the closed loop of paper Sec. 3 makes of the
//! sensor the layout builds. Two convergence maps (every sign positive, the loop's hardest
//! start, and the signs of a seed), each an amplitude x gain grid of loops, counted as
//! converged loops and as the smallest amplitude that fails at every gain; then the
//! calibrated reconstruction's crosstalk, each mode alone at up to 0.5 rad. A layout that
//! clears the grating's terms by drawing copies together, or near the zeroth order, loses
//! here what the terms' count does not show (aberrated copies spill into their neighbours'
//! apertures), so this, not the terms, ranks layouts.
//!
//! The maps are whole loops, not a proxy for them: a 15 x 10 map of 20 iterations is
//! 3,150 propagations, about 0.3 s for 6 modes and 0.6 s for 14 on 2 cores, so every
//! candidate of the search is judged on them. Deterministic: the maps' cells are computed in
//! parallel but gathered in order.

use crate::design::{ConfigError, Design};
use crate::sensing::layout::{figures, LayoutFigures};
use crate::sensing::{response_curve, Sensor};
use crate::sim::closed_loop::seeded_signs;
use crate::sim::convergence::{self, failure_amplitude, Cell};
use serde::Serialize;
use std::cmp::Ordering;

/// The loops of the figure of merit.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopMap {
    /// Initial amplitude per mode (radians).
    pub amplitudes: Vec<f64>,
    pub gains: Vec<f64>,
    pub iterations: usize,
    /// The seed of the second map's signs (`cmws convergence-map --seed`).
    pub sign_seed: u64,
}

impl Default for LoopMap {
    /// The map of `reports/VALIDATION.md` and `make layouts`: 0.1-1.5 rad in 15 steps,
    /// gains 0.1-1.0 in 10, 20 iterations, signs of seed 1.
    fn default() -> Self {
        Self {
            amplitudes: (1..=15).map(|k| k as f64 / 10.0).collect(),
            gains: (1..=10).map(|k| k as f64 / 10.0).collect(),
            iterations: 20,
            sign_seed: 1,
        }
    }
}

impl LoopMap {
    /// A coarse map for quick judgements (tests): 0.3-1.5 rad in 5 steps, gains 0.2-0.8
    /// in 4, 20 iterations, signs of seed 1.
    pub fn coarse() -> Self {
        Self {
            amplitudes: vec![0.3, 0.6, 0.9, 1.2, 1.5],
            gains: vec![0.2, 0.4, 0.6, 0.8],
            ..Self::default()
        }
    }
}

/// Amplitudes of the reconstruction's crosstalk (radians, each mode alone): -0.5 to 0.5
/// in steps of 0.1, zero left out.
const CROSSTALK_AMPLITUDES: [f64; 10] = [-0.5, -0.4, -0.3, -0.2, -0.1, 0.1, 0.2, 0.3, 0.4, 0.5];

/// What the loop makes of a sensor.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LoopFigures {
    /// Loops in each map, and iterations in each loop.
    pub loops: usize,
    pub iterations: usize,
    pub converged_all_positive: usize,
    pub converged_seeded: usize,
    pub sign_seed: u64,
    /// The smallest amplitude at which no gain converges (radians); `None`: none up to the
    /// map's largest.
    pub failing_all_positive_rad: Option<f64>,
    pub failing_seeded_rad: Option<f64>,
    /// The largest `|a_i / a_j|`, `i != j`: the calibrated reconstruction's estimate of mode
    /// `i` over the amplitude of mode `j`, applied alone at up to 0.5 rad.
    pub reconstruction_crosstalk: f64,
}

impl LoopFigures {
    /// The loops of `map` and the reconstruction's crosstalk on `sensor`.
    pub fn measure(sensor: &Sensor, map: &LoopMap) -> Self {
        let rm = sensor.calibrate();
        let n = sensor.basis.len();
        let run = |signs: &[f64]| -> Vec<Cell> {
            convergence::map(
                sensor,
                &rm,
                &map.amplitudes,
                &map.gains,
                signs,
                map.iterations,
                &|| {},
            )
        };
        let positive = run(&vec![1.0; n]);
        let seeded = run(&seeded_signs(n, map.sign_seed));
        let converged = |cells: &[Cell]| cells.iter().filter(|c| c.converged).count();
        let mut crosstalk: f64 = 0.0;
        for j in 0..n {
            let curve = response_curve::compute(sensor, &rm, j, &CROSSTALK_AMPLITUDES, &|| {});
            for (est, a) in curve.estimates.iter().zip(CROSSTALK_AMPLITUDES) {
                for (i, &e) in est.iter().enumerate() {
                    if i != j {
                        crosstalk = crosstalk.max((e / a).abs());
                    }
                }
            }
        }
        Self {
            loops: positive.len(),
            iterations: map.iterations,
            converged_all_positive: converged(&positive),
            converged_seeded: converged(&seeded),
            sign_seed: map.sign_seed,
            failing_all_positive_rad: failure_amplitude(&map.amplitudes, &positive),
            failing_seeded_rad: failure_amplitude(&map.amplitudes, &seeded),
            reconstruction_crosstalk: crosstalk,
        }
    }

    /// Loops converged in both maps.
    pub fn converged(&self) -> usize {
        self.converged_all_positive + self.converged_seeded
    }

    /// The dynamic range: the smaller of the two failing amplitudes (infinite where no
    /// amplitude of the map fails at every gain).
    pub fn dynamic_range_rad(&self) -> f64 {
        let or_inf = |a: Option<f64>| a.unwrap_or(f64::INFINITY);
        or_inf(self.failing_all_positive_rad).min(or_inf(self.failing_seeded_rad))
    }

    /// How two sensors rank in the loop, better first: more loops converged (both maps), then
    /// the wider dynamic range, then the lower reconstruction crosstalk.
    pub fn rank(&self, other: &Self) -> Ordering {
        other
            .converged()
            .cmp(&self.converged())
            .then(
                other
                    .dynamic_range_rad()
                    .total_cmp(&self.dynamic_range_rad()),
            )
            .then(
                self.reconstruction_crosstalk
                    .total_cmp(&other.reconstruction_crosstalk),
            )
    }

    /// Whether `self` is worse than `start` in the loop in any of the figures a user reads
    /// first: fewer loops converged in either map, or a smaller failing amplitude in either.
    pub fn worse_anywhere_than(&self, start: &Self) -> bool {
        let or_inf = |a: Option<f64>| a.unwrap_or(f64::INFINITY);
        self.converged_all_positive < start.converged_all_positive
            || self.converged_seeded < start.converged_seeded
            || or_inf(self.failing_all_positive_rad) < or_inf(start.failing_all_positive_rad)
            || or_inf(self.failing_seeded_rad) < or_inf(start.failing_seeded_rad)
    }

    /// The dynamic range as a person reads it.
    pub fn failing_text(a: Option<f64>) -> String {
        a.map_or("none".into(), |a| format!("{a:.2} rad"))
    }
}

/// The loops candidates are judged on, and the starting layout's figures on them: the bar
/// a result must clear.
#[derive(Debug, Clone, Copy)]
pub struct LoopBar<'a> {
    pub map: &'a LoopMap,
    pub start: &'a LoopFigures,
}

/// A candidate layout judged on the sensor it builds and on that sensor's loops.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Judged {
    pub figures: LayoutFigures,
    #[serde(rename = "loop")]
    pub loop_figures: LoopFigures,
}

impl Judged {
    /// How two candidates rank against the layout they started from, better first: one that
    /// closes no worse than the start ([`LoopFigures::worse_anywhere_than`]) before one that
    /// does, then fewer terms above 2 % of a copy peak near a copy (clearing them is what
    /// the search is asked for), then by the loop ([`LoopFigures::rank`]), then by the
    /// sensor's own figures ([`LayoutFigures::rank`]). So the search never trades the loop's
    /// capture below the start's for cleared terms, and trades loops above it for them.
    pub fn rank(&self, other: &Self, start: &LoopFigures) -> Ordering {
        let worse = |j: &Self| j.loop_figures.worse_anywhere_than(start);
        worse(self)
            .cmp(&worse(other))
            .then(
                self.figures
                    .terms_above_2_percent
                    .cmp(&other.figures.terms_above_2_percent),
            )
            .then(self.loop_figures.rank(&other.loop_figures))
            .then(self.figures.rank(&other.figures))
    }

    /// One line for the log.
    pub fn summary(&self) -> String {
        let (f, l) = (&self.figures, &self.loop_figures);
        format!(
            "{} terms above 2 %, least separation {:.2} lambda/D, converged {} + {} of {} + {}, failing from {} / {}, crosstalk {:.3}",
            f.terms_above_2_percent,
            f.min_separation_lod,
            l.converged_all_positive,
            l.converged_seeded,
            l.loops,
            l.loops,
            LoopFigures::failing_text(l.failing_all_positive_rad),
            LoopFigures::failing_text(l.failing_seeded_rad),
            l.reconstruction_crosstalk
        )
    }
}

/// `design` without its APP: the hologram whose terms and response the layout decides.
pub fn plain(design: &Design) -> Design {
    let mut d = design.clone();
    d.app = None;
    d
}

/// `design` with its `+` copies at `carriers`, judged: terms counted within `clearance`
/// lambda/D of a copy, loops as `map` says.
pub fn judge(
    design: &Design,
    carriers: &[(f64, f64)],
    clearance: f64,
    map: &LoopMap,
) -> Result<Judged, ConfigError> {
    let d = design.with_carriers(carriers, &design.name, "");
    let sensor = Sensor::build(&d)?;
    Ok(Judged {
        figures: figures(&sensor, "optimised", clearance),
        loop_figures: LoopFigures::measure(&sensor, map),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_circle_ranks_above_the_screen_only_six_mode_layout_in_the_loop() {
        // reports/VALIDATION.md: the circle converges in 93 + 114 of the 150 + 150 loops and
        // fails at every gain from 1.40 rad; the layout the term screen chose, 76 + 110 and
        // 1.10 rad, although it clears every term above 2 % from the apertures
        let map = LoopMap::default();
        let circle = LoopFigures::measure(
            &Sensor::build(&crate::test_support::design("hmws-zernike6.toml")).unwrap(),
            &map,
        );
        // the layout the screen chose before the loop judged it (shipped as
        // hmws-zernike6-optimised until the search ranked candidates by the loop)
        let d = crate::test_support::design("hmws-zernike6.toml");
        let screen_only = [
            (11.25, 4.0),
            (6.25, 5.5),
            (3.75, 10.25),
            (-4.25, 9.75),
            (-9.0, 7.75),
            (-11.25, 3.25),
        ];
        let optimised = LoopFigures::measure(
            &Sensor::build(&d.with_carriers(&screen_only, "screen-only", "")).unwrap(),
            &map,
        );
        assert_eq!(
            (circle.converged_all_positive, circle.converged_seeded),
            (93, 114)
        );
        assert_eq!(circle.failing_all_positive_rad, Some(1.4));
        assert!(
            circle.rank(&optimised).is_lt(),
            "{circle:?} vs {optimised:?}"
        );
        assert!(optimised.worse_anywhere_than(&circle));
        assert!(!circle.worse_anywhere_than(&circle));
        // the calibrated reconstruction's crosstalk of VALIDATION's table: 0.052 and 0.079
        // (11 amplitudes there, 10 here without the zero: the same extremes)
        assert!(
            (circle.reconstruction_crosstalk - 0.052).abs() < 0.005,
            "{circle:?}"
        );
        assert!(
            (optimised.reconstruction_crosstalk - 0.079).abs() < 0.005,
            "{optimised:?}"
        );
    }

    #[test]
    fn the_shipped_optimised_six_mode_layout_closes_at_least_as_often_as_the_circle_in_both_maps() {
        // issue 36's bar: at least the circle's loops with every sign positive and with the
        // signs of seed 1, more in one of them, a dynamic range at least the circle's 1.40
        // rad; and fewer terms near its copies (within 3.5 lambda/D, above 2 % of a peak)
        let map = LoopMap::default();
        let judge_file = |f: &str| {
            let d = crate::test_support::design(f);
            let u = crate::design::layout::carrier_positions(&d.layout, d.modes.len());
            judge(&d, &u, 3.5, &map).unwrap()
        };
        let circle = judge_file("hmws-zernike6.toml");
        let shipped = judge_file("hmws-zernike6-optimised.toml");
        let (c, s) = (&circle.loop_figures, &shipped.loop_figures);
        assert!(!s.worse_anywhere_than(c), "{s:?} vs {c:?}");
        assert!(
            s.converged_all_positive > c.converged_all_positive
                || s.converged_seeded > c.converged_seeded,
            "{s:?} vs {c:?}"
        );
        assert!(s.dynamic_range_rad() >= 1.4, "{s:?}");
        assert!(shipped.rank(&circle, c).is_lt());
        assert!(
            shipped.figures.terms_above_2_percent < circle.figures.terms_above_2_percent,
            "{:?}",
            shipped.figures
        );
    }
}
