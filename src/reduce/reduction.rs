//! A reduced archive as the whole-archive analyses and the writers see it: the set-up the
//! frames were reduced with (sensor, calibration placed on the detector, geometry, Strehl
//! reference), the per-frame stages, every frame's record with its image dropped, and the stacks. The pipeline
//! builds it; `reduce`'s analyses and `products`' writers need nothing else.

use crate::reduce::analysis::stacks::{Coadd, Stack, StackBy};
use crate::reduce::stage::{FrameRecord, Stage};
use crate::reduce::stages::photometry::Reading;
use crate::reduce::stages::register::geometry::Geometry;
use crate::reduce::stages::Measure;
use crate::sensing::ResponseMatrix;
use crate::sensing::Sensor;
use ndarray::Array2;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

/// Where a run's detector geometry came from.
#[derive(Debug, Clone, PartialEq)]
pub enum GeometrySource {
    /// No register stage: the nominal scale on the frame's centre.
    Nominal,
    /// Solved on the co-add.
    Solved,
    /// `register.geometry`, the star found on the co-add where no offset was given.
    Given,
    /// `register.geometry_from`'s scale and rotation, the star found on the co-add.
    ScaleAndRotationFrom(PathBuf),
}

impl GeometrySource {
    /// A few words for tables.
    pub fn describe(&self) -> String {
        match self {
            Self::Nominal => "nominal".into(),
            Self::Solved => "solved on the co-add".into(),
            Self::Given => "as given".into(),
            Self::ScaleAndRotationFrom(p) => format!("scale and rotation from {}", p.display()),
        }
    }

    /// A word or two for a picture's title: a file is named by the folder of the reduction
    /// it came from.
    pub fn label(&self) -> String {
        match self {
            Self::Solved => "solved".into(),
            Self::ScaleAndRotationFrom(f) => f
                .parent()
                .and_then(|d| d.file_name())
                .map_or_else(|| f.display().to_string(), |d| d.to_string_lossy().into()),
            other => other.describe(),
        }
    }
}

/// What the photometry, the error analyses and the stacks share: the sensor and its
/// calibration placed on the detector.
pub struct Model {
    pub sensor: Arc<Sensor>,
    pub rm: Arc<ResponseMatrix>,
    pub geometry: Geometry,
    /// Copy centres in lambda0/D, `[mode 0 +, mode 0 -, ...]`.
    pub positions: Vec<(f64, f64)>,
    pub labels: Vec<String>,
    pub radius_lod: f64,
}

impl Model {
    pub fn new(sensor: Arc<Sensor>, rm: Arc<ResponseMatrix>, geometry: Geometry) -> Self {
        let positions = sensor.aperture_centres_lod();
        let labels = sensor.copies.iter().map(|c| sensor.copy_label(c)).collect();
        let radius_lod = sensor.aperture_radius_lod();
        Self {
            sensor,
            rm,
            geometry,
            positions,
            labels,
            radius_lod,
        }
    }
}

/// What the frames were reduced with.
pub struct Setup {
    pub sensor: Arc<Sensor>,
    pub model: Arc<Model>,
    pub stack_by: Option<StackBy>,
    pub geometry: Geometry,
    /// The nominal pixel scale (pixels per lambda0/D, from SAMPLING or the register stage):
    /// the solved scale over it is `lambda_eff / lambda0`.
    pub nominal_scale_px_per_lod: f64,
    /// Frame size `(rows, columns)`.
    pub dims: (usize, usize),
    /// The offset-subtracted co-add the geometry was solved on.
    pub stacked: Array2<f64>,
    pub stacked_frames: usize,
    /// `"simulated"` or the empirical response file used.
    pub response: String,
    pub geometry_source: GeometrySource,
}

/// One frame of a simulated archive's truth: what the simulator put into it.
#[derive(Debug, Clone)]
pub struct TrueFrame {
    /// `sqrt(sum of sensed a_j^2)` (rad RMS).
    pub sensed_rms: f64,
    /// Tip-tilt-removed residual RMS (rad).
    pub residual_rms: f64,
    /// The sensed modes' true coefficients (rad RMS).
    pub coeffs: Vec<f64>,
}

/// A simulated archive's truth by `(file, frame)`.
pub type Truth = HashMap<(String, i64), TrueFrame>;

/// A reduced archive in memory: the set-up, per-frame rows (images dropped) and stacks.
pub struct ReducedArchive {
    pub setup: Setup,
    /// The per-frame stages as run, in order.
    pub stages: Vec<Box<dyn Stage>>,
    /// The running stages' per-frame measures (stacked, plotted).
    pub measures: Vec<&'static Measure>,
    pub rows: Vec<FrameRecord>,
    pub stacks: Vec<Stack>,
    /// The registered co-add of the stacks' accepted frames (none without a stack stage).
    pub coadd: Option<Coadd>,
    /// The simulation truth beside the inputs, when they are a simulated archive.
    pub truth: Option<Truth>,
}

/// The sensed modes' labels of `sensor` (Noll index, or the Fourier mode's name).
pub fn labels_of(sensor: &Sensor) -> Vec<String> {
    sensor.basis.ids().iter().map(|i| i.label()).collect()
}

impl ReducedArchive {
    /// The sensed modes' labels (Noll index, or the Fourier mode's name).
    pub fn labels(&self) -> Vec<String> {
        labels_of(&self.setup.sensor)
    }

    /// The per-frame stage of type `T`, if one ran.
    pub fn stage<T: 'static>(&self) -> Option<&T> {
        self.stages
            .iter()
            .find_map(|s| (**s).as_any().downcast_ref::<T>())
    }

    /// The accepted frames with their photometry (every sensed mode read), in archive order.
    pub fn readings(&self) -> impl Iterator<Item = (&FrameRecord, &Reading)> {
        let n = self.setup.sensor.basis.len();
        self.rows
            .iter()
            .filter(|r| r.rejection.is_none())
            .filter_map(move |r| Some((r, r.get::<Reading>().filter(|x| x.coeffs.len() == n)?)))
    }

    /// Frames flagged and left out of stacks and statistics.
    pub fn rejected(&self) -> usize {
        self.rows.iter().filter(|r| r.rejection.is_some()).count()
    }
}
