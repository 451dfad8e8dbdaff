//! The copy-layout optimiser: where to put the `+` copy of each mode (its `-` twin mirrors it)
//! so that the binary grating's own terms, up to third order, stay off the photometric
//! apertures while the copies stay compact.
//!
//! Why this optimiser. The objective is a sum over (term, copy) pairs of each term's strength
//! times its overlap with the copy's aperture; moving one carrier moves only the copies of
//! its mode and the terms that involve it, so a move's change in cost is cheap to compute
//! exactly, while the landscape is rugged (a term slides across an aperture as a carrier
//! moves by a fraction of lambda/D, and 2N copies and thousands of terms interlock). That
//! suits simulated annealing over a lattice of candidate positions: single-carrier moves with
//! exact incremental costs, a geometric cooling schedule, seeded (ChaCha8) and single-
//! threaded, so the same seed gives the same layout on any thread count. CMA-ES would need
//! a smooth objective and a global re-evaluation per sample; an exhaustive combinatorial
//! search is out of reach (N carriers over ~10^3 lattice points).
//!
//! The strength of each kind of term (`3u_i`, `2u_i +- u_j`, `u_i +- u_j +- u_k`, and the
//! even orders `2u_i`, `u_i +- u_j` that a pixelated binary pattern's uneven fill leaves) is
//! measured once on the starting layout's hologram: its far field evaluated at every term
//! position that lies clear of copies and other terms, relative to the copies' mean peak.
//! The geometric screen then weighs every term by its kind. Positions are taken modulo the
//! pupil grid's field (`grid_px` lambda/D), where a pixelated pattern's terms alias to.
//!
//! Hard constraints: every copy within `max_radius_lod` of the zeroth order and at least
//! `min_separation_lod` from every other copy and from the zeroth order; with a detector
//! window (`field_of_view_lod`), every copy's aperture inside it; with an APP, no copy and
//! no term stronger than `dark_hole_term_limit` of a copy's peak within an aperture radius
//! of the dark hole. Copies are held to the window and off the dark hole by the lattice of
//! candidates itself; terms by a cost far above any overlap. A layout that cannot meet them
//! is an error naming the constraint and the best the optimiser found.
//!
//! The screen is geometric; `sensing::layout` (a layer above) then judges the starts on
//! the built sensor's PSF and response and refines the best one there.

use crate::design::app::AppSpec;
use crate::design::layout;
use crate::design::Design;
use crate::optics::grid::PupilGrid;
use ndarray::Array2;
use rand::{RngExt, SeedableRng};

pub mod wings;
use wings::WingTable;
pub use wings::Wings;

/// What the optimiser must respect and aim at.
#[derive(Debug, Clone, PartialEq)]
pub struct Constraints {
    /// Copies within this distance of the zeroth order (lambda0/D).
    pub max_radius_lod: f64,
    /// Least copy-copy and copy-zeroth-order distance (lambda0/D).
    pub min_separation_lod: f64,
    /// A term this close to a copy counts against the layout, in proportion to its strength
    /// (lambda0/D).
    pub term_clearance_lod: f64,
    /// Lattice step of the candidate positions (lambda0/D).
    pub lattice_lod: f64,
    /// The halos of aberrated copies and of the zeroth order, in units of a term's relative
    /// strength ([`wings`]): they keep copies apart beyond the hard minimum, and away from
    /// the zeroth order, as the loop's capture range asks.
    pub wings: Wings,
    /// Annealing moves per carrier.
    pub moves_per_mode: usize,
    pub seed: u64,
    /// The detector window `(width, height)` centred on the zeroth order (lambda0/D).
    pub field_of_view_lod: Option<(f64, f64)>,
    /// The photometric apertures' radius: the margin of the window and of the dark hole.
    pub aperture_radius_lod: f64,
    /// An APP's dark hole, kept free of copies and of terms above its limit.
    pub dark_hole: Option<DarkHole>,
}

/// An APP's dark hole and the strongest term (of a copy's peak) it tolerates.
#[derive(Debug, Clone, PartialEq)]
pub struct DarkHole {
    pub spec: AppSpec,
    pub term_limit: f64,
}

impl Constraints {
    /// Whether a copy at `p` has its aperture within the radius and the window.
    pub fn in_field(&self, p: (f64, f64)) -> bool {
        let inside_window = self.field_of_view_lod.is_none_or(|(w, h)| {
            let r = self.aperture_radius_lod;
            p.0.abs() <= 0.5 * w - r && p.1.abs() <= 0.5 * h - r
        });
        p.0.hypot(p.1) <= self.max_radius_lod && inside_window
    }

    /// Whether a light at `p` comes within an aperture radius of the dark hole.
    pub fn touches_dark_hole(&self, p: (f64, f64)) -> bool {
        let Some(d) = &self.dark_hole else {
            return false;
        };
        let m = self.aperture_radius_lod;
        // the points looked at lie within m of p: most terms are told by the radius alone
        let (r2, far) = (p.0 * p.0 + p.1 * p.1, d.spec.outer_lod + m);
        if r2 > far * far || r2.sqrt() < d.spec.inner_lod - m {
            return false;
        }
        d.spec.in_dark_hole(p.0, p.1)
            || (0..8).any(|k| {
                let t = std::f64::consts::FRAC_PI_4 * k as f64;
                d.spec.in_dark_hole(p.0 + m * t.cos(), p.1 + m * t.sin())
            })
    }

    /// Whether a `+` carrier at `p` may hold its two copies: both in the field and off the
    /// dark hole.
    pub fn admits_carrier(&self, p: (f64, f64)) -> bool {
        let twin = (-p.0, -p.1);
        self.in_field(p) && !self.touches_dark_hole(p) && !self.touches_dark_hole(twin)
    }
}

impl Default for Constraints {
    fn default() -> Self {
        Self {
            max_radius_lod: 20.0,
            min_separation_lod: 5.0,
            term_clearance_lod: 2.2,
            lattice_lod: 0.25,
            wings: Wings::airy(0.005, 5.0),
            moves_per_mode: 6000,
            seed: 1,
            field_of_view_lod: None,
            aperture_radius_lod: 1.22,
            dark_hole: None,
        }
    }
}

/// The kinds of grating term, by their integer combination of carriers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TermKind {
    /// `2u_i` (even order: uneven fill of a pixelated pattern).
    Double,
    /// `u_i +- u_j`.
    Pair,
    /// `3u_i`.
    Triple,
    /// `2u_i +- u_j`.
    DoublePlusOne,
    /// `u_i +- u_j +- u_k`.
    Three,
}

/// One term: `sum c_k u_k` over `(mode, c)`.
#[derive(Debug, Clone)]
struct TermDef {
    combination: Vec<(usize, i32)>,
    kind: TermKind,
}

fn term_defs(n: usize) -> Vec<TermDef> {
    let mut out = Vec::new();
    let mut push = |combination: Vec<(usize, i32)>, kind| {
        out.push(TermDef { combination, kind });
    };
    // a term and its negative both appear; a copy at -u sees the negative of what the copy
    // at +u sees, so both are listed and both copies are checked
    for i in 0..n {
        for s in [1, -1] {
            push(vec![(i, 2 * s)], TermKind::Double);
            push(vec![(i, 3 * s)], TermKind::Triple);
        }
        for j in 0..n {
            if j == i {
                continue;
            }
            for (a, b) in [(2, 1), (2, -1), (-2, 1), (-2, -1)] {
                push(vec![(i, a), (j, b)], TermKind::DoublePlusOne);
            }
            if j > i {
                for (a, b) in [(1, 1), (1, -1), (-1, 1), (-1, -1)] {
                    push(vec![(i, a), (j, b)], TermKind::Pair);
                }
                for k in j + 1..n {
                    for (a, b, c) in [
                        (1, 1, 1),
                        (1, 1, -1),
                        (1, -1, 1),
                        (1, -1, -1),
                        (-1, 1, 1),
                        (-1, 1, -1),
                        (-1, -1, 1),
                        (-1, -1, -1),
                    ] {
                        push(vec![(i, a), (j, b), (k, c)], TermKind::Three);
                    }
                }
            }
        }
    }
    out
}

/// Relative strength (intensity over the copies' mean peak) of each term kind.
#[derive(Debug, Clone, PartialEq)]
pub struct KindStrengths(pub Vec<(TermKind, f64)>);

impl KindStrengths {
    fn of(&self, k: TermKind) -> f64 {
        self.0
            .iter()
            .find(|(kind, _)| *kind == k)
            .map_or(0.0, |x| x.1)
    }
}

/// The geometric objective over carrier positions.
struct Screen {
    terms: Vec<TermDef>,
    /// The terms that involve each mode.
    by_mode: Vec<Vec<usize>>,
    weight: Vec<f64>,
    field: f64,
    /// Per term, whether it is strong enough to be kept off the dark hole.
    kept_off: Vec<bool>,
    wings: WingTable,
    constraints: Constraints,
}

/// `p` moved into the grid's field `[-field/2, field/2)` (where a pixelated pattern aliases
/// it to).
fn wrap(p: (f64, f64), field: f64) -> (f64, f64) {
    let w = |v: f64| v - field * ((v / field) + 0.5).floor();
    (w(p.0), w(p.1))
}

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

/// A hard-constraint violation costs this much per (lambda/D)^2 of missing separation:
/// far above any sum of term overlaps.
const HARD: f64 = 1e3;

impl Screen {
    fn new(n: usize, strengths: &KindStrengths, c: &Constraints, grid_px: usize) -> Self {
        let terms = term_defs(n);
        let mut by_mode = vec![Vec::new(); n];
        for (t, d) in terms.iter().enumerate() {
            for &(m, _) in &d.combination {
                by_mode[m].push(t);
            }
        }
        let weight: Vec<f64> = terms.iter().map(|t| strengths.of(t.kind)).collect();
        let kept_off = weight
            .iter()
            .map(|&w| c.dark_hole.as_ref().is_some_and(|d| w > d.term_limit))
            .collect();
        Self {
            terms,
            by_mode,
            weight,
            field: grid_px as f64,
            kept_off,
            // copies lie within the largest radius of the axis: no two farther apart than
            // twice it
            wings: WingTable::new(c.wings, 2.0 * c.max_radius_lod),
            constraints: c.clone(),
        }
    }

    /// The hard cost of term `t` at `tp` lying on the dark hole.
    fn dark_cost(&self, t: usize, tp: (f64, f64)) -> f64 {
        if self.kept_off[t] && self.constraints.touches_dark_hole(tp) {
            HARD
        } else {
            0.0
        }
    }

    /// The terms strong enough to be kept off the dark hole that lie on it.
    fn terms_on_dark_hole(&self, u: &[(f64, f64)]) -> usize {
        (0..self.terms.len())
            .filter(|&t| self.dark_cost(t, self.position(t, u)) > 0.0)
            .count()
    }

    fn position(&self, t: usize, u: &[(f64, f64)]) -> (f64, f64) {
        let p = self.terms[t]
            .combination
            .iter()
            .fold((0.0, 0.0), |acc, &(k, c)| {
                (acc.0 + c as f64 * u[k].0, acc.1 + c as f64 * u[k].1)
            });
        wrap(p, self.field)
    }

    /// Overlap of a term at distance `d` from a copy: 1 on the copy, falling to 0 at the
    /// clearance.
    fn overlap(&self, d: f64) -> f64 {
        let x = d / self.constraints.term_clearance_lod;
        if x >= 1.0 {
            0.0
        } else {
            (1.0 - x * x).powi(2)
        }
    }

    fn pair_cost(&self, t: usize, tp: (f64, f64), copy: (f64, f64)) -> f64 {
        // most pairs lie beyond the clearance, where the overlap is 0: told by the squared
        // distance, without the `hypot` that was 64 % of a 14-mode run
        let (dx, dy) = (tp.0 - copy.0, tp.1 - copy.1);
        let clearance = self.constraints.term_clearance_lod;
        if dx * dx + dy * dy >= clearance * clearance {
            return 0.0;
        }
        self.weight[t] * self.overlap(dist(tp, copy))
    }

    /// Two copies `a` and `b`: the hard minimum, and each one's halo on the other.
    fn hard(&self, a: (f64, f64), b: (f64, f64)) -> f64 {
        let d = dist(a, b);
        self.too_near(d) + self.wings.between_copies(d)
    }

    /// A copy at `a` and the zeroth order: the hard minimum, and the zeroth order's halo.
    fn copy_and_zeroth(&self, a: (f64, f64)) -> f64 {
        let d = a.0.hypot(a.1);
        self.too_near(d) + self.wings.zeroth_on_copy(d)
    }

    /// The hard cost of two lights `d` apart.
    fn too_near(&self, d: f64) -> f64 {
        let min_sep = self.constraints.min_separation_lod;
        if d < min_sep {
            HARD * (min_sep - d).powi(2)
        } else {
            0.0
        }
    }

    /// Every cost that involves mode `k`: its copies against every term and copy, and the
    /// terms involving it against every copy.
    fn touching(&self, k: usize, u: &[(f64, f64)]) -> f64 {
        let mine = [u[k], (-u[k].0, -u[k].1)];
        let mut cost = 0.0;
        for (t, _) in self.terms.iter().enumerate() {
            let involves = self.terms[t].combination.iter().any(|&(m, _)| m == k);
            if involves {
                continue;
            }
            let tp = self.position(t, u);
            cost += mine.iter().map(|&c| self.pair_cost(t, tp, c)).sum::<f64>();
        }
        for &t in &self.by_mode[k] {
            let tp = self.position(t, u);
            cost += self.dark_cost(t, tp);
            for &v in u {
                cost += self.pair_cost(t, tp, v) + self.pair_cost(t, tp, (-v.0, -v.1));
            }
        }
        for c in mine {
            cost += self.copy_and_zeroth(c);
            for (m, &v) in u.iter().enumerate() {
                if m != k {
                    cost += self.hard(c, v) + self.hard(c, (-v.0, -v.1));
                }
            }
        }
        cost + self.hard(mine[0], mine[1])
    }

    fn total(&self, u: &[(f64, f64)]) -> f64 {
        let copies: Vec<(f64, f64)> = u.iter().flat_map(|&v| [v, (-v.0, -v.1)]).collect();
        let mut cost = 0.0;
        for t in 0..self.terms.len() {
            let tp = self.position(t, u);
            cost += self.dark_cost(t, tp);
            cost += copies
                .iter()
                .map(|&c| self.pair_cost(t, tp, c))
                .sum::<f64>();
        }
        for (i, &a) in copies.iter().enumerate() {
            cost += self.copy_and_zeroth(a);
            for &b in &copies[i + 1..] {
                cost += self.hard(a, b);
            }
        }
        cost
    }
}

/// Whether `u` (one `+` carrier per mode) meets every hard constraint of `c`, terms weighed
/// by `strengths` for the dark hole.
pub fn admissible(
    u: &[(f64, f64)],
    strengths: &KindStrengths,
    c: &Constraints,
    grid_px: usize,
) -> bool {
    let copies = layout::copies(u);
    u.iter().all(|&p| c.admits_carrier(p))
        && layout::min_separation(&copies) >= c.min_separation_lod - 1e-9
        && (c.dark_hole.is_none()
            || Screen::new(u.len(), strengths, c, grid_px).terms_on_dark_hole(u) == 0)
}

/// The candidate `+` positions: a lattice over the upper half of the annulus between the
/// least separation from the zeroth order and the largest radius, where a carrier's copies
/// are in the field and off the dark hole.
fn lattice(c: &Constraints) -> Vec<(f64, f64)> {
    let s = c.lattice_lod;
    let n = (c.max_radius_lod / s).floor() as i64;
    let mut out = Vec::new();
    for iy in 0..=n {
        for ix in -n..=n {
            let p = (ix as f64 * s, iy as f64 * s);
            let r = p.0.hypot(p.1);
            if (iy > 0 || ix > 0) && r >= c.min_separation_lod && c.admits_carrier(p) {
                out.push(p);
            }
        }
    }
    out
}

/// The optimised carriers, and what the screen says of them.
#[derive(Debug, Clone)]
pub struct Optimised {
    pub carriers: Vec<(f64, f64)>,
    /// The geometric objective (weighted term overlaps) at the end.
    pub cost: f64,
    pub min_separation_lod: f64,
    pub max_radius_lod: f64,
}

/// The hard constraint a layout could not meet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Violated {
    /// No carrier position lies in the field and off the dark hole.
    Field,
    /// Copies closer than `min_separation_lod`.
    Separation,
    /// Terms above `dark_hole_term_limit` on the dark hole.
    DarkHole,
}

impl Violated {
    /// The constraint's key in a design file.
    pub fn key(self) -> &'static str {
        match self {
            Violated::Field => "max_radius_lod",
            Violated::Separation => "min_separation_lod",
            Violated::DarkHole => "dark_hole_term_limit",
        }
    }
}

/// Why no layout meets the constraints.
#[derive(Debug, Clone, PartialEq)]
pub struct Infeasible {
    pub constraint: Violated,
    pub required: f64,
    /// What the best layout found reaches: its least copy separation (lambda0/D), or the
    /// terms it leaves on the dark hole.
    pub best: f64,
}

impl Infeasible {
    /// The nearer of two failures to success: the wider separation, or the fewer terms on
    /// the dark hole (a separation failure first).
    pub fn nearer(self, other: Self) -> Self {
        use Violated::Separation;
        match (self.constraint, other.constraint) {
            (Separation, Separation) if other.best > self.best => other,
            (Separation, _) => self,
            (_, Separation) => other,
            _ if other.best < self.best => other,
            _ => self,
        }
    }
}

impl std::fmt::Display for Infeasible {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let found = match self.constraint {
            Violated::Separation => format!("has copies {:.2} lambda/D apart", self.best),
            Violated::DarkHole => format!("leaves {} terms on the dark hole", self.best),
            Violated::Field => "has no carrier position in the field and off the dark hole".into(),
        };
        write!(
            f,
            "{} = {} cannot be met within the other constraints: the best layout found {found}",
            self.constraint.key(),
            self.required
        )
    }
}

/// The measured strength of each term kind, as `Sensor::nearby_terms` measures a term: the
/// hologram of the term's modes alone (the starting layout's first one to three modes),
/// its far field at the term relative to those modes' mean copy peak. The strength of a
/// kind depends on the bias, the grating amplitude and the modes' shapes, hardly on where
/// the carriers sit.
pub fn kind_strengths(
    design: &Design,
    carriers: &[(f64, f64)],
) -> Result<KindStrengths, crate::design::ConfigError> {
    // the hologram alone: an APP's phase does not move the grating's terms
    let pupil = crate::design::pupil::Pupil::of(design)?;
    let n = carriers.len();
    let field_of = |modes: &[usize]| {
        let u: Vec<(f64, f64)> = modes.iter().map(|&m| carriers[m]).collect();
        let b: Vec<f64> = modes.iter().map(|&m| design.biases_rad[m]).collect();
        let maps: Vec<Array2<f64>> = modes.iter().map(|&m| pupil.basis.map(m).clone()).collect();
        let f = FarField::of_hologram(design, &pupil, &u, &b, &maps);
        let peak = f.mean_copy_peak(&u);
        (f, peak)
    };
    let mut out = Vec::new();
    let samples: &[(TermKind, &[usize], &[i32])] = &[
        (TermKind::Double, &[0], &[2]),
        (TermKind::Triple, &[0], &[3]),
        (TermKind::Pair, &[0, 1], &[1, 1]),
        (TermKind::DoublePlusOne, &[0, 1], &[2, -1]),
        (TermKind::Three, &[0, 1, 2], &[1, 1, -1]),
    ];
    for &(kind, modes, coeffs) in samples {
        if modes.len() > n {
            continue;
        }
        let (f, peak) = field_of(modes);
        let at = modes.iter().zip(coeffs).fold((0.0, 0.0), |acc, (&m, &c)| {
            (
                acc.0 + c as f64 * carriers[m].0,
                acc.1 + c as f64 * carriers[m].1,
            )
        });
        out.push((kind, f.intensity(wrap(at, design.grid_px as f64)) / peak));
    }
    Ok(KindStrengths(out))
}

/// The far field of an aperture-masked phase, evaluated point by point (a direct sum; a few
/// thousand points of a 128 px pupil cost less than planning a transform for each).
struct FarField {
    /// `(x, y, A exp(i phi))` over the aperture's pixels, `x, y` in units of D.
    samples: Vec<(f64, f64, num_complex::Complex64)>,
    norm: f64,
}

impl FarField {
    fn new(grid: &PupilGrid, aperture: &Array2<f64>, phase: &Array2<f64>) -> Self {
        let xs = grid.coords();
        let mut samples = Vec::new();
        let mut norm = 0.0;
        for ((iy, ix), &a) in aperture.indexed_iter() {
            if a > 0.0 {
                samples.push((
                    xs[ix],
                    xs[iy],
                    num_complex::Complex64::from_polar(a, phase[[iy, ix]]),
                ));
                norm += a;
            }
        }
        Self { samples, norm }
    }

    /// The far field of `design`'s binary hologram of `maps` at biases `b`, its `+` copies at
    /// `carriers`, on `pupil`.
    fn of_hologram(
        design: &Design,
        pupil: &crate::design::pupil::Pupil,
        carriers: &[(f64, f64)],
        b: &[f64],
        maps: &[Array2<f64>],
    ) -> Self {
        let h = crate::design::hologram::interferogram(&pupil.grid, carriers, b, maps);
        let phi = crate::design::hologram::binary_phase(
            &h,
            &pupil.aperture,
            design.grating_amplitude_rad,
        );
        Self::new(&pupil.grid, &pupil.aperture, &phi)
    }

    /// The mean intensity at the copies of `carriers` (each `+` and its `-` twin).
    fn mean_copy_peak(&self, carriers: &[(f64, f64)]) -> f64 {
        carriers
            .iter()
            .flat_map(|&p| [p, (-p.0, -p.1)])
            .map(|p| self.intensity(p))
            .sum::<f64>()
            / (2 * carriers.len()) as f64
    }

    /// `|E(u)|^2` in Strehl units (`E(0) = 1` for a flat phase).
    fn intensity(&self, u: (f64, f64)) -> f64 {
        use std::f64::consts::TAU;
        let e: num_complex::Complex64 = self
            .samples
            .iter()
            .map(|&(x, y, f)| {
                f * num_complex::Complex64::from_polar(1.0, -TAU * (u.0 * x + u.1 * y))
            })
            .sum();
        (e / self.norm).norm_sqr()
    }
}

/// Anneals `start` (one `+` position per mode) under `c`, terms weighed by `strengths`;
/// `tick` is told each tenth of the schedule done.
pub fn optimise(
    start: &[(f64, f64)],
    strengths: &KindStrengths,
    c: &Constraints,
    grid_px: usize,
    tick: &dyn Fn(usize),
) -> Result<Optimised, Infeasible> {
    let n = start.len();
    let screen = Screen::new(n, strengths, c, grid_px);
    let candidates = lattice(c);
    if candidates.is_empty() {
        return Err(Infeasible {
            constraint: Violated::Field,
            required: c.max_radius_lod,
            best: 0.0,
        });
    }
    let snap = |p: (f64, f64)| -> (f64, f64) {
        *candidates
            .iter()
            .min_by(|a, b| dist(**a, p).total_cmp(&dist(**b, p)))
            .expect("a lattice of candidates")
    };
    let mut u: Vec<(f64, f64)> = start.iter().map(|&p| snap(p)).collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(c.seed);
    let steps = (c.moves_per_mode * n).max(1);
    // temperatures from a typical weighted overlap down to a hundredth of the weakest
    let top = strengths
        .0
        .iter()
        .map(|x| x.1)
        .fold(0.0, f64::max)
        .max(1e-6);
    let (t0, t1) = (top, top * 1e-3);
    // the running cost follows each accepted move's exact change (a total per improving
    // move was most of a 14-mode run once the halos made most moves improve)
    let mut current = screen.total(&u);
    let mut best = (current, u.clone());
    for step in 0..steps {
        let frac = step as f64 / steps as f64;
        let temp = t0 * (t1 / t0).powf(frac);
        // the neighbourhood shrinks from the whole field to a lattice step or two
        let reach = c.max_radius_lod * (1.0 - frac) + 2.0 * c.lattice_lod * frac;
        let k = rng.random_range(0..n);
        let old = u[k];
        let before = screen.touching(k, &u);
        let proposal = (
            old.0 + reach * (2.0 * rng.random::<f64>() - 1.0),
            old.1 + reach * (2.0 * rng.random::<f64>() - 1.0),
        );
        // a point below the axis is its twin's mirror: the pair's copies are the same
        let proposal = if proposal.1 < 0.0 {
            (-proposal.0, -proposal.1)
        } else {
            proposal
        };
        if !c.admits_carrier(proposal) {
            continue;
        }
        u[k] = snap(proposal);
        let delta = screen.touching(k, &u) - before;
        if delta <= 0.0 || rng.random::<f64>() < (-delta / temp).exp() {
            current += delta;
            if delta < 0.0 && current < best.0 {
                best = (current, u.clone());
            }
        } else {
            u[k] = old;
        }
        if (step + 1) % (steps / 10).max(1) == 0 {
            tick(1);
        }
    }
    let carriers = best.1;
    let cost = screen.total(&carriers);
    let copies = layout::copies(&carriers);
    let sep = layout::min_separation(&copies);
    let radius = carriers.iter().map(|p| p.0.hypot(p.1)).fold(0.0, f64::max);
    if sep < c.min_separation_lod - 1e-9 {
        return Err(Infeasible {
            constraint: Violated::Separation,
            required: c.min_separation_lod,
            best: sep,
        });
    }
    let on_dark_hole = screen.terms_on_dark_hole(&carriers);
    if let (Some(d), true) = (&c.dark_hole, on_dark_hole > 0) {
        return Err(Infeasible {
            constraint: Violated::DarkHole,
            required: d.term_limit,
            best: on_dark_hole as f64,
        });
    }
    Ok(Optimised {
        carriers,
        cost,
        min_separation_lod: sep,
        max_radius_lod: radius,
    })
}

#[cfg(test)]
mod tests;
