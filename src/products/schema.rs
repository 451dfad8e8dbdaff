//! The JSON products as types: every writer and reader of these files goes through them, so a
//! renamed or retyped field fails to compile rather than reading as missing. The analyses'
//! summaries live with their analyses and are re-exported here.

use crate::io::json::nan_from_null;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub use crate::reduce::atmosphere::AtmosphereSummary;
pub use crate::reduce::focus_fit::FocusFitSummary;
pub use crate::reduce::spectral::SpectralSummary;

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
        assert!(from_text::<GeometryJson>(r#"{"scale_px_per_lod": 4.0}"#).is_err());
    }
}
