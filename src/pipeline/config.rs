//! Pipeline files: a design, default inputs, and an ordered list of labelled stages with
//! their parameters, `skip` and `save`. Command-line `--set LABEL.KEY=VALUE` and
//! `--skip LABEL` are applied to the parsed file before it is checked, so they win.
//! Unknown keys, unknown stage kinds and impossible values are errors naming the file, the
//! key and the value.

use super::PipelineError;
pub use crate::reduce::atmosphere::AtmosphereParams;
pub use crate::reduce::focus_fit::FocusFitParams;
pub use crate::reduce::spectral::SpectralParams;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Every stage kind, in the order a pipeline may list them.
pub const KINDS: [&str; 9] = [
    "detrend",
    "register",
    "photometry",
    "jitter",
    "strehl",
    "spectral",
    "stack",
    "focus-fit",
    "atmosphere",
];

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DetrendParams {
    /// `"border"` (per-frame median of the border strip) or a level in ADU.
    #[serde(default = "default_offset")]
    pub offset: toml::Value,
    #[serde(default = "default_border")]
    pub border_px: usize,
    #[serde(default = "default_saturation")]
    pub saturation_adu: f64,
    /// A dark frame (bias included) in ADU: a 2-D image or a cube that is averaged.
    pub dark: Option<PathBuf>,
    /// A bad-pixel mask: non-zero marks a bad pixel.
    pub bad_pixels: Option<PathBuf>,
}

fn default_offset() -> toml::Value {
    toml::Value::String("border".into())
}
fn default_border() -> usize {
    8
}
fn default_saturation() -> f64 {
    65535.0
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RegisterParams {
    /// `fixed`, `centroid` or `xcorr`.
    #[serde(default = "default_method")]
    pub method: String,
    /// Centroid window radius (lambda0/D).
    #[serde(default = "default_radius")]
    pub radius_lod: f64,
    /// Frames per file co-added for the geometry solution.
    #[serde(default = "default_geometry_frames")]
    pub geometry_frames: usize,
    /// Nominal pixels per lambda0/D (default: the SAMPLING header keyword).
    pub pixels_per_lod: Option<f64>,
    #[serde(default = "default_max_shift")]
    pub max_shift_px: f64,
    /// Focal offsets (lambda0/D) of light fixed beside the star that the centroid window
    /// leaves out, with their mirror images: ghosts such as the SLM cover-plate reflection.
    #[serde(default)]
    pub exclude_lod: Vec<[f64; 2]>,
    /// Radius (lambda0/D) of the discs left out at `exclude_lod`.
    #[serde(default = "default_radius")]
    pub exclude_radius_lod: f64,
    /// A detector geometry known beforehand (a lab measurement), used instead of solving
    /// one on the co-add.
    pub geometry: Option<KnownGeometry>,
    /// A previous reduction's `geometry.json` (a lab calibration's, say): its scale and
    /// rotation become [`RegisterParams::geometry`], and the offset is measured on this
    /// run's co-add, since the star sits elsewhere on the detector from run to run.
    pub geometry_from: Option<PathBuf>,
}

/// The detector geometry as a pipeline file gives it.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct KnownGeometry {
    /// Pixels per lambda0/D.
    pub scale_px_per_lod: f64,
    /// Counter-clockwise, degrees.
    #[serde(default)]
    pub rotation_deg: f64,
    /// The star's pixel (x, y), zero-based; without it, the zeroth order's centroid in the
    /// co-add.
    pub offset_px: Option<[f64; 2]>,
}

impl KnownGeometry {
    /// The scale and rotation of a reduction's `geometry.json` at `path`, without its offset.
    pub fn read_scale_and_rotation(path: &Path) -> Result<Self, PipelineError> {
        let input = |message: String| PipelineError::Input {
            path: path.display().to_string(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| input(format!("cannot read: {e}")))?;
        let g: crate::products::schema::GeometryJson = crate::io::json::from_text(&text)
            .map_err(|e| input(format!("not a reduction's geometry.json: {e}")))?;
        Ok(Self {
            scale_px_per_lod: g.scale_px_per_lod,
            rotation_deg: g.rotation_deg,
            offset_px: None,
        })
    }
}

fn default_method() -> String {
    "centroid".into()
}
fn default_radius() -> f64 {
    1.5
}
fn default_geometry_frames() -> usize {
    16
}
fn default_max_shift() -> f64 {
    20.0
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PhotometryParams {
    /// `"simulated"` (the design's own G) or the path of a `response.json` from
    /// `cmws calibrate`.
    #[serde(default = "default_response")]
    pub response: String,
}

fn default_response() -> String {
    "simulated".into()
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StrehlParams {
    /// Radius (lambda0/D) around the star within which the peak is sought.
    #[serde(default = "default_peak_radius")]
    pub radius_lod: f64,
}

fn default_peak_radius() -> f64 {
    1.5
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StackParams {
    /// A header key whose value groups frames (e.g. FOCUSPOS) ...
    pub by: Option<String>,
    /// ... or time windows of this many seconds.
    pub window_s: Option<f64>,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct JitterParams {}

/// A stage's parameters by kind.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum StageKind {
    Detrend(DetrendParams),
    Register(RegisterParams),
    Photometry(PhotometryParams),
    Jitter(JitterParams),
    Strehl(StrehlParams),
    Spectral(SpectralParams),
    Stack(StackParams),
    FocusFit(FocusFitParams),
    Atmosphere(AtmosphereParams),
}

/// One `[[stage]]` entry.
#[derive(Debug, Clone, Serialize)]
pub struct StageSpec {
    pub label: String,
    pub skip: bool,
    /// Whether the stage's own products (tables, plots) are written.
    pub save: bool,
    #[serde(flatten)]
    pub kind: StageKind,
}

/// A checked pipeline.
#[derive(Debug, Clone, Serialize)]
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
    pub stages: Vec<StageSpec>,
    #[serde(skip)]
    pub file: String,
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
        let mut files = Vec::new();
        for s in &self.stages {
            match &s.kind {
                StageKind::Detrend(p) => {
                    files.extend(p.dark.as_deref());
                    files.extend(p.bad_pixels.as_deref());
                }
                StageKind::Photometry(p) if p.response != "simulated" => {
                    files.push(Path::new(&p.response));
                }
                StageKind::Register(p) => files.extend(p.geometry_from.as_deref()),
                _ => {}
            }
        }
        files
    }

    pub fn from_file(path: &Path, overrides: &Overrides) -> Result<Self, PipelineError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| PipelineError::Config {
            file: file.clone(),
            message: format!("cannot read: {e}"),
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
                .ok_or_else(|| {
                    invalid(
                        &format!("--set {label}.{key}"),
                        value,
                        "no stage has this label",
                    )
                })?;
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
            let params = toml::Value::Table(t);
            let bad =
                |e: toml::de::Error| parse(format!("stage `{label}` ({kind}): {}", e.message()));
            let kind = match kind.as_str() {
                "detrend" => StageKind::Detrend(params.try_into().map_err(bad)?),
                "register" => StageKind::Register(params.try_into().map_err(bad)?),
                "photometry" => StageKind::Photometry(params.try_into().map_err(bad)?),
                "jitter" => StageKind::Jitter(params.try_into().map_err(bad)?),
                "strehl" => StageKind::Strehl(params.try_into().map_err(bad)?),
                "spectral" => StageKind::Spectral(params.try_into().map_err(bad)?),
                "stack" => StageKind::Stack(params.try_into().map_err(bad)?),
                "focus-fit" => StageKind::FocusFit(params.try_into().map_err(bad)?),
                "atmosphere" => StageKind::Atmosphere(params.try_into().map_err(bad)?),
                other => {
                    return Err(invalid(
                        &format!("{at}kind"),
                        &other,
                        &format!("unknown stage kind (known: {})", KINDS.join(", ")),
                    ))
                }
            };
            let kind = geometry_read_from(resolve_paths(kind, base), &label, &invalid)?;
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
            });
        }
        for s in &overrides.skip {
            if !stages.iter().any(|t| &t.label == s) {
                return Err(invalid("--skip", s, "no stage has this label"));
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
        if let Some(k) = root.keys().next() {
            return Err(parse(format!(
                "unknown key `{k}` (known: name, description, design, inputs, chunk_frames, wavelength_nm, csv, stage)"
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
            stages,
            file: file.to_string(),
        };
        cfg.check(&invalid)?;
        Ok(cfg)
    }

    /// What a seeing model's `seeing` and `screens` may be.
    fn check_seeing(
        seeing: &str,
        screens: usize,
        key: &dyn Fn(&str) -> String,
        invalid: &dyn Fn(&str, &dyn std::fmt::Display, &str) -> PipelineError,
    ) -> Result<(), PipelineError> {
        let number = seeing
            .parse::<f64>()
            .is_ok_and(|v| v.is_finite() && v >= 0.0);
        if !number && !["measured", "none"].contains(&seeing) {
            return Err(invalid(
                &key("seeing"),
                &seeing,
                "must be measured, none or a residual RMS in rad",
            ));
        }
        if screens == 0 {
            return Err(invalid(&key("screens"), &0, "must be at least 1"));
        }
        Ok(())
    }

    fn check(
        &self,
        invalid: &dyn Fn(&str, &dyn std::fmt::Display, &str) -> PipelineError,
    ) -> Result<(), PipelineError> {
        let mut last = 0;
        for s in &self.stages {
            let key = |k: &str| format!("{}.{k}", s.label);
            let rank = KINDS
                .iter()
                .position(|k| *k == kind_name(&s.kind))
                .unwrap_or(0);
            if rank < last {
                return Err(invalid(
                    &format!("{}.kind", s.label),
                    &kind_name(&s.kind),
                    &format!("stages must run in the order {}", KINDS.join(", ")),
                ));
            }
            last = rank;
            match &s.kind {
                StageKind::Detrend(p) => match &p.offset {
                    toml::Value::String(v) if v == "border" => {}
                    toml::Value::Float(_) | toml::Value::Integer(_) => {}
                    v => {
                        return Err(invalid(
                            &key("offset"),
                            v,
                            "must be \"border\" or a level in ADU",
                        ))
                    }
                },
                StageKind::Register(p) => {
                    if !["fixed", "centroid", "xcorr"].contains(&p.method.as_str()) {
                        return Err(invalid(
                            &key("method"),
                            &p.method,
                            "must be fixed, centroid or xcorr",
                        ));
                    }
                    for (k, v) in [
                        ("radius_lod", p.radius_lod),
                        ("max_shift_px", p.max_shift_px),
                        ("exclude_radius_lod", p.exclude_radius_lod),
                    ] {
                        if !(v.is_finite() && v > 0.0) {
                            return Err(invalid(&key(k), &v, "must be a positive number"));
                        }
                    }
                    if p.geometry_frames == 0 {
                        return Err(invalid(&key("geometry_frames"), &0, "must be at least 1"));
                    }
                    if let Some(h) = p.exclude_lod.iter().find(|h| {
                        let r = h[0].hypot(h[1]);
                        !(r.is_finite() && r > p.exclude_radius_lod)
                    }) {
                        return Err(invalid(
                            &key("exclude_lod"),
                            &format!("[{}, {}]", h[0], h[1]),
                            "must lie further from the star than exclude_radius_lod",
                        ));
                    }
                    if let Some(g) = &p.geometry {
                        let scale = g.scale_px_per_lod;
                        if !(scale.is_finite() && scale > 0.0) {
                            return Err(invalid(
                                &key("geometry.scale_px_per_lod"),
                                &scale,
                                "must be a positive number",
                            ));
                        }
                        let offset = g.offset_px.unwrap_or_default();
                        for (k, v) in [
                            ("geometry.rotation_deg", g.rotation_deg),
                            ("geometry.offset_px", offset[0]),
                            ("geometry.offset_px", offset[1]),
                        ] {
                            if !v.is_finite() {
                                return Err(invalid(&key(k), &v, "must be a finite number"));
                            }
                        }
                    }
                    if let Some(q) = p.pixels_per_lod.filter(|q| !(q.is_finite() && *q > 0.0)) {
                        return Err(invalid(
                            &key("pixels_per_lod"),
                            &q,
                            "must be a positive number",
                        ));
                    }
                }
                StageKind::Strehl(p) => {
                    if !(p.radius_lod.is_finite() && p.radius_lod > 0.0) {
                        return Err(invalid(
                            &key("radius_lod"),
                            &p.radius_lod,
                            "must be a positive number",
                        ));
                    }
                }
                StageKind::Stack(p) => match (&p.by, p.window_s) {
                    (Some(_), None) => {}
                    (None, Some(w)) if w.is_finite() && w > 0.0 => {}
                    (None, Some(w)) => {
                        return Err(invalid(&key("window_s"), &w, "must be a positive number"))
                    }
                    _ => {
                        return Err(invalid(
                            &s.label,
                            &"by / window_s",
                            "give exactly one of `by` and `window_s`",
                        ))
                    }
                },
                StageKind::FocusFit(p) => {
                    Self::check_seeing(&p.seeing, p.screens, &key, invalid)?;
                    if !["sensed", "none"].contains(&p.static_aberration.as_str()) {
                        return Err(invalid(
                            &key("static_aberration"),
                            &p.static_aberration,
                            "must be \"sensed\" or \"none\"",
                        ));
                    }
                    if !(p.reach_rad.is_finite() && p.reach_rad > 0.1) {
                        return Err(invalid(
                            &key("reach_rad"),
                            &p.reach_rad,
                            "must be more than 0.1 rad",
                        ));
                    }
                }
                StageKind::Spectral(p) => {
                    Self::check_seeing(&p.seeing, p.screens, &key, invalid)?;
                    if !(p.bin_nm > 0.0 && p.from_nm > 0.0 && p.to_nm >= p.from_nm + p.bin_nm) {
                        return Err(invalid(
                            &key("bin_nm"),
                            &p.bin_nm,
                            "needs 0 < from_nm, and to_nm at least one bin above it",
                        ));
                    }
                }
                StageKind::Atmosphere(p) => {
                    if p.screens < 4 {
                        return Err(invalid(&key("screens"), &p.screens, "must be at least 4"));
                    }
                    if p.welch_frames < 8 {
                        return Err(invalid(
                            &key("welch_frames"),
                            &p.welch_frames,
                            "must be at least 8",
                        ));
                    }
                }
                StageKind::Photometry(_) | StageKind::Jitter(_) => {}
            }
        }
        for needed in ["detrend", "photometry"] {
            if !self
                .stages
                .iter()
                .any(|s| kind_name(&s.kind) == needed && !s.skip)
            {
                return Err(invalid("stage", &needed, "every pipeline runs this stage"));
            }
        }
        Ok(())
    }

    /// The stage of `kind` that runs, if any.
    pub fn stage(&self, kind: &str) -> Option<&StageSpec> {
        self.stages
            .iter()
            .find(|s| !s.skip && kind_name(&s.kind) == kind)
    }

    /// The configuration as JSON, as written next to the products.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a checked pipeline serialises")
    }
}

/// Paths inside stage parameters are relative to the pipeline file.
fn resolve_paths(kind: StageKind, base: &Path) -> StageKind {
    match kind {
        StageKind::Detrend(mut p) => {
            p.dark = p.dark.map(|d| base.join(d));
            p.bad_pixels = p.bad_pixels.map(|d| base.join(d));
            StageKind::Detrend(p)
        }
        StageKind::Photometry(mut p) if p.response != "simulated" => {
            p.response = base.join(&p.response).display().to_string();
            StageKind::Photometry(p)
        }
        StageKind::Register(mut p) => {
            p.geometry_from = p.geometry_from.map(|g| base.join(g));
            StageKind::Register(p)
        }
        other => other,
    }
}

/// A register stage's `geometry_from` read into its `geometry` (scale and rotation); `label`
/// names the stage in the error when both are given.
fn geometry_read_from(
    kind: StageKind,
    label: &str,
    invalid: &dyn Fn(&str, &dyn std::fmt::Display, &str) -> PipelineError,
) -> Result<StageKind, PipelineError> {
    match kind {
        StageKind::Register(mut p) if p.geometry_from.is_some() => {
            let from = p.geometry_from.as_deref().expect("matched");
            if p.geometry.is_some() {
                return Err(invalid(
                    &format!("{label}.geometry_from"),
                    &from.display(),
                    "give either geometry or geometry_from, not both",
                ));
            }
            p.geometry = Some(KnownGeometry::read_scale_and_rotation(from)?);
            Ok(StageKind::Register(p))
        }
        other => Ok(other),
    }
}

/// The kind's name as written in pipeline files.
pub fn kind_name(k: &StageKind) -> &'static str {
    match k {
        StageKind::Detrend(_) => "detrend",
        StageKind::Register(_) => "register",
        StageKind::Photometry(_) => "photometry",
        StageKind::Jitter(_) => "jitter",
        StageKind::Strehl(_) => "strehl",
        StageKind::Spectral(_) => "spectral",
        StageKind::Stack(_) => "stack",
        StageKind::FocusFit(_) => "focus-fit",
        StageKind::Atmosphere(_) => "atmosphere",
    }
}

#[cfg(test)]
mod tests;
