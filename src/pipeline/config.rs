//! Pipeline files: a design, default inputs, and an ordered list of labelled stages with
//! their parameters, `skip` and `save`. Command-line `--set LABEL.KEY=VALUE` and
//! `--skip LABEL` are applied to the parsed file before it is checked, so they win.
//! Unknown keys, unknown stage kinds and impossible values are errors naming the file, the
//! key and the value.

use super::PipelineError;
pub use crate::reduce::analysis::atmosphere::AtmosphereParams;
pub use crate::reduce::analysis::focus_fit::FocusFitParams;
pub use crate::reduce::analysis::stacks::StackParams;
pub use crate::reduce::stages::detrend::DetrendParams;
pub use crate::reduce::stages::jitter::JitterParams;
pub use crate::reduce::stages::photometry::PhotometryParams;
pub use crate::reduce::stages::register::{KnownGeometry, RegisterParams};
pub use crate::reduce::stages::spectral::SpectralParams;
pub use crate::reduce::stages::strehl::StrehlParams;
use crate::reduce::stages::{self, Invalid, Kind, Params};
use serde::ser::SerializeMap;
use serde::{Serialize, Serializer};
use std::path::{Path, PathBuf};

/// The scale and rotation of a reduction's `geometry.json` at `path`, without its offset.
pub fn read_scale_and_rotation(path: &Path) -> Result<KnownGeometry, PipelineError> {
    let input = |message: String| PipelineError::Input {
        path: path.display().to_string(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| input(format!("cannot read: {e}")))?;
    let g: crate::products::schema::GeometryJson = crate::io::json::from_text(&text)
        .map_err(|e| input(format!("not a reduction's geometry.json: {e}")))?;
    Ok(KnownGeometry {
        scale_px_per_lod: g.scale_px_per_lod,
        rotation_deg: g.rotation_deg,
        offset_px: None,
        frame_px: None,
    })
}

/// One `[[stage]]` entry.
#[derive(Debug)]
pub struct StageSpec {
    pub label: String,
    pub skip: bool,
    /// Whether the stage's own products (tables, plots) are written.
    pub save: bool,
    pub kind: &'static Kind,
    pub params: Box<dyn Params>,
}

impl StageSpec {
    /// The parameters, if they are a `P`.
    pub fn params<P: 'static>(&self) -> Option<&P> {
        (*self.params).as_any().downcast_ref::<P>()
    }
}

/// `{label, skip, save, kind, <the parameters>}`, as `config.json` holds it.
impl Serialize for StageSpec {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let params = match self.params.to_json() {
            serde_json::Value::Object(m) => m,
            _ => serde_json::Map::new(),
        };
        let mut m = s.serialize_map(Some(params.len() + 4))?;
        m.serialize_entry("label", &self.label)?;
        m.serialize_entry("skip", &self.skip)?;
        m.serialize_entry("save", &self.save)?;
        m.serialize_entry("kind", self.kind.name)?;
        for (k, v) in &params {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

/// A checked pipeline.
#[derive(Debug, Serialize)]
pub struct PipelineConfig {
    pub name: String,
    pub description: String,
    /// The design file (resolved against the pipeline file's folder).
    pub design: PathBuf,
    /// Default inputs (resolved likewise); `--input` replaces them.
    pub inputs: Vec<PathBuf>,
    pub chunk_frames: usize,
    /// The observing wavelength (nm) the design model is evaluated at; the design's own
    /// wavelength when not given.
    pub wavelength_nm: Option<f64>,
    /// Also write CSV copies of the tables.
    pub csv: bool,
    /// The `FILTER` header the inputs must carry, when given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub filter: Option<String>,
    pub stages: Vec<StageSpec>,
    #[serde(skip)]
    pub file: String,
    /// Whether inputs whose `DESIGN`, `FILTER` or `SAMPLING` header disagrees with the
    /// pipeline are reduced all the same (`--ignore-headers`).
    #[serde(skip)]
    pub ignore_headers: bool,
}

/// Command-line changes to a pipeline file.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// `(label, key, value)`; the value is read as TOML (a bare word is a string).
    pub set: Vec<(String, String, String)>,
    pub skip: Vec<String>,
}

impl PipelineConfig {
    /// The files the stages read besides the frames: darks, bad-pixel maps, responses and
    /// geometries.
    pub fn auxiliary_files(&self) -> Vec<&Path> {
        self.stages.iter().flat_map(|s| s.params.files()).collect()
    }

    pub fn from_file(path: &Path, overrides: &Overrides) -> Result<Self, PipelineError> {
        let file = path.display().to_string();
        let form = "the form is `cmws reduce PIPELINE.toml --input ARCHIVE... --out DIR`";
        let refuse = |message: String| PipelineError::Config {
            file: file.clone(),
            message,
        };
        if path.is_dir() {
            return Err(refuse(format!(
                "is a folder, not a pipeline file (TOML); {form}"
            )));
        }
        let bytes = std::fs::read(path).map_err(|e| refuse(format!("cannot read: {e}")))?;
        let text = String::from_utf8(bytes).map_err(|e| {
            let what = if e.as_bytes().starts_with(b"SIMPLE  =") {
                "a FITS file"
            } else {
                "not text"
            };
            refuse(format!("{what}, not a pipeline file (TOML); {form}"))
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::from_toml(&text, &file, base, overrides)
    }

    pub fn from_toml(
        text: &str,
        file: &str,
        base: &Path,
        overrides: &Overrides,
    ) -> Result<Self, PipelineError> {
        let parse = |message: String| PipelineError::Config {
            file: file.to_string(),
            message,
        };
        let invalid =
            |key: &str, value: &dyn std::fmt::Display, reason: &str| PipelineError::Invalid {
                file: file.to_string(),
                key: key.to_string(),
                value: value.to_string(),
                reason: reason.to_string(),
            };
        let mut root: toml::Table =
            toml::from_str(text).map_err(|e| parse(e.to_string().trim_end().to_string()))?;
        let mut stage_tables: Vec<toml::Table> = match root.remove("stage") {
            Some(toml::Value::Array(a)) => a
                .into_iter()
                .map(|v| match v {
                    toml::Value::Table(t) => Ok(t),
                    other => Err(invalid("stage", &other, "must be a [[stage]] table")),
                })
                .collect::<Result<_, _>>()?,
            Some(other) => return Err(invalid("stage", &other, "must be [[stage]] tables")),
            None => return Err(invalid("stage", &"(missing)", "a pipeline needs stages")),
        };
        let text_of =
            |t: &mut toml::Table, key: &str, at: &str| -> Result<Option<String>, PipelineError> {
                match t.remove(key) {
                    None => Ok(None),
                    Some(toml::Value::String(s)) => Ok(Some(s)),
                    Some(v) => Err(invalid(&format!("{at}{key}"), &v, "must be a string")),
                }
            };
        let labels: Vec<String> = stage_tables
            .iter()
            .filter_map(|t| t.get("label").or_else(|| t.get("kind")))
            .filter_map(|v| v.as_str().map(str::to_string))
            .collect();
        let no_label = format!("no stage has this label (labels: {})", labels.join(", "));
        // command-line settings go into the raw stage tables, so they are checked like the file
        for (label, key, value) in &overrides.set {
            let t = stage_tables
                .iter_mut()
                .find(|t| {
                    t.get("label")
                        .or_else(|| t.get("kind"))
                        .and_then(|v| v.as_str())
                        == Some(label.as_str())
                })
                .ok_or_else(|| invalid(&format!("--set {label}.{key}"), value, &no_label))?;
            let v: toml::Value = toml::from_str::<toml::Table>(&format!("v = {value}"))
                .ok()
                .and_then(|mut t| t.remove("v"))
                .unwrap_or_else(|| toml::Value::String(value.clone()));
            t.insert(key.clone(), v);
        }
        let mut stages = Vec::new();
        for (i, mut t) in stage_tables.into_iter().enumerate() {
            let at = format!("stage[{i}].");
            let kind = text_of(&mut t, "kind", &at)?.ok_or_else(|| {
                invalid(
                    &format!("{at}kind"),
                    &"(missing)",
                    "every stage needs a kind",
                )
            })?;
            let label = text_of(&mut t, "label", &at)?.unwrap_or_else(|| kind.clone());
            let flag = |t: &mut toml::Table, key: &str, default: bool| match t.remove(key) {
                None => Ok(default),
                Some(toml::Value::Boolean(b)) => Ok(b),
                Some(v) => Err(invalid(&format!("{at}{key}"), &v, "must be true or false")),
            };
            let skip = flag(&mut t, "skip", false)? || overrides.skip.contains(&label);
            let save = flag(&mut t, "save", true)?;
            let kind = stages::kind(&kind).ok_or_else(|| {
                invalid(
                    &format!("{at}kind"),
                    &kind,
                    &format!("unknown stage kind (known: {})", stages::names()),
                )
            })?;
            let set = |k: &str| {
                overrides
                    .set
                    .iter()
                    .find(|(l, key, _)| *l == label && key == k)
            };
            let named = |e: Invalid| match e.key.as_str() {
                k if set(k).is_some() => {
                    let (l, key, value) = set(k).expect("found");
                    PipelineError::Setting {
                        file: file.to_string(),
                        setting: format!("{l}.{key}={value}"),
                        reason: e.reason,
                    }
                }
                "" if e.value.is_empty() => {
                    parse(format!("stage `{label}` ({}): {}", kind.name, e.reason))
                }
                "" => invalid(&label, &e.value, &e.reason),
                k => invalid(&format!("{label}.{k}"), &e.value, &e.reason),
            };
            let mut params = (kind.parse)(t).map_err(named)?;
            params.resolve_paths(base);
            geometry_read_from(params.as_mut(), &label, &invalid)?;
            if stages.iter().any(|s: &StageSpec| s.label == label) {
                return Err(invalid(
                    &format!("{at}label"),
                    &label,
                    "labels must be unique",
                ));
            }
            stages.push(StageSpec {
                label,
                skip,
                save,
                kind,
                params,
            });
        }
        for s in &overrides.skip {
            if !stages.iter().any(|t| &t.label == s) {
                return Err(invalid("--skip", s, &no_label));
            }
        }
        let name = text_of(&mut root, "name", "")?
            .ok_or_else(|| invalid("name", &"(missing)", "a pipeline needs a name"))?;
        let description = text_of(&mut root, "description", "")?.unwrap_or_default();
        let design = base.join(
            text_of(&mut root, "design", "")?
                .ok_or_else(|| invalid("design", &"(missing)", "the sensor design file"))?,
        );
        let inputs = match root.remove("inputs") {
            None => Vec::new(),
            Some(toml::Value::Array(a)) => a
                .into_iter()
                .map(|v| match v {
                    toml::Value::String(s) => Ok(base.join(s)),
                    v => Err(invalid("inputs", &v, "must be a list of paths")),
                })
                .collect::<Result<_, _>>()?,
            Some(v) => return Err(invalid("inputs", &v, "must be a list of paths")),
        };
        let chunk_frames = match root.remove("chunk_frames") {
            None => 32,
            Some(toml::Value::Integer(n)) if n > 0 => n as usize,
            Some(v) => return Err(invalid("chunk_frames", &v, "must be a positive integer")),
        };
        let wavelength_nm = match root.remove("wavelength_nm") {
            None => None,
            Some(toml::Value::Float(v)) if v.is_finite() && v > 0.0 => Some(v),
            Some(toml::Value::Integer(v)) if v > 0 => Some(v as f64),
            Some(v) => return Err(invalid("wavelength_nm", &v, "must be a positive number")),
        };
        let csv = match root.remove("csv") {
            None => false,
            Some(toml::Value::Boolean(b)) => b,
            Some(v) => return Err(invalid("csv", &v, "must be true or false")),
        };
        let filter = text_of(&mut root, "filter", "")?;
        if let Some(k) = root.keys().next() {
            return Err(parse(format!(
                "unknown key `{k}` (known: name, description, design, inputs, chunk_frames, wavelength_nm, csv, filter, stage)"
            )));
        }
        let cfg = Self {
            name,
            description,
            design,
            inputs,
            chunk_frames,
            wavelength_nm,
            csv,
            filter,
            stages,
            file: file.to_string(),
            ignore_headers: false,
        };
        cfg.check(&invalid)?;
        Ok(cfg)
    }

    fn check(
        &self,
        invalid: &dyn Fn(&str, &dyn std::fmt::Display, &str) -> PipelineError,
    ) -> Result<(), PipelineError> {
        let mut last = 0;
        for s in &self.stages {
            let rank = stages::rank(s.kind.name).unwrap_or(0);
            if rank < last {
                return Err(invalid(
                    &format!("{}.kind", s.label),
                    &s.kind.name,
                    &format!("stages must run in the order {}", stages::names()),
                ));
            }
            last = rank;
        }
        for needed in stages::REGISTRY.iter().filter(|k| k.required) {
            if !self
                .stages
                .iter()
                .any(|s| s.kind.name == needed.name && !s.skip)
            {
                return Err(invalid(
                    "stage",
                    &needed.name,
                    "every pipeline runs this stage",
                ));
            }
        }
        Ok(())
    }

    /// The stage of `kind` that runs, if any.
    pub fn stage(&self, kind: &str) -> Option<&StageSpec> {
        self.stages.iter().find(|s| !s.skip && s.kind.name == kind)
    }

    /// The parameters of the running stage whose parameters are a `P`, if any.
    pub fn params<P: 'static>(&self) -> Option<&P> {
        self.stages
            .iter()
            .filter(|s| !s.skip)
            .find_map(|s| s.params::<P>())
    }

    /// The per-frame measures of the running stages, which every stack carries.
    pub fn measures(&self) -> Vec<&'static stages::Measure> {
        self.stages
            .iter()
            .filter(|s| !s.skip)
            .flat_map(|s| s.kind.measures)
            .collect()
    }

    /// The running stage whose parameters are a `P`, if any.
    pub fn spec_of<P: 'static>(&self) -> Option<&StageSpec> {
        self.stages
            .iter()
            .find(|s| !s.skip && s.params::<P>().is_some())
    }

    /// The configuration as JSON, as written next to the products.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a checked pipeline serialises")
    }
}

/// A register stage's `geometry_from` read into its `geometry` (scale and rotation); `label`
/// names the stage in the error when both are given.
fn geometry_read_from(
    params: &mut dyn Params,
    label: &str,
    invalid: &dyn Fn(&str, &dyn std::fmt::Display, &str) -> PipelineError,
) -> Result<(), PipelineError> {
    let Some(p) = params.as_any_mut().downcast_mut::<RegisterParams>() else {
        return Ok(());
    };
    let Some(from) = p.geometry_from.as_deref() else {
        return Ok(());
    };
    if p.geometry.is_some() {
        return Err(invalid(
            &format!("{label}.geometry_from"),
            &from.display(),
            "give either geometry or geometry_from, not both",
        ));
    }
    p.geometry = Some(read_scale_and_rotation(from)?);
    Ok(())
}

#[cfg(test)]
mod tests;
