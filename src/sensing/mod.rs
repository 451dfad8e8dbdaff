//! From focal-plane intensities to modal coefficients: aperture photometry at each copy,
//! the normalised-difference metric, response-matrix calibration and reconstruction.

pub mod calibration;
pub mod metric;
pub mod photometry;

pub use calibration::{Calibrator, ResponseMatrix};
pub use photometry::{Fluxes, Photometry};
