//! Physical-optics core: pupil grids, apertures, mode bases, Fourier transforms,
//! pupil-to-focal propagation and PSF metrics. Names follow HCIPy where it has one.

pub mod aperture;
pub mod atmosphere;
pub mod fft;
pub mod focal;
pub mod grid;
pub mod metrics;
pub mod mft;
pub mod modes;
pub mod noll;
pub mod propagate;
pub mod scratch;
pub mod trig;
pub mod zernike;

pub use num_complex::Complex64;
