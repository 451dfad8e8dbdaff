//! Reduction of frame archives (paper Sec. 4): detrending, registration of the detector
//! geometry and frame jitter, aperture photometry with reconstruction (on masks kept per
//! sub-pixel position, [`masks`]), the mask-jitter error, Strehl, stacking and the
//! focus-scan fit. Everything here is pure computation on in-memory frames and rows;
//! reading and writing belong to [`crate::pipeline`].
//!
//! [`stages`] is the registry of stage kinds, one module per per-frame stage (parameters,
//! checks, construction, `run`, columns); the numerics they call live in the modules named
//! after them here (`detrend`, `register`, `photometry`, `jitter`, `strehl`, `spectral`).
//! The whole-archive analyses (`stacks`, `focus_fit`, `atmosphere`, `spectral::analyse`)
//! read a [`reduction::ReducedArchive`] and return plain result structs.

pub mod atmos;
pub mod atmosphere;
pub mod autocorr;
pub mod detrend;
pub mod focus;
pub mod focus_fit;
pub mod jitter;
pub mod masks;
pub mod outliers;
pub mod photometry;
pub mod reduction;
pub mod register;
pub mod seeing;
pub mod sensed_kolmogorov;
pub mod spectral;
pub mod spectral_model;
pub mod stacks;
pub mod stage;
pub mod stages;
pub mod strehl;
pub mod trimmed;

#[cfg(test)]
mod tests;
