//! `jitter`: the per-frame aperture-mask jitter error (paper Sec. 4.2), the spread of the
//! modal estimates over small translations and rotations of the photometric mask. Written to
//! `jitter.parquet`, not to `frames.parquet`.

pub mod errors;

use crate::reduce::reduction::Model;
use crate::reduce::stage::{FrameRecord, Rejection, Stage};
use crate::reduce::stages::photometry::masks::PlacedMasks;
use crate::reduce::stages::register::shift_of;
use crate::reduce::stages::{no_columns, Context, Invalid, Kind, Params};
use crate::with_pixels;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

pub const KIND: Kind = Kind {
    name: "jitter",
    parse: crate::reduce::stages::parse::<JitterParams>,
    columns: no_columns,
    columns_always: false,
    measures: &[],
    units: &[("sigma_*", "rad RMS")],
    required: false,
};

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct JitterParams {}

impl Params for JitterParams {
    fn build(&self, label: &str, ctx: &Context) -> Result<Option<Box<dyn Stage>>, Invalid> {
        Ok(Some(Box::new(Jitter {
            label: label.into(),
            model: ctx.setup.model.clone(),
        })))
    }
}

/// Per-mode 1-sigma mask-jitter error of a frame (rad RMS).
#[derive(Debug, Clone, PartialEq)]
pub struct MaskJitter(pub Vec<f64>);

/// The stage.
pub struct Jitter {
    pub label: String,
    pub model: Arc<Model>,
}

impl Stage for Jitter {
    fn label(&self) -> &str {
        &self.label
    }

    fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
        let m = &self.model;
        let shift = shift_of(f);
        let bg = f.background;
        let spread = with_pixels!(&f.image, img => match f.get::<PlacedMasks>() {
            Some(p) => errors::spread_placed(img, p, &m.sensor, &m.rm, bg),
            None => errors::spread(img, &m.sensor, &m.rm, &m.geometry, shift, bg),
        });
        f.put(MaskJitter(spread));
        Ok(())
    }
}
