//! Strehl and Marechal (paper Sec. 4.4, PHYSICS.md Sec. 8): the science PSF's peak over the
//! frame's total flux, divided by the same ratio of the design's diffraction-limited
//! reference at the same sampling and the same sub-pixel position (peak-pixel Strehl depends
//! on where the peak falls in its pixel, so the reference is shifted to the frame's measured
//! position); `sigma_S = sqrt(-ln S)`. The total includes the copies in both, so the
//! hologram's share of the light cancels; a seeing halo reaching past any small window is
//! counted, which a peak-over-local-flux ratio would miss.

use crate::io::pixels::Pixel;
use crate::optics::focal::FocalGrid;
use crate::optics::modes::ModeBasis;
use crate::sensing::{Optics, Sensor};
use ndarray::{Array2, ArrayRef2};

/// The brightest background-subtracted pixel within `radius_px` of `centre`.
pub fn peak<P: Pixel>(
    img: &ArrayRef2<P>,
    centre: (f64, f64),
    radius_px: f64,
    background: f64,
) -> f64 {
    let (ny, nx) = img.dim();
    let r = radius_px.ceil() as i64;
    let (cx, cy) = (centre.0.round() as i64, centre.1.round() as i64);
    let mut best = f64::MIN;
    for y in (cy - r).max(0)..=(cy + r).min(ny as i64 - 1) {
        for x in (cx - r).max(0)..=(cx + r).min(nx as i64 - 1) {
            if within(x as f64 - centre.0, y as f64 - centre.1, radius_px) {
                best = best.max(img[[y as usize, x as usize]].adu() - background);
            }
        }
    }
    best
}

/// `hypot(dx, dy) <= r`, to the same answer: the squared distance decides wherever it is
/// clear of `r^2` by far more than its rounding (a few ulp against the 1e-9 margin), `hypot`
/// the rest.
#[inline(always)]
fn within(dx: f64, dy: f64, r: f64) -> bool {
    let (d2, r2) = (dx * dx + dy * dy, r * r);
    let margin = 1e-9 * r2;
    if d2 < r2 - margin {
        true
    } else if d2 > r2 + margin {
        false
    } else {
        dx.hypot(dy) <= r
    }
}

/// The sensor's unaberrated PSF on `grid`, moved by `shift_px` (through a pupil tilt, so the
/// reference falls on the pixels exactly as a shifted star would).
pub fn reference_psf(sensor: &Sensor, grid: &FocalGrid, shift_px: (f64, f64)) -> Array2<f64> {
    ShiftedReference::new(sensor, grid).psf(shift_px)
}

/// [`reference_psf`] on one grid for many shifts: the tilt basis and the propagator are made
/// once.
pub struct ShiftedReference<'a> {
    sensor: &'a Sensor,
    tilt: ModeBasis,
    propagator: crate::optics::propagate::Propagator,
    q: f64,
}

impl<'a> ShiftedReference<'a> {
    pub fn new(sensor: &'a Sensor, grid: &FocalGrid) -> Self {
        Self {
            sensor,
            tilt: ModeBasis::zernike(&sensor.grid, &[2, 3]).orthonormalised(&sensor.aperture),
            propagator: sensor.propagator(std::slice::from_ref(grid)),
            q: grid.q,
        }
    }

    /// The reference moved by `shift_px`.
    pub fn psf(&self, shift_px: (f64, f64)) -> Array2<f64> {
        let phase = shift_phase(&self.tilt, self.q, shift_px);
        self.sensor
            .psf_through(&self.propagator, Some(&phase), Optics::Full)
    }
}

/// The pupil tilt (over the orthonormal Noll tip and tilt `tilt`) that moves the image by
/// `shift_px` pixels at `q` pixels per lambda/D: 1 rad RMS of Noll tip moves it 2/pi lambda/D.
fn shift_phase(tilt: &ModeBasis, q: f64, shift_px: (f64, f64)) -> Array2<f64> {
    let k = std::f64::consts::FRAC_PI_2 / q;
    tilt.phase(&[shift_px.0 * k, shift_px.1 * k])
}

/// Strehl of `frame` against `reference` (same grid, same star position `centre`): peak
/// within `radius_px` over the whole array's flux, for each; and `sqrt(-ln S)` (rad).
pub fn strehl(
    frame: &Array2<f64>,
    reference: &Array2<f64>,
    centre: (f64, f64),
    radius_px: f64,
    background: f64,
) -> (f64, f64) {
    let flux = frame.sum() - background * frame.len() as f64;
    marechal(
        (peak(frame, centre, radius_px, background) / flux)
            / (peak(reference, centre, radius_px, 0.0) / reference.sum()),
    )
}

/// `(S, sqrt(-ln S))`, the error 0 for `S >= 1`.
pub fn marechal(s: f64) -> (f64, f64) {
    (s, (-s.ln()).max(0.0).sqrt())
}

/// The reference's peak over its total flux on the detector, as a function of where the star
/// falls inside its pixel: tabulated on an `n x n` lattice of sub-pixel positions and
/// interpolated bilinearly (periodic in whole pixels), so a frame's Strehl costs no
/// propagation.
pub struct ReferenceTable {
    n: usize,
    ratios: Vec<f64>,
    pub radius_px: f64,
    /// The reference's total flux on the detector (Strehl units).
    pub total: f64,
    /// Pixels per lambda0/D.
    pub q: f64,
}

impl ReferenceTable {
    /// `q` pixels per lambda0/D; peaks searched within `radius_px`; `n` sub-pixel steps per
    /// axis; `total`, the reference's whole flux on the detector (the sum of its
    /// [`crate::reduce::stages::Context::detector_psf`]).
    pub fn new(sensor: &Sensor, q: f64, radius_px: f64, n: usize, total: f64) -> Self {
        use rayon::prelude::*;
        let r = radius_px.ceil() as i64 + 2;
        let grid = FocalGrid {
            q,
            x0: -r,
            y0: -r,
            nx: (2 * r + 1) as usize,
            ny: (2 * r + 1) as usize,
        };
        let reference = ShiftedReference::new(sensor, &grid);
        let ratios = (0..n * n)
            .into_par_iter()
            .map(|k| {
                let f = ((k % n) as f64 / n as f64, (k / n) as f64 / n as f64);
                let psf = reference.psf(f);
                peak(&psf, (r as f64 + f.0, r as f64 + f.1), radius_px, 0.0) / total
            })
            .collect();
        Self {
            n,
            ratios,
            radius_px,
            total,
            q,
        }
    }

    /// The reference's peak-over-total for a star at pixel position `at`.
    pub fn ratio(&self, at: (f64, f64)) -> f64 {
        let n = self.n as f64;
        let (fx, fy) = (at.0.rem_euclid(1.0) * n, at.1.rem_euclid(1.0) * n);
        let (ix, iy) = (fx.floor() as usize % self.n, fy.floor() as usize % self.n);
        let (tx, ty) = (fx - fx.floor(), fy - fy.floor());
        let v = |x: usize, y: usize| self.ratios[(y % self.n) * self.n + x % self.n];
        (1.0 - ty) * ((1.0 - tx) * v(ix, iy) + tx * v(ix + 1, iy))
            + ty * ((1.0 - tx) * v(ix, iy + 1) + tx * v(ix + 1, iy + 1))
    }
}

/// The Strehl stage's estimate modelled for a pupil phase: the zeroth order propagated onto
/// a patch of detector pixels around the star, its brightest pixel within the stage's radius
/// over the reference's total, against the reference at the same sub-pixel position. The
/// brightest pixel of a speckled core is brighter than the tip-tilt-free on-axis intensity,
/// so under seeing the estimate runs above the true Strehl; modelling it lets the frames'
/// measured Marechal error be turned into the turbulence that gives it.
pub struct ModelledStrehl<'a> {
    sensor: &'a Sensor,
    table: &'a ReferenceTable,
    grid: FocalGrid,
    half: f64,
    propagator: crate::optics::propagate::Propagator,
    tilt: ModeBasis,
}

impl<'a> ModelledStrehl<'a> {
    pub fn new(sensor: &'a Sensor, table: &'a ReferenceTable) -> Self {
        let r = table.radius_px.ceil() as i64 + 2;
        let grid = FocalGrid {
            q: table.q,
            x0: -r,
            y0: -r,
            nx: (2 * r + 1) as usize,
            ny: (2 * r + 1) as usize,
        };
        Self {
            sensor,
            table,
            propagator: sensor.propagator(std::slice::from_ref(&grid)),
            grid,
            half: r as f64,
            tilt: ModeBasis::zernike(&sensor.grid, &[2, 3]).orthonormalised(&sensor.aperture),
        }
    }

    /// `(S, sigma_S)` as the stage would measure them for pupil phase `opd` (rad), the star
    /// `sub` pixels into its pixel.
    pub fn estimate(&self, opd: &Array2<f64>, sub: (f64, f64)) -> (f64, f64) {
        use crate::optics::propagate::PupilPhase;
        let phase = opd + &shift_phase(&self.tilt, self.grid.q, sub);
        let psf = self
            .propagator
            .intensity(PupilPhase {
                geometric: Some(self.sensor.pupil_phase()),
                opd_rad: Some(&phase),
            })
            .remove(0);
        let at = (self.half + sub.0, self.half + sub.1);
        let ratio = peak(&psf, at, self.table.radius_px, 0.0) / self.table.total;
        marechal(ratio / self.table.ratio(sub))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::Design;
    use num_complex::Complex64;
    use std::path::PathBuf;

    #[test]
    fn the_in_disc_test_answers_as_hypot_does_on_and_near_the_rim() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        // on the rim exactly (3-4-5), a hair inside and outside it, then pixel offsets from
        // arbitrary star positions against the Strehl stage's radii
        let mut cases = vec![
            (3.0, 4.0, 5.0),
            (3.0, 4.0, 5.0 - 1e-15),
            (3.0, 4.0, 5.0 + 1e-15),
        ];
        for _ in 0..200_000 {
            let r: f64 = rng.random_range(1.0..12.0);
            let (cx, cy): (f64, f64) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let (x, y) = (rng.random_range(-13i32..=13), rng.random_range(-13i32..=13));
            cases.push((f64::from(x) - cx, f64::from(y) - cy, r));
        }
        for (dx, dy, r) in cases {
            assert_eq!(within(dx, dy, r), dx.hypot(dy) <= r, "{dx} {dy} {r}");
        }
    }

    #[test]
    fn strehl_of_the_science_psf_follows_the_pupil_strehl() {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/designs/hmws-zernike6.toml");
        let s = Sensor::build(&Design::from_file(&p).unwrap()).unwrap();
        let q = 4.0;
        let grid = FocalGrid {
            q,
            x0: -64,
            y0: -64,
            nx: 129,
            ny: 129,
        };
        let reference = reference_psf(&s, &grid, (0.0, 0.0));
        for (k, a) in [(0usize, 0.2), (0, 0.4), (2, 0.3), (3, -0.35)] {
            let mut c = vec![0.0; 6];
            c[k] = a;
            let phase = s.modal_phase(&c);
            let frame = s.psf(Some(&phase), &grid, Optics::Full);
            let (est, sigma) = strehl(&frame, &reference, (64.0, 64.0), 1.5 * q, 0.0);
            let mut field = Complex64::new(0.0, 0.0);
            for (&p, &w) in phase.iter().zip(s.aperture.iter()) {
                field += w * Complex64::from_polar(1.0, p);
            }
            let truth = (field / s.aperture.sum()).norm_sqr();
            // the copies' share of the light differs a little between aberrated and flat
            // pupils, and light beyond the 32 lambda/D grid is lost: within 0.02
            assert!(
                (est - truth).abs() < 0.02,
                "mode {k}, a = {a}: {est} vs {truth}"
            );
            // Marechal: sqrt(-ln S) ~ the RMS phase for small errors (measured within 0.015)
            assert!(
                (sigma - a.abs()).abs() < 0.03,
                "mode {k}, a = {a}: sigma {sigma}"
            );
        }
    }
}

#[cfg(test)]
mod table_tests {
    use super::*;
    use crate::design::Design;
    use std::path::PathBuf;

    #[test]
    fn the_tabulated_reference_matches_a_direct_propagation_between_lattice_points() {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/designs/hmws-zernike6.toml");
        let s = Sensor::build(&Design::from_file(&p).unwrap()).unwrap();
        let q = 4.0;
        let grid = FocalGrid::detector(q, (64.0, 64.0), (129, 129));
        let total = s.psf(None, &grid, Optics::Full).sum();
        let table = ReferenceTable::new(&s, q, 1.5 * q, 8, total);
        for f in [(0.3, 0.7), (0.55, 0.05)] {
            let psf = reference_psf(&s, &grid, f);
            let direct = peak(&psf, (64.0 + f.0, 64.0 + f.1), 1.5 * q, 0.0) / total;
            let tab = table.ratio((131.0 + f.0, 77.0 + f.1));
            // the peak pixel's value varies smoothly over a pixel: bilinear over 1/8 px steps
            // is good to a few 1e-3 of the ratio
            assert!(
                (tab / direct - 1.0).abs() < 5e-3,
                "{f:?}: {tab} vs {direct}"
            );
        }
    }
}
