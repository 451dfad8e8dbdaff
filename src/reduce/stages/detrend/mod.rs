//! `detrend`: refuses unusable frames, flags frames with saturated pixels that are not masked
//! as bad, subtracts a dark, repairs bad pixels and sets the frame's offset and total flux.
//! Column: `flux` (ADU above the offset).

pub mod level;
pub mod trimmed;

use crate::reduce::outliers::{FluxOutliers, MIN_FRAMES};
use crate::reduce::stage::{FrameRecord, Rejection, Stage};
use crate::reduce::stages::{column, Column, Context, Images, Invalid, Kind, Params};
use crate::with_pixels;
use ndarray::Array2;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub const KIND: Kind = Kind {
    name: "detrend",
    parse: crate::reduce::stages::parse::<DetrendParams>,
    columns,
    columns_always: true,
    measures: &[],
    units: &[("flux", "ADU")],
    required: true,
};

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DetrendParams {
    /// `"border"` (per-frame median of the border strip) or a level in ADU.
    #[serde(default)]
    pub offset: OffsetSetting,
    /// Width of the border strip (px).
    #[serde(default = "default_border")]
    pub border_px: usize,
    /// Pixels at or above this level (ADU) are saturated.
    #[serde(default = "default_saturation")]
    pub saturation_adu: f64,
    /// A dark frame (bias included) in ADU: a 2-D image or a cube that is averaged.
    pub dark: Option<PathBuf>,
    /// A bad-pixel mask: non-zero marks a bad pixel.
    pub bad_pixels: Option<PathBuf>,
    /// Robust standard deviations of `ln flux` from its block's median beyond which a frame
    /// is flagged (0: no flux-outlier test); see [`crate::reduce::outliers`].
    #[serde(default = "default_outlier_sigma")]
    pub flux_outlier_sigma: f64,
    /// Least relative flux deviation flagged as an outlier.
    #[serde(default = "default_outlier_fraction")]
    pub flux_outlier_fraction: f64,
    /// Frames per block the flux-outlier test compares a frame with.
    #[serde(default = "default_outlier_frames")]
    pub flux_outlier_frames: usize,
}

fn default_border() -> usize {
    8
}
fn default_outlier_sigma() -> f64 {
    5.0
}
fn default_outlier_fraction() -> f64 {
    0.05
}
fn default_outlier_frames() -> usize {
    64
}

impl DetrendParams {
    /// The flux-outlier test these parameters ask for, if any.
    pub fn flux_outliers(&self) -> Option<FluxOutliers> {
        (self.flux_outlier_sigma > 0.0).then_some(FluxOutliers {
            sigma: self.flux_outlier_sigma,
            fraction: self.flux_outlier_fraction,
            frames: self.flux_outlier_frames,
        })
    }
}
fn default_saturation() -> f64 {
    65535.0
}

/// How the pipeline file gives the electronic offset.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum OffsetSetting {
    /// The median of the border strip, per frame.
    #[default]
    Border,
    /// A known level (ADU).
    Level(f64),
}

impl<'de> Deserialize<'de> for OffsetSetting {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match crate::reduce::stages::WordOrNumber::deserialize(d) {
            Ok(crate::reduce::stages::WordOrNumber::Word(w)) if w == "border" => Ok(Self::Border),
            Ok(crate::reduce::stages::WordOrNumber::Number(v)) if v.is_finite() => {
                Ok(Self::Level(v))
            }
            _ => Err(serde::de::Error::custom(
                "must be \"border\" or a level in ADU",
            )),
        }
    }
}

impl Serialize for OffsetSetting {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Border => s.serialize_str("border"),
            Self::Level(v) => s.serialize_f64(*v),
        }
    }
}

impl Params for DetrendParams {
    fn check(&self) -> Result<(), Invalid> {
        Invalid::unless_positive("saturation_adu", self.saturation_adu)?;
        if !(self.flux_outlier_sigma >= 0.0 && self.flux_outlier_sigma.is_finite()) {
            return Err(Invalid::new(
                "flux_outlier_sigma",
                self.flux_outlier_sigma,
                "must be 0 (no test) or a positive number of standard deviations",
            ));
        }
        if !(self.flux_outlier_fraction >= 0.0 && self.flux_outlier_fraction.is_finite()) {
            return Err(Invalid::new(
                "flux_outlier_fraction",
                self.flux_outlier_fraction,
                "must be a relative deviation of 0 or more",
            ));
        }
        if self.flux_outlier_frames < MIN_FRAMES {
            return Err(Invalid::new(
                "flux_outlier_frames",
                self.flux_outlier_frames,
                format!("a block needs at least {MIN_FRAMES} frames for a robust median"),
            ));
        }
        if self.offset == OffsetSetting::Border && self.border_px == 0 {
            return Err(Invalid::new(
                "border_px",
                0,
                "a border offset needs a strip at least 1 px wide",
            ));
        }
        Ok(())
    }

    fn check_frames(&self, dims: (usize, usize)) -> Result<(), Invalid> {
        // the strip on both sides of the narrower axis must leave the frame's middle half
        if self.offset == OffsetSetting::Border && 4 * self.border_px > dims.0.min(dims.1) {
            return Err(Invalid::new(
                "border_px",
                self.border_px,
                format!(
                    "a border strip this wide covers more than half of a {} x {} px frame, star included",
                    dims.1, dims.0
                ),
            ));
        }
        Ok(())
    }

    fn resolve_paths(&mut self, base: &Path) {
        self.dark = self.dark.take().map(|d| base.join(d));
        self.bad_pixels = self.bad_pixels.take().map(|d| base.join(d));
    }

    fn images(&self) -> Vec<&Path> {
        self.dark
            .iter()
            .chain(&self.bad_pixels)
            .map(|p| p.as_path())
            .collect()
    }

    fn uses_detector_psf(&self) -> bool {
        self.offset == OffsetSetting::Border
    }

    fn build(&self, label: &str, ctx: &Context) -> Result<Option<Box<dyn Stage>>, Invalid> {
        let mut d = Detrend::new(label, self, ctx.images)?;
        if let Offset::Border(w) = d.offset {
            // the design's diffracted light in the strip, per unit of the frame's light
            let psf = ctx.detector_psf();
            d.halo_per_flux = level::border_level(&psf, w) / psf.sum();
        }
        Ok(Some(Box::new(d)))
    }
}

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

impl BadPixels {
    /// The pixels where `map` is non-zero.
    pub fn from_map(map: &Array2<f64>) -> Self {
        let mask = map.mapv(|v| v != 0.0);
        let list = mask
            .indexed_iter()
            .filter(|(_, &b)| b)
            .map(|(i, _)| i)
            .collect();
        Self { list, mask }
    }
}

/// The detrended frame's total light above the offset (ADU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Flux(pub f64);

/// The frame's pixels at or above the saturation level, `(row, column)`.
pub struct Saturated(pub Vec<(usize, usize)>);

/// The stage.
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

impl Detrend {
    /// The stage as `p` gives it, before the geometry is known (no halo correction): the
    /// set-up detrends the frames it solves the geometry on with it.
    pub fn new(label: &str, p: &DetrendParams, images: &Images) -> Result<Self, Invalid> {
        let image = |path: &Option<PathBuf>| {
            path.as_deref()
                .map(|p| crate::reduce::stages::image_in(images, p))
                .transpose()
        };
        Ok(Self {
            label: label.into(),
            offset: match p.offset {
                OffsetSetting::Level(v) => Offset::Fixed(v),
                OffsetSetting::Border => Offset::Border(p.border_px),
            },
            dark: image(&p.dark)?,
            bad_pixels: image(&p.bad_pixels)?.map(|m| Arc::new(BadPixels::from_map(&m))),
            saturation_adu: p.saturation_adu,
            halo_per_flux: 0.0,
        })
    }
}

impl Stage for Detrend {
    fn label(&self) -> &str {
        &self.label
    }

    fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
        let sat = self.saturation_adu;
        let survey = match f.summary {
            Some(s) => with_pixels!(&f.image, img => level::survey_summarised(img, s, sat)),
            None => with_pixels!(&f.image, img => level::survey(img, sat)),
        };
        if let Some(why) = survey.unusable() {
            return Err(Rejection(why));
        }
        let mut sum = survey.sum;
        let mut saturated = survey.saturated;
        if let Some(b) = &self.bad_pixels {
            // a masked pixel is repaired from its neighbours below: its level feeds nothing
            saturated.retain(|&i| !b.mask[i]);
        }
        if !saturated.is_empty() {
            // every pixel feeds the frame's flux (and so every normalised quantity): a clipped
            // or impossible level there makes them wrong by an unknown amount
            let top = saturated
                .iter()
                .map(|&i| f.image.at(i))
                .fold(f64::MIN, f64::max);
            let (y, x) = saturated[0];
            f.flag(format!(
                "{} pixels at or above saturation_adu {} (up to {top} ADU, first at x {x}, y {y})",
                saturated.len(),
                self.saturation_adu
            ));
        }
        f.put_scratch(Saturated(saturated));
        if let Some(d) = &self.dark {
            let img = f.image.make_f64();
            *img -= &**d;
            sum = img.sum();
        }
        if let Some(b) = &self.bad_pixels {
            let img = f.image.make_f64();
            let before: f64 = b.list.iter().map(|&i| img[i]).sum();
            level::repair(img, &b.list, &b.mask);
            sum += b.list.iter().map(|&i| img[i]).sum::<f64>() - before;
        }
        let n = f.image.len();
        f.background = match self.offset {
            Offset::Fixed(v) => v,
            Offset::Border(w) => level::offset_below_halo(
                with_pixels!(&f.image, img => level::border_level(img, w)),
                sum,
                n,
                self.halo_per_flux,
            ),
        };
        let flux = sum - f.background * n as f64;
        f.put(Flux(flux));
        if flux <= 0.0 {
            return Err(Rejection("no light above the offset".into()));
        }
        Ok(())
    }
}

fn columns(rows: &[FrameRecord], _: &[String]) -> Vec<Column> {
    vec![("flux".into(), column(rows, |f: &Flux| f.0))]
}
