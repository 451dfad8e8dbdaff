//! Pupil-to-focal-plane propagation, monochromatic and broadband, in Strehl units.
//!
//! A pupil is an amplitude `A`, a geometric phase (achromatic: hologram levels, a
//! geometric-phase APP) and an OPD phase given in radians at lambda0 (scales as
//! `lambda0/lambda`). At wavelength `lambda` the focal coordinate `u` (lambda0/D) samples
//! the spatial frequency `u lambda0/lambda`. Each wavelength carries its weight of photons:
//! its intensity is scaled by `(lambda0/lambda)^2` so its total flux is its weight, and the
//! sum is normalised so that the unaberrated, hologram-free PSF of the same pupil and band
//! peaks at 1.

use super::focal::FocalGrid;
use super::grid::PupilGrid;
use super::mft::Mft;
use super::scratch::with_taken;
use super::trig::sin_cos;
use crate::vectorise::vectorised;
use ndarray::{Array2, Zip};
use num_complex::Complex64;
use std::cell::RefCell;

/// One wavelength of a band: `lambda/lambda0` and its relative photon weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wavelength {
    pub ratio: f64,
    pub weight: f64,
}

/// A list of wavelengths; weights need not be normalised.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    pub wavelengths: Vec<Wavelength>,
}

impl Band {
    /// A single wavelength equal to lambda0.
    pub fn monochromatic() -> Self {
        Self {
            wavelengths: vec![Wavelength {
                ratio: 1.0,
                weight: 1.0,
            }],
        }
    }

    /// Peak of the unaberrated hologram-free PSF before normalisation.
    fn reference_peak(&self) -> f64 {
        self.wavelengths
            .iter()
            .map(|w| w.weight / (w.ratio * w.ratio))
            .sum()
    }
}

/// The phase screens applied in the pupil (radians; `None` = zero).
#[derive(Clone, Copy, Default)]
pub struct PupilPhase<'a> {
    pub geometric: Option<&'a Array2<f64>>,
    pub opd_rad: Option<&'a Array2<f64>>,
}

/// Per-thread work buffers of the pupil field: the lit pixels' angles and their sines and
/// cosines.
#[derive(Default)]
struct FieldWork {
    angles: Vec<f64>,
    sin: Vec<f64>,
    cos: Vec<f64>,
}

/// The per-thread buffers of [`Propagator::intensity`].
#[derive(Default)]
struct Work {
    angles: FieldWork,
    field: Array2<Complex64>,
}

thread_local! {
    static WORK: RefCell<Work> = RefCell::default();
}

/// Propagates pupils on one grid and aperture to fixed focal patches in a fixed band, with
/// one cached MFT plan per wavelength.
#[derive(Clone)]
pub struct Propagator {
    grid: PupilGrid,
    amplitude: Array2<f64>,
    /// Row-major indices of the pixels with non-zero amplitude.
    lit: Vec<usize>,
    band: Band,
    plans: Vec<Mft>,
    norm: f64,
}

impl Propagator {
    pub fn new(grid: PupilGrid, amplitude: Array2<f64>, patches: &[FocalGrid], band: Band) -> Self {
        let plans = band
            .wavelengths
            .iter()
            .map(|w| Mft::new(&grid, patches, 1.0 / w.ratio))
            .collect();
        let sum = amplitude.sum();
        let norm = 1.0 / (sum * sum * band.reference_peak());
        let amplitude = amplitude.as_standard_layout().into_owned();
        let lit = amplitude
            .iter()
            .enumerate()
            .filter(|(_, a)| **a != 0.0)
            .map(|(i, _)| i)
            .collect();
        Self {
            grid,
            amplitude,
            lit,
            band,
            plans,
            norm,
        }
    }

    pub fn grid(&self) -> &PupilGrid {
        &self.grid
    }

    pub fn amplitude(&self) -> &Array2<f64> {
        &self.amplitude
    }

    pub fn patches(&self) -> &[FocalGrid] {
        self.plans[0].grids()
    }

    /// The complex pupil field at `lambda/lambda0 = ratio`: `A exp(i (phi_g + phi_opd /
    /// ratio))`, evaluated on the lit pixels only.
    pub fn pupil_field(&self, phase: PupilPhase<'_>, ratio: f64) -> Array2<Complex64> {
        let mut field = Array2::zeros(self.amplitude.raw_dim());
        let phases = self.gathered(phase);
        WORK.with(|w| {
            self.fill_field(&phases, 1.0 / ratio, &mut field, &mut w.borrow_mut().angles)
        });
        field
    }

    /// The values of `a` (on this pupil grid) at the lit pixels, in the order that
    /// [`Self::intensity_lit`] takes.
    pub fn lit_values(&self, a: &Array2<f64>) -> Vec<f64> {
        assert_eq!(
            a.raw_dim(),
            self.amplitude.raw_dim(),
            "values on the pupil grid"
        );
        self.lit
            .iter()
            .map(|&i| a[[i / a.ncols(), i % a.ncols()]])
            .collect()
    }

    /// Focal intensity (Strehl units) on every patch.
    pub fn intensity(&self, phase: PupilPhase<'_>) -> Vec<Array2<f64>> {
        let (geometric, opd) = self.gathered(phase);
        self.intensity_lit(&geometric, &opd)
    }

    /// [`Self::intensity`] of the phases given on the lit pixels ([`Self::lit_values`]):
    /// `geometric` (radians) and `opd_rad` (radians at lambda0).
    pub fn intensity_lit(&self, geometric: &[f64], opd_rad: &[f64]) -> Vec<Array2<f64>> {
        assert!(
            geometric.len() == self.lit.len() && opd_rad.len() == self.lit.len(),
            "one phase per lit pixel"
        );
        let mut out: Vec<Array2<f64>> = self
            .patches()
            .iter()
            .map(|g| Array2::zeros((g.ny, g.nx)))
            .collect();
        with_taken(&WORK, |work| {
            let mut field = std::mem::take(&mut work.field);
            if field.raw_dim() != self.amplitude.raw_dim() {
                field = Array2::zeros(self.amplitude.raw_dim());
            }
            for (w, plan) in self.band.wavelengths.iter().zip(&self.plans) {
                // the dark pixels of a buffer filled for this pupil stay zero
                field.fill(Complex64::ZERO);
                let phases = (geometric, opd_rad);
                self.fill_field(&phases, 1.0 / w.ratio, &mut field, &mut work.angles);
                let fields = plan.forward(&field);
                let scale = self.norm * w.weight / (w.ratio * w.ratio);
                for (acc, e) in out.iter_mut().zip(fields) {
                    Zip::from(acc)
                        .and(&e)
                        .for_each(|a, e| *a += scale * e.norm_sqr());
                }
            }
            work.field = field;
        });
        out
    }

    /// The geometric and OPD phases at the lit pixels (zero where absent).
    fn gathered(&self, phase: PupilPhase<'_>) -> (Vec<f64>, Vec<f64>) {
        let lit = |a: Option<&Array2<f64>>| match a {
            Some(a) => self.lit_values(a),
            None => vec![0.0; self.lit.len()],
        };
        (lit(phase.geometric), lit(phase.opd_rad))
    }

    /// Writes the lit pixels of `A exp(i (phi_g + inv phi_opd))` into `field`, whose other
    /// pixels are left as they are.
    fn fill_field(
        &self,
        (geometric, opd): &(impl AsRef<[f64]>, impl AsRef<[f64]>),
        inv: f64,
        field: &mut Array2<Complex64>,
        work: &mut FieldWork,
    ) {
        let FieldWork { angles, sin, cos } = work;
        let (geometric, opd) = (geometric.as_ref(), opd.as_ref());
        angles.resize(geometric.len(), 0.0);
        sin.resize(angles.len(), 0.0);
        cos.resize(angles.len(), 0.0);
        vectorised(
            #[inline(always)]
            || {
                for ((a, g), o) in angles.iter_mut().zip(geometric).zip(opd) {
                    *a = g + inv * o;
                }
            },
        );
        sin_cos(angles, sin, cos);
        let amplitude = self.amplitude.as_slice().expect("standard layout");
        let out = field.as_slice_mut().expect("standard layout");
        for ((&i, s), c) in self.lit.iter().zip(&*sin).zip(&*cos) {
            out[i] = Complex64::new(amplitude[i] * c, amplitude[i] * s);
        }
    }

    /// Total focal-plane flux (Strehl units x (lambda0/D)^2) of an unaberrated pupil: the
    /// denominator of encircled-energy fractions. By Parseval it is `N^2 sum A^2 / (sum A)^2`
    /// for a monochromatic pupil, summed over the band with the same weights.
    pub fn total_flux(&self) -> f64 {
        let n2 = (self.grid.n() * self.grid.n()) as f64;
        let sum = self.amplitude.sum();
        let sum2 = self.amplitude.mapv(|a| a * a).sum();
        let band_flux: f64 = self.band.wavelengths.iter().map(|w| w.weight).sum();
        n2 * sum2 / (sum * sum) * band_flux / self.band.reference_peak()
    }
}
