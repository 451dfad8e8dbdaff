//! Before the frames stream: the design and its calibration (simulated, or an empirical G
//! from `cmws calibrate`), the detector geometry (given in the pipeline file, or solved on a
//! co-add of the first frames of the inputs whose zeroth order is sharpest), and the
//! configured per-frame stages built around them. Frames too small for the design, or a
//! geometry that cannot be found, stop the run here.

use super::config::{DetrendParams, PhotometryParams, PipelineConfig, RegisterParams, StackParams};
use super::inputs::{Container, Reader, Source, SourceInfo};
use super::PipelineError;
use crate::design::Design;
use crate::io::frames::FitsCube;
use crate::io::json::from_text;
use crate::io::pixels::Pixel;
use crate::products::schema::ResponseJson;
use crate::reduce::analysis::stacks::add_shifted;
use crate::reduce::reduction::{GeometrySource, Model, Setup};
use crate::reduce::stage::{Origin, Stage};
use crate::reduce::stages::detrend::Detrend;
use crate::reduce::stages::photometry::Response;
use crate::reduce::stages::register::geometry::{
    frame_shift, placed_on_zeroth_order, reference_centroids, solve_geometry, Geometry,
};
use crate::reduce::stages::{detector_psf, Context, Images, Invalid};
use crate::sensing::Sensor;
use crate::sensing::{Calibrator, ResponseMatrix};
use ndarray::Array2;
use rayon::prelude::*;
use std::path::Path;
use std::sync::Arc;

mod stream;
pub use stream::prepare_stream;

/// Everything the frame loop needs.
pub struct Prepared {
    /// What the frames are reduced with (handed on to the analyses and writers).
    pub setup: Setup,
    pub stages: Vec<Box<dyn Stage>>,
    pub infos: Vec<SourceInfo>,
    /// The earliest input's start (s since 1970), the zero of `time_s`.
    pub night_start_s: f64,
}

fn input_err(path: &Path, message: impl Into<String>) -> PipelineError {
    PipelineError::Input {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// Mean of a FITS image or cube.
fn read_mean_image(path: &Path) -> Result<Array2<f64>, PipelineError> {
    let mut c = FitsCube::open(path).map_err(|e| input_err(path, e.to_string()))?;
    let planes = c
        .read(0, c.planes)
        .map_err(|e| input_err(path, e.to_string()))?;
    let n = planes.len() as f64;
    let mut sum = Array2::<f64>::zeros((c.ny, c.nx));
    for p in &planes {
        crate::with_pixels!(p, a => sum.zip_mut_with(a, |s, v| *s += v.adu()));
    }
    Ok(sum / n)
}

/// The images the stages read (darks, masks), each the mean of its planes.
fn read_images(cfg: &PipelineConfig) -> Result<Images, PipelineError> {
    let mut images = Images::new();
    for s in cfg.stages.iter().filter(|s| !s.skip) {
        for path in s.params.images() {
            if !images.contains_key(path) {
                images.insert(path.to_path_buf(), Arc::new(read_mean_image(path)?));
            }
        }
    }
    Ok(images)
}

/// Every stage's images (darks, masks) must be the frames' size.
fn check_image_shapes(
    cfg: &PipelineConfig,
    images: &Images,
    dims: (usize, usize),
) -> Result<(), PipelineError> {
    for s in cfg.stages.iter().filter(|s| !s.skip) {
        for path in s.params.images() {
            let d = images.get(path).map_or(dims, |m| m.dim());
            if d != dims {
                return Err(input_err(
                    path,
                    format!(
                        "stage `{}`: the image is {} x {} px, the frames {} x {}",
                        s.label, d.1, d.0, dims.1, dims.0
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// A stage's parameter refused against the design or the frames, named in the pipeline file.
fn invalid_in(cfg: &PipelineConfig, label: &str, e: Invalid) -> PipelineError {
    PipelineError::Invalid {
        file: cfg.file.clone(),
        key: if e.key.is_empty() {
            label.to_string()
        } else {
            format!("{label}.{}", e.key)
        },
        value: e.value,
        reason: e.reason,
    }
}

/// Reads a `response.json` written by `cmws calibrate` for `sensor`.
pub fn read_response(path: &Path, sensor: &Sensor) -> Result<ResponseMatrix, PipelineError> {
    let text =
        std::fs::read_to_string(path).map_err(|e| input_err(path, format!("cannot read: {e}")))?;
    let labels: Vec<String> = sensor.basis.ids().iter().map(|i| i.label()).collect();
    let n = labels.len();
    let r: ResponseJson = from_text(&text).map_err(|e| {
        input_err(
            path,
            format!("not a response.json (needs `modes`, `g` ({n} x {n}) and `reference_metric` ({n})): {e}"),
        )
    })?;
    if r.modes != labels {
        return Err(input_err(
            path,
            format!(
                "calibrated modes {:?} are not the design's {labels:?}",
                r.modes
            ),
        ));
    }
    let finite = |v: &[f64]| v.len() == n && v.iter().all(|x| x.is_finite());
    if !(r.g.len() == n && r.g.iter().all(|row| finite(row)) && finite(&r.reference_metric)) {
        return Err(input_err(
            path,
            format!("needs `g` ({n} x {n}) and `reference_metric` ({n}), all finite"),
        ));
    }
    Ok(Calibrator {
        n_modes: n,
        amplitudes_rad: &[],
        condition_limit: sensor.design.condition_limit,
        reference: sensor.design.reference,
        a_c: vec![0.0; n],
    }
    .from_g(&r.g, r.reference_metric))
}

/// Files whose co-add the geometry is solved on, at most this many.
const GEOMETRY_FILES: usize = 4;

/// A file's zeroth-order peak over its total light may fall this far below the sharpest
/// file's and still join the geometry's co-add.
const GEOMETRY_SHARPNESS: f64 = 0.9;

/// The sharpest files' co-adds, for the geometry. The geometry is fitted to the design's
/// unaberrated copy centroids, and an aberration moves a biased copy's centroid (defocus
/// walks a coma-biased copy sideways), so a focus scan's co-add of every position solves a
/// rotation of half a degree where there is none: only the files whose zeroth order is
/// nearly as sharp as the sharpest's are co-added. Files of the same seeing and aberration
/// all qualify, up to [`GEOMETRY_FILES`] of them (memory stays a few frames).
#[derive(Default)]
struct SharpestFiles {
    /// `(sharpness, co-add)`, sharpest first.
    kept: Vec<(f64, Centred)>,
}

/// Frames shifted by whole pixels so that their zeroth order's centroid sits on the centre
/// pixel, and added.
struct Centred {
    coadd: Array2<f64>,
    frames: usize,
    /// The sum of the frames' shifts (px): their centroids' offsets from the centre pixel.
    moved: (i64, i64),
}

impl Centred {
    /// The frames' mean shift (whole px): the co-add moved by it is in the frames' own
    /// coordinates, its star where theirs is on average.
    fn back(&self) -> (i64, i64) {
        let mean = |m: i64| (m as f64 / self.frames.max(1) as f64).round() as i64;
        (mean(self.moved.0), mean(self.moved.1))
    }
}

impl SharpestFiles {
    /// Offers a file's co-add; `q` is its nominal pixels per lambda0/D (the peak is sought
    /// within 1.5 lambda0/D of the frame's centre, where the co-add put the zeroth order).
    fn offer(&mut self, c: Centred, q: f64) {
        let s = zeroth_order_sharpness(&c.coadd, q);
        let at = self.kept.partition_point(|k| k.0 >= s);
        self.kept.insert(at, (s, c));
        self.kept.truncate(GEOMETRY_FILES);
    }

    /// The co-add of the kept files within [`GEOMETRY_SHARPNESS`] of the sharpest; `None`
    /// without any file.
    fn coadd(self) -> Option<Centred> {
        let best = self.kept.first()?.0;
        let mut out: Option<Centred> = None;
        for (s, c) in self.kept {
            if s < GEOMETRY_SHARPNESS * best {
                break;
            }
            match &mut out {
                Some(acc) => {
                    acc.coadd += &c.coadd;
                    acc.frames += c.frames;
                    acc.moved = (acc.moved.0 + c.moved.0, acc.moved.1 + c.moved.1);
                }
                None => out = Some(c),
            }
        }
        out
    }
}

/// The brightest pixel within 1.5 lambda0/D of the image's centre over the image's sum
/// (a non-positive sum scores nothing).
fn zeroth_order_sharpness(img: &Array2<f64>, q: f64) -> f64 {
    let (ny, nx) = img.dim();
    let (cx, cy) = ((nx / 2) as f64, (ny / 2) as f64);
    let r = 1.5 * q;
    let total = img.sum();
    if total.is_nan() || total <= 0.0 {
        return f64::NEG_INFINITY;
    }
    let peak = img
        .indexed_iter()
        .filter(|((y, x), _)| (*x as f64 - cx).hypot(*y as f64 - cy) <= r)
        .map(|(_, &v)| v)
        .fold(f64::NEG_INFINITY, f64::max);
    peak / total
}

/// Why a run without a pixel scale cannot go on.
const NO_SCALE: &str =
    "no pixel scale: the frames have no SAMPLING keyword; set register.pixels_per_lod";

/// Usable frames a file's geometry co-add needs (or every frame read, when fewer).
const MIN_GEOMETRY_FRAMES: usize = 4;

/// Builds the run: design, calibration, geometry and stages.
pub fn prepare(cfg: &PipelineConfig, sources: &[Source]) -> Result<Prepared, PipelineError> {
    let stack_by = cfg.params::<StackParams>().map(StackParams::by);
    let group_key = match &stack_by {
        Some(crate::reduce::analysis::stacks::StackBy::Key(k)) => Some(k.as_str()),
        _ => None,
    };
    let images = read_images(cfg)?;
    let detrend = detrend_of(cfg, &images)?;
    let register = cfg.params::<RegisterParams>();
    let per_file = register.map_or(16, |r| r.geometry_frames);

    let given_scale = register.and_then(|r| r.pixels_per_lod);
    // the design is built while the inputs are opened and their first frames co-added
    let (sensor, survey) = rayon::join(
        || sensor_of(cfg),
        || {
            survey_inputs(
                cfg,
                sources,
                &images,
                &detrend,
                group_key,
                per_file,
                given_scale,
            )
        },
    );
    let sensor = sensor?;
    let InputSurvey {
        infos,
        sharpest,
        seen_sampling,
        unusable,
    } = survey?;
    if !cfg.ignore_headers {
        check_headers(cfg, &sensor.design.name, given_scale, sources, &infos)?;
    }
    if let Some(key) = group_key {
        let fits_only = sources.iter().all(|s| s.container == Container::Fits);
        if fits_only && infos.iter().all(|i| i.group.is_none()) {
            let label = cfg
                .spec_of::<StackParams>()
                .map_or("stack".into(), |s| s.label.clone());
            return Err(PipelineError::Invalid {
                file: cfg.file.clone(),
                key: format!("{label}.by"),
                value: key.to_string(),
                reason: format!(
                    "no input has this header key with a number (to reduce them unstacked: --skip {label})"
                ),
            });
        }
    }
    let centred = sharpest.coadd();
    let stacked_frames = centred.as_ref().map_or(0, |c| c.frames);
    let first = &sources[0].path;
    let centred = centred.ok_or_else(|| {
        input_err(
            first,
            match &unusable {
                Some(why) => format!(
                    "no input has {MIN_GEOMETRY_FRAMES} usable frames among those read for the geometry; first unusable: {why}"
                ),
                None => "no usable frame in any input".into(),
            },
        )
    })?;
    let dims = centred.coadd.dim();
    let q = given_scale
        .or(seen_sampling)
        .ok_or_else(|| input_err(first, NO_SCALE))?;
    let centre = ((dims.1 / 2) as f64, (dims.0 / 2) as f64);
    let nominal = Geometry {
        scale_px_per_lod: q,
        rotation_rad: 0.0,
        offset_px: centre,
    };
    check_fits(&sensor, &nominal, dims, first)?;
    let geometry_source = match register {
        None => GeometrySource::Nominal,
        Some(p) => match (&p.geometry_from, &p.geometry) {
            (Some(from), _) => GeometrySource::ScaleAndRotationFrom(from.clone()),
            (None, Some(_)) => GeometrySource::Given,
            (None, None) => GeometrySource::Solved,
        },
    };
    // the geometry is solved while the design is calibrated
    let (geometry, response) = rayon::join(
        || match register {
            Some(RegisterParams {
                geometry: Some(g), ..
            }) => Ok(given_geometry(&sensor, g, &centred.coadd)),
            Some(_) => {
                let copies = reference_centroids(&sensor, q);
                solve_geometry(&centred.coadd, &copies, q, None).ok_or_else(|| {
                    input_err(
                        first,
                        format!(
                            "the copies could not be found in the co-add of {stacked_frames} frames"
                        ),
                    )
                })
            }
            None => Ok(nominal),
        },
        || response_of(cfg, &sensor),
    );
    // an offset found on the co-add (solved, or placed on its zeroth order) moved back into
    // the frames' own coordinates, with the co-add itself: the shift-and-add centred the
    // frames' zeroth-order centroids, which for a one-sided APP core sit off the star
    let back = centred.back();
    let from_coadd =
        register.is_some_and(|p| p.geometry.as_ref().is_none_or(|g| g.offset_px.is_none()));
    let mut geometry = geometry?;
    if matches!(geometry_source, GeometrySource::Solved) && !cfg.ignore_headers {
        check_solved_scale(geometry.scale_px_per_lod, q, given_scale.is_some(), first)?;
    }
    if from_coadd {
        geometry.offset_px.0 += back.0 as f64;
        geometry.offset_px.1 += back.1 as f64;
    }
    let mut stacked = Array2::zeros(dims);
    add_shifted(&mut stacked, &centred.coadd, back.0, back.1, 0.0);
    let night_start_s = infos
        .iter()
        .filter_map(|i| i.start_s)
        .fold(f64::INFINITY, f64::min);
    assemble(
        cfg,
        Known {
            response: response?,
            sensor,
            images,
            stack_by,
            geometry,
            geometry_source,
            nominal_scale_px_per_lod: q,
            stacked,
            stacked_frames,
        },
        first,
        infos,
        if night_start_s.is_finite() {
            night_start_s
        } else {
            0.0
        },
    )
}

/// What opening every input found: each file's facts, the co-adds the geometry is solved on,
/// the first SAMPLING keyword seen and the first frame unusable for the geometry.
struct InputSurvey {
    infos: Vec<SourceInfo>,
    sharpest: SharpestFiles,
    seen_sampling: Option<f64>,
    unusable: Option<String>,
}

/// Opens every input: its header, and its first `per_file` frames (through `detrend`) for
/// the geometry co-add; `given_scale` (px per lambda0/D) overrides the files' SAMPLING.
fn survey_inputs(
    cfg: &PipelineConfig,
    sources: &[Source],
    images: &Images,
    detrend: &Detrend,
    group_key: Option<&str>,
    per_file: usize,
    given_scale: Option<f64>,
) -> Result<InputSurvey, PipelineError> {
    let mut infos = Vec::new();
    let mut sharpest = SharpestFiles::default();
    // the first SAMPLING keyword seen: a file without one (an MCAP stream) takes it
    let mut seen_sampling: Option<f64> = None;
    let mut frame_dims: Option<(usize, usize)> = None;
    // the first frame that could not be used for the geometry, and the files left out
    let mut unusable = None::<String>;
    for s in sources {
        let (mut reader, info) = Reader::open(s, group_key)?;
        reader.check_memory(per_file, 2, "register.geometry_frames")?;
        // the co-add, its frames and the sum of the whole-pixel shifts that centred them
        let mut file: Option<(Array2<f64>, usize, (i64, i64))> = None;
        let mut read_here = 0usize;
        for raw in reader.chunk(per_file)? {
            let origin = Origin {
                file: s.name.clone(),
                frame: raw.frame,
                time_s: 0.0,
                group: None,
            };
            let mut f = raw.into_record(origin).map_err(|e| input_err(&s.path, e))?;
            if frame_dims.is_none() {
                check_frame_dims(cfg, images, f.image.dim())?;
            }
            let dims = *frame_dims.get_or_insert(f.image.dim());
            if dims != f.image.dim() {
                return Err(input_err(
                    &s.path,
                    format!(
                        "frames of {} x {} px, but the first input's are {} x {}",
                        f.image.ncols(),
                        f.image.nrows(),
                        dims.1,
                        dims.0
                    ),
                ));
            }
            // a frame detrend flags (a saturated or impossible pixel: a cosmic ray, a slipped
            // byte) stays out of the co-add the geometry is solved on
            read_here += 1;
            let refused = detrend.run(&mut f).err().map(|r| r.0);
            if let Some(why) = refused.or(f.rejection.take()) {
                unusable
                    .get_or_insert_with(|| format!("{} frame {}: {why}", s.name, f.origin.frame));
                continue;
            }
            // shift-and-add on the zeroth order's centroid (whole pixels), so the jitter
            // does not blur the copies the geometry is fitted to
            let bg = f.background;
            let img = crate::with_pixels!(&f.image, px => px.mapv(|v| v.adu() - bg));
            let (ny, nx) = img.dim();
            let centre = Geometry {
                scale_px_per_lod: 1.0,
                rotation_rad: 0.0,
                offset_px: ((nx / 2) as f64, (ny / 2) as f64),
            };
            let reach = (ny.min(nx) / 16).max(2) as f64;
            let (dx, dy) = frame_shift(&img, &centre, reach, 0.0).unwrap_or((0.0, 0.0));
            let (dx, dy) = (dx.round() as i64, dy.round() as i64);
            let (acc, n, moved) = file.get_or_insert_with(|| (Array2::zeros(img.dim()), 0, (0, 0)));
            add_shifted(acc, &img, -dx, -dy, 0.0);
            *n += 1;
            *moved = (moved.0 + dx, moved.1 + dy);
        }
        seen_sampling = seen_sampling.or(info.sampling);
        // a geometry fitted to one or two frames' copies is off by a degree and percents of
        // scale (a cube whose later frames are corrupt), which every frame would inherit:
        // a file of which enough frames were read gives its co-add only when enough of them
        // are usable (a shorter file gives what it has)
        let enough = if read_here >= MIN_GEOMETRY_FRAMES {
            MIN_GEOMETRY_FRAMES
        } else {
            1
        };
        if let Some((coadd, n, moved)) = file.filter(|f| f.1 >= enough) {
            let q_file = given_scale
                .or(info.sampling)
                .or(seen_sampling)
                .ok_or_else(|| input_err(&s.path, NO_SCALE))?;
            sharpest.offer(
                Centred {
                    coadd,
                    frames: n,
                    moved,
                },
                q_file,
            );
        }
        infos.push(info);
    }
    Ok(InputSurvey {
        infos,
        sharpest,
        seen_sampling,
        unusable,
    })
}

/// Refuses inputs whose headers say they were taken with another sensor (`DESIGN`), another
/// filter than the pipeline's `filter`, or another sampling than `register.pixels_per_lod`,
/// naming both values.
fn check_headers(
    cfg: &PipelineConfig,
    design: &str,
    given_scale: Option<f64>,
    sources: &[Source],
    infos: &[SourceInfo],
) -> Result<(), PipelineError> {
    let way_out = "(--ignore-headers reduces it all the same)";
    for (s, info) in sources.iter().zip(infos) {
        let mismatch = |key: &str, theirs: &dyn std::fmt::Display, ours: String| {
            input_err(
                &s.path,
                format!(
                    "{key} = {theirs}, but the pipeline {} expects {ours} {way_out}",
                    cfg.file
                ),
            )
        };
        if let Some(d) = info.design.as_deref().filter(|d| *d != design) {
            return Err(mismatch(
                "DESIGN",
                &format!("'{d}'"),
                format!("the design '{design}'"),
            ));
        }
        if let (Some(theirs), Some(ours)) = (info.filter.as_deref(), cfg.filter.as_deref()) {
            if theirs != ours {
                return Err(mismatch(
                    "FILTER",
                    &format!("'{theirs}'"),
                    format!("filter '{ours}'"),
                ));
            }
        }
        if let (Some(theirs), Some(ours)) = (info.sampling, given_scale) {
            // the same number as written in two places, to rounding
            if (theirs / ours - 1.0).abs() > 1e-9 {
                return Err(mismatch(
                    "SAMPLING",
                    &theirs,
                    format!("register.pixels_per_lod = {ours}"),
                ));
            }
        }
    }
    Ok(())
}

/// How far a solved scale may lie from the one the solve started from (the header's
/// `SAMPLING` or `register.pixels_per_lod`): the simulated archives solve within 0.3 % of
/// theirs; a start twice the truth (SAMPLING = 8 for 4) ended 4.4 % from it, on copies that
/// were not the design's.
pub const SCALE_TOLERANCE: f64 = 0.03;

/// Refuses a solved scale further than [`SCALE_TOLERANCE`] from its start `q`, naming both:
/// the start was wrong, or the solve found something other than the design's copies.
fn check_solved_scale(
    solved: f64,
    q: f64,
    from_pipeline: bool,
    first: &Path,
) -> Result<(), PipelineError> {
    let off = solved / q - 1.0;
    if off.abs() <= SCALE_TOLERANCE {
        return Ok(());
    }
    let start = if from_pipeline {
        format!("register.pixels_per_lod = {q}")
    } else {
        format!("the header's SAMPLING = {q}")
    };
    Err(input_err(
        first,
        format!(
            "the geometry solved at {solved:.3} px per lambda/D, {:.1} % from {start} it started \
             from (more than {:.0} %): the sampling given is not the frames', or the copies found \
             are not the design's; give the frames' own as register.pixels_per_lod \
             (--ignore-headers reduces them all the same)",
            100.0 * off.abs(),
            100.0 * SCALE_TOLERANCE
        ),
    ))
}

/// A geometry given in the pipeline file; without an offset, placed on `image`'s zeroth
/// order.
fn given_geometry(
    sensor: &Sensor,
    g: &crate::reduce::stages::register::KnownGeometry,
    image: &Array2<f64>,
) -> Geometry {
    let rotation_rad = g.rotation_deg.to_radians();
    match g.offset_px {
        Some([x, y]) => Geometry {
            scale_px_per_lod: g.scale_px_per_lod,
            rotation_rad,
            offset_px: (x, y),
        },
        None => placed_on_zeroth_order(
            image,
            g.scale_px_per_lod,
            rotation_rad,
            &reference_centroids(sensor, g.scale_px_per_lod),
        ),
    }
}

/// The pipeline's sensor, observed at its wavelength.
fn sensor_of(cfg: &PipelineConfig) -> Result<Arc<Sensor>, PipelineError> {
    let design = Design::from_file(&cfg.design)?;
    let mut sensor = Sensor::build(&design)?;
    if let Some(l) = cfg.wavelength_nm {
        sensor = sensor.observed_at(l);
    }
    Ok(Arc::new(sensor))
}

/// The pipeline's detrend stage, which the geometry's frames go through first.
fn detrend_of(cfg: &PipelineConfig, images: &Images) -> Result<Detrend, PipelineError> {
    let spec = cfg
        .spec_of::<DetrendParams>()
        .expect("checked: detrend runs");
    Detrend::new(
        &spec.label,
        spec.params::<DetrendParams>().expect("found by type"),
        images,
    )
    .map_err(|e| invalid_in(cfg, &spec.label, e))
}

/// Checks a frame's size against the images and every stage's needs.
fn check_frame_dims(
    cfg: &PipelineConfig,
    images: &Images,
    dims: (usize, usize),
) -> Result<(), PipelineError> {
    check_image_shapes(cfg, images, dims)?;
    for spec in cfg.stages.iter().filter(|s| !s.skip) {
        spec.params
            .check_frames(dims)
            .map_err(|e| invalid_in(cfg, &spec.label, e))?;
    }
    Ok(())
}

/// What the stages are built from once the geometry is known.
pub(super) struct Known {
    pub sensor: Arc<Sensor>,
    pub images: Images,
    pub stack_by: Option<crate::reduce::analysis::stacks::StackBy>,
    pub geometry: crate::reduce::stages::register::geometry::Geometry,
    pub geometry_source: GeometrySource,
    pub nominal_scale_px_per_lod: f64,
    /// The offset-subtracted image the geometry was found on (its size is the frames').
    pub stacked: Array2<f64>,
    pub stacked_frames: usize,
    /// The response matrix and where it came from (a file's path, or `simulated`).
    pub response: (ResponseMatrix, String),
}

/// The response matrix the photometry stage names, or the design's simulated calibration;
/// with where it came from.
pub(super) fn response_of(
    cfg: &PipelineConfig,
    sensor: &Sensor,
) -> Result<(ResponseMatrix, String), PipelineError> {
    match cfg.params::<PhotometryParams>().map(|p| &p.response) {
        Some(Response::File(path)) => {
            read_response(path, sensor).map(|rm| (rm, path.display().to_string()))
        }
        _ => Ok((sensor.calibrate(), "simulated".to_string())),
    }
}

/// Checks the geometry against the frame, propagates the detector PSF where a stage reads
/// it, makes the model (of the response matrix in `k`) and builds the stages side by side.
pub(super) fn assemble(
    cfg: &PipelineConfig,
    k: Known,
    first: &Path,
    infos: Vec<SourceInfo>,
    night_start_s: f64,
) -> Result<Prepared, PipelineError> {
    let Known {
        sensor,
        images,
        stack_by,
        geometry,
        geometry_source,
        nominal_scale_px_per_lod,
        stacked,
        stacked_frames,
        response: (rm, response),
    } = k;
    let dims = stacked.dim();
    check_fits(&sensor, &geometry, dims, first)?;
    let uses_psf = cfg
        .stages
        .iter()
        .any(|s| !s.skip && s.params.uses_detector_psf());
    let detector_psf = uses_psf.then(|| detector_psf(&sensor, &geometry, dims));
    let model = Arc::new(Model::new(sensor.clone(), Arc::new(rm), geometry));
    let setup = Setup {
        geometry_source,
        sensor,
        model,
        stack_by,
        geometry,
        nominal_scale_px_per_lod,
        dims,
        stacked,
        stacked_frames,
        response,
    };
    let ctx = Context {
        setup: &setup,
        images: &images,
        detector_psf,
    };
    // the stages are built side by side (the Strehl reference and the border halo each
    // propagate the design's PSF), kept in the pipeline's order
    let built: Vec<Result<Option<Box<dyn Stage>>, PipelineError>> = cfg
        .stages
        .par_iter()
        .filter(|s| !s.skip)
        .map(|spec| {
            spec.params
                .build(&spec.label, &ctx)
                .map_err(|e| invalid_in(cfg, &spec.label, e))
        })
        .collect();
    let mut stages: Vec<Box<dyn Stage>> = Vec::new();
    for b in built {
        stages.extend(b?);
    }
    Ok(Prepared {
        setup,
        stages,
        infos,
        night_start_s,
    })
}

/// Every copy's aperture must lie inside the frame.
fn check_fits(
    sensor: &Sensor,
    g: &Geometry,
    dims: (usize, usize),
    path: &Path,
) -> Result<(), PipelineError> {
    let r = sensor.aperture_radius_lod() * g.scale_px_per_lod;
    for c in &sensor.copies {
        let (x, y) = g.to_pixel(sensor.aperture_centre_lod(c));
        if x - r < 0.0 || y - r < 0.0 || x + r > dims.1 as f64 - 1.0 || y + r > dims.0 as f64 - 1.0
        {
            return Err(input_err(
                path,
                format!(
                    "frames of {} x {} px cannot hold the design's copy {} (at pixel {x:.1}, {y:.1}, \
                     aperture radius {r:.1} px)",
                    dims.1,
                    dims.0,
                    sensor.copy_label(c)
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 64 x 64 co-add of total light 100 whose zeroth order (at the centre) peaks at
    /// `peak`, and a copy 20 px out peaking at `copy`.
    fn coadd(peak: f64, copy: f64) -> Array2<f64> {
        let mut img = Array2::from_elem((64, 64), 0.0);
        img[[32, 32]] = peak;
        img[[32, 52]] = copy;
        img[[0, 0]] = 100.0 - peak - copy;
        img
    }

    /// A file's co-add of `frames` frames that needed no shift.
    fn file(coadd: Array2<f64>, frames: usize) -> Centred {
        Centred {
            coadd,
            frames,
            moved: (0, 0),
        }
    }

    #[test]
    fn the_coadd_goes_back_by_its_frames_mean_whole_pixel_shift() {
        // three frames whose centroids sat 1, 1 and 0 px right and -2, -1, -2 px down of
        // the centre pixel: on average 0.67 and -1.67, so back by 1 and -2 px
        let mut s = SharpestFiles::default();
        s.offer(
            Centred {
                coadd: coadd(50.0, 0.0),
                frames: 2,
                moved: (2, -3),
            },
            4.0,
        );
        s.offer(
            Centred {
                coadd: coadd(49.0, 0.0),
                frames: 1,
                moved: (0, -2),
            },
            4.0,
        );
        let c = s.coadd().unwrap();
        assert_eq!((c.frames, c.moved, c.back()), (3, (2, -5), (1, -2)));
    }

    #[test]
    fn the_geometry_coadds_the_sharpest_files_only() {
        let mut s = SharpestFiles::default();
        // peaks (of 100) and frames: the four sharpest are within 90 % of the best
        for (i, peak) in [50.0, 46.0, 45.5, 10.0, 45.2, 45.1].into_iter().enumerate() {
            s.offer(file(coadd(peak, 0.0), i + 1), 4.0);
        }
        let Centred {
            coadd: img, frames, ..
        } = s.coadd().unwrap();
        // at most four files: 50 (1 frame), 46 (2), 45.5 (3) and 45.2 (5); 45.1 is the fifth
        assert_eq!(frames, 1 + 2 + 3 + 5);
        assert!((img[[32, 32]] - (50.0 + 46.0 + 45.5 + 45.2)).abs() < 1e-9);

        // one under 90 % of the best (45 of 50) is left out
        let mut s = SharpestFiles::default();
        s.offer(file(coadd(50.0, 0.0), 1), 4.0);
        s.offer(file(coadd(44.0, 0.0), 1), 4.0);
        assert_eq!(s.coadd().unwrap().frames, 1);

        // a defocused file whose bias-cancelling copy outshines every zeroth order is not
        // taken for sharp: only the light about the centre counts
        let mut s = SharpestFiles::default();
        s.offer(file(coadd(30.0, 0.0), 20), 4.0);
        s.offer(file(coadd(10.0, 60.0), 20), 4.0);
        s.offer(file(coadd(26.0, 0.0), 20), 4.0);
        let Centred {
            coadd: img, frames, ..
        } = s.coadd().unwrap();
        assert_eq!(
            (frames, img[[32, 32]]),
            (20, 30.0),
            "26 is under 90 % of 30"
        );

        assert!(SharpestFiles::default().coadd().is_none());
    }
}
