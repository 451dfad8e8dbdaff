//! Reading MCAP frame streams (what [`super::FrameStream`] writes, or any MCAP of
//! `foxglove.RawImage` frames in JSON): frames in message order, each with its log time and
//! the stacking key from the `/camera/meta` message that follows it. A file still being
//! written reads on from where it is.

use crate::io::pixels::Pixels;
use base64::Engine;
use ndarray::Array2;
use std::io::Read;

/// The largest MCAP record accepted (a 4k x 4k 32-bit frame in base64 JSON is ~90 MB).
const MAX_MCAP_RECORD: usize = 256 << 20;

/// A frame as read: its index, its log time (s), its group, and the pixels.
pub struct McapFrame {
    pub frame: usize,
    pub time_s: f64,
    /// The stacking key's value, when a number.
    pub group: Option<f64>,
    /// The stacking key's text when it is there but not a finite number.
    pub bad_group: Option<String>,
    pub pixels: Pixels,
}

/// Reads the frames of an MCAP stream a chunk at a time.
pub struct FrameReader {
    messages: Box<mcap::io::MessageReader<std::io::BufReader<Box<dyn Read + Send>>>>,
    next: usize,
    /// The frame waiting for the metadata message that follows it, with its log time (ns).
    pending: Option<(u64, Pixels)>,
    /// The stacking key, lower case.
    group_key: Option<String>,
}

impl FrameReader {
    /// Reads `bytes` (a file, or one still being written); `group_key` names the stacking key.
    pub fn new(bytes: Box<dyn Read + Send>, group_key: Option<&str>) -> Self {
        Self {
            messages: Box::new(mcap::io::MessageReader::new_with_options(
                std::io::BufReader::new(bytes),
                // a corrupt length field must be an error, not a huge allocation
                mcap::sans_io::LinearReaderOptions::default()
                    .with_record_length_limit(MAX_MCAP_RECORD),
            )),
            next: 0,
            pending: None,
            group_key: group_key.map(str::to_lowercase),
        }
    }

    /// Up to `n` more frames (none at the end); an error says what is wrong with the stream.
    pub fn frames(&mut self, n: usize) -> Result<Vec<McapFrame>, String> {
        let mut out = Vec::new();
        while out.len() < n {
            let Some(m) = self.messages.next() else { break };
            let m = m.map_err(|e| format!("unreadable MCAP: {e}"))?;
            match m.channel.topic.as_str() {
                "/camera/image" => {
                    raw_image_channel(&m.channel)?;
                    emit(&mut self.pending, (None, None), &mut self.next, &mut out);
                    self.pending = Some((m.log_time, decode_raw_image(&m.data)?));
                }
                "/camera/meta" => {
                    let group = self
                        .group_key
                        .as_deref()
                        .map_or((None, None), |k| meta_group(&m.data, k));
                    emit(&mut self.pending, group, &mut self.next, &mut out);
                }
                _ => {}
            }
        }
        if out.len() < n {
            emit(&mut self.pending, (None, None), &mut self.next, &mut out);
        }
        Ok(out)
    }
}

/// Moves the frame waiting for its metadata (if any) into `out` as frame `next`.
fn emit(
    pending: &mut Option<(u64, Pixels)>,
    (group, bad_group): (Option<f64>, Option<String>),
    next: &mut usize,
    out: &mut Vec<McapFrame>,
) {
    if let Some((t, image)) = pending.take() {
        out.push(McapFrame {
            frame: *next,
            time_s: t as f64 * 1e-9,
            group,
            bad_group,
            pixels: image,
        });
        *next += 1;
    }
}

/// A field of a `/camera/meta` object, by key (case-insensitive; FOCUSPOS is the simulator's
/// `focus_mm`): its value when a number, else its text when it is there at all.
fn meta_group(data: &[u8], key: &str) -> (Option<f64>, Option<String>) {
    let Ok(serde_json::Value::Object(obj)) = serde_json::from_slice(data) else {
        return (None, None);
    };
    let alias = if key == "focuspos" { "focus_mm" } else { key };
    match obj
        .iter()
        .find(|(k, _)| k.to_lowercase() == key || k.as_str() == alias)
    {
        None => (None, None),
        Some((_, v)) => match v.as_f64() {
            Some(x) => (Some(x), None),
            None => (None, Some(v.to_string())),
        },
    }
}

/// Refuses a `/camera/image` channel that does not carry `foxglove.RawImage` in JSON (a
/// protobuf or ROS encoding would decode as garbage or not at all).
fn raw_image_channel(c: &mcap::Channel) -> Result<(), String> {
    let schema = c.schema.as_ref().map(|s| s.name.as_str());
    if c.message_encoding != "json" || schema.is_some_and(|n| n != "foxglove.RawImage") {
        return Err(format!(
            "channel {} carries `{}` in `{}` encoding; cmws reads foxglove.RawImage in JSON",
            c.topic,
            schema.unwrap_or("(no schema)"),
            c.message_encoding
        ));
    }
    Ok(())
}

/// The pixels of a JSON `foxglove.RawImage` (mono8, mono16 or 32FC1, little-endian).
pub fn decode_raw_image(data: &[u8]) -> Result<Pixels, String> {
    let v: serde_json::Value =
        serde_json::from_slice(data).map_err(|e| format!("RawImage is not JSON: {e}"))?;
    let w = v["width"].as_u64().ok_or("RawImage without width")? as usize;
    let h = v["height"].as_u64().ok_or("RawImage without height")? as usize;
    let enc = v["encoding"].as_str().unwrap_or("mono16");
    let raw = base64::engine::general_purpose::STANDARD
        .decode(v["data"].as_str().ok_or("RawImage without data")?)
        .map_err(|e| format!("RawImage data: {e}"))?;
    // every value of these encodings is exact in f32
    let px: Vec<f32> = match enc {
        "mono8" | "8UC1" => raw.iter().map(|&b| f32::from(b)).collect(),
        "mono16" | "16UC1" => raw
            .chunks_exact(2)
            .map(|c| f32::from(u16::from_le_bytes([c[0], c[1]])))
            .collect(),
        "32FC1" => raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
        other => return Err(format!("RawImage encoding `{other}` is not supported")),
    };
    if px.len() != w * h || w * h == 0 {
        return Err(format!("RawImage of {w} x {h} holds {} pixels", px.len()));
    }
    Array2::from_shape_vec((h, w), px)
        .map(Pixels::F32)
        .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_images_of_every_supported_encoding_decode_and_bad_ones_are_named() {
        let b64 = |bytes: &[u8]| base64::engine::general_purpose::STANDARD.encode(bytes);
        let msg = |enc: &str, w: usize, h: usize, bytes: &[u8]| {
            serde_json::json!({"width": w, "height": h, "encoding": enc, "data": b64(bytes)})
                .to_string()
        };
        let m8 = decode_raw_image(msg("mono8", 2, 1, &[3, 250]).as_bytes()).unwrap();
        assert_eq!(m8.at((0, 1)), 250.0);
        let m16 = decode_raw_image(msg("mono16", 1, 2, &[1, 1, 0, 2]).as_bytes()).unwrap();
        assert_eq!((m16.at((0, 0)), m16.at((1, 0))), (257.0, 512.0));
        let f = 1.5f32.to_le_bytes();
        let f32c1 = decode_raw_image(msg("32FC1", 1, 1, &f).as_bytes()).unwrap();
        assert_eq!(f32c1.at((0, 0)), 1.5);
        let e = decode_raw_image(msg("rgb8", 1, 1, &[1, 2, 3]).as_bytes()).unwrap_err();
        assert!(e.contains("rgb8"), "{e}");
        let e = decode_raw_image(msg("mono16", 4, 4, &[0, 0]).as_bytes()).unwrap_err();
        assert!(e.contains("4 x 4 holds 1 pixels"), "{e}");
    }
}
