//! Pictures: colour maps and plotters-based PNG/SVG figures.

pub mod colormap;
pub mod plots;
