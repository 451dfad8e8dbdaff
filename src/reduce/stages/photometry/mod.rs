//! `photometry`: the flux in every copy's photometric disc (placed by the geometry, moved
//! with the frame's shift), the normalised-difference metric and the modal coefficients
//! through the response matrix; flags saturated apertures and metrics outside [-1, 1].
//! Columns: `i_plus_<j>`, `i_minus_<j>` (ADU), `metric_<j>`, `a_<j>` (rad RMS) per mode, and
//! `sigma_wfs` (rad RMS, the coefficients' quadrature sum).

pub mod fluxes;
pub mod masks;

use crate::reduce::reduction::Model;
use crate::reduce::stage::{FrameRecord, Rejection, Stage};
use crate::reduce::stages::detrend::Saturated;
use crate::reduce::stages::photometry::fluxes::{disc_fluxes, metric};
use crate::reduce::stages::photometry::masks::MaskCache;
use crate::reduce::stages::register::shift_of;
use crate::reduce::stages::{Column, Context, Invalid, Kind, Params};
use crate::with_pixels;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub const KIND: Kind = Kind {
    name: "photometry",
    parse: crate::reduce::stages::parse::<PhotometryParams>,
    columns,
    columns_always: true,
    measures: &[],
    units: &[
        ("i_plus_*", "ADU"),
        ("i_minus_*", "ADU"),
        ("a_*", "rad RMS"),
        ("sigma_wfs", "rad RMS"),
    ],
    required: true,
};

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PhotometryParams {
    /// `"simulated"` (the design's own G) or the path of a `response.json` from
    /// `cmws calibrate`.
    #[serde(default)]
    pub response: Response,
    /// Every disc's centre is rounded to this step (px) and the weights of each sub-pixel
    /// position are kept and shared ([`crate::reduce::stages::photometry::masks`]); 0 builds the discs at every
    /// frame's exact centres.
    #[serde(default = "default_mask_step")]
    pub mask_step_px: f64,
}

fn default_mask_step() -> f64 {
    1.0 / 16.0
}

impl Default for PhotometryParams {
    fn default() -> Self {
        Self {
            response: Response::default(),
            mask_step_px: default_mask_step(),
        }
    }
}

/// The response matrix the coefficients are reconstructed with.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Response {
    /// The design model's own.
    #[default]
    Simulated,
    /// An empirical one, a `response.json` from `cmws calibrate`.
    File(PathBuf),
}

impl<'de> Deserialize<'de> for Response {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Ok(if s == "simulated" {
            Self::Simulated
        } else {
            Self::File(s.into())
        })
    }
}

impl Serialize for Response {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Simulated => s.serialize_str("simulated"),
            Self::File(p) => s.serialize_str(&p.display().to_string()),
        }
    }
}

impl Params for PhotometryParams {
    fn check(&self) -> Result<(), Invalid> {
        if !(0.0..=0.5).contains(&self.mask_step_px) {
            return Err(Invalid::new(
                "mask_step_px",
                self.mask_step_px,
                "must be 0 (exact placement) or a step of at most 0.5 px",
            ));
        }
        Ok(())
    }

    fn resolve_paths(&mut self, base: &Path) {
        if let Response::File(p) = &mut self.response {
            *p = base.join(&*p);
        }
    }

    fn files(&self) -> Vec<&Path> {
        match &self.response {
            Response::File(p) => vec![p.as_path()],
            Response::Simulated => Vec::new(),
        }
    }

    fn build(&self, label: &str, ctx: &Context) -> Result<Option<Box<dyn Stage>>, Invalid> {
        Ok(Some(Box::new(Photometry {
            label: label.into(),
            model: ctx.setup.model.clone(),
            masks: MaskCache::new(self.mask_step_px),
        })))
    }
}

/// A frame's photometry.
#[derive(Debug, Clone, PartialEq)]
pub struct Reading {
    /// `(I_k+, I_k-)` per mode (ADU).
    pub fluxes: Vec<(f64, f64)>,
    pub metric: Vec<f64>,
    /// The modal coefficients (rad RMS).
    pub coeffs: Vec<f64>,
}

/// The frame's reading where the stages let it through ([`FrameRecord::usable`]), else why
/// not: its flag, or that a stage stopped it before the photometry.
pub fn usable_reading(record: &FrameRecord) -> Result<&Reading, String> {
    match (record.get::<Reading>(), &record.rejection) {
        (Some(r), _) if record.usable() => Ok(r),
        (_, Some(why)) => Err(why.clone()),
        _ => Err("stopped before photometry".into()),
    }
}

/// `sigma_wfs` of modal coefficients: their quadrature sum (rad RMS).
pub fn sigma_wfs(coeffs: &[f64]) -> f64 {
    coeffs.iter().map(|a| a * a).sum::<f64>().sqrt()
}

impl Reading {
    /// `sigma_wfs`: the coefficients' quadrature sum (rad RMS).
    pub fn sigma_wfs(&self) -> f64 {
        sigma_wfs(&self.coeffs)
    }
}

/// The stage.
pub struct Photometry {
    pub label: String,
    pub model: Arc<Model>,
    /// The frames' masks by sub-pixel position (the jitter stage measures with them too).
    pub masks: MaskCache,
}

impl Stage for Photometry {
    fn label(&self) -> &str {
        &self.label
    }

    fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
        let m = &self.model;
        let shift = shift_of(f);
        let placed = self.masks.place(m, shift);
        let (bg, (dx, dy)) = (f.background, placed.offset);
        let fluxes = with_pixels!(&f.image, img => disc_fluxes(img, &placed.set.base, dx, dy, bg));
        let metric = metric(&fluxes);
        let coeffs = m.rm.reconstruct(&metric);
        f.put_scratch(placed);
        let r_px = m.radius_lod * m.geometry.scale_px_per_lod + 1.0;
        let saturated = f.get::<Saturated>().map_or(&[][..], |s| &s.0);
        let mut flags = Vec::new();
        for (u, label) in m.positions.iter().zip(&m.labels) {
            let p = m.geometry.to_pixel(*u);
            let (cx, cy) = (p.0 + shift.0, p.1 + shift.1);
            let hit = saturated
                .iter()
                .any(|&(y, x)| (x as f64 - cx).hypot(y as f64 - cy) <= r_px);
            if hit {
                flags.push(format!("saturated aperture {label}"));
            }
        }
        flags.extend(
            m.sensor
                .basis
                .ids()
                .iter()
                .zip(&metric)
                .filter(|(_, i)| !i.is_finite() || i.abs() > 1.0)
                .map(|(id, i)| format!("|I_{}| = {i:.3} outside [-1, 1]", id.label())),
        );
        for why in flags {
            f.flag(why);
        }
        f.put(Reading {
            fluxes,
            metric,
            coeffs,
        });
        Ok(())
    }
}

fn columns(rows: &[FrameRecord], labels: &[String]) -> Vec<Column> {
    let of = |k: usize, pick: &dyn Fn(&Reading, usize) -> Option<f64>| -> Vec<f64> {
        rows.iter()
            .map(|r| {
                r.get::<Reading>()
                    .and_then(|x| pick(x, k))
                    .unwrap_or(f64::NAN)
            })
            .collect()
    };
    let mut out = Vec::new();
    for (k, j) in labels.iter().enumerate() {
        out.push((
            format!("i_plus_{j}"),
            of(k, &|x, k| x.fluxes.get(k).map(|p| p.0)),
        ));
        out.push((
            format!("i_minus_{j}"),
            of(k, &|x, k| x.fluxes.get(k).map(|p| p.1)),
        ));
    }
    for (k, j) in labels.iter().enumerate() {
        out.push((
            format!("metric_{j}"),
            of(k, &|x, k| x.metric.get(k).copied()),
        ));
    }
    for (k, j) in labels.iter().enumerate() {
        out.push((format!("a_{j}"), of(k, &|x, k| x.coeffs.get(k).copied())));
    }
    out.push((
        "sigma_wfs".into(),
        crate::reduce::stages::column(rows, |x: &Reading| {
            if x.coeffs.is_empty() {
                f64::NAN
            } else {
                x.sigma_wfs()
            }
        }),
    ));
    out
}
