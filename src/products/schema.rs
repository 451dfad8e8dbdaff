//! The JSON products as types: every writer and reader of these files goes through them, so a
//! renamed or retyped field fails to compile rather than reading as missing. The analyses'
//! summaries live with their analyses and are re-exported here.

use crate::io::json::{nan_from_null, nan_rows_from_nulls, nans_from_nulls};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub use crate::io::atomic::ProductManifest;
pub use crate::products::design_build::Summary as DesignSummary;
pub use crate::reduce::analysis::atmosphere::AtmosphereSummary;
pub use crate::reduce::analysis::focus_fit::FocusFitSummary;
pub use crate::reduce::analysis::spectral::SpectralSummary;

/// A reduction's `geometry.json`: the detector geometry the frames were reduced with. Read
/// back by `register.geometry_from`, which needs only the scale and rotation, so a file
/// written by hand with those two (a lab measurement) reads too.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GeometryJson {
    /// Pixels per lambda0/D.
    #[serde(deserialize_with = "nan_from_null")]
    pub scale_px_per_lod: f64,
    /// Counter-clockwise, degrees.
    #[serde(deserialize_with = "nan_from_null")]
    pub rotation_deg: f64,
    /// The star's pixel `(x, y)`, zero-based.
    #[serde(default)]
    pub offset_px: [f64; 2],
    /// Frames in the co-add it was solved or placed on.
    #[serde(default)]
    pub frames_coadded: usize,
    /// Where it came from (solved, as given, or the file its scale and rotation came from).
    #[serde(default)]
    pub source: String,
    /// Frame size `(width, height)` in pixels.
    #[serde(default)]
    pub frame_px: [usize; 2],
}

/// A reduction's `manifest.json` (written last: its presence means the products are whole).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReductionManifest {
    /// `"reduction"` (absent in manifests written before products named their kind).
    #[serde(default)]
    pub product: Option<String>,
    /// Of configuration, design, cmws version and inputs; `-shard-I-of-N` for a shard.
    pub fingerprint: String,
    pub frames: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rejected: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stacks: Option<usize>,
    /// `I/N` for a shard (`--shard`).
    #[serde(default)]
    pub shard: Option<String>,
    /// The shard folders a merged reduction was made from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub merged_from: Option<Vec<String>>,
    /// Every product's size in bytes.
    #[serde(default)]
    pub products: BTreeMap<String, u64>,
}

/// `response.json` from `cmws calibrate`: the empirical response, loadable as
/// `photometry.response`. Only `modes`, `g` and `reference_metric` are needed to load one, so
/// a response measured elsewhere and written by hand reads too.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ResponseJson {
    #[serde(default)]
    pub cmws_version: String,
    #[serde(default)]
    pub design: String,
    /// The sensed modes' labels, in the design's order.
    pub modes: Vec<String>,
    /// `G[i][j] = dI_i / da_j`.
    #[serde(deserialize_with = "nan_rows_from_nulls")]
    pub g: Vec<Vec<f64>>,
    /// The metric of the unaberrated setting.
    #[serde(deserialize_with = "nans_from_nulls")]
    pub reference_metric: Vec<f64>,
    #[serde(default, deserialize_with = "nan_from_null")]
    pub condition_number: f64,
    /// `(Noll label, amplitude rad, frames)` of every setting used.
    #[serde(default)]
    pub settings: Vec<(String, f64, usize)>,
    /// The simulated G refitted at the same amplitudes, and `G_jj` empirical over it, less 1.
    #[serde(default, deserialize_with = "nan_rows_from_nulls")]
    pub simulated_g_same_amplitudes: Vec<Vec<f64>>,
    #[serde(default, deserialize_with = "nans_from_nulls")]
    pub diagonal_difference: Vec<f64>,
    /// The design's own simulated G (its calibration amplitudes), and the same ratio to it.
    #[serde(default, deserialize_with = "nan_rows_from_nulls")]
    pub design_g: Vec<Vec<f64>>,
    #[serde(default, deserialize_with = "nans_from_nulls")]
    pub diagonal_difference_design: Vec<f64>,
}

/// One input of a reduction, as `config.json` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputJson {
    /// The name relative to the input it was found under.
    pub name: String,
    pub path: String,
}

/// A reduction's `config.json`: how it was run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConfigJson {
    pub cmws_version: String,
    /// The pipeline as run, overrides applied (its stages with every default filled in).
    pub pipeline: serde_json::Value,
    pub pipeline_file: String,
    /// The design file's text.
    pub design: String,
    /// `"simulated"` or the `response.json` used.
    pub response: String,
    pub inputs: Vec<InputJson>,
}

/// `loop.json` from `cmws closed-loop`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoopJson {
    pub cmws_version: String,
    pub design: String,
    pub amplitude_per_mode_rad: f64,
    pub gain: f64,
    pub iterations: usize,
    /// The sign of each mode's initial aberration.
    pub signs: Vec<f64>,
    pub seed: Option<u64>,
    #[serde(deserialize_with = "nan_from_null")]
    pub initial_residual_rms: f64,
    /// The first iteration with a residual under 1e-2 rad RMS.
    pub converged_at: Option<usize>,
    #[serde(deserialize_with = "nan_from_null")]
    pub final_residual_rms: f64,
    pub final_strehl: Option<f64>,
    pub reconstruction_reference: crate::design::config::ReferenceKind,
}

/// `map.json` from `cmws convergence-map`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapJson {
    pub cmws_version: String,
    pub design: String,
    pub iterations: usize,
    pub signs: Vec<f64>,
    pub seed: Option<u64>,
    pub cells: usize,
    pub converged_cells: usize,
    /// The dynamic range: the smallest initial amplitude at which no gain converges.
    pub smallest_amplitude_failing_at_every_gain: Option<f64>,
}

/// `stream.json` from `cmws stream`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StreamJson {
    pub cmws_version: String,
    pub design: String,
    pub from: String,
    pub to: String,
    /// Frames reduced after the first (which placed the geometry, and is reported apart).
    pub frames: u64,
    /// Frames the source posted that were never read (gone from its buffer when reached).
    pub missed: u64,
    /// Frames posted during the set-up, not read.
    #[serde(default)]
    pub passed_over: u64,
    /// Frames taken from the source's circular buffer because the reader was behind.
    #[serde(default)]
    pub kept: u64,
    /// The first frame's latency (ms), set-up included; `None` when it was flagged.
    #[serde(default)]
    pub first_latency_ms: Option<f64>,
    /// Frames flagged by a stage: reduced, their coefficients not posted.
    pub flagged: u64,
    /// Posted coefficients' `writetime` minus their frame's (us): median, 99th percentile,
    /// largest; `None` before any post.
    pub latency_p50_us: Option<f64>,
    pub latency_p99_us: Option<f64>,
    pub latency_max_us: Option<f64>,
    /// Times the source stream was re-created by a restarted producer and followed.
    #[serde(default)]
    pub restarts: u64,
    /// The run ended because no frame came for this long (`--timeout`, s), and why.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub silent_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub silent_because: Option<String>,
}

/// `loop.json` of a loop through the streams (`cmws simulate --dm`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StreamLoopJson {
    pub cmws_version: String,
    pub design: String,
    pub scenario: String,
    pub frames_stream: String,
    pub dm_stream: String,
    /// The mirror's gain (its `GAIN` keyword).
    pub gain: f64,
    pub iterations: usize,
    /// Quadrature sum of the true sensed-mode coefficients (rad), before any correction.
    pub initial_residual_rms: f64,
    /// First iteration with that residual below 0.01 rad.
    pub converged_at: Option<usize>,
    pub final_residual_rms: f64,
    /// Strehl of the last frame's wavefront (tip and tilt removed).
    pub final_strehl: Option<f64>,
    /// Frame posted to the mirror's answer posted (us): median and largest.
    pub loop_latency_median_us: f64,
    pub loop_latency_max_us: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::json::{from_text, to_text};

    #[test]
    fn geometry_and_manifests_round_trip_and_older_manifests_still_read() {
        let g = GeometryJson {
            scale_px_per_lod: 4.011,
            rotation_deg: 0.087,
            offset_px: [127.5, 128.25],
            frames_coadded: 32,
            source: "solved on the co-add".into(),
            frame_px: [256, 256],
        };
        assert_eq!(from_text::<GeometryJson>(&to_text(&g)).unwrap(), g);
        let m = ReductionManifest {
            product: Some("reduction".into()),
            fingerprint: "ab".into(),
            frames: 27,
            rejected: Some(1),
            stacks: Some(9),
            shard: None,
            merged_from: None,
            products: [("frames.parquet".to_string(), 1234)].into(),
        };
        let text = to_text(&m);
        assert!(text.contains("\"shard\": null") && !text.contains("merged_from"));
        assert_eq!(from_text::<ReductionManifest>(&text).unwrap(), m);
        // a merged manifest from before products named their kind
        let old = r#"{"fingerprint": "ab", "frames": 3, "merged_from": ["a", "b"]}"#;
        let m: ReductionManifest = from_text(old).unwrap();
        assert_eq!((m.product, m.merged_from.unwrap().len()), (None, 2));
        assert!(from_text::<GeometryJson>(r#"{"rotation_deg": 4.0}"#).is_err());
        // a hand-written response with what loading needs
        let r: ResponseJson =
            from_text(r#"{"modes": ["4"], "g": [[0.5]], "reference_metric": [null]}"#).unwrap();
        assert!(r.reference_metric[0].is_nan() && r.settings.is_empty());
        assert!(from_text::<ResponseJson>(r#"{"modes": ["4"], "g": [[0.5]]}"#).is_err());
    }
}

/// `experiment.json` of `cmws ncpa`: the loop's settings, each run's settled dark hole and
/// residual, the improvement factors and the design's own floor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NcpaJson {
    pub cmws_version: String,
    pub scenario: String,
    pub design: String,
    pub gain: f64,
    pub leak: f64,
    pub update_frames: usize,
    pub delay_frames: usize,
    pub settled_after_s: f64,
    /// Open, closed, oracle.
    pub runs: Vec<NcpaRunJson>,
    /// Open over closed settled contrast, and its 1-sigma error.
    pub improvement: f64,
    pub improvement_error: f64,
    /// `open / (closed + 2 sigma_closed)`: what the frames can say where the corrected
    /// contrast is lost in their noise.
    pub improvement_lower_limit: f64,
    /// Open over oracle: the most a perfect sensor of these modes gives.
    pub oracle_improvement: f64,
    pub oracle_improvement_error: f64,
    /// `design build`'s noise-free dark-hole mean, APP and hologram (of the peak).
    pub design_floor: f64,
    /// The APP alone.
    pub design_floor_app: f64,
    /// Frames made, reduced and corrected per second of wall-clock time.
    pub frames_per_s: f64,
    /// The closed run's noise per sensed mode (rad RMS at lambda0): the estimate's scatter
    /// about the truth per frame and the settled residual, each measured and predicted from
    /// the photon, read and dark noise of the apertures' fluxes (type-B metric only).
    pub noise: Vec<NcpaNoiseJson>,
    /// The `contrast` stage's zone, where it has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zone: Option<NcpaZoneJson>,
}

/// `experiment.json`'s `zone`: a disc of the dark hole (lambda0/D from the star), the
/// design's noise-free contrast there and the improvements in it (as the hole's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NcpaZoneJson {
    pub centre_lod: [f64; 2],
    pub radius_lod: f64,
    pub design_floor: f64,
    pub improvement: f64,
    pub improvement_error: f64,
    pub oracle_improvement: f64,
    pub oracle_improvement_error: f64,
}

/// One mode of `experiment.json`'s `noise`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NcpaNoiseJson {
    pub mode: String,
    pub predicted_sigma: f64,
    pub measured_sigma: f64,
    pub predicted_residual: f64,
    pub measured_residual: f64,
}

/// One run of `experiment.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NcpaRunJson {
    pub run: String,
    pub frames: usize,
    pub flagged: usize,
    /// Mean dark-hole contrast over the settled frames (of the unaberrated peak).
    pub settled_contrast: f64,
    /// Its standard error from block means.
    pub settled_contrast_error: f64,
    pub settled_frames: usize,
    /// Mean true residual RMS over the settled frames, in the sensed modes and outside them
    /// (rad at lambda0).
    pub settled_sensed_rms: f64,
    pub settled_outside_rms: f64,
    /// The settled mean contrast in the `contrast` stage's zone and its error, where it has
    /// one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settled_zone_contrast: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settled_zone_contrast_error: Option<f64>,
}
