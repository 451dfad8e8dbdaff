//! A design's pupil: its grid, its aperture (checked not empty on that grid) and its
//! mode basis on that aperture, the parts every model of the sensor starts from.

use super::config::{ApertureSpec, ConfigError, Design};
use crate::optics::aperture;
use crate::optics::grid::PupilGrid;
use crate::optics::modes::{ModeBasis, ModeId};
use ndarray::Array2;

/// The pupil of a design.
pub struct Pupil {
    pub grid: PupilGrid,
    /// Transmission (0-1) on the grid.
    pub aperture: Array2<f64>,
    /// The sensed modes, orthonormalised on the aperture where the design asks for it.
    pub basis: ModeBasis,
}

impl Pupil {
    /// The pupil of `design`; an aperture with (nearly) no transmitting pixels on the grid is
    /// refused.
    pub fn of(design: &Design) -> Result<Self, ConfigError> {
        let grid = PupilGrid::new(design.grid_px);
        let ap = match &design.aperture {
            ApertureSpec::Circular => aperture::circular(&grid),
            ApertureSpec::Telescope(t) => aperture::telescope(&grid, t),
            ApertureSpec::SubAperture(t, s) => aperture::sub_aperture(&grid, t, s),
        };
        if ap.sum() < 16.0 {
            return Err(ConfigError::Invalid {
                file: design.source.clone(),
                key: "pupil".into(),
                value: format!("{} transmitting pixels", ap.sum()),
                reason: "the aperture is (nearly) empty on this grid".into(),
            });
        }
        let raw = match design.modes.iter().all(|m| matches!(m, ModeId::Zernike(_))) {
            true => ModeBasis::zernike(
                &grid,
                &design.modes.iter().map(|m| m.number(0)).collect::<Vec<_>>(),
            ),
            false => ModeBasis::fourier(&grid, design.modes.clone()),
        };
        let basis = if design.orthonormalise {
            raw.orthonormalised(&ap)
        } else {
            raw
        };
        Ok(Self {
            grid,
            aperture: ap,
            basis,
        })
    }
}
