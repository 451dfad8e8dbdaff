//! The sensor's pupil optics: design files, copy layouts and their checks, the multiplexed
//! binary hologram, and the assembled sensor model.

pub mod app;
pub mod config;
pub mod hologram;
pub mod layout;
pub mod optimise;
pub mod sensor;

pub use config::{ConfigError, Design};
pub use sensor::{Optics, Sensor};
