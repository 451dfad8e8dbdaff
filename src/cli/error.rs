//! The command line's one error type: every failure a command can meet, as a variant that
//! knows its exit code (2 for bad input, 1 for any other failure) and keeps its cause chain
//! for the message.

use crate::design::ConfigError;
use crate::io::shm::ShmError;
use crate::io::IoError;
use crate::pipeline::PipelineError;
use crate::products::archive::ArchiveError;
use crate::products::design_build::BuildError;
use crate::sim::layout::OptimiseError;
use crate::sim::live::player::PlayError;

/// Bad input from the command line (as opposed to a failure while running).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// Why a command failed.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error(transparent)]
    Usage(#[from] UsageError),
    #[error(transparent)]
    Design(#[from] ConfigError),
    #[error(transparent)]
    Io(#[from] IoError),
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    #[error(transparent)]
    Stream(#[from] ShmError),
    #[error(transparent)]
    Play(#[from] PlayError),
    #[error(transparent)]
    Optimise(#[from] OptimiseError),
    #[error(transparent)]
    Build(#[from] BuildError),
    #[error(transparent)]
    Archive(#[from] ArchiveError),
    /// The system refused something cmws needs (signal handlers, threads).
    #[error(transparent)]
    System(#[from] std::io::Error),
}

/// What a command returns.
pub type CliResult<T = ()> = Result<T, CliError>;

impl CliError {
    /// The process's exit code: 2 for bad input (the message names the file, key and
    /// value), 3 for a stream source that fell silent for `--timeout`, 1 for any other
    /// failure.
    pub fn exit_code(&self) -> i32 {
        if matches!(self, Self::Pipeline(PipelineError::Silent { .. })) {
            return 3;
        }
        let bad_input = match self {
            Self::Usage(_) | Self::Design(_) | Self::Stream(_) => true,
            Self::Io(e) => e.is_bad_input(),
            Self::Pipeline(e) => e.is_bad_input(),
            Self::Play(e) => e.is_bad_input(),
            Self::Optimise(e) => e.is_bad_input(),
            Self::Build(e) => e.is_bad_input(),
            Self::Archive(e) => e.is_bad_input(),
            Self::System(_) => false,
        };
        if bad_input {
            2
        } else {
            1
        }
    }

    /// The error and its causes, each said once (an error that shows its source in its own
    /// message is not followed by the source again), in the user's paths.
    pub fn message(&self) -> String {
        let mut out = String::new();
        let mut cause: Option<&dyn std::error::Error> = Some(self);
        while let Some(c) = cause {
            let text = c.to_string();
            if !out.contains(&text) {
                if !out.is_empty() {
                    out.push_str(": ");
                }
                out.push_str(&text);
            }
            cause = c.source();
        }
        crate::io::atomic::in_user_terms(&out)
    }
}
