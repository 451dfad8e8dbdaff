//! # cmws
//!
//! Simulator and data-reduction pipeline for the coronagraphic Modal Wavefront Sensor
//! (Wilby et al. 2017): a pupil-plane optic multiplexing an Apodizing Phase Plate with a
//! binary computer-generated hologram, whose pairs of biased PSF copies measure the
//! wavefront mode by mode in the science focal plane.
//!
//! The map: each folder, its job, and what it may import (nothing above it: the layers are
//! listed bottom up, and a folder imports only folders listed before it).
//!
//! - [`io`]: FITS, MCAP, Parquet/CSV, JSON, shared-memory streams, atomic products. Imports nothing of cmws.
//! - [`optics`]: grids, apertures, mode bases, Fourier transforms, propagation, metrics. Imports nothing of cmws.
//! - [`report`]: colour maps and plots. Imports `io`.
//! - [`design`]: design files, copy layouts and their annealing, the hologram, the APP, the pupil. Imports `optics`.
//! - [`sensing`]: the assembled [`sensing::Sensor`], photometry, metrics, calibration, reconstruction, dark-hole contrast, response curves, a layout's figures on its sensor. Imports `design`, `optics`, `io`.
//! - [`sim`]: atmosphere and detector, observing scenarios, the closed loops, the layout search judged by them, the live stream actors. Imports `sensing` and below.
//! - [`reduce`]: the per-frame stages and whole-archive analyses of a reduction, pure computation. Imports `sensing` and below.
//! - [`products`]: writers and pictures of result types, each into a staged folder or atomically. Imports `reduce`, `sim` and below.
//! - [`pipeline`]: pipeline files, inputs, the streaming runner, which analyses run and which writers write them. Imports `products` and below.
//! - [`cli`]: the `cmws` command line, one module per subcommand. Imports everything.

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
