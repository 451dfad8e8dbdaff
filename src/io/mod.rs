//! File formats and safe writing: FITS images (cfitsio through `fitsio`; uncompressed frames
//! read straight into [`pixels::Pixels`]), tables (polars:
//! Parquet and CSV), JSON products, FITS dates, atomic products (temporary file or
//! directory, then rename) and their processing logs.

pub mod atomic;
pub mod fits;
pub mod frames;
pub mod growing;
pub mod json;
pub mod limits;
pub mod mcap;
pub mod pixels;
pub mod raw;
pub mod runlog;
pub mod shm;
pub mod table;
pub mod time;

/// A product that could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    #[error("{path}: {source}")]
    File {
        path: String,
        source: std::io::Error,
    },
    #[error("FITS file {path}: {message}")]
    Fits { path: String, message: String },
    #[error("table {path}: {message}")]
    Table { path: String, message: String },
    /// An output path that must not be replaced (a file, a folder that is not a cmws
    /// product of the right kind, an input), given as `flag`: bad input, nothing written.
    #[error("{flag} {path}: {reason}")]
    Refused {
        flag: &'static str,
        path: String,
        reason: String,
    },
    #[error("cannot start the worker threads: {0}")]
    Threads(String),
    /// A request over a resource limit ([`limits`]): bad input, nothing allocated or written.
    #[error("{what} needs {}, more than {limit_name} ({})", limits::human(*needed), limits::human(*limit))]
    TooLarge {
        what: String,
        needed: u64,
        limit: u64,
        limit_name: String,
    },
    /// A path cfitsio cannot take: bad input, nothing read or written.
    #[error("{path}: the file name is not UTF-8, which cfitsio needs; rename it")]
    NotUtf8 { path: String },
}

impl IoError {
    /// What went wrong, without the path, for a caller that names the file itself.
    pub fn reason(&self) -> String {
        match self {
            Self::File { source, .. } => source.to_string(),
            Self::Fits { message, .. } | Self::Table { message, .. } => message.clone(),
            other => other.to_string(),
        }
    }

    /// Bad input (exit code 2) rather than a failure while writing.
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            Self::Refused { .. } | Self::NotUtf8 { .. } | Self::TooLarge { .. }
        )
    }

    /// `path` as UTF-8, as cfitsio (through `fitsio`, which panics on anything else) needs it.
    pub fn utf8(path: &std::path::Path) -> Result<&str, Self> {
        path.to_str().ok_or_else(|| Self::NotUtf8 {
            path: path.display().to_string(),
        })
    }

    pub fn file(path: &std::path::Path, source: std::io::Error) -> Self {
        Self::File {
            path: path.display().to_string(),
            source,
        }
    }
}
