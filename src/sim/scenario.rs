//! Observation scenarios (TOML, `deny_unknown_fields`): target, telescope, atmosphere, band,
//! exposure, detector, ghosts, static aberrations, a focus scan or SLM calibration settings,
//! and the sensor design used. Validated once into a typed [`Scenario`]; every error names
//! the file, the key and the value.

use super::detector::Detector;
use crate::design::config::Checker;
use crate::design::{ConfigError, Design};
use crate::optics::propagate::{Band, Wavelength};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: String,
    #[serde(default)]
    description: String,
    /// Design file, relative to the scenario file.
    design: String,
    #[serde(default = "one_u64")]
    seed: u64,
    target: RawTarget,
    telescope: RawTelescope,
    #[serde(default)]
    atmosphere: Option<RawAtmosphere>,
    band: RawBand,
    exposure: RawExposure,
    detector: RawDetector,
    #[serde(default)]
    ghosts: RawGhosts,
    #[serde(default)]
    aberrations: RawAberrations,
    #[serde(default)]
    drift: RawDrift,
    #[serde(default)]
    focus_scan: Option<RawFocusScan>,
    #[serde(default)]
    calibration: Option<RawCalibration>,
    /// How `cmws ncpa` closes its loop ([`super::control`]).
    #[serde(default, rename = "loop")]
    control: Option<super::control::RawLoop>,
}

fn one_u64() -> u64 {
    1
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawTarget {
    name: String,
    magnitude: f64,
    /// Photons s^-1 m^-2 over the band for magnitude 0.
    zero_point_photons_per_s_m2: f64,
    /// Telescope, instrument and filter throughput at the band's peak.
    throughput: f64,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawTelescope {
    name: String,
    /// Diameter of the pupil the design's grid spans (the sub-aperture stop on the WHT).
    pupil_diameter_m: f64,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawAtmosphere {
    seeing_arcsec: f64,
    #[serde(default = "inf")]
    outer_scale_m: f64,
    wind_speed_m_s: f64,
    #[serde(default)]
    wind_direction_deg: f64,
    /// Screen samples along the wind (the screen repeats after this length).
    #[serde(default = "screen_len")]
    screen_length_px: usize,
    /// "extruded" (non-periodic, isotropic von Karman; the default) or "periodic" (one FFT
    /// screen four pupils across, anisotropic: kept to reproduce older archives).
    #[serde(default = "extruded")]
    screen: String,
}

fn extruded() -> String {
    "extruded".into()
}

fn inf() -> f64 {
    f64::INFINITY
}
fn screen_len() -> usize {
    4096
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawBand {
    /// "narrowband" (box of width_nm around centre_nm), "bessel-r" (550-900 nm, tabulated
    /// curve), "laser" or "monochromatic" (one line at centre_nm: a laser, or a star simulated as the paper's Sec. 3 does).
    kind: String,
    #[serde(default)]
    centre_nm: f64,
    #[serde(default)]
    width_nm: f64,
    /// Wavelength sampling step for broadband kinds.
    #[serde(default = "step")]
    step_nm: f64,
    /// Filter name for the FILTER keyword.
    filter: String,
}

fn step() -> f64 {
    20.0
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawExposure {
    exposure_s: f64,
    cadence_hz: f64,
    frames: usize,
    full_frames: usize,
    date_obs: String,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawDetector {
    instrument: String,
    pixels_per_lod: f64,
    roi_px: [usize; 2],
    quantum_efficiency: f64,
    gain_e_per_adu: f64,
    read_noise_e: f64,
    bias_adu: f64,
    #[serde(default = "twelve")]
    bit_depth: u32,
    #[serde(default)]
    dark_e_per_s: f64,
    #[serde(default)]
    hot_pixel_fraction: f64,
    #[serde(default = "hot_dark")]
    hot_dark_e_per_s: f64,
    #[serde(default)]
    cold_pixel_fraction: f64,
    #[serde(default)]
    cosmic_ray_rate_hz: f64,
    #[serde(default = "cr_e")]
    cosmic_ray_e: f64,
}

fn twelve() -> u32 {
    12
}
fn hot_dark() -> f64 {
    2e4
}
fn cr_e() -> f64 {
    3e4
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawGhosts {
    /// Offsets (lambda0/D) and intensity ratio of filter ghosts: shifted copies of the image.
    #[serde(default)]
    filter_offsets_lod: Vec<[f64; 2]>,
    #[serde(default)]
    filter_ratio: f64,
    /// The cover-plate reflection: the bare-aperture PSF (not diffracted by the hologram)
    /// at this offset from the zeroth order and from each filter ghost.
    #[serde(default)]
    cover_plate_offset_lod: Option<[f64; 2]>,
    #[serde(default)]
    cover_plate_ratio: f64,
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawAberrations {
    /// Static upstream aberrations: Noll indices and radians RMS at lambda0.
    #[serde(default)]
    noll: Vec<usize>,
    #[serde(default)]
    rad: Vec<f64>,
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawDrift {
    /// Slowly drifting quasi-static aberrations: Noll indices, amplitudes (rad RMS at
    /// lambda0) and periods (s) of `a_j(t) = rad_j sin(2 pi t / period_j + phase_j)`.
    #[serde(default)]
    noll: Vec<usize>,
    #[serde(default)]
    rad: Vec<f64>,
    #[serde(default)]
    period_s: Vec<f64>,
    /// Phases (degrees); default 0.
    #[serde(default)]
    phase_deg: Vec<f64>,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawFocusScan {
    positions_mm: Vec<f64>,
    /// Defocus (Noll 4, rad RMS at lambda0) per mm of secondary-mirror motion.
    rad_per_mm: f64,
    frames_per_position: usize,
    full_frames_per_position: usize,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawCalibration {
    /// SLM-injected aberrations: each sensed... any Noll mode, at each amplitude (rad RMS).
    noll: Vec<usize>,
    amplitudes_rad: Vec<f64>,
    frames_per_setting: usize,
    full_frames_per_setting: usize,
}

/// One FITS cube of the archive: its file stem, frames and the extra aberration it carries.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    pub stem: String,
    pub frames: usize,
    /// Extra `(noll, rad)` applied during the segment (focus position, SLM setting).
    pub extra: Vec<(usize, f64)>,
    /// The FOCUSPOS keyword (mm) where it applies.
    pub focus_mm: Option<f64>,
    /// Whether `extra` is put on by the SLM (calibration) rather than upstream of it (the
    /// telescope's focus): the cover-plate reflection bypasses the SLM.
    pub on_slm: bool,
}

/// Ghost images.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Ghosts {
    pub filter_offsets_lod: Vec<(f64, f64)>,
    pub filter_ratio: f64,
    pub cover_plate_offset_lod: Option<(f64, f64)>,
    pub cover_plate_ratio: f64,
}

/// One drifting quasi-static aberration: `a(t) = rad sin(2 pi t / period_s + phase_rad)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drift {
    pub noll: usize,
    /// Amplitude (rad RMS at lambda0).
    pub rad: f64,
    pub period_s: f64,
    pub phase_rad: f64,
}

impl Drift {
    /// The coefficient at time `t` (s).
    pub fn at(&self, t: f64) -> f64 {
        self.rad * (std::f64::consts::TAU * t / self.period_s + self.phase_rad).sin()
    }
}

/// Frozen-flow turbulence.
#[derive(Debug, Clone, PartialEq)]
pub struct Turbulence {
    pub seeing_arcsec: f64,
    pub r0_500nm_m: f64,
    pub outer_scale_m: f64,
    pub wind_speed_m_s: f64,
    pub wind_direction_deg: f64,
    pub screen_length_px: usize,
    pub screen: ScreenKind,
}

/// How the frozen-flow screen is made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScreenKind {
    /// Column extrusion ([`crate::optics::atmosphere::extruded`]), one pupil across.
    Extruded,
    /// One periodic FFT screen four pupils across.
    Periodic,
}

/// The longest screen (samples): 262,144 columns of a 128-sample pupil (132 rows) hold
/// 277 MB.
const MAX_SCREEN_LENGTH_PX: usize = 1 << 18;

/// A validated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub name: String,
    pub source: PathBuf,
    pub design: Design,
    pub seed: u64,
    pub target: String,
    pub magnitude: f64,
    /// Photons per second collected through the pupil at the band's peak throughput.
    pub photons_per_s: f64,
    pub pupil_diameter_m: f64,
    pub turbulence: Option<Turbulence>,
    pub band: Band,
    pub band_name: String,
    pub filter: String,
    pub exposure_s: f64,
    pub cadence_hz: f64,
    pub date_obs: String,
    pub instrument: String,
    /// The telescope's name (`telescope.name`).
    pub telescope: String,
    pub pixels_per_lod: f64,
    pub roi_px: (usize, usize),
    pub detector: Detector,
    pub ghosts: Ghosts,
    pub static_aberrations: Vec<(usize, f64)>,
    /// Quasi-static aberrations drifting over the archive.
    pub drift: Vec<Drift>,
    pub segments: Vec<Segment>,
    pub focus_rad_per_mm: Option<f64>,
    /// The `[loop]` table, where the scenario has one.
    pub control: Option<super::control::LoopSettings>,
    raw: RawScenario,
}

/// Bessel R transmission (Bessell 1990), nm and relative transmission.
const BESSEL_R: [(f64, f64); 20] = [
    (550.0, 0.00),
    (560.0, 0.23),
    (570.0, 0.74),
    (580.0, 0.91),
    (590.0, 0.98),
    (600.0, 1.00),
    (610.0, 0.98),
    (620.0, 0.96),
    (630.0, 0.93),
    (640.0, 0.90),
    (650.0, 0.86),
    (660.0, 0.81),
    (670.0, 0.78),
    (680.0, 0.72),
    (690.0, 0.67),
    (700.0, 0.61),
    (750.0, 0.35),
    (800.0, 0.14),
    (850.0, 0.03),
    (900.0, 0.00),
];

/// The Bessel R curve at `nm` (linear interpolation, 0 outside 550-900 nm).
pub fn bessel_r(nm: f64) -> f64 {
    BESSEL_R
        .windows(2)
        .find(|w| nm >= w[0].0 && nm <= w[1].0)
        .map_or(0.0, |w| {
            w[0].1 + (w[1].1 - w[0].1) * (nm - w[0].0) / (w[1].0 - w[0].0)
        })
}

impl Scenario {
    /// Reads and validates a scenario; `full` selects the paper-sized frame counts.
    pub fn from_file(path: &Path, full: bool) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: file.clone(),
            source,
        })?;
        let raw: RawScenario = toml::from_str(&text)
            .map_err(|e| crate::design::config::toml_error(&text, &file, &e))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Self::validate(raw, path, dir, full)
    }

    /// The scenario as TOML with defaults filled in.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(&self.raw).expect("a parsed scenario serialises")
    }

    fn validate(
        raw: RawScenario,
        path: &Path,
        dir: &Path,
        full: bool,
    ) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let c = Checker { file: &file };
        let design = Design::from_file(&dir.join(&raw.design))?;
        let t = &raw.target;
        if !t.magnitude.is_finite() {
            return Err(c.invalid("target.magnitude", t.magnitude, "must be finite"));
        }
        let zp = c.positive(
            "target.zero_point_photons_per_s_m2",
            t.zero_point_photons_per_s_m2,
        )?;
        let throughput = c.fraction("target.throughput", t.throughput)?;
        let d = c.positive("telescope.pupil_diameter_m", raw.telescope.pupil_diameter_m)?;
        let area = std::f64::consts::PI * d * d / 4.0;
        let photons_per_s = zp * 10f64.powf(-0.4 * t.magnitude) * throughput * area;
        let turbulence = match &raw.atmosphere {
            None => None,
            Some(a) => {
                let seeing = c.positive("atmosphere.seeing_arcsec", a.seeing_arcsec)?;
                if a.outer_scale_m.is_nan() || a.outer_scale_m <= 0.0 {
                    return Err(c.invalid(
                        "atmosphere.outer_scale_m",
                        a.outer_scale_m,
                        "must be positive (inf for Kolmogorov)",
                    ));
                }
                let screen = match a.screen.as_str() {
                    "extruded" => ScreenKind::Extruded,
                    "periodic" => ScreenKind::Periodic,
                    other => {
                        return Err(c.invalid(
                            "atmosphere.screen",
                            other,
                            "must be \"extruded\" or \"periodic\"",
                        ))
                    }
                };
                let max_len = match screen {
                    ScreenKind::Extruded => MAX_SCREEN_LENGTH_PX,
                    ScreenKind::Periodic => 65536,
                };
                if !(256..=max_len).contains(&a.screen_length_px) {
                    return Err(c.invalid(
                        "atmosphere.screen_length_px",
                        a.screen_length_px,
                        &format!(
                            "must be between 256 and {max_len} for a {} screen",
                            a.screen
                        ),
                    ));
                }
                Some(Turbulence {
                    seeing_arcsec: seeing,
                    r0_500nm_m: crate::optics::atmosphere::r0_from_seeing(seeing, 500e-9),
                    outer_scale_m: a.outer_scale_m,
                    wind_speed_m_s: c
                        .non_negative("atmosphere.wind_speed_m_s", a.wind_speed_m_s)?,
                    wind_direction_deg: a.wind_direction_deg,
                    screen_length_px: a.screen_length_px,
                    screen,
                })
            }
        };
        let b = &raw.band;
        let lambda0 = design.wavelength_nm;
        let sample = |nm: f64, w: f64| Wavelength {
            ratio: nm / lambda0,
            weight: w,
        };
        let (band, band_name) = match b.kind.as_str() {
            "laser" | "monochromatic" => (
                Band {
                    wavelengths: vec![sample(c.positive("band.centre_nm", b.centre_nm)?, 1.0)],
                },
                format!("laser {} nm", b.centre_nm),
            ),
            "narrowband" => {
                let centre = c.positive("band.centre_nm", b.centre_nm)?;
                let width = c.positive("band.width_nm", b.width_nm)?;
                let n = 3;
                let w = (0..n)
                    .map(|k| sample(centre + width * ((k as f64 + 0.5) / n as f64 - 0.5), 1.0))
                    .collect();
                (Band { wavelengths: w }, format!("{centre}/{width} nm"))
            }
            "bessel-r" => {
                let step = c.positive("band.step_nm", b.step_nm)?;
                // every wavelength is a propagation per frame; below 1 nm (350 over the
                // band) a tiny step neither adds accuracy nor, below 1e-13 nm, advances
                if step < 1.0 {
                    return Err(c.invalid(
                        "band.step_nm",
                        step,
                        "must be at least 1 nm (350 wavelengths over Bessel R's 550-900 nm)",
                    ));
                }
                let mut w = Vec::new();
                let mut nm = 550.0 + 0.5 * step;
                while nm < 900.0 {
                    w.push(sample(nm, bessel_r(nm)));
                    nm += step;
                }
                (Band { wavelengths: w }, "Bessel R 550-900 nm".into())
            }
            other => {
                return Err(c.invalid(
                    "band.kind",
                    format!("\"{other}\""),
                    "must be \"narrowband\", \"bessel-r\", \"laser\" or \"monochromatic\"",
                ))
            }
        };
        let e = &raw.exposure;
        let exposure_s = c.positive("exposure.exposure_s", e.exposure_s)?;
        let cadence_hz = c.positive("exposure.cadence_hz", e.cadence_hz)?;
        if exposure_s > 1.0 / cadence_hz + 1e-12 {
            return Err(c.invalid(
                "exposure.exposure_s",
                exposure_s,
                "is longer than one frame period (1/cadence_hz)",
            ));
        }
        let dt = &raw.detector;
        let q = c.positive("detector.pixels_per_lod", dt.pixels_per_lod)?;
        if !(8..=4096).contains(&dt.roi_px[0]) || !(8..=4096).contains(&dt.roi_px[1]) {
            return Err(c.invalid(
                "detector.roi_px",
                format!("{:?}", dt.roi_px),
                "each side must be between 8 and 4096",
            ));
        }
        if !(8..=16).contains(&dt.bit_depth) {
            return Err(c.invalid(
                "detector.bit_depth",
                dt.bit_depth,
                "must be between 8 and 16",
            ));
        }
        let detector = Detector {
            quantum_efficiency: c.fraction("detector.quantum_efficiency", dt.quantum_efficiency)?,
            gain_e_per_adu: c.positive("detector.gain_e_per_adu", dt.gain_e_per_adu)?,
            read_noise_e: c.non_negative("detector.read_noise_e", dt.read_noise_e)?,
            bias_adu: {
                let bias = c.non_negative("detector.bias_adu", dt.bias_adu)?;
                let full = f64::from((1u32 << dt.bit_depth) - 1);
                if bias >= full {
                    return Err(c.invalid(
                        "detector.bias_adu",
                        bias,
                        &format!(
                            "must lie below the {}-bit camera's full scale of {full} ADU",
                            dt.bit_depth
                        ),
                    ));
                }
                bias
            },
            bit_depth: dt.bit_depth,
            dark_e_per_s: c.non_negative("detector.dark_e_per_s", dt.dark_e_per_s)?,
            hot_pixel_fraction: c.fraction("detector.hot_pixel_fraction", dt.hot_pixel_fraction)?,
            hot_dark_e_per_s: c.non_negative("detector.hot_dark_e_per_s", dt.hot_dark_e_per_s)?,
            cold_pixel_fraction: c
                .fraction("detector.cold_pixel_fraction", dt.cold_pixel_fraction)?,
            cosmic_ray_rate_hz: c
                .non_negative("detector.cosmic_ray_rate_hz", dt.cosmic_ray_rate_hz)?,
            cosmic_ray_e: c.non_negative("detector.cosmic_ray_e", dt.cosmic_ray_e)?,
        };
        let g = &raw.ghosts;
        let ghosts = Ghosts {
            filter_offsets_lod: g.filter_offsets_lod.iter().map(|p| (p[0], p[1])).collect(),
            filter_ratio: c.non_negative("ghosts.filter_ratio", g.filter_ratio)?,
            cover_plate_offset_lod: g.cover_plate_offset_lod.map(|p| (p[0], p[1])),
            cover_plate_ratio: c.non_negative("ghosts.cover_plate_ratio", g.cover_plate_ratio)?,
        };
        let ab = &raw.aberrations;
        if ab.noll.len() != ab.rad.len() {
            return Err(c.invalid(
                "aberrations.rad",
                format!("{} values", ab.rad.len()),
                &format!("needs one per aberrations.noll entry ({})", ab.noll.len()),
            ));
        }
        for (k, j) in ab.noll.iter().enumerate() {
            if *j < 2 || *j > 231 {
                return Err(c.invalid(
                    &format!("aberrations.noll[{k}]"),
                    j,
                    "must be a Noll index between 2 and 231",
                ));
            }
        }
        let static_aberrations: Vec<(usize, f64)> = ab
            .noll
            .iter()
            .copied()
            .zip(ab.rad.iter().copied())
            .collect();
        let drift = Self::drift(&c, &raw.drift)?;
        let pick = |small: usize, big: usize| if full { big } else { small };
        let (segments, focus_rad_per_mm) = match (&raw.focus_scan, &raw.calibration) {
            (Some(_), Some(_)) => {
                return Err(c.invalid(
                    "focus_scan",
                    "(with calibration)",
                    "a scenario has a focus scan or an SLM calibration, not both",
                ))
            }
            (Some(f), None) => {
                let scale = c.positive("focus_scan.rad_per_mm", f.rad_per_mm)?;
                if f.positions_mm.is_empty() || f.frames_per_position == 0 {
                    return Err(c.invalid(
                        "focus_scan.positions_mm",
                        format!("{:?}", f.positions_mm),
                        "needs positions and frames_per_position >= 1",
                    ));
                }
                let n = pick(f.frames_per_position, f.full_frames_per_position);
                let segs = f
                    .positions_mm
                    .iter()
                    .enumerate()
                    .map(|(k, &mm)| Segment {
                        stem: format!("focus_{k:02}"),
                        frames: n,
                        extra: vec![(4, mm * scale)],
                        focus_mm: Some(mm),
                        on_slm: false,
                    })
                    .collect();
                (segs, Some(scale))
            }
            (None, Some(cal)) => {
                let n = pick(cal.frames_per_setting, cal.full_frames_per_setting);
                let mut segs = vec![Segment {
                    stem: "flat".into(),
                    frames: n,
                    extra: vec![],
                    focus_mm: None,
                    on_slm: true,
                }];
                for j in &cal.noll {
                    for a in &cal.amplitudes_rad {
                        segs.push(Segment {
                            stem: format!("slm_z{j}_{a:+.2}"),
                            frames: n,
                            extra: vec![(*j, *a)],
                            focus_mm: None,
                            on_slm: true,
                        });
                    }
                }
                (segs, None)
            }
            (None, None) => (
                vec![Segment {
                    stem: "seeing".into(),
                    frames: pick(e.frames, e.full_frames),
                    extra: vec![],
                    focus_mm: None,
                    on_slm: false,
                }],
                None,
            ),
        };
        if segments.iter().any(|s| s.frames == 0) {
            return Err(c.invalid("exposure.frames", 0, "every file needs at least one frame"));
        }
        let duration_s = segments.iter().map(|s| s.frames).sum::<usize>() as f64 / cadence_hz;
        let control = raw
            .control
            .as_ref()
            .map(|l| super::control::LoopSettings::from_raw(&c, l, duration_s))
            .transpose()?;
        Ok(Self {
            name: raw.name.clone(),
            source: path.to_path_buf(),
            design,
            seed: raw.seed,
            target: t.name.clone(),
            magnitude: t.magnitude,
            photons_per_s,
            pupil_diameter_m: d,
            turbulence,
            band,
            band_name,
            filter: b.filter.clone(),
            exposure_s,
            cadence_hz,
            date_obs: e.date_obs.clone(),
            instrument: dt.instrument.clone(),
            telescope: raw.telescope.name.clone(),
            pixels_per_lod: q,
            roi_px: (dt.roi_px[0], dt.roi_px[1]),
            detector,
            ghosts,
            static_aberrations,
            drift,
            segments,
            focus_rad_per_mm,
            control,
            raw,
        })
    }

    /// The `[drift]` table checked: one amplitude and period per Noll index, phases optional.
    fn drift(c: &Checker, d: &RawDrift) -> Result<Vec<Drift>, ConfigError> {
        let n = d.noll.len();
        for (key, len) in [
            ("drift.rad", d.rad.len()),
            ("drift.period_s", d.period_s.len()),
        ] {
            if len != n {
                return Err(c.invalid(
                    key,
                    format!("{len} values"),
                    &format!("needs one per drift.noll entry ({n})"),
                ));
            }
        }
        if !d.phase_deg.is_empty() && d.phase_deg.len() != n {
            return Err(c.invalid(
                "drift.phase_deg",
                format!("{} values", d.phase_deg.len()),
                &format!("needs none or one per drift.noll entry ({n})"),
            ));
        }
        (0..n)
            .map(|k| {
                let noll = d.noll[k];
                if !(2..=231).contains(&noll) {
                    return Err(c.invalid(
                        &format!("drift.noll[{k}]"),
                        noll,
                        "must be a Noll index between 2 and 231",
                    ));
                }
                let phase_deg = d.phase_deg.get(k).copied().unwrap_or(0.0);
                if !phase_deg.is_finite() {
                    return Err(c.invalid(
                        &format!("drift.phase_deg[{k}]"),
                        phase_deg,
                        "must be a finite number",
                    ));
                }
                Ok(Drift {
                    noll,
                    rad: c.non_negative(&format!("drift.rad[{k}]"), d.rad[k])?,
                    period_s: c.positive(&format!("drift.period_s[{k}]"), d.period_s[k])?,
                    phase_rad: phase_deg.to_radians(),
                })
            })
            .collect()
    }

    /// Total frames over all segments.
    pub fn total_frames(&self) -> usize {
        self.segments.iter().map(|s| s.frames).sum()
    }

    /// The segment holding global frame `index` (`index < total_frames()`).
    pub fn segment_of(&self, index: usize) -> &Segment {
        let mut start = 0;
        for s in &self.segments {
            if index < start + s.frames {
                return s;
            }
            start += s.frames;
        }
        panic!("frame {index} beyond the scenario's {start} frames")
    }

    /// Caps every segment at `n` frames (the `--frames` override).
    pub fn limit_frames(&mut self, n: usize) {
        for s in &mut self.segments {
            s.frames = s.frames.min(n).max(1);
        }
    }
}
