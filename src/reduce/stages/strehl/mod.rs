//! `strehl`: the zeroth order's peak over the frame's flux against the design's reference
//! (tabulated over sub-pixel star positions), and the Marechal error `sqrt(-ln S)`. A frame
//! whose Strehl exceeds the design's ceiling by more than three times its shot-noise error is
//! flagged. Columns: `strehl`, `strehl_error`, `sigma_s` (rad RMS).

pub mod reference;

use crate::reduce::stage::{FrameRecord, Rejection, Stage};
use crate::reduce::stages::detrend::Flux;
use crate::reduce::stages::register::geometry::Geometry;
use crate::reduce::stages::register::shift_of;
use crate::reduce::stages::strehl::reference::{marechal, peak, ReferenceTable};
use crate::reduce::stages::{column, Column, Context, Invalid, Kind, Params};
use crate::with_pixels;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

pub const KIND: Kind = Kind {
    name: "strehl",
    parse: crate::reduce::stages::parse::<StrehlParams>,
    columns,
    columns_always: true,
    measures: &[],
    units: &[("sigma_s", "rad RMS")],
    required: false,
};

/// Sub-pixel star positions per axis the reference is tabulated at.
const REFERENCE_STEPS: usize = 8;

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StrehlParams {
    /// Radius (lambda0/D) around the star within which the peak is sought.
    #[serde(default = "default_peak_radius")]
    pub radius_lod: f64,
    /// Camera gain (e-/ADU) for the Strehl's shot-noise error. The default 1 overstates the
    /// error of a camera with more electrons per ADU, so it flags fewer frames, never more.
    #[serde(default = "default_gain")]
    pub gain_e_per_adu: f64,
}

fn default_peak_radius() -> f64 {
    1.5
}
fn default_gain() -> f64 {
    1.0
}

/// Standard errors above the ceiling at which a Strehl is flagged (a 3-sigma excursion of
/// shot noise happens in 0.13 % of honest frames).
const CEILING_SIGMAS: f64 = 3.0;

impl Params for StrehlParams {
    fn uses_detector_psf(&self) -> bool {
        true
    }

    fn check(&self) -> Result<(), Invalid> {
        Invalid::unless_positive("radius_lod", self.radius_lod)?;
        Invalid::unless_positive("gain_e_per_adu", self.gain_e_per_adu)
    }

    fn build(&self, label: &str, ctx: &Context) -> Result<Option<Box<dyn Stage>>, Invalid> {
        let s = ctx.setup;
        let g = s.geometry;
        let k = g.scale_px_per_lod;
        let table = ReferenceTable::new(
            &s.sensor,
            k,
            self.radius_lod * k,
            REFERENCE_STEPS,
            ctx.detector_psf().sum(),
        );
        Ok(Some(Box::new(Strehl {
            label: label.into(),
            geometry: g,
            table: Arc::new(table),
            ceiling: ceiling(&s.sensor),
            gain: self.gain_e_per_adu,
        })))
    }
}

/// A frame's Strehl estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrehlReading {
    /// Peak-over-total against the reference's.
    pub strehl: f64,
    /// Its shot-noise standard error (peak and flux).
    pub error: f64,
    /// The Marechal error `sqrt(-ln S)` (rad RMS).
    pub sigma_s: f64,
}

/// The stage.
pub struct Strehl {
    pub label: String,
    pub geometry: Geometry,
    /// The reference the estimate is taken against (the focus fit models the stage with it).
    pub table: Arc<ReferenceTable>,
    /// The largest Strehl the design allows (see [`ceiling`]).
    pub ceiling: f64,
    /// Camera gain (e-/ADU).
    pub gain: f64,
}

/// The largest Strehl a pupil phase can give against the design's reference. With a hologram
/// alone it is 1: the zeroth order's on-axis intensity is that of the mean pupil field, which
/// no smooth aberration raises to first order. An APP's own phase lowers the peak, and an
/// aberration can undo part of it, to first order in the aberration, so frames read above 1
/// legitimately; at most by the bare aperture's peak over the APP's (the hologram's zeroth-
/// order share being common to both).
pub fn ceiling(sensor: &crate::sensing::Sensor) -> f64 {
    use crate::sensing::Optics;
    if sensor.coronagraph().is_none() {
        return 1.0;
    }
    let centre = crate::optics::focal::FocalGrid {
        q: 1.0,
        x0: 0,
        y0: 0,
        nx: 1,
        ny: 1,
    };
    let on_axis = |o| sensor.psf(None, &centre, o)[[0, 0]];
    (on_axis(Optics::None) / on_axis(Optics::Coronagraph)).max(1.0)
}

impl Stage for Strehl {
    fn label(&self) -> &str {
        &self.label
    }

    fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
        let shift = shift_of(f);
        let at = (
            self.geometry.offset_px.0 + shift.0,
            self.geometry.offset_px.1 + shift.1,
        );
        let flux = f.get::<Flux>().map_or(f64::NAN, |x| x.0);
        let (r, bg) = (self.table.radius_px, f.background);
        let top = with_pixels!(&f.image, img => peak(img, at, r, bg));
        let (strehl, sigma_s) = marechal(top / flux / self.table.ratio(at));
        // Poisson: relative variances 1/N of the peak's and the flux's electrons
        let error = strehl * (1.0 / (self.gain * top) + 1.0 / (self.gain * flux)).sqrt();
        // no light at the star gives no error (NaN), and no Strehl above the ceiling
        let bound = self.ceiling + CEILING_SIGMAS * if error.is_nan() { 0.0 } else { error };
        if strehl > bound {
            f.flag(format!(
                "Strehl {strehl:.3} +/- {error:.3} above the design's ceiling {:.3}",
                self.ceiling
            ));
        }
        f.put(StrehlReading {
            strehl,
            error,
            sigma_s,
        });
        Ok(())
    }
}

fn columns(rows: &[FrameRecord], _: &[String]) -> Vec<Column> {
    vec![
        ("strehl".into(), column(rows, |s: &StrehlReading| s.strehl)),
        (
            "strehl_error".into(),
            column(rows, |s: &StrehlReading| s.error),
        ),
        (
            "sigma_s".into(),
            column(rows, |s: &StrehlReading| s.sigma_s),
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optics::focal::FocalGrid;
    use crate::sensing::{Optics, Sensor};

    fn on_axis(s: &Sensor, opd: Option<&ndarray::Array2<f64>>) -> f64 {
        let centre = FocalGrid {
            q: 1.0,
            x0: 0,
            y0: 0,
            nx: 1,
            ny: 1,
        };
        s.psf(opd, &centre, Optics::Full)[[0, 0]]
    }

    #[test]
    fn the_ceiling_is_one_for_a_hologram_and_what_undoing_the_app_gives_for_a_cmws() {
        let hmws = Sensor::build(&crate::test_support::design("hmws-zernike6.toml")).unwrap();
        assert_eq!(ceiling(&hmws), 1.0);
        let (a, _) = crate::test_support::sensor_a();
        let c = ceiling(a);
        // an aberration equal and opposite to the APP's phase leaves the hologram alone
        let undo = a.coronagraph().unwrap().mapv(|p| -p);
        let undone = on_axis(a, Some(&undo)) / on_axis(a, None);
        assert!(c > 1.1, "the APP lowers the peak: ceiling {c}");
        // the hologram's zeroth order is common to both up to its cross terms with the APP's
        // phase, a few per cent of the zeroth order's field
        assert!(
            (undone / c - 1.0).abs() < 0.05,
            "undone {undone}, ceiling {c}"
        );
    }
}
