//! Reduction of frame archives (paper Sec. 4). Everything here is pure computation on
//! in-memory frames and rows; reading and writing belong to the pipeline.
//!
//! - [`stages`]: the registry of stage kinds and one folder per per-frame stage (detrend,
//!   register, photometry, jitter, Strehl, contrast, spectral bins): the stage's parameters,
//!   checks, construction, `run` and columns in its `mod.rs`, its numerics beside it.
//! - [`analysis`]: the whole-archive analyses (stacks, focus fit, atmosphere, spectral).
//! - [`stage`]: the frame under reduction and the `Stage` trait; [`reduction`]: the reduced
//!   archive the analyses and the writers read; [`outliers`]: flux-outlier blocks.

pub mod analysis;
pub mod outliers;
pub mod reduction;
pub mod stage;
pub mod stages;

#[cfg(test)]
mod tests;
