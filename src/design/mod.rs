//! The sensor's pupil optics: design files, copy layouts and their checks, the multiplexed
//! binary hologram and the APP (the assembled sensor is `sensing::Sensor`, a layer above).

pub mod app;
pub mod config;
pub mod hologram;
pub mod layout;
pub mod optimise;
pub mod pupil;

pub use config::{ConfigError, Design};
