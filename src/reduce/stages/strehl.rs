//! `strehl`: the zeroth order's peak over the frame's flux against the design's reference
//! (tabulated over sub-pixel star positions), and the Marechal error `sqrt(-ln S)`. Columns:
//! `strehl`, `sigma_s` (rad RMS).

use super::detrend::Flux;
use super::register::shift_of;
use super::{column, Column, Context, Invalid, Kind, Params};
use crate::reduce::register::Geometry;
use crate::reduce::stage::{FrameRecord, Rejection, Stage};
use crate::reduce::strehl::{marechal, peak, ReferenceTable};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

pub const KIND: Kind = Kind {
    name: "strehl",
    parse: super::parse::<StrehlParams>,
    columns,
    columns_always: true,
    measures: &[],
};

/// Sub-pixel star positions per axis the reference is tabulated at.
const REFERENCE_STEPS: usize = 8;

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StrehlParams {
    /// Radius (lambda0/D) around the star within which the peak is sought.
    #[serde(default = "default_peak_radius")]
    pub radius_lod: f64,
}

fn default_peak_radius() -> f64 {
    1.5
}

impl Params for StrehlParams {
    fn check(&self) -> Result<(), Invalid> {
        Invalid::unless_positive("radius_lod", self.radius_lod)
    }

    fn build(&self, label: &str, ctx: &Context) -> Result<Option<Box<dyn Stage>>, Invalid> {
        let s = ctx.setup;
        let g = s.geometry;
        let k = g.scale_px_per_lod;
        let table = ReferenceTable::new(
            &s.sensor,
            k,
            s.dims,
            g.offset_px,
            self.radius_lod * k,
            REFERENCE_STEPS,
        );
        Ok(Some(Box::new(Strehl {
            label: label.into(),
            geometry: g,
            table: Arc::new(table),
        })))
    }
}

/// A frame's Strehl estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrehlReading {
    /// Peak-over-total against the reference's.
    pub strehl: f64,
    /// The Marechal error `sqrt(-ln S)` (rad RMS).
    pub sigma_s: f64,
}

/// The stage.
pub struct Strehl {
    pub label: String,
    pub geometry: Geometry,
    /// The reference the estimate is taken against (the focus fit models the stage with it).
    pub table: Arc<ReferenceTable>,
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
        let ratio = peak(&f.image, at, self.table.radius_px, f.background) / flux;
        let (strehl, sigma_s) = marechal(ratio / self.table.ratio(at));
        f.put(StrehlReading { strehl, sigma_s });
        Ok(())
    }
}

fn columns(rows: &[FrameRecord], _: &[String]) -> Vec<Column> {
    vec![
        ("strehl".into(), column(rows, |s: &StrehlReading| s.strehl)),
        (
            "sigma_s".into(),
            column(rows, |s: &StrehlReading| s.sigma_s),
        ),
    ]
}
