//! Apodizing Phase Plate design: a phase-only pupil optimised for a one-sided dark hole by a
//! Gerchberg-Saxton-type loop with over-relaxation (in the spirit of Keller 2016).
//!
//! Each iteration propagates `A exp(i phi)` to a focal grid covering the dark hole (matrix
//! Fourier transform), takes the field inside the dark hole, removes `(1 + beta)` times it
//! through the adjoint transform, and keeps only the phase on the aperture. Contrast is the
//! intensity relative to the PSF's own peak.
//!
//! The binary hologram multiplexed with the APP scatters light into the dark hole (its
//! intermodulation halo). The paper (Sec. 2.2) suggests re-optimising the APP in its
//! presence: the same loop, started from the APP alone, run on the multiplexed pupil
//! `A exp(i (phi_c + phi_h))` with `phi_h` held fixed (`compensate_iterations`).

use crate::optics::focal::FocalGrid;
use crate::optics::grid::PupilGrid;
use crate::optics::mft::Mft;
use ndarray::{Array2, Zip};
use num_complex::Complex64;

/// What the APP must achieve and how hard to try.
#[derive(Debug, Clone, PartialEq)]
pub struct AppSpec {
    pub inner_lod: f64,
    pub outer_lod: f64,
    pub opening_deg: f64,
    /// Position angle of the dark hole's centre line (degrees, counter-clockwise from +u).
    pub orientation_deg: f64,
    pub target_contrast: f64,
    pub iterations: usize,
    /// Over-relaxation `beta`: the dark-hole field is removed `1 + beta` times.
    pub relaxation: f64,
    pub sampling_px_per_lod: f64,
    /// Further iterations through the hologram, compensating its scattered light in the
    /// dark hole (0: the APP alone is used as designed).
    pub compensate_iterations: usize,
}

impl AppSpec {
    /// Whether the focal point `(u, v)` (lambda0/D) is in the dark hole.
    pub fn in_dark_hole(&self, u: f64, v: f64) -> bool {
        let r = u.hypot(v);
        r >= self.inner_lod && r <= self.outer_lod && self.in_sector(v.atan2(u))
    }

    /// Whether the position angle `theta` (radians) lies within the opening.
    pub fn in_sector(&self, theta: f64) -> bool {
        let d = (theta - self.orientation_deg.to_radians()).rem_euclid(std::f64::consts::TAU);
        let d = d.min(std::f64::consts::TAU - d);
        d <= 0.5 * self.opening_deg.to_radians() + 1e-12
    }

    /// A sector `margin_deg` narrower on each side, for contrast statistics away from the
    /// dark hole's straight edges.
    pub fn in_inner_sector(&self, theta: f64, margin_deg: f64) -> bool {
        let narrower = AppSpec {
            opening_deg: (self.opening_deg - 2.0 * margin_deg).max(0.0),
            ..self.clone()
        };
        narrower.in_sector(theta)
    }
}

/// Dark-hole contrast after one iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AppIteration {
    pub iteration: usize,
    /// Whether this iteration optimised through the hologram (compensation).
    pub through_hologram: bool,
    pub mean_contrast: f64,
    pub std_contrast: f64,
    pub peak: f64,
}

/// The optimised APP.
#[derive(Debug, Clone)]
pub struct App {
    pub phase: Array2<f64>,
    pub history: Vec<AppIteration>,
    /// The APP alone as first designed, when `phase` was then compensated for a hologram.
    pub uncompensated: Option<Array2<f64>>,
}

impl App {
    pub fn final_state(&self) -> AppIteration {
        *self.history.last().expect("at least one iteration")
    }
}

/// Optimises the APP phase on `aperture` alone; then, with `spec.compensate_iterations`
/// and a `hologram` phase, further through the hologram. `report` sees every iteration.
pub fn design(
    grid: &PupilGrid,
    aperture: &Array2<f64>,
    spec: &AppSpec,
    hologram: Option<&Array2<f64>>,
    report: &mut dyn FnMut(&AppIteration),
) -> App {
    let zero = Array2::<f64>::zeros(aperture.raw_dim());
    let alone = optimise(
        grid,
        aperture,
        spec,
        Run {
            iterations: spec.iterations,
            through: &zero,
            start: &zero,
            first: 0,
            through_hologram: false,
        },
        report,
    );
    match hologram.filter(|_| spec.compensate_iterations > 0) {
        None => App {
            phase: alone.0,
            history: alone.1,
            uncompensated: None,
        },
        Some(h) => {
            let first = alone.1.len();
            let (phase, more) = optimise(
                grid,
                aperture,
                spec,
                Run {
                    iterations: spec.compensate_iterations,
                    through: h,
                    start: &alone.0,
                    first,
                    through_hologram: true,
                },
                report,
            );
            App {
                phase,
                history: alone.1.into_iter().chain(more).collect(),
                uncompensated: Some(alone.0),
            }
        }
    }
}

/// One run of the loop: `iterations` steps from the phase `start`, seen through the fixed
/// phase `through` (the hologram, or zeros for the APP alone), numbered from `first`.
struct Run<'a> {
    iterations: usize,
    through: &'a Array2<f64>,
    start: &'a Array2<f64>,
    first: usize,
    through_hologram: bool,
}

/// Runs `run`: the phase reached and the contrast per step.
fn optimise(
    grid: &PupilGrid,
    aperture: &Array2<f64>,
    spec: &AppSpec,
    run: Run<'_>,
    report: &mut dyn FnMut(&AppIteration),
) -> (Array2<f64>, Vec<AppIteration>) {
    let Run {
        iterations,
        through,
        start,
        first,
        through_hologram,
    } = run;
    let focal = FocalGrid::centred(spec.sampling_px_per_lod, spec.outer_lod + 1.0);
    let mask = Array2::from_shape_fn((focal.ny, focal.nx), |(j, i)| {
        spec.in_dark_hole(focal.u(i), focal.v(j))
    });
    let centre = focal.index_of(0.0, 0.0).expect("centred grid");
    let mft = Mft::new(grid, std::slice::from_ref(&focal), 1.0);
    let n2 = (grid.n() * grid.n()) as f64;
    let q2 = spec.sampling_px_per_lod * spec.sampling_px_per_lod;
    let sum_a = aperture.sum();
    let mut phase = start.clone();
    let mut history = Vec::with_capacity(iterations);
    let mut field = pupil_field(aperture, &(&phase + through));
    for step in 0..iterations.max(1) {
        let mut e = mft.forward(&field).remove(0);
        let state = AppIteration {
            through_hologram,
            ..contrast(&e, &mask, centre, sum_a, first + step)
        };
        report(&state);
        history.push(state);
        if state.mean_contrast <= spec.target_contrast || step + 1 == iterations.max(1) {
            break;
        }
        // the dark-hole field, (1 + beta) times, through the continuous inverse transform:
        // E = sum / N^2 per (lambda/D)^2 forward, sum / q^2 back
        let scale = (1.0 + spec.relaxation) / (n2 * q2);
        Zip::from(&mut e).and(&mask).for_each(|e, &m| {
            *e = if m {
                *e * scale
            } else {
                Complex64::new(0.0, 0.0)
            }
        });
        let correction = mft.adjoint(std::slice::from_ref(&e));
        Zip::from(&mut phase)
            .and(&field)
            .and(&correction)
            .and(aperture)
            .and(through)
            .for_each(|p, &f, &c, &a, &h| {
                if a > 0.0 {
                    *p = (f - c).arg() - h;
                }
            });
        field = pupil_field(aperture, &(&phase + through));
    }
    (phase, history)
}

fn pupil_field(aperture: &Array2<f64>, phase: &Array2<f64>) -> Array2<Complex64> {
    let mut f = Array2::zeros(aperture.raw_dim());
    Zip::from(&mut f)
        .and(aperture)
        .and(phase)
        .for_each(|f, &a, &p| {
            if a > 0.0 {
                *f = Complex64::from_polar(a, p);
            }
        });
    f
}

fn contrast(
    e: &Array2<Complex64>,
    mask: &Array2<bool>,
    centre: (usize, usize),
    sum_a: f64,
    iteration: usize,
) -> AppIteration {
    let peak = e[centre].norm_sqr() / (sum_a * sum_a);
    let (mut s, mut s2, mut n) = (0.0, 0.0, 0usize);
    Zip::from(e).and(mask).for_each(|e, &m| {
        if m {
            let c = e.norm_sqr() / (sum_a * sum_a) / peak;
            s += c;
            s2 += c * c;
            n += 1;
        }
    });
    let mean = s / n as f64;
    AppIteration {
        iteration,
        through_hologram: false,
        mean_contrast: mean,
        std_contrast: (s2 / n as f64 - mean * mean).max(0.0).sqrt(),
        peak,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optics::aperture;

    fn spec(opening: f64) -> AppSpec {
        AppSpec {
            inner_lod: 2.7,
            outer_lod: 6.0,
            opening_deg: opening,
            orientation_deg: 90.0,
            target_contrast: 1e-6,
            iterations: 400,
            relaxation: 0.5,
            sampling_px_per_lod: 3.0,
            compensate_iterations: 0,
        }
    }

    #[test]
    fn sector_and_annulus_geometry() {
        let s = spec(180.0);
        assert!(s.in_dark_hole(0.0, 4.0));
        assert!(!s.in_dark_hole(0.0, -4.0));
        assert!(!s.in_dark_hole(0.0, 7.0) && !s.in_dark_hole(0.0, 2.0));
        let q = spec(90.0);
        assert!(q.in_dark_hole(2.0, 3.0) && !q.in_dark_hole(4.0, 1.0));
    }

    #[test]
    fn gerchberg_saxton_digs_a_deep_dark_hole_quickly() {
        let grid = PupilGrid::new(64);
        let ap = aperture::circular(&grid);
        let app = design(&grid, &ap, &spec(180.0), None, &mut |_| {});
        let first = app.history[0];
        let last = app.final_state();
        // the Airy halo at 2.7-6 lambda/D is ~1e-3 of the peak; the optimiser must gain at
        // least two decades (the shipped design is tested against 1e-5 elsewhere)
        assert!(first.mean_contrast > 1e-4, "{first:?}");
        assert!(last.mean_contrast < 1e-5, "{last:?}");
        // a phase-only APP keeps most of the peak
        assert!(last.peak > 0.4, "{last:?}");
    }
}
