//! `register`: measures each frame's shift against the detector geometry (the zeroth order's
//! centroid less the design PSF's own centroid offset, refined by cross-correlation with the
//! co-add, or none), and rejects frames whose star left the mask. The geometry itself (given, read from an earlier reduction, or solved
//! on the co-add) is the set-up's; this kind's parameters say how. Columns: `shift_x_px`,
//! `shift_y_px`.

pub mod geometry;
pub mod windows;

use crate::reduce::stage::{FrameRecord, Rejection, Stage};
use crate::reduce::stages::register::geometry::{xcorr_shift, Geometry, Window};
use crate::reduce::stages::register::windows::WindowCache;
use crate::reduce::stages::{column, Column, Context, Invalid, Kind, Params};
use crate::with_pixels;
use ndarray::Array2;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub const KIND: Kind = Kind {
    name: "register",
    parse: crate::reduce::stages::parse::<RegisterParams>,
    columns,
    columns_always: true,
    measures: &[],
    units: &[("shift_x_px", "px"), ("shift_y_px", "px")],
    required: false,
};

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RegisterParams {
    #[serde(default)]
    pub method: ShiftMethod,
    /// Centroid window radius (lambda0/D).
    #[serde(default = "default_radius")]
    pub radius_lod: f64,
    /// Frames per file co-added for the geometry solution.
    #[serde(default = "default_geometry_frames")]
    pub geometry_frames: usize,
    /// Nominal pixels per lambda0/D (default: the SAMPLING header keyword).
    pub pixels_per_lod: Option<f64>,
    #[serde(default = "default_max_shift")]
    pub max_shift_px: f64,
    /// Focal offsets (lambda0/D) of light fixed beside the star that the centroid window
    /// leaves out, with their mirror images: ghosts such as the SLM cover-plate reflection.
    #[serde(default)]
    pub exclude_lod: Vec<[f64; 2]>,
    /// Radius (lambda0/D) of the discs left out at `exclude_lod`.
    #[serde(default = "default_radius")]
    pub exclude_radius_lod: f64,
    /// Step (px) the centroid window's position is rounded to, its weights kept per step
    /// (0: placed exactly; see `reduce::stages::register::windows`).
    #[serde(default = "default_window_step")]
    pub window_step_px: f64,
    /// A detector geometry known beforehand (a lab measurement), used instead of solving
    /// one on the co-add.
    pub geometry: Option<KnownGeometry>,
    /// A previous reduction's `geometry.json` (a lab calibration's, say): its scale and
    /// rotation become [`RegisterParams::geometry`], and the offset is measured on this
    /// run's co-add, since the star sits elsewhere on the detector from run to run.
    pub geometry_from: Option<PathBuf>,
}

fn default_radius() -> f64 {
    1.5
}
fn default_window_step() -> f64 {
    1.0 / 16.0
}
fn default_geometry_frames() -> usize {
    16
}
fn default_max_shift() -> f64 {
    20.0
}

/// The detector geometry as a pipeline file gives it.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct KnownGeometry {
    /// Pixels per lambda0/D.
    pub scale_px_per_lod: f64,
    /// Counter-clockwise, degrees.
    #[serde(default)]
    pub rotation_deg: f64,
    /// The star's pixel (x, y), zero-based; without it, the zeroth order's centroid in the
    /// co-add.
    pub offset_px: Option<[f64; 2]>,
    /// The frames' `[width, height]` (px) this geometry was measured on: frames of another
    /// size (a camera's other region of interest or binning) are refused before any is
    /// reduced. Without it, any size that holds the copies.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_px: Option<[usize; 2]>,
}

/// How a frame's tip-tilt shift is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ShiftMethod {
    /// The mask stays where the geometry put it (lab frames without turbulence).
    Fixed,
    /// The zeroth order's centroid.
    #[default]
    Centroid,
    /// The centroid, refined by cross-correlation with the stacked reference image.
    Xcorr,
}

impl Params for RegisterParams {
    fn check(&self) -> Result<(), Invalid> {
        Invalid::unless_positive("radius_lod", self.radius_lod)?;
        Invalid::unless_positive("max_shift_px", self.max_shift_px)?;
        Invalid::unless_positive("exclude_radius_lod", self.exclude_radius_lod)?;
        if self.geometry_frames == 0 {
            return Err(Invalid::new("geometry_frames", 0, "must be at least 1"));
        }
        if !(0.0..=0.5).contains(&self.window_step_px) {
            return Err(Invalid::new(
                "window_step_px",
                self.window_step_px,
                "must be 0 (exact placement) or a step of at most 0.5 px",
            ));
        }
        if let Some(h) = self.exclude_lod.iter().find(|h| {
            let r = h[0].hypot(h[1]);
            !(r.is_finite() && r > self.exclude_radius_lod)
        }) {
            return Err(Invalid::new(
                "exclude_lod",
                format!("[{}, {}]", h[0], h[1]),
                "must lie further from the star than exclude_radius_lod",
            ));
        }
        if let Some(g) = &self.geometry {
            Invalid::unless_positive("geometry.scale_px_per_lod", g.scale_px_per_lod)?;
            let offset = g.offset_px.unwrap_or_default();
            for (k, v) in [
                ("geometry.rotation_deg", g.rotation_deg),
                ("geometry.offset_px", offset[0]),
                ("geometry.offset_px", offset[1]),
            ] {
                if !v.is_finite() {
                    return Err(Invalid::new(k, v, "must be a finite number"));
                }
            }
        }
        if let Some(q) = self.pixels_per_lod {
            Invalid::unless_positive("pixels_per_lod", q)?;
        }
        if let Some([w, h]) = self.geometry.and_then(|g| g.frame_px) {
            if w == 0 || h == 0 {
                return Err(Invalid::new(
                    "geometry.frame_px",
                    format!("[{w}, {h}]"),
                    "must be a width and a height of at least 1 px",
                ));
            }
        }
        Ok(())
    }

    fn check_frames(&self, (rows, columns): (usize, usize)) -> Result<(), Invalid> {
        match self.geometry.and_then(|g| g.frame_px) {
            Some([w, h]) if (w, h) != (columns, rows) => Err(Invalid::new(
                "geometry.frame_px",
                format!("[{w}, {h}]"),
                format!(
                    "the frames are {columns} x {rows} px: the geometry (scale, rotation, \
                     offset) was given for frames of {w} x {h} px"
                ),
            )),
            _ => Ok(()),
        }
    }

    fn resolve_paths(&mut self, base: &Path) {
        self.geometry_from = self.geometry_from.take().map(|g| base.join(g));
    }

    fn files(&self) -> Vec<&Path> {
        self.geometry_from.iter().map(|p| p.as_path()).collect()
    }

    fn uses_detector_psf(&self) -> bool {
        self.method != ShiftMethod::Fixed
    }

    fn build(&self, label: &str, ctx: &Context) -> Result<Option<Box<dyn Stage>>, Invalid> {
        let g = ctx.setup.geometry;
        let holes: Vec<(f64, f64)> = self.exclude_lod.iter().map(|h| (h[0], h[1])).collect();
        let windows = WindowCache::new(
            Window::about_star(&g, self.radius_lod, &holes, self.exclude_radius_lod),
            self.window_step_px,
        );
        // where the design's own unaberrated PSF, its star on the geometry's offset, puts the
        // window's centroid: a one-sided APP core's sits ~0.4 px toward its bright side
        let axis_centroid_px = match self.method {
            ShiftMethod::Fixed => (0.0, 0.0),
            _ => windows
                .frame_shift(&*ctx.detector_psf(), &g, 0.0)
                .unwrap_or((0.0, 0.0)),
        };
        Ok(Some(Box::new(Register {
            label: label.into(),
            geometry: g,
            method: self.method,
            reference: Some(Arc::new(ctx.setup.stacked.clone())),
            max_shift_px: self.max_shift_px,
            windows,
            axis_centroid_px,
        })))
    }
}

/// The frame's shift against the geometry (px).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shift(pub f64, pub f64);

/// The frame's registered shift, `(0, 0)` where no register stage measured one (the mask
/// stays where the geometry put it).
pub fn shift_of(f: &FrameRecord) -> (f64, f64) {
    f.get::<Shift>()
        .filter(|s| s.0.is_finite() && s.1.is_finite())
        .map_or((0.0, 0.0), |s| (s.0, s.1))
}

/// The stage.
pub struct Register {
    pub label: String,
    pub geometry: Geometry,
    pub method: ShiftMethod,
    /// Offset-subtracted stacked image the cross-correlation compares with.
    pub reference: Option<Arc<Array2<f64>>>,
    /// Frames that moved further than this are rejected (the star left the mask).
    pub max_shift_px: f64,
    /// The centroid window (a disc less any ghosts' discs) as placed on frames; its radius
    /// also sets the cross-correlation's patch.
    pub windows: WindowCache,
    /// The centroid's offset from the star for the design's unaberrated PSF (px), taken off
    /// every frame's centroid so that the shift moves the star, not the centroid, off the
    /// geometry's offset (which [`geometry::solve_geometry`] anchors on the star likewise).
    pub axis_centroid_px: (f64, f64),
}

impl Stage for Register {
    fn label(&self) -> &str {
        &self.label
    }

    fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
        if self.method == ShiftMethod::Fixed {
            f.put(Shift(0.0, 0.0));
            return Ok(());
        }
        let bg = f.background;
        let c = with_pixels!(&f.image, img => self.windows.frame_shift(img, &self.geometry, bg))
            .ok_or_else(|| Rejection("no zeroth order near the expected position".into()))?;
        let c = (c.0 - self.axis_centroid_px.0, c.1 - self.axis_centroid_px.1);
        let shift = match (&self.reference, self.method) {
            (Some(r), ShiftMethod::Xcorr) => {
                let half = self.windows.window().radius_px.ceil() as usize;
                let centre = self.geometry.offset_px;
                with_pixels!(&f.image, img => xcorr_shift(img, r, centre, half, c, 2, bg))
                    .unwrap_or(c)
            }
            _ => c,
        };
        f.put(Shift(shift.0, shift.1));
        let moved = shift.0.hypot(shift.1);
        if moved > self.max_shift_px {
            return Err(Rejection(format!(
                "shift of {moved:.1} px exceeds {} px",
                self.max_shift_px
            )));
        }
        Ok(())
    }
}

fn columns(rows: &[FrameRecord], _: &[String]) -> Vec<Column> {
    vec![
        ("shift_x_px".into(), column(rows, |s: &Shift| s.0)),
        ("shift_y_px".into(), column(rows, |s: &Shift| s.1)),
    ]
}
