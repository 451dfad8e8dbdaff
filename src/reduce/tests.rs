//! End to end on the simulator's own lab-calibration frames: registration, photometry and
//! reconstruction on detector frames read what the design model reads for the SLM-injected
//! aberrations.

use crate::reduce::stages::photometry::fluxes::reconstruct;
use crate::reduce::stages::register::geometry::{reference_centroids, solve_geometry};
use crate::sim::observe::Observer;
use crate::sim::scenario::Scenario;
use ndarray::Array2;
use std::path::PathBuf;

#[test]
fn injected_slm_aberrations_come_back_from_detector_frames() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/scenarios/lab-calibration.toml");
    let mut sc = Scenario::from_file(&p, false).unwrap();
    sc.limit_frames(10);
    let obs = Observer::new(sc).unwrap();
    let rm = obs.sensor.calibrate();
    let to_f64 = |img: &Array2<u16>| img.mapv(f64::from);
    // geometry from the stacked flat frames
    let flat = obs.scenario.segments[0].clone();
    let mut stack = Array2::<f64>::zeros(obs.scenario.roi_px);
    for k in 0..flat.frames {
        stack += &to_f64(&obs.frame(&flat, k).image);
    }
    let copies = reference_centroids(&obs.sensor, obs.scenario.pixels_per_lod);
    let g = solve_geometry(&stack, &copies, obs.scenario.pixels_per_lod, None).unwrap();
    // 10 stacked noisy frames with ghosts (the cover-plate reflection 3 lambda/D from the
    // zeroth order, filter ghosts below it): measured 0.15 % in scale and 0.2 deg; the
    // noiseless geometry test holds the tight bounds
    assert!(
        (g.scale_px_per_lod / 4.0 - 1.0).abs() < 0.005
            && g.rotation_rad.abs() < 0.5f64.to_radians(),
        "{g:?}"
    );
    // the electronic offset (bias and dark current): the light of the hologram's halo in the
    // apertures is part of the signal the simulated response matrix was calibrated with
    let det = &obs.scenario.detector;
    let offset = det.bias_adu + det.dark_e_per_s * obs.scenario.exposure_s / det.gain_e_per_adu;
    let mut global = flat.frames;
    for seg in obs.scenario.segments[1..].iter() {
        let (j, a) = seg.extra[0];
        let k = obs
            .sensor
            .design
            .modes
            .iter()
            .position(|m| m.label() == j.to_string())
            .unwrap();
        let mut sum = 0.0;
        for f in 0..seg.frames {
            let img = to_f64(&obs.frame(seg, global + f).image);
            // no turbulence in the lab: the image does not move, and the mask stays where the
            // geometry put it. (A zeroth-order centroid would follow coma's centroid shift,
            // 1.5 px for 1.5 rad of Noll 7, and drag the mask with it.)
            sum += reconstruct(&img, &obs.sensor, &rm, &g, (0.0, 0.0), offset)[k];
        }
        global += seg.frames;
        let est = sum / seg.frames as f64;
        // what the design model itself reads for this input (b = 1.5 rad bends the response:
        // 0.5 rad of defocus reads 0.39)
        let mut input = vec![0.0; obs.sensor.basis.len()];
        input[k] = a;
        let model = rm.reconstruct(&obs.sensor.metric_for_modes(&input))[k];
        // photon and read noise over 4 frames and the ghosts: about 0.01 rad
        assert!(est.signum() == a.signum(), "{}: {est}", seg.stem);
        if a.abs() <= 0.5 {
            // the mask-jitter error of one frame: the paper finds ~0.04 rad per mode; measured
            // here 0.008-0.117 rad over Noll 4-9, every +-0.5 rad setting and four frames of
            // each (the largest, coma's, spread 0.066-0.117 from frame to frame with the photon
            // noise): the bound catches a spread grown by half
            let img = to_f64(&obs.frame(seg, global - 1).image);
            let sigma = crate::reduce::stages::jitter::errors::spread(
                &img,
                &obs.sensor,
                &rm,
                &g,
                (0.0, 0.0),
                offset,
            );
            assert!(
                sigma.iter().all(|s| (0.003..0.15).contains(s)),
                "{}: {sigma:?}",
                seg.stem
            );
        }
        if a.abs() <= 0.5 {
            // photon and read noise over 10 frames and the ghosts (~0.015 rad with the exact
            // geometry), plus the solved geometry's residual (~0.2 deg: 0.2 px at the copies),
            // which the coma copies' steep edges feel most (measured up to 0.034 rad)
            assert!(
                (est - model).abs() < 0.05,
                "{}: injected {a}, model {model:.3}, recovered from frames {est:.3}",
                seg.stem
            );
        }
    }
}

#[test]
fn a_frame_seen_off_the_design_wavelength_reads_what_the_model_reads() {
    use crate::design::Design;
    use crate::optics::focal::FocalGrid;
    use crate::reduce::stages::register::geometry::Geometry;
    use crate::sensing::{Optics, Sensor};
    // the WHT design of the 633 nm calibration, seen through the 650 nm filter: its copies
    // land 2.7 % further out (0.9 px at 8 lambda0/D and 4 px per lambda0/D), their
    // apertures 2.7 % wider
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/designs/wht-hmws-zernike6.toml");
    let sensor = Sensor::build(&Design::from_file(&p).unwrap())
        .unwrap()
        .observed_at(650.0);
    let rm = sensor.calibrate();
    let q = 4.0;
    let grid = FocalGrid::centred(q, sensor.picture_grid().u(sensor.picture_grid().nx - 1));
    let g = Geometry {
        scale_px_per_lod: q,
        rotation_rad: 0.0,
        offset_px: (-grid.x0 as f64, -grid.y0 as f64),
    };
    // 1 rad of defocus on 0.2 rad of astigmatism, where the focus scan found the frames'
    // apertures misplaced (b = 1.5 rad: the readings there are flat, 0.1 per rad)
    let c = [1.0, 0.2, 0.0, 0.0, 0.0, 0.0];
    let frame = sensor.psf(Some(&sensor.modal_phase(&c)), &grid, Optics::Full);
    let read = reconstruct(&frame, &sensor, &rm, &g, (0.0, 0.0), 0.0);
    let model = rm.reconstruct(&sensor.metric_for_modes(&c));
    for (k, (r, m)) in read.iter().zip(&model).enumerate() {
        // the same fractional discs on the detector's pixels and on the model's patches;
        // apertures left at the 633 nm places read defocus 0.0039 off (0.04 rad of input)
        assert!((r - m).abs() < 1e-3, "mode {k}: frame {r:.5}, model {m:.5}");
    }
}
