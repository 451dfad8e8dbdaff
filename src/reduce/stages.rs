//! The per-frame stages of a reduction, each a thin [`Stage`] over the pure functions of its
//! module: `detrend`, `register`, `photometry`, `jitter` and `strehl`.

use super::detrend;
use super::jitter;
use super::photometry::{copy_discs, disc_fluxes, metric};
use super::register::{frame_shift_in, xcorr_shift, Geometry, Window};
use super::stage::{FrameRecord, Rejection, Stage};
use super::strehl::{marechal, peak, ReferenceTable};
use crate::design::Sensor;
use crate::sensing::ResponseMatrix;
use ndarray::Array2;
use std::sync::Arc;

/// How the electronic offset is found.
#[derive(Debug, Clone, PartialEq)]
pub enum Offset {
    /// A known level (ADU), e.g. the camera's bias plus dark current.
    Fixed(f64),
    /// The median of a border strip this many pixels wide, per frame.
    Border(usize),
}

/// Masked bad pixels: their list and the mask itself.
pub struct BadPixels {
    pub list: Vec<(usize, usize)>,
    pub mask: Array2<bool>,
}

/// Refuses unusable frames, notes saturated pixels, subtracts a dark, repairs bad pixels
/// and sets the frame's offset and total flux.
pub struct Detrend {
    pub label: String,
    pub offset: Offset,
    pub dark: Option<Arc<Array2<f64>>>,
    pub bad_pixels: Option<Arc<BadPixels>>,
    pub saturation_adu: f64,
    /// The share of a frame's flux that the design model puts on each border pixel (its
    /// diffracted light there): taken out of a border offset, which would otherwise count
    /// the star's own light as offset and take it out of every pixel.
    pub halo_per_flux: f64,
}

impl Stage for Detrend {
    fn label(&self) -> &str {
        &self.label
    }

    fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
        let survey = detrend::survey(&f.image, self.saturation_adu);
        if let Some(why) = survey.unusable() {
            return Err(Rejection(why));
        }
        let mut sum = survey.sum;
        f.saturated = survey.saturated;
        if let Some(d) = &self.dark {
            f.image -= &**d;
            sum = f.image.sum();
        }
        if let Some(b) = &self.bad_pixels {
            let before: f64 = b.list.iter().map(|&i| f.image[i]).sum();
            detrend::repair(&mut f.image, &b.list, &b.mask);
            sum += b.list.iter().map(|&i| f.image[i]).sum::<f64>() - before;
        }
        f.background = match self.offset {
            Offset::Fixed(v) => v,
            Offset::Border(w) => detrend::offset_below_halo(
                detrend::border_level(&f.image, w),
                sum,
                f.image.len(),
                self.halo_per_flux,
            ),
        };
        f.flux = sum - f.background * f.image.len() as f64;
        if f.flux <= 0.0 {
            return Err(Rejection("no light above the offset".into()));
        }
        Ok(())
    }
}

/// How a frame's tip-tilt shift is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShiftMethod {
    /// The mask stays where the geometry put it (lab frames without turbulence).
    Fixed,
    /// The zeroth order's centroid.
    Centroid,
    /// The centroid, refined by cross-correlation with the stacked reference image.
    Xcorr,
}

/// Measures the frame's shift against the geometry.
pub struct Register {
    pub label: String,
    pub geometry: Geometry,
    pub method: ShiftMethod,
    /// Offset-subtracted stacked image the cross-correlation compares with.
    pub reference: Option<Arc<Array2<f64>>>,
    /// Frames that moved further than this are rejected (the star left the mask).
    pub max_shift_px: f64,
    /// The centroid window (a disc less any ghosts' discs); its radius also sets the
    /// cross-correlation's patch.
    pub window: Window,
}

impl Stage for Register {
    fn label(&self) -> &str {
        &self.label
    }

    fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
        if self.method == ShiftMethod::Fixed {
            f.shift_px = (0.0, 0.0);
            return Ok(());
        }
        let c = frame_shift_in(&f.image, &self.geometry, &self.window, f.background)
            .ok_or_else(|| Rejection("no zeroth order near the expected position".into()))?;
        f.shift_px = match (&self.reference, self.method) {
            (Some(r), ShiftMethod::Xcorr) => {
                let half = self.window.radius_px.ceil() as usize;
                let centre = self.geometry.offset_px;
                xcorr_shift(&f.image, r, centre, half, c, 2, f.background).unwrap_or(c)
            }
            _ => c,
        };
        let moved = f.shift_px.0.hypot(f.shift_px.1);
        if moved > self.max_shift_px {
            return Err(Rejection(format!(
                "shift of {moved:.1} px exceeds {} px",
                self.max_shift_px
            )));
        }
        Ok(())
    }
}

/// What the photometry and the error analysis share: the sensor and its calibration placed
/// on the detector.
pub struct Model {
    pub sensor: Arc<Sensor>,
    pub rm: Arc<ResponseMatrix>,
    pub geometry: Geometry,
    /// Copy centres in lambda0/D, `[mode 0 +, mode 0 -, ...]`.
    pub positions: Vec<(f64, f64)>,
    pub labels: Vec<String>,
    pub radius_lod: f64,
}

impl Model {
    pub fn new(sensor: Arc<Sensor>, rm: Arc<ResponseMatrix>, geometry: Geometry) -> Self {
        let positions = sensor.aperture_centres_lod();
        let labels = sensor.copies.iter().map(|c| sensor.copy_label(c)).collect();
        let radius_lod = sensor.aperture_radius_lod();
        Self {
            sensor,
            rm,
            geometry,
            positions,
            labels,
            radius_lod,
        }
    }

    fn shift(f: &FrameRecord) -> (f64, f64) {
        if f.shift_px.0.is_finite() && f.shift_px.1.is_finite() {
            f.shift_px
        } else {
            (0.0, 0.0)
        }
    }
}

/// Aperture photometry, the metric and the modal coefficients; flags saturated apertures
/// and metrics outside [-1, 1].
pub struct Photometry {
    pub label: String,
    pub model: Arc<Model>,
}

impl Stage for Photometry {
    fn label(&self) -> &str {
        &self.label
    }

    fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
        let m = &self.model;
        let shift = Model::shift(f);
        f.discs = copy_discs(&m.positions, &m.geometry, shift, m.radius_lod);
        f.fluxes = disc_fluxes(&f.image, &f.discs, 0, 0, f.background);
        f.metric = metric(&f.fluxes);
        f.coeffs = m.rm.reconstruct(&f.metric);
        let r_px = m.radius_lod * m.geometry.scale_px_per_lod + 1.0;
        for (u, label) in m.positions.iter().zip(&m.labels) {
            let p = m.geometry.to_pixel(*u);
            let (cx, cy) = (p.0 + shift.0, p.1 + shift.1);
            let hit = f
                .saturated
                .iter()
                .any(|&(y, x)| (x as f64 - cx).hypot(y as f64 - cy) <= r_px);
            if hit {
                f.flag(format!("saturated aperture {label}"));
            }
        }
        let out_of_range: Vec<String> = m
            .sensor
            .basis
            .ids()
            .iter()
            .zip(&f.metric)
            .filter(|(_, i)| !i.is_finite() || i.abs() > 1.0)
            .map(|(id, i)| format!("|I_{}| = {i:.3} outside [-1, 1]", id.label()))
            .collect();
        for why in out_of_range {
            f.flag(why);
        }
        Ok(())
    }
}

/// The per-frame aperture-mask jitter error.
pub struct Jitter {
    pub label: String,
    pub model: Arc<Model>,
}

impl Stage for Jitter {
    fn label(&self) -> &str {
        &self.label
    }

    fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
        let m = &self.model;
        let shift = Model::shift(f);
        f.jitter = if f.discs.is_empty() {
            jitter::spread(&f.image, &m.sensor, &m.rm, &m.geometry, shift, f.background)
        } else {
            jitter::spread_from(
                &f.image,
                &f.discs,
                &m.sensor,
                &m.rm,
                &m.geometry,
                shift,
                f.background,
            )
        };
        Ok(())
    }
}

/// Peak-over-total Strehl against the tabulated reference and the Marechal error.
pub struct Strehl {
    pub label: String,
    pub geometry: Geometry,
    pub table: Arc<ReferenceTable>,
}

impl Stage for Strehl {
    fn label(&self) -> &str {
        &self.label
    }

    fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
        let shift = Model::shift(f);
        let at = (
            self.geometry.offset_px.0 + shift.0,
            self.geometry.offset_px.1 + shift.1,
        );
        let ratio = peak(&f.image, at, self.table.radius_px, f.background) / f.flux;
        (f.strehl, f.sigma_s) = marechal(ratio / self.table.ratio(at));
        Ok(())
    }
}
