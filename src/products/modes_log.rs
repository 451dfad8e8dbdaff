//! The MCAP log of `cmws stream` (`--to mcap:PATH`): one JSON message per frame reduced on
//! `/cmws/modes` (schema `cmws.Modes`): the frame's `cnt0`, its time stamp (ns since 1970),
//! the modes' labels, the coefficients (rad RMS) and `sigma_wfs`; log time = when it was
//! written, publish time = the frame's. The chunk under way is written out every 50 ms, so
//! the file can be followed while it grows; complete (summary and footer) once the run ends.

use crate::io::mcap::{err, writer};
use crate::io::IoError;
use crate::optics::modes::ModeId;
use mcap::records::MessageHeader;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// The JSON schema of a `/cmws/modes` message.
pub const MODES_SCHEMA: &str = r#"{"title":"cmws.Modes","type":"object","properties":{"cnt0":{"type":"integer","minimum":0},"frame_time_ns":{"type":"integer"},"modes":{"type":"array","items":{"type":"string"}},"coefficients":{"type":"array","items":{"type":"number"},"description":"rad RMS at lambda0"},"sigma_wfs":{"type":"number"}}}"#;

/// How often the chunk under way is finished and flushed to the file (ns), so a follower
/// lags the run by this much at most.
const FLUSH_NS: i64 = 50_000_000;

/// An open log.
pub struct ModesLog {
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    channel: u16,
    modes: Vec<String>,
    sequence: u32,
    flushed_ns: i64,
    path: PathBuf,
}

impl ModesLog {
    /// Creates `path`; an existing file is refused (bad input), never replaced.
    pub fn create(path: &Path, ids: &[ModeId]) -> Result<Self, IoError> {
        let f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::AlreadyExists => IoError::Refused {
                    flag: "--to",
                    path: path.display().to_string(),
                    reason: "exists; an MCAP log is written to a new file".into(),
                },
                _ => IoError::file(path, e),
            })?;
        let mut writer = writer(f, path)?;
        let schema = writer
            .add_schema("cmws.Modes", "jsonschema", MODES_SCHEMA.as_bytes())
            .map_err(|e| err(path, e))?;
        let channel = writer
            .add_channel(schema, "/cmws/modes", "json", &BTreeMap::new())
            .map_err(|e| err(path, e))?;
        Ok(Self {
            writer,
            channel,
            modes: ids.iter().map(ModeId::label).collect(),
            sequence: 0,
            flushed_ns: 0,
            path: path.to_path_buf(),
        })
    }

    /// Appends one frame's coefficients and their `sigma_wfs`, logged at `now_ns`.
    pub fn write(
        &mut self,
        cnt0: u64,
        frame_ns: i64,
        coeffs: &[f64],
        sigma_wfs: f64,
        now_ns: i64,
    ) -> Result<(), IoError> {
        let body = serde_json::json!({
            "cnt0": cnt0,
            "frame_time_ns": frame_ns,
            "modes": self.modes,
            "coefficients": coeffs,
            "sigma_wfs": sigma_wfs,
        });
        let header = MessageHeader {
            channel_id: self.channel,
            sequence: self.sequence,
            log_time: now_ns.max(0) as u64,
            publish_time: frame_ns.max(0) as u64,
        };
        let data = serde_json::to_vec(&body).expect("JSON values serialise");
        self.writer
            .write_to_known_channel(&header, &data)
            .map_err(|e| err(&self.path, e))?;
        self.sequence = self.sequence.wrapping_add(1);
        if now_ns - self.flushed_ns > FLUSH_NS {
            self.writer.flush().map_err(|e| err(&self.path, e))?;
            self.flushed_ns = now_ns;
        }
        Ok(())
    }

    /// Writes the summary and footer.
    pub fn finish(mut self) -> Result<(), IoError> {
        self.writer.finish().map_err(|e| err(&self.path, e))?;
        Ok(())
    }
}
