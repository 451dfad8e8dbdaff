//! The stage registry. Every kind a pipeline file may name is one [`Kind`] here, listed in
//! the order a pipeline runs them; a kind's parameters, their checks, the per-frame stage
//! they build and the `frames.parquet` columns it fills all live in the kind's own module.
//! The config reader, the runner and the table writer iterate over [`REGISTRY`]; adding a
//! per-frame stage is its module and one line here.
//!
//! Per-frame stages (`detrend` to `spectral`) build a [`Stage`] from the prepared
//! [`Context`]; whole-archive kinds (`stack`, `focus-fit`, `atmosphere`) only carry their
//! parameters to the analyses in [`crate::reduce::analysis::stacks`], [`crate::reduce::analysis::focus_fit`] and
//! [`crate::reduce::analysis::atmosphere`].

pub mod contrast;
pub mod detrend;
pub mod jitter;
pub mod photometry;
pub mod register;
pub mod spectral;
pub mod strehl;

use crate::optics::focal::FocalGrid;
use crate::reduce::reduction::Setup;
use crate::reduce::stage::{AsAny, FrameRecord, Stage};
use crate::reduce::stages::register::geometry::Geometry;
use crate::sensing::sensor::Optics;
use crate::sensing::Sensor;
use ndarray::Array2;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::collections::HashMap;
use std::fmt::{Debug, Display};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Every stage kind, in the order a pipeline may list them.
pub const REGISTRY: &[Kind] = &[
    detrend::KIND,
    register::KIND,
    photometry::KIND,
    jitter::KIND,
    strehl::KIND,
    contrast::KIND,
    spectral::KIND,
    crate::reduce::analysis::stacks::KIND,
    crate::reduce::analysis::focus_fit::KIND,
    crate::reduce::analysis::atmosphere::KIND,
];

/// One stage kind: its name in pipeline files, how its parameters are read, the columns its
/// results give `frames.parquet`, and the per-frame measures the stacks average and the
/// report plots.
pub struct Kind {
    pub name: &'static str,
    pub parse: fn(toml::Table) -> Result<Box<dyn Params>, Invalid>,
    /// Its `frames.parquet` columns, NaN where the stage did not reach a frame.
    pub columns: fn(&[FrameRecord], &[String]) -> Vec<Column>,
    /// Whether every `frames.parquet` has its columns (the first reductions' stages, so that
    /// every table has them), or only the tables of pipelines that list the kind.
    pub columns_always: bool,
    /// Per-frame scalars whose mean and standard error every stack carries, and which the
    /// report plots against time and `sigma_wfs`.
    pub measures: &'static [Measure],
    /// The units of the table columns this kind writes: `(name, unit)`, a name ending in `*`
    /// standing for every column it begins.
    pub units: &'static [(&'static str, &'static str)],
    /// Whether every pipeline must run it.
    pub required: bool,
}

/// A per-frame scalar a stage measures.
pub struct Measure {
    /// Its column name (`stacks.parquet` has it and `sem_<name>`).
    pub name: &'static str,
    /// Axis title, with its unit.
    pub title: &'static str,
    pub value: fn(&FrameRecord) -> Option<f64>,
    /// Plotted as log10: a quantity spread over decades (the contrast).
    pub log10: bool,
}

impl Debug for Kind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name)
    }
}

/// A named `frames.parquet` column, one value per frame.
pub type Column = (String, Vec<f64>);

/// The unit of a `frames.parquet` or `stacks.parquet` column, from the kind that writes it
/// (the first in the registry's order that claims the name); `time_s` is in seconds, and a
/// column no kind claims has none.
pub fn unit_of(column: &str) -> &'static str {
    let claims = |pattern: &str| match pattern.strip_suffix('*') {
        Some(prefix) => column.starts_with(prefix),
        None => column == pattern,
    };
    if column == "time_s" {
        return "s";
    }
    REGISTRY
        .iter()
        .flat_map(|k| k.units)
        .find(|(pattern, _)| claims(pattern))
        .map_or("", |(_, unit)| unit)
}

/// The kind named `name`.
pub fn kind(name: &str) -> Option<&'static Kind> {
    REGISTRY.iter().find(|k| k.name == name)
}

/// The kinds' names, in order, for messages.
pub fn names() -> String {
    REGISTRY
        .iter()
        .map(|k| k.name)
        .collect::<Vec<_>>()
        .join(", ")
}

/// A kind's place in the registry's order.
pub fn rank(name: &str) -> Option<usize> {
    REGISTRY.iter().position(|k| k.name == name)
}

/// A parameter that cannot be used: its key (within the stage; empty for the stage as a
/// whole), its value as written, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    pub key: String,
    pub value: String,
    pub reason: String,
}

impl Invalid {
    pub fn new(key: &str, value: impl Display, reason: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }

    /// Refuses a value that is not a positive finite number.
    pub fn unless_positive(key: &str, v: f64) -> Result<(), Self> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(Self::new(key, v, "must be a positive number"))
        }
    }
}

/// A value as serialised into `config.json`.
pub trait ToJson {
    fn to_json(&self) -> serde_json::Value;
}

impl<T: Serialize> ToJson for T {
    fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("stage parameters serialise")
    }
}

/// A kind's parameters as read from a `[[stage]]` table: checked, their paths resolved, and
/// (for a per-frame kind) built into a stage.
pub trait Params: Debug + Send + Sync + AsAny + ToJson {
    /// Checks what serde's types cannot say (ranges, combinations).
    fn check(&self) -> Result<(), Invalid> {
        Ok(())
    }

    /// Checks the parameters against the frames' size `(rows, columns)`, before any frame is
    /// reduced.
    fn check_frames(&self, _dims: (usize, usize)) -> Result<(), Invalid> {
        Ok(())
    }

    /// Makes relative paths relative to the pipeline file's folder `base`.
    fn resolve_paths(&mut self, _base: &Path) {}

    /// The images the stage reads (darks, masks), which the pipeline reads for it into
    /// [`Context::images`].
    fn images(&self) -> Vec<&Path> {
        Vec::new()
    }

    /// Whether [`Self::build`] reads [`Context::detector_psf`] (propagated up front, beside
    /// the calibration, when some stage does).
    fn uses_detector_psf(&self) -> bool {
        false
    }

    /// Every file the stage reads besides the frames (its images, responses, geometries).
    fn files(&self) -> Vec<&Path> {
        self.images()
    }

    /// The per-frame stage labelled `label`, checked against the design; `None` for a
    /// whole-archive kind.
    fn build(&self, _label: &str, _ctx: &Context) -> Result<Option<Box<dyn Stage>>, Invalid> {
        Ok(None)
    }
}

/// What a per-frame stage is built from: the run's set-up and the auxiliary images the
/// pipeline read for it (each the mean of its planes, by path).
pub struct Context<'a> {
    pub setup: &'a Setup,
    pub images: &'a Images,
    /// [`Self::detector_psf`], when propagated up front.
    pub detector_psf: Option<Array2<f64>>,
}

impl Context<'_> {
    /// The design's unaberrated PSF, every copy, on the whole detector at the set-up's
    /// geometry (per unit incident flux): propagated once for the stages that read it
    /// (detrend's border halo, the Strehl reference's total), here if it was not up front.
    pub fn detector_psf(&self) -> std::borrow::Cow<'_, Array2<f64>> {
        match &self.detector_psf {
            Some(psf) => std::borrow::Cow::Borrowed(psf),
            None => {
                let s = self.setup;
                std::borrow::Cow::Owned(detector_psf(&s.sensor, &s.geometry, s.dims))
            }
        }
    }
}

/// [`Context::detector_psf`]: `sensor`'s PSF on a detector of `dims` (rows, columns) at
/// `geometry`.
pub fn detector_psf(sensor: &Sensor, geometry: &Geometry, dims: (usize, usize)) -> Array2<f64> {
    let grid = FocalGrid::detector(geometry.scale_px_per_lod, geometry.offset_px, dims);
    sensor.psf(None, &grid, Optics::Full)
}

/// Auxiliary images by path, each the mean of its planes.
pub type Images = HashMap<PathBuf, Arc<Array2<f64>>>;

/// The image read from `path` among `images`.
pub fn image_in(images: &Images, path: &Path) -> Result<Arc<Array2<f64>>, Invalid> {
    images
        .get(path)
        .cloned()
        .ok_or_else(|| Invalid::new("", path.display(), "was not read"))
}

/// Reads a `[[stage]]` table (less `kind`, `label`, `skip` and `save`) into `P`, checked; an
/// error names the key within the stage and its value as written.
pub fn parse<P: Params + DeserializeOwned + 'static>(
    table: toml::Table,
) -> Result<Box<dyn Params>, Invalid> {
    let raw = table.clone();
    let p: P = toml::Value::Table(table).try_into().map_err(|e| {
        // toml says which key failed on a line `in `a.b``, after the message
        let text = e.to_string();
        let key = text
            .lines()
            .find_map(|l| l.strip_prefix("in `").and_then(|k| k.strip_suffix('`')))
            .unwrap_or_default()
            .to_string();
        let value = lookup(&raw, &key).map_or_else(String::new, |v| v.to_string());
        Invalid {
            key,
            value,
            reason: e.message().to_string(),
        }
    })?;
    p.check()?;
    Ok(Box::new(p))
}

/// The value at the dotted `key` of `table`.
fn lookup<'a>(table: &'a toml::Table, key: &str) -> Option<&'a toml::Value> {
    let mut parts = key.split('.');
    let mut v = table.get(parts.next()?)?;
    for p in parts {
        v = v.get(p)?;
    }
    Some(v)
}

/// A kind without `frames.parquet` columns.
pub fn no_columns(_: &[FrameRecord], _: &[String]) -> Vec<Column> {
    Vec::new()
}

/// One value per frame: `value` of the frame's `T`, NaN where the stage left none.
pub fn column<T: 'static>(rows: &[FrameRecord], value: impl Fn(&T) -> f64) -> Vec<f64> {
    rows.iter()
        .map(|r| r.get::<T>().map_or(f64::NAN, &value))
        .collect()
}

/// A setting that is one word or a number, as written in pipeline files.
#[derive(Deserialize)]
#[serde(untagged)]
enum WordOrNumber {
    Number(f64),
    Word(String),
}

/// The turbulence a model of the frames is seen through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Seeing {
    /// The frames' own (their Strehl stage's Marechal error).
    Measured,
    /// None: diffraction-limited.
    None,
    /// A given residual RMS (rad, tip-tilt removed), e.g. from a seeing monitor.
    Rms(f64),
}

impl<'de> Deserialize<'de> for Seeing {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let bad = |v: &dyn Display| {
            serde::de::Error::custom(format!(
                "seeing {v} must be measured, none or a residual RMS in rad"
            ))
        };
        match WordOrNumber::deserialize(d).map_err(|_| bad(&"of this type"))? {
            WordOrNumber::Word(w) if w == "measured" => Ok(Self::Measured),
            WordOrNumber::Word(w) if w == "none" => Ok(Self::None),
            WordOrNumber::Word(w) => match w.parse::<f64>() {
                Ok(v) if v.is_finite() && v >= 0.0 => Ok(Self::Rms(v)),
                _ => Err(bad(&w)),
            },
            WordOrNumber::Number(v) if v.is_finite() && v >= 0.0 => Ok(Self::Rms(v)),
            WordOrNumber::Number(v) => Err(bad(&v)),
        }
    }
}

impl Serialize for Seeing {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Measured => s.serialize_str("measured"),
            Self::None => s.serialize_str("none"),
            Self::Rms(v) => s.serialize_f64(*v),
        }
    }
}

/// Refuses a seeing model without screens.
pub fn check_screens(screens: usize) -> Result<(), Invalid> {
    if screens == 0 {
        return Err(Invalid::new("screens", 0, "must be at least 1"));
    }
    Ok(())
}

#[cfg(test)]
mod tests;
