//! Synthetic frames: frozen-flow turbulence, static and scanned aberrations, the sensor's
//! pupil optics, broadband propagation onto the detector, ghosts, photons and the camera;
//! with the truth of every frame.
//!
//! The hologram and APP are achromatic (geometric) phases; atmosphere and aberrations are
//! OPD and scale as `lambda0/lambda`. Each frame draws its noise from its own generator seeded
//! by the scenario seed and the frame's global index, so frames can be made in any order and
//! on any number of threads with the same bytes.

use super::detector::{ExposureEvents, PixelMap};
use super::scenario::{Scenario, ScreenKind, Segment};
use crate::design::ConfigError;
use crate::optics::atmosphere::{extruded::extruded, PhaseScreen, ScreenSpec};
use crate::optics::focal::FocalGrid;
use crate::optics::modes::ModeBasis;
use crate::optics::propagate::{Band, Propagator, PupilPhase, Wavelength};
use crate::sensing::Sensor;
use ndarray::{s, Array2, Zip};
use num_complex::Complex64;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The truth of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    pub time_s: f64,
    /// True coefficients (rad RMS at lambda0) of every sensed mode.
    pub sensed: Vec<f64>,
    /// True Noll 2 and 3.
    pub tip_tilt: [f64; 2],
    /// RMS of the piston-removed phase (rad at lambda0).
    pub residual_rms: f64,
    /// `|<exp(i (phi - tip/tilt))>|^2` at lambda0: Strehl without the image motion.
    pub strehl: f64,
    /// RMS of the static and drifting aberrations (rad at lambda0, piston removed): the
    /// quasi-static wavefront without the turbulence.
    pub quasi_static_rms: f64,
    pub events: ExposureEvents,
}

/// One frame and its truth.
pub struct Frame {
    pub image: Array2<u16>,
    pub truth: Truth,
}

/// Everything fixed over an archive.
pub struct Observer {
    pub scenario: Scenario,
    pub sensor: Sensor,
    pub grid: FocalGrid,
    propagator: Propagator,
    /// The cover-plate reflection's patch, its propagator and its offset (lambda0/D).
    cover_plate: Option<(FocalGrid, Propagator, (f64, f64))>,
    tip_tilt: ModeBasis,
    screen: Option<PhaseScreen>,
    static_phase: Array2<f64>,
    /// The drifting modes (orthonormal on the aperture), in the scenario's order.
    drift: Option<ModeBasis>,
    pixel_map: PixelMap,
    photons_per_frame: f64,
}

fn seeded(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

impl Observer {
    pub fn new(scenario: Scenario) -> Result<Self, ConfigError> {
        let sensor = Sensor::build(&scenario.design)?;
        let n = sensor.grid.n();
        let (nx, ny) = scenario.roi_px;
        let q = scenario.pixels_per_lod;
        let grid = FocalGrid {
            q,
            x0: -(nx as i64 / 2),
            y0: -(ny as i64 / 2),
            nx,
            ny,
        };
        let propagator = Propagator::new(
            sensor.grid,
            sensor.aperture.clone(),
            std::slice::from_ref(&grid),
            scenario.band.clone(),
        );
        let cover_plate = scenario.ghosts.cover_plate_offset_lod.map(|off| {
            // the reflection's own PSF about its star, 6 lambda0/D around, placed at `off`
            let g = FocalGrid::patch(q, (0.0, 0.0), 6.0);
            let centre = central(&scenario.band);
            let p = Propagator::new(
                sensor.grid,
                sensor.aperture.clone(),
                std::slice::from_ref(&g),
                Band {
                    wavelengths: vec![centre],
                },
            );
            (g, p, off)
        });
        let tip_tilt = ModeBasis::zernike(&sensor.grid, &[2, 3]).orthonormalised(&sensor.aperture);
        let lambda0 = scenario.design.wavelength_nm;
        let screen = scenario.turbulence.as_ref().map(|t| {
            let mut spec = ScreenSpec {
                nx: t.screen_length_px,
                ny: 4 * n,
                dx_m: scenario.pupil_diameter_m / n as f64,
                r0_m: t.r0_500nm_m,
                outer_scale_m: t.outer_scale_m,
                subharmonic_levels: 3,
            };
            let mut rng = seeded(scenario.seed, u64::MAX);
            let mut s = match t.screen {
                ScreenKind::Periodic => PhaseScreen::generate(&spec, &mut rng),
                ScreenKind::Extruded => {
                    // the pupil is sampled rotated into the wind, so its disc spans one
                    // diameter across the screen; a few samples spare for the interpolation
                    spec.ny = n + 4;
                    extruded(&spec, &mut rng)
                }
            };
            // radians at 500 nm -> radians at lambda0
            s.phase.mapv_inplace(|p| p * 500.0 / lambda0);
            s
        });
        let zern = |js: &[(usize, f64)]| -> Array2<f64> {
            let ids: Vec<usize> = js.iter().map(|(j, _)| *j).collect();
            if ids.is_empty() {
                return Array2::zeros((n, n));
            }
            let b = ModeBasis::zernike(&sensor.grid, &ids).orthonormalised(&sensor.aperture);
            b.phase(&js.iter().map(|(_, a)| *a).collect::<Vec<_>>())
        };
        let static_phase = zern(&scenario.static_aberrations);
        let drift = (!scenario.drift.is_empty()).then(|| {
            let ids: Vec<usize> = scenario.drift.iter().map(|d| d.noll).collect();
            ModeBasis::zernike(&sensor.grid, &ids).orthonormalised(&sensor.aperture)
        });
        let pixel_map =
            scenario
                .detector
                .pixel_map(ny, nx, &mut seeded(scenario.seed, u64::MAX - 1));
        let photons_per_frame = scenario.photons_per_s * scenario.exposure_s;
        Ok(Self {
            scenario,
            sensor,
            grid,
            propagator,
            cover_plate,
            tip_tilt,
            screen,
            static_phase,
            drift,
            pixel_map,
            photons_per_frame,
        })
    }

    /// The static and drifting aberrations at time `t` (rad at lambda0).
    pub fn quasi_static_phase(&self, t: f64) -> Array2<f64> {
        match &self.drift {
            Some(b) => {
                let c: Vec<f64> = self.scenario.drift.iter().map(|d| d.at(t)).collect();
                &self.static_phase + &b.phase(&c)
            }
            None => self.static_phase.clone(),
        }
    }

    /// The OPD phase (rad at lambda0) of `segment` at time `t`, upstream of the SLM and on
    /// it: `(upstream, slm)`.
    pub fn phase(&self, segment: &Segment, t: f64) -> (Array2<f64>, Option<Array2<f64>>) {
        let n = self.sensor.grid.n();
        let mut phase = self.quasi_static_phase(t);
        if let (Some(screen), Some(turb)) = (&self.screen, &self.scenario.turbulence) {
            let pitch = self.scenario.pupil_diameter_m / n as f64;
            // an extruded screen is not periodic: the pupil starts wholly inside it (half a
            // diameter and two samples in), not straddling the join of its two ends
            let start = match turb.screen {
                ScreenKind::Extruded => 0.5 * self.scenario.pupil_diameter_m + 2.0 * pitch,
                ScreenKind::Periodic => 0.0,
            };
            let travel = start + turb.wind_speed_m_s * t;
            let centre = (travel, 0.5 * screen.phase.nrows() as f64 * pitch);
            phase += &screen.sample(n, pitch, centre, -turb.wind_direction_deg.to_radians());
        }
        if segment.extra.is_empty() {
            return (phase, None);
        }
        let ids: Vec<usize> = segment.extra.iter().map(|(j, _)| *j).collect();
        let b = ModeBasis::zernike(&self.sensor.grid, &ids).orthonormalised(&self.sensor.aperture);
        let extra = b.phase(&segment.extra.iter().map(|(_, a)| *a).collect::<Vec<_>>());
        if segment.on_slm {
            (phase, Some(extra))
        } else {
            (phase + extra, None)
        }
    }

    /// Synthesises frame `index` (global, over the archive) of `segment`.
    pub fn frame(&self, segment: &Segment, index: usize) -> Frame {
        self.frame_corrected(segment, index, None)
    }

    /// Frame `index` of `segment` behind a deformable mirror holding `dm`: coefficients of
    /// the sensed modes (rad RMS at lambda0) taken off the upstream wavefront, as a mirror
    /// ahead of the sensor applies them.
    pub fn frame_corrected(&self, segment: &Segment, index: usize, dm: Option<&[f64]>) -> Frame {
        let t = index as f64 / self.scenario.cadence_hz;
        let (mut upstream, slm) = self.phase(segment, t);
        if let Some(c) = dm {
            upstream -= &self.sensor.basis.phase(c);
        }
        let phase = match &slm {
            Some(s) => &upstream + s,
            None => upstream.clone(),
        };
        let geometric = self.sensor.pupil_phase();
        let mut intensity = self
            .propagator
            .intensity(PupilPhase {
                geometric: Some(geometric),
                opd_rad: Some(&phase),
            })
            .remove(0);
        self.add_ghosts(&mut intensity, &upstream);
        let scale = self.photons_per_frame * self.grid.pixel_area() / self.propagator.total_flux();
        let mut photons = intensity;
        photons.mapv_inplace(|i| (i * scale).max(0.0));
        let mut rng = seeded(self.scenario.seed, index as u64);
        let (image, events) = self.scenario.detector.expose(
            &photons,
            self.scenario.exposure_s,
            &self.pixel_map,
            &mut rng,
        );
        Frame {
            image,
            truth: self.truth(&phase, t, events),
        }
    }

    /// Filter ghosts and the cover-plate reflection; `upstream` is the phase before the SLM
    /// (the reflection sees the turbulence and the telescope, not the SLM).
    fn add_ghosts(&self, img: &mut Array2<f64>, upstream: &Array2<f64>) {
        if self.cover_plate.is_none() && self.scenario.ghosts.filter_offsets_lod.is_empty() {
            return;
        }
        let ghost = self.ghosts(img, upstream);
        *img += &ghost;
    }

    /// The ghosts' light on the detector for the image `img` and the upstream phase: the
    /// cover-plate reflection (a bare-aperture PSF at its offset from the star), then the
    /// filter ghosts (shifted copies of the image and of that reflection).
    fn ghosts(&self, img: &Array2<f64>, upstream: &Array2<f64>) -> Array2<f64> {
        let g = &self.scenario.ghosts;
        let q = self.grid.q;
        let pix = |(u, v): (f64, f64)| ((u * q).round() as i64, (v * q).round() as i64);
        let mut ghost = Array2::<f64>::zeros(img.raw_dim());
        if let Some((pg, p, off)) = &self.cover_plate {
            let cp = p
                .intensity(PupilPhase {
                    geometric: None,
                    opd_rad: Some(upstream),
                })
                .remove(0);
            let (dx, dy) = pix(*off);
            add_shifted(
                &mut ghost,
                &cp,
                (pg.x0 - self.grid.x0 + dx, pg.y0 - self.grid.y0 + dy),
                g.cover_plate_ratio,
            );
        }
        let base = img + &ghost;
        for &off in &g.filter_offsets_lod {
            add_shifted(&mut ghost, &base, pix(off), g.filter_ratio);
        }
        ghost
    }

    fn truth(&self, phase: &Array2<f64>, t: f64, events: ExposureEvents) -> Truth {
        let ap = &self.sensor.aperture;
        let sensed = self.sensor.basis.project(phase, ap);
        let tt = self.tip_tilt.project(phase, ap);
        let w = ap.sum();
        let rms_of = |phase: &Array2<f64>| {
            let mean = (phase * ap).sum() / w;
            ((phase.mapv(|p| (p - mean).powi(2)) * ap).sum() / w).sqrt()
        };
        let residual = phase - &self.tip_tilt.phase(&tt);
        let mut field = Complex64::new(0.0, 0.0);
        Zip::from(&residual)
            .and(ap)
            .for_each(|&p, &a| field += a * Complex64::from_polar(1.0, p));
        Truth {
            time_s: t,
            sensed,
            tip_tilt: [tt[0], tt[1]],
            residual_rms: rms_of(phase),
            quasi_static_rms: rms_of(&self.quasi_static_phase(t)),
            strehl: (field / w).norm_sqr(),
            events,
        }
    }
}

/// The band's photon-weighted central wavelength.
fn central(band: &Band) -> Wavelength {
    let w: f64 = band.wavelengths.iter().map(|w| w.weight).sum();
    let ratio = band
        .wavelengths
        .iter()
        .map(|w| w.weight * w.ratio)
        .sum::<f64>()
        / w;
    Wavelength { ratio, weight: 1.0 }
}

/// `dst += ratio * src` shifted by `(dx, dy)` pixels (parts falling outside are dropped).
fn add_shifted(dst: &mut Array2<f64>, src: &Array2<f64>, (dx, dy): (i64, i64), ratio: f64) {
    let (dny, dnx) = (dst.nrows() as i64, dst.ncols() as i64);
    let (sny, snx) = (src.nrows() as i64, src.ncols() as i64);
    let (x0, x1) = (dx.max(0), (dx + snx).min(dnx));
    let (y0, y1) = (dy.max(0), (dy + sny).min(dny));
    if x0 >= x1 || y0 >= y1 {
        return;
    }
    let from = src.slice(s![
        (y0 - dy) as usize..(y1 - dy) as usize,
        (x0 - dx) as usize..(x1 - dx) as usize
    ]);
    let mut to = dst.slice_mut(s![y0 as usize..y1 as usize, x0 as usize..x1 as usize]);
    to.scaled_add(ratio, &from);
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    #[test]
    fn the_first_frames_of_an_extruded_screen_are_seeing_like_the_rest() {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/scenarios/defocus-scan.toml");
        let mut scenario = Scenario::from_file(&p, false).unwrap();
        scenario.static_aberrations.clear();
        // a long screen, whose two ends have drifted far apart
        scenario.turbulence.as_mut().unwrap().screen_length_px = 65_536;
        let obs = Observer::new(scenario).unwrap();
        let seg = Segment {
            stem: "t".into(),
            frames: 1,
            extra: Vec::new(),
            focus_mm: None,
            on_slm: false,
        };
        let ap = &obs.sensor.aperture;
        let high_order_rms = |k: usize| {
            let (phase, _) = obs.phase(&seg, k as f64 / obs.scenario.cadence_hz);
            let tt = obs.tip_tilt.project(&phase, ap);
            let r = &phase - &obs.tip_tilt.phase(&tt);
            let mean = (&r * ap).sum() / ap.sum();
            ((r.mapv(|v| (v - mean).powi(2)) * ap).sum() / ap.sum()).sqrt()
        };
        let mut later: Vec<f64> = (40..140).map(high_order_rms).collect();
        later.sort_by(f64::total_cmp);
        let (median, top) = (later[50], later[99]);
        // a pupil straddling the screen's two (unrelated) ends has a step across it and reads
        // many times the seeing's RMS (16 rad against 0.9 before the start was moved in);
        // the first frames must look like any others
        for k in 0..4 {
            let r = high_order_rms(k);
            assert!(
                r < top.max(2.0 * median),
                "frame {k}: {r} rad (median {median})"
            );
        }
    }

    #[test]
    fn the_cover_plate_reflection_lands_at_its_offset_from_the_star() {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/scenarios/defocus-scan.toml");
        let mut scenario = Scenario::from_file(&p, false).unwrap();
        scenario.turbulence = None;
        scenario.ghosts.filter_ratio = 0.0;
        let off = scenario.ghosts.cover_plate_offset_lod.unwrap();
        let obs = Observer::new(scenario).unwrap();
        let img = Array2::zeros((obs.grid.ny, obs.grid.nx));
        let flat = Array2::zeros(obs.sensor.aperture.dim());
        let ghost = obs.ghosts(&img, &flat);
        let (mut best, mut at) = (f64::MIN, (0, 0));
        for ((y, x), &v) in ghost.indexed_iter() {
            if v > best {
                (best, at) = (v, (x as i64, y as i64));
            }
        }
        // the star is at focal (0, 0), pixel (-x0, -y0); an unaberrated bare-aperture core
        // peaks on the pixel nearest its centre
        let q = obs.grid.q;
        let want = (
            -obs.grid.x0 + (off.0 * q).round() as i64,
            -obs.grid.y0 + (off.1 * q).round() as i64,
        );
        assert_eq!(at, want, "offset {off:?} at {q} px per lambda0/D");
        assert!(best > 0.0);
    }
}
