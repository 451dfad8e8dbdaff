//! `cmws ncpa`: the loop closed on the science frames. Each frame is made behind the mirror's
//! current command (the scenario's aberrations, turbulence, photons and detector), read
//! through the pipeline's own per-frame stages exactly as `cmws reduce` reads an archive's,
//! and its estimate fed to the integrator of [`crate::sim::science_loop`]. Frames whose
//! command is already decided (a block and its delay) are made and reduced in parallel; the
//! result is the same whatever the thread count. Three runs on the same seed (the same
//! aberrations, turbulence and noise draws) make the experiment: open, closed, and the
//! oracle. Every run is written as a normal archive with truth (`cmws reduce` and `cmws
//! report` work on its frames), beside the loop's telemetry and the comparison
//! (`products::ncpa`).

use super::config::PipelineConfig;
use super::prepare::{prepare_stream, Prepared};
use super::PipelineError;
use crate::io::atomic::{ProductKind, StagedDir};
use crate::io::pixels::Pixel;
use crate::optics::metrics::RadialBin;
use crate::products::archive::{ArchiveWriter, Format, CHUNK_FRAMES};
use crate::reduce::analysis::stacks::add_shifted;
use crate::reduce::stage::{run_all, FrameRecord, Origin, Stage};
use crate::reduce::stages::contrast::{Contrast, ContrastParams, DarkHole};
use crate::reduce::stages::detrend::Flux;
use crate::reduce::stages::photometry::usable_reading;
use crate::sensing::dark_hole;
use crate::sim::control::LoopSettings;
use crate::sim::observe::{Frame, Observer};
use crate::sim::scenario::{Scenario, Segment};
use crate::sim::science_loop::{
    loop_noise_gain, type_b_variance, Camera, Controller, Correction, Experiment, LoopFrame,
    LoopRun, ModeNoise, RunKind, Settled, ZoneFloor,
};
use crate::with_pixels;
use ndarray::Array2;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Runs the experiment of `scenario` (which needs a `[loop]` table) with the pipeline `cfg`
/// into `out`: the runs `kinds` (in the order open, closed, oracle), each archive in
/// `format`; `tick()` per frame made.
pub fn experiment(
    scenario: Scenario,
    cfg: &PipelineConfig,
    out: &Path,
    (format, kinds): (Format, &[RunKind]),
    tick: &(dyn Fn() + Sync),
) -> Result<(PathBuf, Experiment), PipelineError> {
    let scenario_file = scenario.source.display().to_string();
    let settings = scenario.control.ok_or_else(|| PipelineError::Input {
        path: scenario_file.clone(),
        message: "has no [loop] table: give the loop's gain and settled_after_s there".into(),
    })?;
    let seg = single_segment(&scenario)?.clone();
    let run_s = seg.frames as f64 / scenario.cadence_hz;
    if settings.settled_after_s >= run_s {
        return Err(PipelineError::Input {
            path: scenario_file,
            message: format!(
                "loop.settled_after_s = {}: the run of {} frames lasts {run_s} s; settle earlier                  (--settled-after) or run longer",
                settings.settled_after_s, seg.frames
            ),
        });
    }
    let stage = StagedDir::new(
        out,
        ProductKind::Ncpa,
        &[scenario.source.as_path(), Path::new(&cfg.file)],
    )?;
    let observer = Observer::new(scenario)?;
    let loop_ = ScienceLoop::new(&observer, cfg, &seg)?;
    let started = std::time::Instant::now();
    let mut runs = Vec::new();
    let mut kinds = kinds.to_vec();
    kinds.sort_by_key(|k| RunKind::ALL.iter().position(|a| a == k));
    kinds.dedup();
    for correction in kinds.into_iter().map(|k| k.correction(settings)) {
        let dir = stage.path(correction.name());
        std::fs::create_dir_all(&dir).map_err(|e| crate::io::IoError::file(&dir, e))?;
        let mut archive = ArchiveWriter::create(&observer, dir, format)?;
        runs.push(loop_.run(
            correction,
            settings.settled_after_s,
            Some(&mut archive),
            tick,
        )?);
        archive.finish()?;
    }
    let made = runs.iter().map(|r| r.frames.len()).sum::<usize>();
    let frames_per_s = made as f64 / started.elapsed().as_secs_f64();
    let noise = runs
        .iter()
        .find(|r| r.correction.name() == "closed")
        .map_or_else(Vec::new, |r| loop_.noise(r, &settings));
    let sensor = &observer.sensor;
    let app = sensor
        .design
        .app
        .clone()
        .expect("checked by ScienceLoop::new");
    let exp = Experiment {
        scenario: observer.scenario.name.clone(),
        design: sensor.design.name.clone(),
        modes: sensor.basis.ids().iter().map(|id| id.label()).collect(),
        settings,
        runs,
        floor: dark_hole::measure(sensor, &app, None),
        frames_per_s,
        noise,
        zone: loop_.zone_floor,
    };
    crate::products::ncpa::write(&exp, &stage)?;
    Ok((stage.commit()?, exp))
}

/// The scenario's one segment: a loop runs on plain time series, not a focus scan or an SLM
/// calibration.
pub fn single_segment(sc: &Scenario) -> Result<&Segment, PipelineError> {
    match sc.segments.as_slice() {
        [seg] if seg.extra.is_empty() => Ok(seg),
        _ => Err(PipelineError::Input {
            path: sc.source.display().to_string(),
            message: "a loop runs on a plain time series: drop its [focus_scan] or [calibration]"
                .into(),
        }),
    }
}

/// The sensor of a loop: the pipeline's stages, set up once on the first uncorrected frame,
/// and the contrast stage's normalisation for the radial curves.
pub struct ScienceLoop<'a> {
    observer: &'a Observer,
    segment: &'a Segment,
    prepared: Prepared,
    contrast: Contrast,
    /// The contrast stage's zone and the design's floor there (none without a zone).
    zone_floor: Option<ZoneFloor>,
}

impl<'a> ScienceLoop<'a> {
    /// Refuses a design without an APP, a pipeline of another design, or one whose stages
    /// do not reconstruct or measure the dark hole.
    pub fn new(
        observer: &'a Observer,
        cfg: &PipelineConfig,
        segment: &'a Segment,
    ) -> Result<Self, PipelineError> {
        let design = &observer.sensor.design;
        let invalid = |key: &str, value: String, reason: &str| PipelineError::Invalid {
            file: cfg.file.clone(),
            key: key.into(),
            value,
            reason: reason.into(),
        };
        if design.app.is_none() {
            return Err(PipelineError::Input {
                path: observer.scenario.source.display().to_string(),
                message: format!(
                    "design `{}` has no APP: a loop on the science image needs a dark hole to \
                     deepen",
                    design.name
                ),
            });
        }
        let pipeline_design = crate::design::Design::from_file(&cfg.design)?;
        if pipeline_design.name != design.name {
            return Err(invalid(
                "design",
                cfg.design.display().to_string(),
                &format!(
                    "is `{}`, the scenario's `{}`: the loop senses with the scenario's sensor",
                    pipeline_design.name, design.name
                ),
            ));
        }
        let kinds: Vec<&str> = cfg
            .stages
            .iter()
            .filter(|s| !s.skip)
            .map(|s| s.kind.name)
            .collect();
        for (kind, why) in [
            (
                "photometry",
                "the loop needs the modal coefficients it reconstructs",
            ),
            ("contrast", "the loop's result is the dark hole it measures"),
        ] {
            if !kinds.contains(&kind) {
                return Err(invalid(
                    "stage",
                    format!("{kinds:?}"),
                    &format!("has no `{kind}` stage: {why}"),
                ));
            }
        }
        let first = observer.frame(segment, 0);
        let mut record = record_of(&first, 0);
        let prepared = prepare_stream(cfg, &mut record, "the loop's first frame")?;
        let setup = &prepared.setup;
        let params = cfg
            .params::<ContrastParams>()
            .expect("a contrast stage, checked above");
        let unaberrated =
            crate::reduce::stages::detector_psf(&setup.sensor, &setup.geometry, setup.dims);
        let contrast = Contrast::new(
            "contrast",
            &setup.sensor,
            setup.geometry,
            params,
            unaberrated.sum(),
        )
        .map_err(|e| invalid("contrast", e.value, &e.reason))?;
        Ok(Self {
            observer,
            segment,
            prepared,
            zone_floor: zone_floor(&contrast, unaberrated),
            contrast,
        })
    }

    /// One run of `correction`, its frames written into `archive` (none: the loop alone, as
    /// the benchmark times it); the contrast is averaged from `settled_after_s` on.
    pub fn run(
        &self,
        correction: Correction,
        settled_after_s: f64,
        mut archive: Option<&mut ArchiveWriter<'a>>,
        tick: &(dyn Fn() + Sync),
    ) -> Result<LoopRun, PipelineError> {
        let total = self.segment.frames;
        let modes = self.observer.sensor.basis.len();
        let mut ctl = Controller::new(&correction, modes);
        let (mut frames, mut sum, mut summed) = (Vec::with_capacity(total), None, 0usize);
        let mut next = 0;
        if let Some(a) = archive.as_deref_mut() {
            a.begin(self.segment)?;
        }
        // the previous block's frames are written while this block's are made
        let mut unwritten: Vec<Frame> = Vec::new();
        while next < total {
            let end = ctl.known_until().min(total).min(next + CHUNK_FRAMES);
            // this thread writes (the FITS file stays on it) while the pool makes the block
            let mut made: Vec<(Frame, Sensed)> = Vec::new();
            rayon::in_place_scope(|scope| {
                scope.spawn(|_| {
                    made = (next..end)
                        .into_par_iter()
                        .map(|k| {
                            let command = ctl.command(k);
                            let dm = (correction != Correction::Open).then_some(command);
                            let frame = self.observer.frame_corrected(self.segment, k, dm);
                            let settled = frame.truth.time_s >= settled_after_s;
                            let sensed = self.sense(record_of(&frame, k), settled);
                            tick();
                            (frame, sensed)
                        })
                        .collect();
                });
                write(archive.as_deref_mut(), std::mem::take(&mut unwritten))
            })?;
            let mut images = Vec::with_capacity(made.len());
            for (k, (frame, sensed)) in (next..end).zip(made) {
                let estimate = match correction {
                    Correction::Oracle(_) => Some(frame.truth.sensed.as_slice()),
                    _ => sensed.estimate.as_deref().ok(),
                };
                ctl.record(estimate);
                if let Some((img, (dx, dy))) = sensed.normalised {
                    let acc = sum.get_or_insert_with(|| Array2::zeros(img.dim()));
                    add_shifted(acc, &img, dx, dy, 0.0);
                    summed += 1;
                }
                frames.push(LoopFrame::new(
                    &frame.truth,
                    ctl.command(k),
                    sensed.estimate,
                    (sensed.contrast, sensed.zone),
                    sensed.fluxes,
                ));
                images.push(frame);
            }
            unwritten = images;
            next = end;
        }
        write(archive, unwritten)?;
        let radial = match sum {
            Some(s) => self.radial(&(s / summed as f64)),
            None => Vec::new(),
        };
        let settled = Settled::of(&frames, settled_after_s);
        let zone = self
            .contrast
            .zone
            .map(|_| Settled::of_measure(&frames, settled_after_s, |f| f.zone_contrast));
        Ok(LoopRun {
            correction,
            frames,
            radial,
            settled,
            zone,
        })
    }

    /// A frame through the pipeline's stages.
    fn sense(&self, mut record: FrameRecord, keep_image: bool) -> Sensed {
        run_all(&self.prepared.stages, &mut record);
        let reading = usable_reading(&record);
        let estimate = reading
            .as_ref()
            .map(|r| r.coeffs.clone())
            .map_err(String::clone);
        let fluxes = reading.map_or_else(|_| Vec::new(), |r| r.fluxes.clone());
        let dark = record.get::<DarkHole>().filter(|_| record.usable());
        let contrast = dark.map_or(f64::NAN, |d| d.contrast);
        let zone = dark.and_then(|d| d.zone).unwrap_or(f64::NAN);
        let flux = record
            .get::<Flux>()
            .filter(|_| keep_image && dark.is_some());
        // the frame over its unaberrated peak, and the whole pixels to the geometry's star
        let normalised = flux.map(|flux| {
            let top = flux.0 * self.contrast.peak_per_flux;
            let bg = record.background;
            let img = with_pixels!(&record.image, px => px.mapv(|v| (v.adu() - bg) / top));
            let (star, at) = (
                self.contrast.star(&record),
                self.contrast.geometry.offset_px,
            );
            let by = (
                (at.0 - star.0).round() as i64,
                (at.1 - star.1).round() as i64,
            );
            (img, by)
        });
        Sensed {
            estimate,
            contrast,
            zone,
            normalised,
            fluxes,
        }
    }

    /// The closed run's noise, mode by mode: the estimates' scatter about the truth and the
    /// settled residual, against the photon, read and dark noise of the apertures' mean
    /// fluxes through the type-B metric, the reconstructor and the loop. Empty for a type-C
    /// metric, whose reference term the frames do not record.
    pub fn noise(&self, run: &LoopRun, settings: &LoopSettings) -> Vec<ModeNoise> {
        let sensor = &self.observer.sensor;
        if sensor.design.metric != crate::design::config::MetricKind::TypeB {
            return Vec::new();
        }
        let settled: Vec<&LoopFrame> = run
            .frames
            .iter()
            .filter(|f| f.time_s >= settings.settled_after_s && f.estimate.is_some())
            .collect();
        let modes = sensor.basis.len();
        if settled.len() < 2 || settled.iter().any(|f| f.fluxes.len() != modes) {
            return Vec::new();
        }
        let n = settled.len() as f64;
        let sc = &self.observer.scenario;
        let q = self.prepared.setup.geometry.scale_px_per_lod;
        let camera = Camera {
            gain_e_per_adu: sc.detector.gain_e_per_adu,
            read_noise_e: sc.detector.read_noise_e,
            dark_e: sc.detector.dark_e_per_s * sc.exposure_s,
            aperture_pixels: std::f64::consts::PI * (sensor.aperture_radius_lod() * q).powi(2),
        };
        // the metric's variance per mode at the settled mean fluxes
        let var_m: Vec<f64> = (0..modes)
            .map(|k| {
                let p = settled.iter().map(|f| f.fluxes[k].0).sum::<f64>() / n;
                let m = settled.iter().map(|f| f.fluxes[k].1).sum::<f64>() / n;
                type_b_variance(p, m, camera.variance(p), camera.variance(m))
            })
            .collect();
        // the reconstructor is linear in the metric: its columns from unit steps
        let rm = &self.prepared.setup.model.rm;
        let base = rm.reference_metric.clone();
        let at = rm.reconstruct(&base);
        let columns: Vec<Vec<f64>> = (0..modes)
            .map(|j| {
                let mut m = base.clone();
                m[j] += 1.0;
                rm.reconstruct(&m)
                    .iter()
                    .zip(&at)
                    .map(|(a, b)| a - b)
                    .collect()
            })
            .collect();
        let gain = loop_noise_gain(settings);
        let labels: Vec<String> = sensor.basis.ids().iter().map(|id| id.label()).collect();
        (0..modes)
            .map(|k| {
                let predicted_sigma = (0..modes)
                    .map(|j| columns[j][k].powi(2) * var_m[j])
                    .sum::<f64>()
                    .sqrt();
                let errors: Vec<f64> = settled
                    .iter()
                    .map(|f| f.estimate.as_ref().expect("settled")[k] - f.sensed[k])
                    .collect();
                let mean = errors.iter().sum::<f64>() / n;
                let measured_sigma =
                    (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
                ModeNoise {
                    mode: labels[k].clone(),
                    predicted_sigma,
                    measured_sigma,
                    predicted_residual: predicted_sigma * gain,
                    measured_residual: (settled.iter().map(|f| f.sensed[k].powi(2)).sum::<f64>()
                        / n)
                        .sqrt(),
                }
            })
            .collect()
    }

    /// The radial contrast of a mean normalised image about the geometry's star.
    fn radial(&self, mean: &Array2<f64>) -> Vec<RadialBin> {
        self.contrast.radial(mean, self.contrast.geometry.offset_px)
    }
}

/// What the sensor made of one frame.
struct Sensed {
    estimate: Result<Vec<f64>, String>,
    contrast: f64,
    /// The contrast in the stage's zone (NaN without one).
    zone: f64,
    /// The frame over its unaberrated peak, where it is settled and usable, and the whole
    /// pixels that move its star onto the geometry's.
    normalised: Option<(Array2<f64>, (i64, i64))>,
    /// The photometry's `(I+, I-)` per mode (ADU), where usable.
    fluxes: Vec<(f64, f64)>,
}

/// Appends `frames` to the archive, if there is one.
fn write(archive: Option<&mut ArchiveWriter<'_>>, frames: Vec<Frame>) -> Result<(), PipelineError> {
    match archive {
        Some(a) if !frames.is_empty() => Ok(a.push(frames)?),
        _ => Ok(()),
    }
}

/// Frame `k` as the stages take it.
fn record_of(frame: &Frame, k: usize) -> FrameRecord {
    let origin = Origin {
        file: "loop".into(),
        frame: k,
        time_s: frame.truth.time_s,
        group: None,
    };
    FrameRecord::new(origin, &frame.image)
}

/// The contrast stage's zone and the design's floor there: the stage run on `unaberrated`,
/// the noise-free frame of the design on this detector (the star at the geometry's offset).
fn zone_floor(contrast: &Contrast, unaberrated: Array2<f64>) -> Option<ZoneFloor> {
    let zone = contrast.zone?;
    let origin = Origin {
        file: "unaberrated".into(),
        frame: 0,
        time_s: 0.0,
        group: None,
    };
    let flux = unaberrated.sum();
    let mut f = FrameRecord::new(origin, unaberrated);
    f.put(crate::reduce::stages::register::Shift(0.0, 0.0));
    f.put(Flux(flux));
    contrast.run(&mut f).ok()?;
    Some(ZoneFloor {
        centre_lod: zone.centre_lod,
        radius_lod: zone.radius_lod,
        floor: f.get::<DarkHole>()?.zone?,
    })
}
