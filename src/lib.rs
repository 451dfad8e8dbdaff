//! # cmws
//!
//! Simulator and data-reduction pipeline for the coronagraphic Modal Wavefront Sensor
//! (Wilby et al. 2017): a pupil-plane optic multiplexing an Apodizing Phase Plate with a
//! binary computer-generated hologram, whose pairs of biased PSF copies measure the
//! wavefront mode by mode in the science focal plane.
//!
//! - [`optics`]: grids, apertures, mode bases, Fourier transforms, propagation, metrics.
//! - [`design`]: design files, copy layouts, the hologram and the assembled [`design::Sensor`].
//! - [`sensing`]: photometry, metrics, response-matrix calibration and reconstruction.
//! - [`sim`]: atmosphere, detector, observing scenarios and closed loops.
//! - [`reduce`]: the per-frame stages and analyses of a reduction (pure computation).
//! - [`pipeline`]: pipeline files, inputs, and the streaming runner that writes products.
//! - [`io`]: FITS, MCAP, Parquet/CSV, atomic products.
//! - [`report`]: colour maps and plots.
//! - [`cli`]: the `cmws` command line.

pub mod cli;
pub mod design;
pub mod io;
pub mod optics;
pub mod pipeline;
pub mod products;
pub mod reduce;
pub mod report;
pub mod sensing;
pub mod sim;
mod vectorise;

/// The cmws version recorded in every product.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

#[cfg(test)]
pub(crate) mod test_support;
