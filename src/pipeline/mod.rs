//! The reduction pipeline: a pipeline file ([`config`]) names the design and the ordered
//! stages; [`inputs`] finds and reads the frames; [`prepare`] solves the detector geometry
//! and builds the stages; [`runner`] streams the archive through them in chunks, in
//! parallel, and [`products`] writes the tables, plots and manifest atomically.

pub mod calibrate;
pub mod config;
pub mod filing;
pub mod in_memory;
pub mod inputs;
pub mod merge;
pub mod prepare;
pub mod products;
pub mod runner;
pub mod science_loop;
pub mod shard;
pub mod stream;
pub mod truth;

pub use config::{Overrides, PipelineConfig};

#[cfg(test)]
mod tests;
pub use runner::{reduce, Outcome, RunOptions};

/// Why a reduction could not run.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("pipeline file {file}: {message}")]
    Config { file: String, message: String },
    #[error("pipeline file {file}: key `{key}` = {value}: {reason}")]
    Invalid {
        file: String,
        key: String,
        value: String,
        reason: String,
    },
    #[error("input {path}: {message}")]
    Input { path: String, message: String },
    /// A command-line `--set LABEL.KEY=VALUE` that the stage cannot take.
    #[error("--set {setting}: {reason} (pipeline file {file})")]
    Setting {
        file: String,
        setting: String,
        reason: String,
    },
    #[error(transparent)]
    Design(#[from] crate::design::ConfigError),
    #[error(transparent)]
    Io(#[from] crate::io::IoError),
    #[error(transparent)]
    Stream(#[from] crate::io::shm::ShmError),
    /// A live source gave no frame for the run's `--timeout` (exit code 3).
    #[error("{from}: no frame for {waited_s} s ({why}); {after}")]
    Silent {
        from: String,
        waited_s: f64,
        /// What the source looked like: no stream file, a producer that ended, no post.
        why: String,
        /// What the run did before it ended.
        after: String,
    },
}

impl PipelineError {
    /// Bad input (exit code 2) rather than a failure while writing.
    pub fn is_bad_input(&self) -> bool {
        match self {
            Self::Io(e) => e.is_bad_input(),
            Self::Silent { .. } => false,
            _ => true,
        }
    }
}
