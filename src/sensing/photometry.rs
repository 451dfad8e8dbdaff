//! Simulated aperture photometry: the flux inside a disc (default radius 1.22 lambda/D) at
//! every first-order copy and at the zeroth order, computed on small focal patches only.

use crate::optics::focal::FocalGrid;
use crate::optics::propagate::{Propagator, PupilPhase};
use ndarray::{Array2, Zip};

/// Sub-samples per pixel side for the fractional disc weights.
const DISC_SUBSAMPLING: usize = 16;

/// Fluxes (Strehl units x (lambda0/D)^2) in the photometric apertures.
#[derive(Debug, Clone, PartialEq)]
pub struct Fluxes {
    /// `I_k+` per sensed mode.
    pub plus: Vec<f64>,
    /// `I_k-` per sensed mode.
    pub minus: Vec<f64>,
    /// The zeroth-order (science) PSF core.
    pub zeroth: f64,
    /// The zeroth-order intensity on axis (Strehl units): the science PSF's Strehl ratio
    /// times the zeroth-order transmission.
    pub zeroth_peak: f64,
}

impl Fluxes {
    /// `(I_k+, I_k-)` per mode (or per bin and mode).
    pub fn pairs(&self) -> Vec<(f64, f64)> {
        self.plus
            .iter()
            .copied()
            .zip(self.minus.iter().copied())
            .collect()
    }
}

/// Photometric apertures at fixed focal positions, with a propagator that evaluates only
/// their neighbourhoods.
#[derive(Clone)]
pub struct Photometry {
    propagator: Propagator,
    weights: Vec<Array2<f64>>,
    n_modes: usize,
    axis: (usize, usize),
}

impl Photometry {
    /// `centres` lists `[mode 0 +, mode 0 -, mode 1 +, ...]` with one disc radius each
    /// (`radii_lod`); the zeroth order is added last with `zeroth_radius_lod`. `make` builds
    /// the propagator for the given patches.
    pub fn new(
        centres: &[(f64, f64)],
        radii_lod: &[f64],
        zeroth_radius_lod: f64,
        q: f64,
        make: impl FnOnce(&[FocalGrid]) -> Propagator,
    ) -> Self {
        assert!(centres.len() % 2 == 0, "copies come in +/- pairs");
        assert_eq!(centres.len(), radii_lod.len(), "one radius per disc");
        let mut all: Vec<((f64, f64), f64)> = centres
            .iter()
            .copied()
            .zip(radii_lod.iter().copied())
            .collect();
        all.push(((0.0, 0.0), zeroth_radius_lod));
        let patches: Vec<FocalGrid> = all
            .iter()
            .map(|&(c, r)| FocalGrid::patch(q, c, r))
            .collect();
        let weights = patches
            .iter()
            .zip(&all)
            .map(|(g, &(c, r))| g.disc_weights(c, r, DISC_SUBSAMPLING) * g.pixel_area())
            .collect();
        let axis = patches[centres.len()]
            .index_of(0.0, 0.0)
            .expect("zeroth-order patch holds the axis");
        Self {
            axis,
            propagator: make(&patches),
            weights,
            n_modes: centres.len() / 2,
        }
    }

    pub fn propagator(&self) -> &Propagator {
        &self.propagator
    }

    /// Propagates `phase` and integrates every aperture.
    pub fn measure(&self, phase: PupilPhase<'_>) -> Fluxes {
        self.integrate(&self.propagator.intensity(phase))
    }

    /// [`Self::measure`] of phases given on the propagator's lit pixels
    /// ([`Propagator::intensity_lit`]).
    pub fn measure_lit(&self, geometric: &[f64], opd_rad: &[f64]) -> Fluxes {
        self.integrate(&self.propagator.intensity_lit(geometric, opd_rad))
    }

    /// Integrates precomputed patch intensities (same order as the patches).
    pub fn integrate(&self, patches: &[Array2<f64>]) -> Fluxes {
        let flux: Vec<f64> = patches
            .iter()
            .zip(&self.weights)
            .map(|(img, w)| {
                let mut s = 0.0;
                Zip::from(img).and(w).for_each(|&i, &w| s += i * w);
                s
            })
            .collect();
        Fluxes {
            plus: (0..self.n_modes).map(|k| flux[2 * k]).collect(),
            minus: (0..self.n_modes).map(|k| flux[2 * k + 1]).collect(),
            zeroth: flux[2 * self.n_modes],
            zeroth_peak: patches[2 * self.n_modes][self.axis],
        }
    }
}
