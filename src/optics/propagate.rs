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
use ndarray::{Array2, Zip};
use num_complex::Complex64;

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

/// Propagates pupils on one grid and aperture to fixed focal patches in a fixed band, with
/// one cached MFT plan per wavelength.
#[derive(Clone)]
pub struct Propagator {
    grid: PupilGrid,
    amplitude: Array2<f64>,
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
        Self {
            grid,
            amplitude,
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

    /// The complex pupil field at `lambda/lambda0 = ratio`.
    pub fn pupil_field(&self, phase: PupilPhase<'_>, ratio: f64) -> Array2<Complex64> {
        let mut total = match phase.geometric {
            Some(g) => g.clone(),
            None => Array2::zeros(self.amplitude.raw_dim()),
        };
        if let Some(opd) = phase.opd_rad {
            total.scaled_add(1.0 / ratio, opd);
        }
        let mut field = Array2::zeros(self.amplitude.raw_dim());
        Zip::from(&mut field)
            .and(&self.amplitude)
            .and(&total)
            .for_each(|f, &a, &p| {
                if a != 0.0 {
                    *f = Complex64::from_polar(a, p);
                }
            });
        field
    }

    /// Focal intensity (Strehl units) on every patch.
    pub fn intensity(&self, phase: PupilPhase<'_>) -> Vec<Array2<f64>> {
        let mut out: Vec<Array2<f64>> = self
            .patches()
            .iter()
            .map(|g| Array2::zeros((g.ny, g.nx)))
            .collect();
        for (w, plan) in self.band.wavelengths.iter().zip(&self.plans) {
            let fields = plan.forward(&self.pupil_field(phase, w.ratio));
            let scale = self.norm * w.weight / (w.ratio * w.ratio);
            for (acc, e) in out.iter_mut().zip(fields) {
                Zip::from(acc)
                    .and(&e)
                    .for_each(|a, e| *a += scale * e.norm_sqr());
            }
        }
        out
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
