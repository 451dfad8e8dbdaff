//! MCAP frame streams: one `foxglove.RawImage` message (JSON encoding, `mono16`, data in
//! base64 as Foxglove's JSON schema has it) per frame on `/camera/image`, and one JSON
//! metadata message per frame on `/camera/meta`. Chunks are zstd-compressed by `mcap`.
//! Written here, read by [`read::FrameReader`].

mod read;
pub use read::{decode_raw_image, FrameReader, McapFrame};

use super::IoError;
use base64::Engine;
use mcap::records::MessageHeader;
use ndarray::Array2;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

/// The Foxglove `RawImage` JSON schema (the fields cmws writes).
pub const RAW_IMAGE_SCHEMA: &str = r#"{"title":"foxglove.RawImage","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"frame_id":{"type":"string"},"width":{"type":"integer","minimum":0},"height":{"type":"integer","minimum":0},"encoding":{"type":"string"},"step":{"type":"integer","minimum":0},"data":{"type":"string","contentEncoding":"base64"}}}"#;

const META_SCHEMA: &str = r#"{"title":"cmws.FrameMeta","type":"object"}"#;

/// An MCAP error on `path`.
pub fn err(path: &Path, e: impl std::fmt::Display) -> IoError {
    IoError::Table {
        path: path.display().to_string(),
        message: format!("MCAP: {e}"),
    }
}

/// An open MCAP frame stream.
pub struct FrameStream {
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    image: u16,
    meta: u16,
    sequence: u32,
    path: std::path::PathBuf,
}

/// An MCAP writer on `file` (at `path`, for messages), cmws named as its library.
pub fn writer(
    file: std::fs::File,
    path: &Path,
) -> Result<mcap::Writer<BufWriter<std::fs::File>>, IoError> {
    mcap::WriteOptions::new()
        .profile("")
        .library(format!("cmws {}", crate::VERSION))
        .create(BufWriter::new(file))
        .map_err(|e| err(path, e))
}

impl FrameStream {
    pub fn create(path: &Path) -> Result<Self, IoError> {
        let f = std::fs::File::create(path).map_err(|e| IoError::file(path, e))?;
        let mut writer = writer(f, path)?;
        let s_img = writer
            .add_schema(
                "foxglove.RawImage",
                "jsonschema",
                RAW_IMAGE_SCHEMA.as_bytes(),
            )
            .map_err(|e| err(path, e))?;
        let s_meta = writer
            .add_schema("cmws.FrameMeta", "jsonschema", META_SCHEMA.as_bytes())
            .map_err(|e| err(path, e))?;
        let none = BTreeMap::new();
        let image = writer
            .add_channel(s_img, "/camera/image", "json", &none)
            .map_err(|e| err(path, e))?;
        let meta = writer
            .add_channel(s_meta, "/camera/meta", "json", &none)
            .map_err(|e| err(path, e))?;
        Ok(Self {
            writer,
            image,
            meta,
            sequence: 0,
            path: path.to_path_buf(),
        })
    }

    /// Appends one frame at `time_ns` (nanoseconds since the archive's start epoch) with its
    /// metadata object.
    pub fn write(
        &mut self,
        image: &Array2<u16>,
        time_ns: u64,
        frame_id: &str,
        meta: &serde_json::Value,
    ) -> Result<(), IoError> {
        let (h, w) = image.dim();
        let bytes: Vec<u8> = image.iter().flat_map(|v| v.to_le_bytes()).collect();
        let msg = serde_json::json!({
            "timestamp": {"sec": time_ns / 1_000_000_000, "nsec": time_ns % 1_000_000_000},
            "frame_id": frame_id,
            "width": w,
            "height": h,
            "encoding": "mono16",
            "step": 2 * w,
            "data": base64::engine::general_purpose::STANDARD.encode(&bytes),
        });
        for (channel, body) in [(self.image, msg), (self.meta, meta.clone())] {
            let header = MessageHeader {
                channel_id: channel,
                sequence: self.sequence,
                log_time: time_ns,
                publish_time: time_ns,
            };
            let data = serde_json::to_vec(&body).expect("JSON values serialise");
            self.writer
                .write_to_known_channel(&header, &data)
                .map_err(|e| err(&self.path, e))?;
        }
        self.sequence += 1;
        Ok(())
    }

    pub fn finish(mut self) -> Result<(), IoError> {
        self.writer.finish().map_err(|e| err(&self.path, e))?;
        Ok(())
    }
}

/// Reads back every `/camera/image` frame of an MCAP file as `(log_time_ns, image)`.
pub fn read_frames(path: &Path) -> Result<Vec<(u64, Array2<u16>)>, IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::file(path, e))?;
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).map_err(|e| err(path, e))? {
        let m = m.map_err(|e| err(path, e))?;
        if m.channel.topic != "/camera/image" {
            continue;
        }
        let v: serde_json::Value = serde_json::from_slice(&m.data).map_err(|e| err(path, e))?;
        let (w, h) = (
            v["width"].as_u64().unwrap_or(0) as usize,
            v["height"].as_u64().unwrap_or(0) as usize,
        );
        let raw = base64::engine::general_purpose::STANDARD
            .decode(v["data"].as_str().unwrap_or(""))
            .map_err(|e| err(path, e))?;
        let px: Vec<u16> = raw
            .chunks_exact(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]))
            .collect();
        let img = Array2::from_shape_vec((h, w), px).map_err(|e| err(path, e))?;
        out.push((m.log_time, img));
    }
    Ok(out)
}
