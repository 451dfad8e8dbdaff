//! From focal-plane intensities to modal coefficients: aperture photometry at each copy,
//! the normalised-difference metric, response-matrix calibration and reconstruction.

pub mod calibration;
pub mod dark_hole;
pub mod layout;
pub mod metric;
pub mod photometry;
pub mod response_curve;
pub mod sensor;

pub use calibration::{Calibrator, ResponseMatrix};
pub use photometry::{Fluxes, Photometry};
pub use sensor::{Optics, Sensor};
