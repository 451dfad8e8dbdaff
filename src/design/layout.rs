//! Copy layouts and their checks: first-order copy positions, separations from each other and
//! from the zeroth order, and the higher-order / intermodulation term locations of a binary
//! multiplexed grating up to third order.

use crate::design::config::LayoutSpec;
use std::f64::consts::PI;

/// One first-order PSF copy: mode index `mode` (into the sensed list), `sign` +1 carries
/// `+b_k` and sits at `+u_k`, -1 carries `-b_k` at `-u_k`.
#[derive(Debug, Clone, PartialEq)]
pub struct Copy {
    pub mode: usize,
    pub sign: i32,
    pub position_lod: (f64, f64),
}

/// The `+` copy position `u_k` of every mode.
pub fn carrier_positions(spec: &LayoutSpec, n_modes: usize) -> Vec<(f64, f64)> {
    match spec {
        LayoutSpec::Circular {
            radius_lod,
            start_angle_deg,
        } => (0..n_modes)
            .map(|k| {
                let theta = start_angle_deg.to_radians() + PI * k as f64 / n_modes as f64;
                (radius_lod * theta.cos(), radius_lod * theta.sin())
            })
            .collect(),
        LayoutSpec::Sawtooth {
            spacing_lod,
            row_lod,
            tooth_lod,
        } => (0..n_modes)
            .map(|k| {
                let x = (k as f64 - 0.5 * (n_modes as f64 - 1.0)) * spacing_lod;
                let y = row_lod + if k % 2 == 1 { *tooth_lod } else { 0.0 };
                (x, y)
            })
            .collect(),
        LayoutSpec::Explicit(p) => p.clone(),
    }
}

/// All `2N` first-order copies, ordered `[mode 0 +, mode 0 -, mode 1 +, ...]`.
pub fn copies(carriers: &[(f64, f64)]) -> Vec<Copy> {
    carriers
        .iter()
        .enumerate()
        .flat_map(|(k, &(x, y))| {
            [
                Copy {
                    mode: k,
                    sign: 1,
                    position_lod: (x, y),
                },
                Copy {
                    mode: k,
                    sign: -1,
                    position_lod: (-x, -y),
                },
            ]
        })
        .collect()
}

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

/// Smallest distance between any two first-order copies or a copy and the zeroth order.
pub fn min_separation(copies: &[Copy]) -> f64 {
    let mut best = f64::INFINITY;
    for (i, a) in copies.iter().enumerate() {
        best = best.min(dist(a.position_lod, (0.0, 0.0)));
        for b in &copies[i + 1..] {
            best = best.min(dist(a.position_lod, b.position_lod));
        }
    }
    best
}

/// Pairs closer than `min_lod`, described with `label(copy)` names.
pub fn violations(copies: &[Copy], min_lod: f64, label: impl Fn(&Copy) -> String) -> Vec<String> {
    let mut out = Vec::new();
    let fmt = |p: (f64, f64)| format!("({:.2}, {:.2})", p.0, p.1);
    for (i, a) in copies.iter().enumerate() {
        let d0 = dist(a.position_lod, (0.0, 0.0));
        if d0 < min_lod {
            out.push(format!(
                "{} at {} is {d0:.2} lambda/D from the zeroth order",
                label(a),
                fmt(a.position_lod)
            ));
        }
        for b in &copies[i + 1..] {
            let d = dist(a.position_lod, b.position_lod);
            if d < min_lod {
                out.push(format!(
                    "{} at {} and {} at {} are {d:.2} lambda/D apart",
                    label(a),
                    fmt(a.position_lod),
                    label(b),
                    fmt(b.position_lod)
                ));
            }
        }
    }
    out
}

/// A higher-order or intermodulation term: `sum_k c_k u_k` with small integer `c_k`.
#[derive(Debug, Clone, PartialEq)]
pub struct Term {
    /// `(mode, coefficient)` pairs, e.g. `[(0, 2), (3, -1)]` for `2u_0 - u_3`.
    pub combination: Vec<(usize, i32)>,
    pub order: u32,
    pub position_lod: (f64, f64),
}

impl Term {
    /// `2u[Z4] - u[Z7]` style description with mode names from `name`.
    pub fn describe(&self, name: impl Fn(usize) -> String) -> String {
        let mut s = String::new();
        for (i, &(k, c)) in self.combination.iter().enumerate() {
            let sign = if c < 0 {
                "-"
            } else if i > 0 {
                "+"
            } else {
                ""
            };
            let mag = if c.abs() == 1 {
                String::new()
            } else {
                c.abs().to_string()
            };
            s.push_str(&format!("{sign}{mag}u[{}]", name(k)));
        }
        s
    }
}

/// Every term `3u_i`, `2u_i +- u_j`, `u_i +- u_j`, `u_i +- u_j +- u_k` (and their negatives,
/// as both conjugate orders appear) for distinct modes.
pub fn cross_terms(carriers: &[(f64, f64)]) -> Vec<Term> {
    let n = carriers.len();
    let mut terms = Vec::new();
    let mut push = |comb: Vec<(usize, i32)>| {
        let order = comb.iter().map(|(_, c)| c.unsigned_abs()).sum();
        for overall in [1, -1] {
            let comb: Vec<(usize, i32)> = comb.iter().map(|&(k, c)| (k, overall * c)).collect();
            let pos = comb.iter().fold((0.0, 0.0), |acc, &(k, c)| {
                (
                    acc.0 + c as f64 * carriers[k].0,
                    acc.1 + c as f64 * carriers[k].1,
                )
            });
            terms.push(Term {
                combination: comb,
                order,
                position_lod: pos,
            });
        }
    };
    for i in 0..n {
        push(vec![(i, 3)]);
        for j in 0..n {
            if j != i {
                push(vec![(i, 2), (j, 1)]);
                push(vec![(i, 2), (j, -1)]);
            }
        }
        for j in i + 1..n {
            push(vec![(i, 1), (j, 1)]);
            push(vec![(i, 1), (j, -1)]);
            for k in j + 1..n {
                for (sj, sk) in [(1, 1), (1, -1), (-1, 1), (-1, -1)] {
                    push(vec![(i, 1), (j, sj), (k, sk)]);
                }
            }
        }
    }
    terms
}

/// Terms within `min_lod` of a first-order copy, with the index of the nearest copy and the
/// distance to it.
pub fn terms_near_copies(terms: &[Term], copies: &[Copy], min_lod: f64) -> Vec<(Term, usize, f64)> {
    terms
        .iter()
        .filter_map(|t| {
            let (ci, d) = copies
                .iter()
                .enumerate()
                .map(|(ci, c)| (ci, dist(t.position_lod, c.position_lod)))
                .min_by(|a, b| a.1.total_cmp(&b.1))?;
            (d < min_lod).then(|| (t.clone(), ci, d))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circular_layout_puts_plus_copies_in_the_upper_half_and_twins_opposite() {
        let spec = LayoutSpec::Circular {
            radius_lod: 12.0,
            start_angle_deg: 15.0,
        };
        let c = copies(&carrier_positions(&spec, 6));
        assert_eq!(c.len(), 12);
        for pair in c.chunks(2) {
            assert!(pair[0].position_lod.1 > 0.0);
            assert_eq!(pair[0].position_lod.0, -pair[1].position_lod.0);
        }
        // 12 copies on a circle of radius 12: neighbours 2 R sin(15 deg) apart
        let expected = 24.0 * (15f64).to_radians().sin();
        assert!((min_separation(&c) - expected).abs() < 1e-9);
    }

    #[test]
    fn sawtooth_layout_zigzags_along_a_row_and_mirrors_through_the_origin() {
        let spec = LayoutSpec::Sawtooth {
            spacing_lod: 6.0,
            row_lod: 8.0,
            tooth_lod: 4.0,
        };
        let u = carrier_positions(&spec, 4);
        assert_eq!(u, vec![(-9.0, 8.0), (-3.0, 12.0), (3.0, 8.0), (9.0, 12.0)]);
        let c = copies(&u);
        assert_eq!(c[7].position_lod, (-9.0, -12.0));
        assert!((min_separation(&c) - 6.0f64.hypot(4.0)).abs() < 1e-12);
    }

    #[test]
    fn close_pairs_are_named() {
        let spec = LayoutSpec::Explicit(vec![(6.0, 0.0), (6.0, 3.0)]);
        let c = copies(&carrier_positions(&spec, 2));
        let v = violations(&c, 5.0, |c| {
            format!("m{}{}", c.mode, if c.sign > 0 { '+' } else { '-' })
        });
        assert_eq!(v.len(), 2, "{v:?}");
        assert!(v[0].contains("m0+") && v[0].contains("m1+") && v[0].contains("3.00"));
    }

    #[test]
    fn cross_terms_cover_every_combination_to_third_order() {
        let carriers = [(10.0, 0.0), (0.0, 10.0), (-7.0, 7.0)];
        let t = cross_terms(&carriers);
        // 3u_i: 3; 2u_i +- u_j: 3*2*2; u_i +- u_j: 3*2; u_i +- u_j +- u_k: 1*4; all times 2 signs
        assert_eq!(t.len(), 2 * (3 + 12 + 6 + 4));
        let two_minus = t
            .iter()
            .find(|t| t.combination == vec![(0, 2), (1, -1)])
            .unwrap();
        assert_eq!(two_minus.position_lod, (20.0, -10.0));
        assert_eq!(two_minus.order, 3);
        assert_eq!(
            two_minus.describe(|k| format!("Z{}", k + 4)),
            "2u[Z4]-u[Z5]"
        );
    }
}
