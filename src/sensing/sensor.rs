//! The assembled sensor model: aperture, orthonormal sensing basis, copy layout (checked),
//! binary hologram, optional coronagraph phase (the APP hook), photometry and calibration.

use crate::design::app::{self, App, AppIteration};
use crate::design::config::{ConfigError, Design, ReferenceKind};
use crate::design::hologram;
use crate::design::layout::{self, Copy};
use crate::design::pupil::Pupil;
use crate::optics::focal::FocalGrid;
use crate::optics::grid::PupilGrid;
use crate::optics::modes::ModeBasis;
use crate::optics::propagate::{Band, Propagator, PupilPhase};
use crate::sensing::calibration::{Calibrator, ResponseMatrix};
use crate::sensing::metric::normalised_difference;
use crate::sensing::photometry::{Fluxes, Photometry};
use crate::vectorise::vectorised;
use ndarray::Array2;
use rayon::prelude::*;
use std::sync::OnceLock;

/// A higher-order or cross term near a first-order copy, with its simulated intensity.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NearbyTerm {
    pub term: String,
    pub order: u32,
    pub x_lod: f64,
    pub y_lod: f64,
    pub nearest_copy: String,
    pub distance_lod: f64,
    /// The term's peak relative to a first-order copy peak, measured on the hologram of the
    /// term's modes alone.
    pub relative_to_copy_peak: f64,
    /// That ratio times this design's mean copy peak: the term's expected intensity
    /// (Strehl units).
    pub intensity: f64,
    /// The full design's PSF at the term's location (includes any copy there).
    pub psf_intensity_at_location: f64,
}

/// Which pupil optics a PSF is computed through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Optics {
    /// The bare aperture (the Strehl reference).
    None,
    /// The coronagraph alone (no hologram).
    Coronagraph,
    /// Hologram and coronagraph: the sensor.
    Full,
}

/// A built sensor.
#[derive(Clone)]
pub struct Sensor {
    pub design: Design,
    pub grid: PupilGrid,
    pub aperture: Array2<f64>,
    pub basis: ModeBasis,
    pub carriers: Vec<(f64, f64)>,
    pub copies: Vec<Copy>,
    pub hologram: Array2<f64>,
    coronagraph: Option<Array2<f64>>,
    geometric: Array2<f64>,
    photometry: Photometry,
    band: Band,
    unbiased_scale: f64,
    app: Option<App>,
    /// The wavelength the photometric apertures are placed for (the first of
    /// [`Sensor::observed_in_bins`]' discs) over the design's: copies land `ratio` times
    /// further out, and are `ratio` times wider, than at lambda0.
    observed_ratio: f64,
    /// The geometric phase and the sensed modes on the lit pixels, made on first use.
    lit: OnceLock<LitPupil>,
}

/// The sensor's pupil on its propagator's lit pixels ([`Propagator::lit_values`]).
#[derive(Clone)]
struct LitPupil {
    geometric: Vec<f64>,
    modes: Vec<Vec<f64>>,
}

impl Sensor {
    /// Builds the optics of a design and checks its layout; a copy closer than
    /// `min_separation_lod` to another copy or the zeroth order is an error naming the pairs.
    pub fn build(design: &Design) -> Result<Self, ConfigError> {
        Self::build_reporting(design, &mut |_| {})
    }

    /// As [`Sensor::build`], reporting every APP-optimisation iteration to `report`.
    pub fn build_reporting(
        design: &Design,
        report: &mut dyn FnMut(&AppIteration),
    ) -> Result<Self, ConfigError> {
        let Pupil {
            grid,
            aperture: ap,
            basis,
        } = Pupil::of(design)?;
        let carriers = layout::carrier_positions(&design.layout, design.modes.len());
        let copies = layout::copies(&carriers);
        let label = |c: &Copy| copy_label(design, c);
        let bad = layout::violations(&copies, design.min_separation_lod, label);
        if !bad.is_empty() {
            return Err(ConfigError::Layout {
                file: design.source.clone(),
                min_lod: design.min_separation_lod,
                pairs: bad,
            });
        }
        let h = hologram::interferogram(&grid, &carriers, &design.biases_rad, basis.maps());
        let phi_h = hologram::binary_phase(&h, &ap, design.grating_amplitude_rad);
        let band = Band::monochromatic();
        let centres: Vec<(f64, f64)> = copies.iter().map(|c| c.position_lod).collect();
        let photometry = Photometry::new(
            &centres,
            &vec![design.aperture_radius_lod; centres.len()],
            design.aperture_radius_lod,
            design.sampling_px_per_lod,
            |patches| Propagator::new(grid, ap.clone(), patches, band.clone()),
        );
        let mut sensor = Self {
            design: design.clone(),
            grid,
            aperture: ap,
            basis,
            carriers,
            copies,
            geometric: phi_h.clone(),
            hologram: phi_h,
            coronagraph: None,
            photometry,
            band,
            unbiased_scale: 1.0,
            app: None,
            observed_ratio: 1.0,
            lit: OnceLock::new(),
        };
        sensor.update_unbiased_scale();
        if let Some(spec) = &design.app {
            let app = app::design(
                &grid,
                &sensor.aperture,
                spec,
                Some(&sensor.hologram),
                report,
            );
            sensor = sensor.with_coronagraph(app.phase.clone());
            sensor.app = Some(app);
        }
        Ok(sensor)
    }

    /// Multiplexes a coronagraph phase `phi_c` (radians, geometric) with the hologram:
    /// the pupil becomes `A exp(i (phi_c + phi_h))`.
    pub fn with_coronagraph(mut self, phi_c: Array2<f64>) -> Self {
        self.geometric = &self.hologram + &phi_c;
        self.coronagraph = Some(phi_c);
        self.lit = OnceLock::new();
        self.update_unbiased_scale();
        self
    }

    /// The optimised APP (phase and per-iteration contrast), for designs with one.
    pub fn app(&self) -> Option<&App> {
        self.app.as_ref()
    }

    pub fn coronagraph(&self) -> Option<&Array2<f64>> {
        self.coronagraph.as_ref()
    }

    /// `phi_h + phi_c`: the sensor's whole pupil phase.
    pub fn pupil_phase(&self) -> &Array2<f64> {
        &self.geometric
    }

    /// `a_c`: the coronagraph phase projected on the sensed modes (zeros without one).
    pub fn a_c(&self) -> Vec<f64> {
        match &self.coronagraph {
            Some(c) => self.basis.project(c, &self.aperture),
            None => vec![0.0; self.basis.len()],
        }
    }

    /// The sensor observed at `lambda_nm` instead of its design wavelength. The hologram and
    /// APP are achromatic (geometric) phase, so the biases stay while an aberration's phase
    /// scales as `lambda0 / lambda`; the copies move outward with `lambda / lambda0`, and the
    /// photometric apertures follow them (centres and radius scaled), as apertures placed by
    /// a geometry solved on such frames do.
    pub fn observed_at(self, lambda_nm: f64) -> Self {
        let ratio = lambda_nm / self.design.wavelength_nm;
        if (ratio - 1.0).abs() < 1e-12 {
            return self;
        }
        let band = Band {
            wavelengths: vec![crate::optics::propagate::Wavelength { ratio, weight: 1.0 }],
        };
        self.observed_in_bins(band, &[lambda_nm])
    }

    /// The sensor observed through `band` with photometric apertures placed where the copies
    /// of each wavelength in `discs_nm` land (centres and radius scaled by
    /// `lambda / lambda0`): the bins of a radially dispersed broadband copy, each of which
    /// also collects the neighbouring wavelengths of the band. The fluxes list the bins one
    /// after the other, each as the copies do.
    pub fn observed_in_bins(mut self, band: Band, discs_nm: &[f64]) -> Self {
        let lambda0 = self.design.wavelength_nm;
        let (mut centres, mut radii) = (Vec::new(), Vec::new());
        for &l in discs_nm {
            let ratio = l / lambda0;
            for c in &self.copies {
                centres.push((c.position_lod.0 * ratio, c.position_lod.1 * ratio));
                radii.push(self.design.aperture_radius_lod * ratio);
            }
        }
        self.observed_ratio = discs_nm[0] / lambda0;
        let zeroth = self.design.aperture_radius_lod * self.observed_ratio;
        self.band = band;
        let (grid, ap, band) = (self.grid, self.aperture.clone(), self.band.clone());
        self.photometry = Photometry::new(
            &centres,
            &radii,
            zeroth,
            self.design.sampling_px_per_lod,
            |patches| Propagator::new(grid, ap, patches, band),
        );
        self.lit = OnceLock::new();
        self.update_unbiased_scale();
        self
    }

    fn update_unbiased_scale(&mut self) {
        let f = self.fluxes(None);
        let mean_copy =
            (f.plus.iter().sum::<f64>() + f.minus.iter().sum::<f64>()) / (2 * f.plus.len()) as f64;
        self.unbiased_scale = mean_copy / f.zeroth;
    }

    /// Where `copy`'s photometric aperture is centred (lambda0/D): its carrier position,
    /// scaled to the wavelength the sensor is observed at.
    pub fn aperture_centre_lod(&self, copy: &Copy) -> (f64, f64) {
        let r = self.observed_ratio;
        (copy.position_lod.0 * r, copy.position_lod.1 * r)
    }

    /// Every copy's aperture centre ([`Sensor::aperture_centre_lod`]), in copy order.
    pub fn aperture_centres_lod(&self) -> Vec<(f64, f64)> {
        self.copies
            .iter()
            .map(|c| self.aperture_centre_lod(c))
            .collect()
    }

    /// The wavelength the sensor is observed at over the design's (1 unless
    /// [`Sensor::observed_at`] or [`Sensor::observed_in_bins`] moved it).
    pub fn observed_ratio(&self) -> f64 {
        self.observed_ratio
    }

    /// The photometric apertures' radius (lambda0/D) at the wavelength observed.
    pub fn aperture_radius_lod(&self) -> f64 {
        self.design.aperture_radius_lod * self.observed_ratio
    }

    /// `"Z4+"`-style label of a copy.
    pub fn copy_label(&self, c: &Copy) -> String {
        copy_label(&self.design, c)
    }

    /// The phase map of modal coefficients on the sensed basis.
    pub fn modal_phase(&self, coeffs: &[f64]) -> Array2<f64> {
        self.basis.phase(coeffs)
    }

    /// Aperture fluxes for an aberration given as OPD phase (radians at lambda0).
    pub fn fluxes(&self, opd_rad: Option<&Array2<f64>>) -> Fluxes {
        self.photometry.measure(PupilPhase {
            geometric: Some(&self.geometric),
            opd_rad,
        })
    }

    /// The metric vector `I_k` for an aberration.
    pub fn metric(&self, opd_rad: Option<&Array2<f64>>) -> Vec<f64> {
        self.metric_from_fluxes(&self.fluxes(opd_rad))
    }

    /// The metric vector from measured fluxes.
    pub fn metric_from_fluxes(&self, f: &Fluxes) -> Vec<f64> {
        normalised_difference(f, self.design.metric, f.zeroth * self.unbiased_scale)
    }

    /// The metric for an aberration made of sensed modes.
    pub fn metric_for_modes(&self, coeffs: &[f64]) -> Vec<f64> {
        self.metric_from_fluxes(&self.fluxes_for_modes(coeffs))
    }

    /// Aperture fluxes for an aberration made of sensed modes: [`Self::fluxes`] of
    /// [`Self::modal_phase`], with the phase summed on the lit pixels only.
    pub fn fluxes_for_modes(&self, coeffs: &[f64]) -> Fluxes {
        assert_eq!(
            coeffs.len(),
            self.basis.len(),
            "one coefficient per sensed mode"
        );
        let lit = self.lit.get_or_init(|| {
            let p = self.photometry.propagator();
            LitPupil {
                geometric: p.lit_values(&self.geometric),
                modes: self.basis.maps().iter().map(|m| p.lit_values(m)).collect(),
            }
        });
        let mut opd = vec![0.0; lit.geometric.len()];
        // as ModeBasis::phase: the modes added in order, zero coefficients skipped
        vectorised(
            #[inline(always)]
            || {
                for (c, mode) in coeffs.iter().zip(&lit.modes).filter(|(c, _)| **c != 0.0) {
                    for (o, m) in opd.iter_mut().zip(mode) {
                        *o += c * m;
                    }
                }
            },
        );
        self.photometry.measure_lit(&lit.geometric, &opd)
    }

    /// The simulated calibration with the design's amplitudes (`N * amplitudes + 1`
    /// propagations, in parallel).
    pub fn calibrate(&self) -> ResponseMatrix {
        Calibrator {
            n_modes: self.basis.len(),
            amplitudes_rad: &self.design.calibration_amplitudes_rad,
            condition_limit: self.design.condition_limit,
            reference: self.design.reference,
            a_c: match self.design.reference {
                ReferenceKind::Projection => self.a_c(),
                ReferenceKind::Offset => vec![0.0; self.basis.len()],
            },
        }
        .run(|c| self.metric_for_modes(c))
    }

    /// A propagator of this sensor's aperture, in its band, onto `patches` (Strehl units).
    pub fn propagator(&self, patches: &[FocalGrid]) -> Propagator {
        Propagator::new(self.grid, self.aperture.clone(), patches, self.band.clone())
    }

    /// The focal-plane intensity (Strehl units) on `focal` through the chosen pupil optics.
    pub fn psf(
        &self,
        opd_rad: Option<&Array2<f64>>,
        focal: &FocalGrid,
        optics: Optics,
    ) -> Array2<f64> {
        self.psf_through(
            &self.propagator(std::slice::from_ref(focal)),
            opd_rad,
            optics,
        )
    }

    /// [`Self::psf`] through a propagator made once for many calls ([`Self::propagator`]
    /// on one focal grid).
    pub fn psf_through(
        &self,
        p: &Propagator,
        opd_rad: Option<&Array2<f64>>,
        optics: Optics,
    ) -> Array2<f64> {
        let geometric = match optics {
            Optics::Full => Some(&self.geometric),
            Optics::Coronagraph => self.coronagraph.as_ref(),
            Optics::None => None,
        };
        p.intensity(PupilPhase { geometric, opd_rad }).remove(0)
    }

    /// A centred picture grid holding every copy with a margin.
    pub fn picture_grid(&self) -> FocalGrid {
        let reach = self
            .copies
            .iter()
            .map(|c| c.position_lod.0.abs().max(c.position_lod.1.abs()))
            .fold(0.0, f64::max);
        let half = self.design.picture_half_width_lod.unwrap_or(reach + 4.0);
        FocalGrid::centred(self.design.picture_sampling_px_per_lod, half)
    }

    /// Higher-order and cross-term locations within `min_separation_lod` of a first-order
    /// copy (brightest first). A term often falls on a copy (on an equally spaced circle
    /// `u_i - u_j` can equal `u_m`), so its own strength is measured in isolation: the
    /// hologram of the term's modes alone is propagated and the term's intensity taken
    /// relative to those modes' first-order copy peaks. The full design's PSF value at the
    /// location is reported too.
    pub fn nearby_terms(&self) -> Vec<NearbyTerm> {
        let terms = layout::cross_terms(&self.carriers);
        let near = layout::terms_near_copies(&terms, &self.copies, self.design.min_separation_lod);
        if near.is_empty() {
            return Vec::new();
        }
        let q = self.design.sampling_px_per_lod;
        let point = |pos: (f64, f64)| FocalGrid::patch(q, pos, 0.0);
        let sample = |img: &Array2<f64>, g: &FocalGrid, pos: (f64, f64)| {
            let (j, i) = g.index_of(pos.0, pos.1).expect("patch holds its centre");
            img[[j, i]]
        };
        let peaks_of = |phase: &Array2<f64>, positions: &[(f64, f64)]| -> Vec<f64> {
            let grids: Vec<FocalGrid> = positions.iter().map(|&p| point(p)).collect();
            let p = Propagator::new(self.grid, self.aperture.clone(), &grids, self.band.clone());
            let img = p.intensity(PupilPhase {
                geometric: Some(phase),
                opd_rad: None,
            });
            positions
                .iter()
                .zip(&grids)
                .zip(&img)
                .map(|((&pos, g), im)| sample(im, g, pos))
                .collect()
        };
        let all_copies: Vec<(f64, f64)> = self.copies.iter().map(|c| c.position_lod).collect();
        let mut full_points = all_copies.clone();
        full_points.extend(near.iter().map(|(t, _, _)| t.position_lod));
        let full = peaks_of(&self.geometric, &full_points);
        let copy_peak = full[..all_copies.len()].iter().sum::<f64>() / all_copies.len() as f64;
        let name = |k: usize| self.design.modes[k].to_string();
        let mut out: Vec<NearbyTerm> = near
            .par_iter()
            .enumerate()
            .map(|(k, (t, ci, d))| {
                let modes: Vec<usize> = t.combination.iter().map(|&(m, _)| m).collect();
                let sub = self.sub_hologram(&modes);
                let mut pts: Vec<(f64, f64)> = self
                    .copies
                    .iter()
                    .filter(|c| modes.contains(&c.mode))
                    .map(|c| c.position_lod)
                    .collect();
                pts.push(t.position_lod);
                let v = peaks_of(&sub, &pts);
                let own_peak = v[..v.len() - 1].iter().sum::<f64>() / (v.len() - 1) as f64;
                let relative = v[v.len() - 1] / own_peak;
                NearbyTerm {
                    term: t.describe(name),
                    order: t.order,
                    x_lod: t.position_lod.0,
                    y_lod: t.position_lod.1,
                    nearest_copy: self.copy_label(&self.copies[*ci]),
                    distance_lod: *d,
                    relative_to_copy_peak: relative,
                    intensity: relative * copy_peak,
                    psf_intensity_at_location: full[all_copies.len() + k],
                }
            })
            .collect();
        out.sort_by(|a, b| b.relative_to_copy_peak.total_cmp(&a.relative_to_copy_peak));
        out
    }

    /// The binary hologram (plus coronagraph) of a subset of the sensed modes.
    fn sub_hologram(&self, modes: &[usize]) -> Array2<f64> {
        let carriers: Vec<(f64, f64)> = modes.iter().map(|&m| self.carriers[m]).collect();
        let biases: Vec<f64> = modes.iter().map(|&m| self.design.biases_rad[m]).collect();
        let maps: Vec<Array2<f64>> = modes.iter().map(|&m| self.basis.map(m).clone()).collect();
        let h = hologram::interferogram(&self.grid, &carriers, &biases, &maps);
        let phi = hologram::binary_phase(&h, &self.aperture, self.design.grating_amplitude_rad);
        match &self.coronagraph {
            Some(c) => phi + c,
            None => phi,
        }
    }
}

#[cfg(test)]
mod tests;

fn copy_label(design: &Design, c: &Copy) -> String {
    format!(
        "{}{}",
        design.modes[c.mode],
        if c.sign > 0 { '+' } else { '-' }
    )
}
