//! The whole-archive analyses: each reads a [`crate::reduce::reduction::ReducedArchive`] and
//! returns a plain result struct, and each is a stage kind of its own (its parameters and
//! checks in its module, listed in [`crate::reduce::stages::REGISTRY`]).
//!
//! - [`stacks`]: per-stack means and standard errors allowing for the frames' correlation.
//! - [`focus_fit`]: the focus-scan fit with its seeing-aware theory curve.
//! - [`atmosphere`]: modal variances, the D/r0 fit through the sensor, temporal spectra.
//! - [`spectral`]: the broadband radial bins through a forward model of the band.
//! - [`coadd_contrast`]: the co-added dark hole's radial and 5-sigma contrast (no kind of
//!   its own: it runs with the `contrast` stage wherever stacks make a co-add).
//! - [`seeing`]: Kolmogorov screens through the sensor, shared by the two above that model
//!   turbulence.

pub mod atmosphere;
pub mod coadd_contrast;
pub mod focus_fit;
pub mod seeing;
pub mod spectral;
pub mod stacks;
