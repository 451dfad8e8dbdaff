//! Design files (TOML): the raw, serde-checked layer and its validation into a typed
//! [`Design`]. Unknown keys are errors (`deny_unknown_fields`); every unit is in the key's
//! name; every error names the file, the key and the offending value.

use crate::design::app::AppSpec;
use crate::optics::aperture::{Stop, Telescope};
use crate::optics::modes::ModeId;
use crate::optics::zernike;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A design or scenario file that cannot be used (the message names the file itself).
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {file}: {source}")]
    Read {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: key `{key}` = {value}: {reason}")]
    Invalid {
        file: String,
        key: String,
        value: String,
        reason: String,
    },
    #[error("{file}: copy layout rejected (min_separation_lod = {min_lod}):\n  {}", pairs.join("\n  "))]
    Layout {
        file: String,
        min_lod: f64,
        pairs: Vec<String>,
    },
}

/// A TOML file's error: a missing key named with its table (`pupil.grid_px`), without the
/// parser's excerpt (which points at the table's first line, often a comment); any other
/// error as the parser says it.
pub(crate) fn toml_error(text: &str, file: &str, e: &toml::de::Error) -> ConfigError {
    let missing = e
        .message()
        .strip_prefix("missing field `")
        .and_then(|m| m.split('`').next());
    let Some(key) = missing else {
        return ConfigError::Parse {
            file: file.to_string(),
            message: e.to_string().trim_end().to_string(),
        };
    };
    // the span is the table's header (`[pupil]`), or the file's start for a top-level key
    let table = e
        .span()
        .and_then(|s| text.get(s.start..))
        .and_then(|rest| rest.strip_prefix('['))
        .and_then(|rest| rest.split(']').next())
        .map(|t| t.trim_start_matches('[').trim().to_string());
    ConfigError::Invalid {
        file: file.to_string(),
        key: table.map_or(key.to_string(), |t| format!("{t}.{key}")),
        value: "(missing)".into(),
        reason: "is required".into(),
    }
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawDesign {
    name: String,
    #[serde(default)]
    description: String,
    wavelength_nm: f64,
    pupil: RawPupil,
    modes: RawModes,
    hologram: RawHologram,
    #[serde(default)]
    photometry: RawPhotometry,
    #[serde(default)]
    calibration: RawCalibration,
    #[serde(default)]
    picture: RawPicture,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    app: Option<RawApp>,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawApp {
    inner_lod: f64,
    outer_lod: f64,
    opening_deg: f64,
    #[serde(default = "default_orientation")]
    orientation_deg: f64,
    #[serde(default = "default_target")]
    target_contrast: f64,
    #[serde(default = "default_app_iterations")]
    iterations: usize,
    #[serde(default = "default_relaxation")]
    relaxation: f64,
    #[serde(default = "default_app_q")]
    sampling_px_per_lod: f64,
    #[serde(default)]
    compensate_iterations: usize,
}

fn default_orientation() -> f64 {
    90.0
}
fn default_target() -> f64 {
    1e-6
}
fn default_app_iterations() -> usize {
    500
}
fn default_relaxation() -> f64 {
    0.5
}
fn default_app_q() -> f64 {
    3.0
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawPupil {
    grid_px: usize,
    #[serde(default = "default_aperture")]
    aperture: String,
    telescope_diameter_m: Option<f64>,
    #[serde(default)]
    obscuration_m: f64,
    #[serde(default)]
    spider_count: usize,
    #[serde(default)]
    spider_width_m: f64,
    #[serde(default)]
    spider_angle_deg: f64,
    stop_diameter_m: Option<f64>,
    #[serde(default)]
    stop_offset_m: [f64; 2],
}

fn default_aperture() -> String {
    "circular".into()
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawModes {
    sensed: Vec<String>,
    bias_rad: OneOrMany,
    #[serde(default)]
    fourier_points_lod: Vec<[f64; 2]>,
    #[serde(default = "yes")]
    orthonormalise: bool,
}

fn yes() -> bool {
    true
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(untagged)]
enum OneOrMany {
    One(f64),
    Many(Vec<f64>),
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawHologram {
    grating_amplitude_pi: f64,
    layout: String,
    radius_lod: Option<f64>,
    start_angle_deg: Option<f64>,
    spacing_lod: Option<f64>,
    row_lod: Option<f64>,
    tooth_lod: Option<f64>,
    positions_lod: Option<Vec<[f64; 2]>>,
    #[serde(default = "default_min_sep")]
    min_separation_lod: f64,
    max_radius_lod: Option<f64>,
    term_clearance_lod: Option<f64>,
    field_of_view_lod: Option<[f64; 2]>,
    dark_hole_term_limit: Option<f64>,
}

fn default_min_sep() -> f64 {
    5.0
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawPhotometry {
    #[serde(default = "default_radius")]
    aperture_radius_lod: f64,
    #[serde(default = "default_q")]
    sampling_px_per_lod: f64,
    #[serde(default = "default_metric")]
    metric: String,
    #[serde(default = "one")]
    type_c_gamma: f64,
}

impl Default for RawPhotometry {
    fn default() -> Self {
        Self {
            aperture_radius_lod: default_radius(),
            sampling_px_per_lod: default_q(),
            metric: default_metric(),
            type_c_gamma: 1.0,
        }
    }
}

fn default_radius() -> f64 {
    1.22
}
fn default_q() -> f64 {
    4.0
}
fn default_metric() -> String {
    "type-b".into()
}
fn one() -> f64 {
    1.0
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawCalibration {
    #[serde(default = "default_amplitudes")]
    amplitudes_rad: Vec<f64>,
    #[serde(default = "default_reference")]
    reference: String,
    #[serde(default = "default_condition_limit")]
    condition_limit: f64,
}

impl Default for RawCalibration {
    fn default() -> Self {
        Self {
            amplitudes_rad: default_amplitudes(),
            reference: default_reference(),
            condition_limit: default_condition_limit(),
        }
    }
}

fn default_amplitudes() -> Vec<f64> {
    vec![-0.1, 0.1]
}
fn default_reference() -> String {
    "offset".into()
}
fn default_condition_limit() -> f64 {
    1e6
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawPicture {
    sampling_px_per_lod: Option<f64>,
    half_width_lod: Option<f64>,
}

/// The pupil's aperture function.
#[derive(Debug, Clone, PartialEq)]
pub enum ApertureSpec {
    Circular,
    Telescope(Telescope),
    SubAperture(Telescope, Stop),
}

/// Where the `+` copies sit (the `-` copies mirror them through the origin).
#[derive(Debug, Clone, PartialEq)]
pub enum LayoutSpec {
    /// `2N` copies equally spaced on a circle; `+` copies at `start + k pi / N`.
    Circular {
        radius_lod: f64,
        start_angle_deg: f64,
    },
    /// `+` copies along a zig-zag: `x_k = (k - (N-1)/2) spacing`, `y_k = row + tooth (k odd)`.
    Sawtooth {
        spacing_lod: f64,
        row_lod: f64,
        tooth_lod: f64,
    },
    /// Explicit `+` copy positions, one per mode.
    Explicit(Vec<(f64, f64)>),
}

/// Normalised intensity-difference metric.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MetricKind {
    /// `(I+ - I-)/(I+ + I-)`.
    TypeB,
    /// `(I+ - I-)/(I+ + gamma I0 + I-)`, `I0` an unbiased reference flux.
    TypeC { gamma: f64 },
}

/// How the static (e.g. coronagraph) part of the measured signal is removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
pub enum ReferenceKind {
    /// `a = G+ (I - I_ref)`, `I_ref` the simulated unaberrated sensor.
    #[serde(rename = "offset")]
    Offset,
    /// `a = G+ I - a_c`, `a_c` the projection of the coronagraph phase on the sensed modes.
    #[serde(rename = "projection")]
    Projection,
}

/// A validated sensor design.
#[derive(Debug, Clone)]
pub struct Design {
    pub name: String,
    pub description: String,
    pub source: String,
    pub wavelength_nm: f64,
    pub grid_px: usize,
    pub aperture: ApertureSpec,
    pub modes: Vec<ModeId>,
    pub biases_rad: Vec<f64>,
    pub orthonormalise: bool,
    pub grating_amplitude_rad: f64,
    pub layout: LayoutSpec,
    pub min_separation_lod: f64,
    pub aperture_radius_lod: f64,
    pub sampling_px_per_lod: f64,
    pub metric: MetricKind,
    pub calibration_amplitudes_rad: Vec<f64>,
    pub reference: ReferenceKind,
    pub condition_limit: f64,
    pub picture_sampling_px_per_lod: f64,
    pub picture_half_width_lod: Option<f64>,
    /// The APP coronagraph multiplexed with the hologram, if any.
    pub app: Option<AppSpec>,
    /// `layout = "optimised"`: the optimiser's constraints; `layout` is then its starting
    /// circle, and only `cmws design optimise` takes the file ([`Design::to_optimise`]).
    pub optimise: Option<OptimiseKeys>,
    raw: RawDesign,
}

/// The constraints of a `layout = "optimised"` design (lambda0/D).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OptimiseKeys {
    pub max_radius_lod: f64,
    pub term_clearance_lod: f64,
    /// `field_of_view_lod = [width, height]`: the detector window, centred on the zeroth
    /// order, that every copy's photometric aperture must lie wholly inside.
    pub field_of_view_lod: Option<(f64, f64)>,
    /// With an APP: terms stronger than this fraction of a copy's peak kept off the dark
    /// hole (copies always are).
    pub dark_hole_term_limit: Option<f64>,
}

/// Terms stronger than this fraction of a copy's peak are kept off an APP's dark hole, unless
/// the file says.
pub const DEFAULT_DARK_HOLE_TERM_LIMIT: f64 = 1e-3;

/// A term this close to a copy counts against a layout, unless the file says (lambda0/D).
pub const DEFAULT_TERM_CLEARANCE_LOD: f64 = 2.2;

/// Validation helpers whose errors name the file, the key and the value.
pub(crate) struct Checker<'a> {
    pub(crate) file: &'a str,
}

impl Checker<'_> {
    pub(crate) fn invalid(
        &self,
        key: &str,
        value: impl std::fmt::Display,
        reason: &str,
    ) -> ConfigError {
        ConfigError::Invalid {
            file: self.file.to_string(),
            key: key.to_string(),
            value: value.to_string(),
            reason: reason.to_string(),
        }
    }

    pub(crate) fn positive(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.invalid(key, v, "must be a positive number"))
        }
    }

    pub(crate) fn non_negative(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(self.invalid(key, v, "must be zero or positive"))
        }
    }

    pub(crate) fn fraction(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if (0.0..=1.0).contains(&v) {
            Ok(v)
        } else {
            Err(self.invalid(key, v, "must be between 0 and 1"))
        }
    }

    pub(crate) fn required(
        &self,
        key: &str,
        v: Option<f64>,
        why: &str,
    ) -> Result<f64, ConfigError> {
        v.ok_or_else(|| self.invalid(key, "(missing)", why))
    }
}

impl Design {
    /// Reads and validates a design file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let d = Self::to_optimise(path)?;
        if d.optimise.is_some() {
            return Err(ConfigError::Invalid {
                file: d.source.clone(),
                key: "hologram.layout".into(),
                value: "\"optimised\"".into(),
                reason: format!(
                    "is the optimiser's input: `cmws design optimise {} --out DIR` writes the \
                     design to use (explicit positions)",
                    path.display()
                ),
            });
        }
        Ok(d)
    }

    /// Reads and validates a design file, `layout = "optimised"` included (its
    /// [`Design::optimise`] constraints, its `layout` the starting circle).
    pub fn to_optimise(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: file.clone(),
            source,
        })?;
        Self::from_toml(&text, &file)
    }

    /// Parses and validates design TOML; `file` names the source in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<Self, ConfigError> {
        let raw: RawDesign = toml::from_str(text).map_err(|e| toml_error(text, file, &e))?;
        Self::validate(raw, file)
    }

    /// This design with its `+` copies at `carriers` (an explicit layout, which rebuilds
    /// without whatever placed them), renamed `name`.
    pub fn with_carriers(&self, carriers: &[(f64, f64)], name: &str, note: &str) -> Self {
        // to 1e-3 lambda/D: the file says what the optimiser chose, not float noise, and
        // the design rebuilt from it is this one
        let at: Vec<(f64, f64)> = carriers
            .iter()
            .map(|p| ((p.0 * 1e3).round() / 1e3, (p.1 * 1e3).round() / 1e3))
            .collect();
        let mut d = self.clone();
        d.name = name.to_string();
        d.description = format!("{}; {note}", self.description);
        d.layout = LayoutSpec::Explicit(at.clone());
        d.optimise = None;
        let h = &mut d.raw.hologram;
        h.layout = "explicit".into();
        (h.max_radius_lod, h.term_clearance_lod) = (None, None);
        (h.field_of_view_lod, h.dark_hole_term_limit) = (None, None);
        h.positions_lod = Some(at.iter().map(|p| [p.0, p.1]).collect());
        (h.radius_lod, h.start_angle_deg) = (None, None);
        (h.spacing_lod, h.row_lod, h.tooth_lod) = (None, None, None);
        d.raw.name = d.name.clone();
        d.raw.description = d.description.clone();
        d
    }

    /// The design as TOML, with every default filled in (written next to products).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(&self.raw).expect("a parsed design serialises")
    }

    fn validate(raw: RawDesign, file: &str) -> Result<Self, ConfigError> {
        let c = Checker { file };
        if raw.name.trim().is_empty() {
            return Err(c.invalid("name", "\"\"", "must not be empty"));
        }
        let wavelength_nm = c.positive("wavelength_nm", raw.wavelength_nm)?;
        let p = &raw.pupil;
        if !(16..=2048).contains(&p.grid_px) {
            return Err(c.invalid("pupil.grid_px", p.grid_px, "must be between 16 and 2048"));
        }
        let aperture = Self::aperture(&c, p)?;
        let m = &raw.modes;
        if m.sensed.is_empty() {
            return Err(c.invalid("modes.sensed", "[]", "at least one mode must be sensed"));
        }
        for (k, pt) in m.fourier_points_lod.iter().enumerate() {
            if !(pt[0].is_finite() && pt[1].is_finite()) {
                return Err(c.invalid(
                    &format!("modes.fourier_points_lod[{k}]"),
                    format!("{pt:?}"),
                    "must be finite",
                ));
            }
        }
        let modes = m
            .sensed
            .iter()
            .enumerate()
            .map(|(k, s)| {
                parse_mode(s, &m.fourier_points_lod).map_err(|why| {
                    c.invalid(&format!("modes.sensed[{k}]"), format!("\"{s}\""), &why)
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        for (k, id) in modes.iter().enumerate() {
            if modes[..k].contains(id) {
                return Err(c.invalid(
                    &format!("modes.sensed[{k}]"),
                    format!("\"{}\"", m.sensed[k]),
                    "is listed twice",
                ));
            }
        }
        let biases_rad = match &m.bias_rad {
            OneOrMany::One(b) => vec![*b; modes.len()],
            OneOrMany::Many(v) if v.len() == modes.len() => v.clone(),
            OneOrMany::Many(v) => {
                return Err(c.invalid(
                    "modes.bias_rad",
                    format!("{} values", v.len()),
                    &format!("needs one value or one per sensed mode ({})", modes.len()),
                ))
            }
        };
        for (k, b) in biases_rad.iter().enumerate() {
            c.positive(&format!("modes.bias_rad[{k}]"), *b)?;
        }
        let h = &raw.hologram;
        let s = h.grating_amplitude_pi;
        if !(s.is_finite() && s > 0.0 && s <= 1.0) {
            return Err(c.invalid(
                "hologram.grating_amplitude_pi",
                s,
                "must be in (0, 1] (units of pi)",
            ));
        }
        let layout = Self::layout(&c, h, modes.len())?;
        let optimise = Self::optimise_keys(&c, h, raw.app.is_some())?;
        let min_separation_lod =
            c.non_negative("hologram.min_separation_lod", h.min_separation_lod)?;
        let ph = &raw.photometry;
        let aperture_radius_lod =
            c.positive("photometry.aperture_radius_lod", ph.aperture_radius_lod)?;
        // a pupil of N samples across carries spatial frequencies up to N/2 cycles per D: a
        // carrier beyond that field is aliased back into it, and would plan a focal plane
        // without bound
        let field_lod = p.grid_px as f64 / 2.0;
        let reach = crate::design::layout::carrier_positions(&layout, modes.len())
            .iter()
            .map(|u| u.0.hypot(u.1))
            .fold(0.0, f64::max);
        if reach.is_nan() || reach + aperture_radius_lod >= field_lod {
            return Err(c.invalid(
                "hologram",
                format!("copies {reach:.1} lambda/D out"),
                &format!(
                    "every copy and its aperture must lie within the pupil grid's field of {field_lod} lambda/D (pupil.grid_px / 2)"
                ),
            ));
        }
        let sampling = c.positive("photometry.sampling_px_per_lod", ph.sampling_px_per_lod)?;
        if sampling > 32.0 {
            return Err(c.invalid(
                "photometry.sampling_px_per_lod",
                sampling,
                "must be at most 32",
            ));
        }
        let metric = match ph.metric.as_str() {
            "type-b" => MetricKind::TypeB,
            "type-c" => MetricKind::TypeC {
                gamma: c.non_negative("photometry.type_c_gamma", ph.type_c_gamma)?,
            },
            other => {
                return Err(c.invalid(
                    "photometry.metric",
                    format!("\"{other}\""),
                    "must be \"type-b\" or \"type-c\"",
                ))
            }
        };
        let cal = &raw.calibration;
        let mut distinct = cal.amplitudes_rad.clone();
        distinct.sort_by(f64::total_cmp);
        distinct.dedup();
        if distinct.len() < 2 || distinct.iter().any(|a| !a.is_finite() || *a == 0.0) {
            return Err(c.invalid(
                "calibration.amplitudes_rad",
                format!("{:?}", cal.amplitudes_rad),
                "needs at least two distinct, finite, non-zero amplitudes",
            ));
        }
        let reference = match cal.reference.as_str() {
            "offset" => ReferenceKind::Offset,
            "projection" => ReferenceKind::Projection,
            other => {
                return Err(c.invalid(
                    "calibration.reference",
                    format!("\"{other}\""),
                    "must be \"offset\" or \"projection\"",
                ))
            }
        };
        let condition_limit = c.positive("calibration.condition_limit", cal.condition_limit)?;
        let pic = &raw.picture;
        let picture_sampling = match pic.sampling_px_per_lod {
            Some(q) => c.positive("picture.sampling_px_per_lod", q)?,
            None => sampling,
        };
        let app = raw.app.as_ref().map(|a| Self::app(&c, a)).transpose()?;
        let picture_half_width_lod = pic
            .half_width_lod
            .map(|w| c.positive("picture.half_width_lod", w))
            .transpose()?;
        Ok(Self {
            name: raw.name.clone(),
            description: raw.description.clone(),
            source: file.to_string(),
            wavelength_nm,
            grid_px: p.grid_px,
            aperture,
            modes,
            biases_rad,
            orthonormalise: m.orthonormalise,
            grating_amplitude_rad: s * std::f64::consts::PI,
            layout,
            min_separation_lod,
            aperture_radius_lod,
            sampling_px_per_lod: sampling,
            metric,
            calibration_amplitudes_rad: cal.amplitudes_rad.clone(),
            reference,
            condition_limit,
            picture_sampling_px_per_lod: picture_sampling,
            picture_half_width_lod,
            app,
            optimise,
            raw,
        })
    }

    /// The constraints of `layout = "optimised"`, and no optimiser keys for other layouts.
    fn optimise_keys(
        c: &Checker<'_>,
        h: &RawHologram,
        has_app: bool,
    ) -> Result<Option<OptimiseKeys>, ConfigError> {
        if h.layout != "optimised" {
            for (key, v) in [
                ("max_radius_lod", h.max_radius_lod),
                ("term_clearance_lod", h.term_clearance_lod),
                ("field_of_view_lod", h.field_of_view_lod.map(|f| f[0])),
                ("dark_hole_term_limit", h.dark_hole_term_limit),
            ] {
                if let Some(v) = v {
                    return Err(c.invalid(
                        &format!("hologram.{key}"),
                        v,
                        "is a constraint of layout \"optimised\" only",
                    ));
                }
            }
            return Ok(None);
        }
        let max_radius_lod = c.positive(
            "hologram.max_radius_lod",
            c.required(
                "hologram.max_radius_lod",
                h.max_radius_lod,
                "is required for layout \"optimised\"",
            )?,
        )?;
        let term_clearance_lod = c.positive(
            "hologram.term_clearance_lod",
            h.term_clearance_lod.unwrap_or(DEFAULT_TERM_CLEARANCE_LOD),
        )?;
        let field_of_view_lod = match h.field_of_view_lod {
            Some([w, hgt]) => Some((
                c.positive("hologram.field_of_view_lod[0]", w)?,
                c.positive("hologram.field_of_view_lod[1]", hgt)?,
            )),
            None => None,
        };
        let dark_hole_term_limit = match (h.dark_hole_term_limit, has_app) {
            (Some(v), false) => {
                return Err(c.invalid(
                    "hologram.dark_hole_term_limit",
                    v,
                    "needs an [app] section: without a coronagraph there is no dark hole",
                ))
            }
            (v, true) => Some(c.positive(
                "hologram.dark_hole_term_limit",
                v.unwrap_or(DEFAULT_DARK_HOLE_TERM_LIMIT),
            )?),
            (None, false) => None,
        };
        Ok(Some(OptimiseKeys {
            max_radius_lod,
            term_clearance_lod,
            field_of_view_lod,
            dark_hole_term_limit,
        }))
    }

    fn app(c: &Checker<'_>, a: &RawApp) -> Result<AppSpec, ConfigError> {
        let inner_lod = c.positive("app.inner_lod", a.inner_lod)?;
        let outer_lod = c.positive("app.outer_lod", a.outer_lod)?;
        if outer_lod <= inner_lod {
            return Err(c.invalid("app.outer_lod", outer_lod, "must exceed app.inner_lod"));
        }
        let opening_deg = c.positive("app.opening_deg", a.opening_deg)?;
        if opening_deg > 360.0 {
            return Err(c.invalid("app.opening_deg", opening_deg, "must be at most 360"));
        }
        if !(1..=100_000).contains(&a.iterations) {
            return Err(c.invalid(
                "app.iterations",
                a.iterations,
                "must be between 1 and 100000",
            ));
        }
        if !(a.relaxation.is_finite() && (0.0..2.0).contains(&a.relaxation)) {
            return Err(c.invalid("app.relaxation", a.relaxation, "must be in [0, 2)"));
        }
        if a.compensate_iterations > 100_000 {
            return Err(c.invalid(
                "app.compensate_iterations",
                a.compensate_iterations,
                "must be at most 100000",
            ));
        }
        let q = c.positive("app.sampling_px_per_lod", a.sampling_px_per_lod)?;
        if q > 32.0 {
            return Err(c.invalid("app.sampling_px_per_lod", q, "must be at most 32"));
        }
        if !a.orientation_deg.is_finite() {
            return Err(c.invalid("app.orientation_deg", a.orientation_deg, "must be finite"));
        }
        Ok(AppSpec {
            inner_lod,
            outer_lod,
            opening_deg,
            orientation_deg: a.orientation_deg,
            target_contrast: c.positive("app.target_contrast", a.target_contrast)?,
            iterations: a.iterations,
            relaxation: a.relaxation,
            sampling_px_per_lod: q,
            compensate_iterations: a.compensate_iterations,
        })
    }

    fn aperture(c: &Checker<'_>, p: &RawPupil) -> Result<ApertureSpec, ConfigError> {
        let telescope = |c: &Checker<'_>| -> Result<Telescope, ConfigError> {
            let d = c.positive(
                "pupil.telescope_diameter_m",
                c.required(
                    "pupil.telescope_diameter_m",
                    p.telescope_diameter_m,
                    "is required for this aperture",
                )?,
            )?;
            let obs = c.non_negative("pupil.obscuration_m", p.obscuration_m)?;
            if obs >= d {
                return Err(c.invalid(
                    "pupil.obscuration_m",
                    obs,
                    "must be smaller than the telescope diameter",
                ));
            }
            Ok(Telescope {
                diameter_m: d,
                obscuration_m: obs,
                spider_count: p.spider_count,
                spider_width_m: c.non_negative("pupil.spider_width_m", p.spider_width_m)?,
                spider_angle_deg: p.spider_angle_deg,
            })
        };
        match p.aperture.as_str() {
            "circular" => Ok(ApertureSpec::Circular),
            "telescope" => Ok(ApertureSpec::Telescope(telescope(c)?)),
            "sub-aperture" => {
                let tel = telescope(c)?;
                let d = c.positive(
                    "pupil.stop_diameter_m",
                    c.required(
                        "pupil.stop_diameter_m",
                        p.stop_diameter_m,
                        "is required for a sub-aperture",
                    )?,
                )?;
                let stop = Stop {
                    diameter_m: d,
                    offset_m: (p.stop_offset_m[0], p.stop_offset_m[1]),
                };
                Ok(ApertureSpec::SubAperture(tel, stop))
            }
            other => Err(c.invalid(
                "pupil.aperture",
                format!("\"{other}\""),
                "must be \"circular\", \"telescope\" or \"sub-aperture\"",
            )),
        }
    }

    fn layout(c: &Checker<'_>, h: &RawHologram, n_modes: usize) -> Result<LayoutSpec, ConfigError> {
        let need = |key: &str, v: Option<f64>| {
            c.required(
                &format!("hologram.{key}"),
                v,
                &format!("is required for layout \"{}\"", h.layout),
            )
        };
        match h.layout.as_str() {
            // the optimiser starts from the circle
            "circular" | "optimised" => Ok(LayoutSpec::Circular {
                radius_lod: c.positive("hologram.radius_lod", need("radius_lod", h.radius_lod)?)?,
                start_angle_deg: h.start_angle_deg.unwrap_or(90.0 / n_modes as f64),
            }),
            "sawtooth" => Ok(LayoutSpec::Sawtooth {
                spacing_lod: c
                    .positive("hologram.spacing_lod", need("spacing_lod", h.spacing_lod)?)?,
                row_lod: need("row_lod", h.row_lod)?,
                tooth_lod: need("tooth_lod", h.tooth_lod)?,
            }),
            "explicit" => {
                let pos = h.positions_lod.clone().ok_or_else(|| {
                    c.invalid(
                        "hologram.positions_lod",
                        "(missing)",
                        "is required for layout \"explicit\"",
                    )
                })?;
                if pos.len() != n_modes {
                    return Err(c.invalid(
                        "hologram.positions_lod",
                        format!("{} positions", pos.len()),
                        &format!("needs one position per sensed mode ({n_modes})"),
                    ));
                }
                Ok(LayoutSpec::Explicit(
                    pos.iter().map(|p| (p[0], p[1])).collect(),
                ))
            }
            other => Err(c.invalid(
                "hologram.layout",
                format!("\"{other}\""),
                "must be \"circular\", \"sawtooth\", \"explicit\" or \"optimised\"",
            )),
        }
    }
}

/// Parses one sensed-mode name: `Z<j>` (Noll, j >= 2), a Zernike name such as `defocus`,
/// or `F<p>S` / `F<p>C` (sine/cosine Fourier mode probing `fourier_points_lod[p-1]`).
fn parse_mode(s: &str, points: &[[f64; 2]]) -> Result<ModeId, String> {
    let t = s.trim();
    if let Some(j) = t
        .strip_prefix(['Z', 'z'])
        .and_then(|d| d.parse::<usize>().ok())
    {
        return match j {
            0 => Err("Noll indices start at 1".into()),
            1 => Err("piston (Z1) cannot be sensed".into()),
            j if j > 231 => Err("Noll index above 231 (radial order 20) is not supported".into()),
            j => Ok(ModeId::Zernike(j)),
        };
    }
    if let Some(rest) = t.strip_prefix(['F', 'f']) {
        // the last character, whatever its width (a mode name may be any text)
        let cut = rest.char_indices().last().map_or(0, |(i, _)| i);
        let (num, kind) = rest.split_at(cut);
        let sine = match kind {
            "S" | "s" => Some(true),
            "C" | "c" => Some(false),
            _ => None,
        };
        if let (Ok(p), Some(sine)) = (num.parse::<usize>(), sine) {
            let [nx, ny] = *points.get(p.wrapping_sub(1)).ok_or_else(|| {
                format!(
                    "Fourier point {p} is not defined in modes.fourier_points_lod ({} points)",
                    points.len()
                )
            })?;
            return Ok(ModeId::Fourier {
                point: p,
                nx,
                ny,
                sine,
            });
        }
    }
    (2..=11)
        .find(|&j| zernike::name(j).replace(' ', "-") == t.to_lowercase())
        .map(ModeId::Zernike)
        .ok_or_else(|| "unknown mode name (use Z<j> for Noll j, a Zernike name such as \"defocus\", or F<p>S / F<p>C)".into())
}

#[cfg(test)]
mod tests;
