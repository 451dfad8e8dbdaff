//! Reduction of frame archives (paper Sec. 4): detrending, registration of the detector
//! geometry and frame jitter, aperture photometry with reconstruction, the mask-jitter
//! error, Strehl, stacking and the focus-scan fit. Everything here is pure computation on
//! in-memory frames and rows; reading and writing belong to [`crate::pipeline`].

pub mod atmos;
pub mod atmosphere;
pub mod autocorr;
pub mod detrend;
pub mod focus;
pub mod focus_fit;
pub mod jitter;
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

#[cfg(test)]
mod tests;
