//! `spectral`: broadband radial spectral binning (paper Sec. 4.3). For each wavelength bin
//! the photometric discs follow the copies out to `u_k lambda / lambda0`, so one frame gives
//! `I_k+-(lambda)` per bin; the whole-archive fit is [`crate::reduce::analysis::spectral::analyse`].
//! Written to `spectral.json`, not to `frames.parquet`.

use crate::reduce::analysis::spectral::bin_centres;
use crate::reduce::reduction::Model;
use crate::reduce::stage::{FrameRecord, Rejection, Stage};
use crate::reduce::stages::photometry::fluxes::{copy_discs, disc_fluxes};
use crate::reduce::stages::register::geometry::Geometry;
use crate::reduce::stages::register::shift_of;
use crate::reduce::stages::{check_screens, no_columns, Context, Invalid, Kind, Params, Seeing};
use crate::with_pixels;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

pub const KIND: Kind = Kind {
    name: "spectral",
    parse: crate::reduce::stages::parse::<SpectralParams>,
    columns: no_columns,
    columns_always: false,
    measures: &[],
    units: &[],
    required: false,
};

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SpectralParams {
    /// The band binned (nm).
    #[serde(default = "default_from")]
    pub from_nm: f64,
    #[serde(default = "default_to")]
    pub to_nm: f64,
    /// Bin width (nm).
    #[serde(default = "default_bin")]
    pub bin_nm: f64,
    /// The bins' model seen through `"measured"` seeing (the frames' RMS Marechal error), a
    /// residual RMS in rad, or `"none"` (diffraction-limited).
    #[serde(default = "default_seeing")]
    pub seeing: Seeing,
    /// Phase screens of the bins' seeing model.
    #[serde(default = "default_spectral_screens")]
    pub screens: usize,
}

fn default_spectral_screens() -> usize {
    16
}
fn default_from() -> f64 {
    550.0
}
fn default_to() -> f64 {
    900.0
}
fn default_bin() -> f64 {
    20.0
}
fn default_seeing() -> Seeing {
    Seeing::Measured
}

impl Params for SpectralParams {
    fn check(&self) -> Result<(), Invalid> {
        check_screens(self.screens)?;
        if !(self.bin_nm > 0.0 && self.from_nm > 0.0 && self.to_nm >= self.from_nm + self.bin_nm) {
            return Err(Invalid::new(
                "bin_nm",
                self.bin_nm,
                "needs 0 < from_nm, and to_nm at least one bin above it",
            ));
        }
        Ok(())
    }

    fn build(&self, label: &str, ctx: &Context) -> Result<Option<Box<dyn Stage>>, Invalid> {
        let s = ctx.setup;
        Ok(Some(Box::new(SpectralBins {
            label: label.into(),
            model: s.model.clone(),
            geometry: Geometry {
                scale_px_per_lod: s.nominal_scale_px_per_lod,
                ..s.geometry
            },
            centres_nm: bin_centres(self.from_nm, self.to_nm, self.bin_nm),
            lambda0_nm: s.sensor.design.wavelength_nm,
        })))
    }
}

/// `I_k+-` per wavelength bin, `[bin][mode]` (ADU).
#[derive(Debug, Clone, PartialEq)]
pub struct BinFluxes(pub Vec<Vec<(f64, f64)>>);

/// The stage.
pub struct SpectralBins {
    pub label: String,
    pub model: Arc<Model>,
    /// The geometry at lambda0: the solved offset and rotation with the nominal scale (the
    /// solved scale belongs to the band's effective wavelength).
    pub geometry: Geometry,
    pub centres_nm: Vec<f64>,
    pub lambda0_nm: f64,
}

impl Stage for SpectralBins {
    fn label(&self) -> &str {
        &self.label
    }

    fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
        let m = &self.model;
        let shift = shift_of(f);
        let bins = self
            .centres_nm
            .iter()
            .map(|&l| {
                let k = l / self.lambda0_nm;
                let at: Vec<(f64, f64)> = m.positions.iter().map(|u| (u.0 * k, u.1 * k)).collect();
                let discs = copy_discs(&at, &self.geometry, shift, m.radius_lod * k);
                with_pixels!(&f.image, img => disc_fluxes(img, &discs, 0, 0, f.background))
            })
            .collect();
        f.put(BinFluxes(bins));
        Ok(())
    }
}
