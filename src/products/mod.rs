//! Products: everything `cmws design build` writes, response curves, closed loops, synthetic
//! archives, and the pictures and fits of reductions. Each writes into a staged directory or atomically, never a partial product.

pub mod archive;
pub mod atmosphere;
pub mod closed_loop;
pub mod coadd;
pub mod coadd_contrast;
pub mod contrast;
pub mod design_build;
pub mod focus_scan;
pub mod layout_optimise;
pub mod modes_log;
pub mod ncpa;
pub mod paper;
pub mod pictures;
pub mod reduction_plots;
pub mod report;
pub mod response_curve;
pub mod schema;
pub mod spectral;
pub mod stream_log;
pub mod stream_loop;
