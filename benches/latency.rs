//! Per-frame latency, the figure a real-time user needs: one 256 x 256 uint16 frame, already
//! in memory, through the per-frame stages of `benches/compare/hmws6-reduce.toml` (detrend
//! with the border offset, centroid registration, photometry with reconstruction, the
//! 11-placement mask-jitter analysis, Strehl) on one thread, for the 6- and 14-mode Zernike
//! HMWS. Frames are the design's own PSF with random aberrations (0.1 rad RMS per mode) and
//! tip-tilt (0.6 px RMS), 10^6 photons, a bias of 100 ADU, rounded to whole ADU and written
//! as a uint16 cube so they are read as the reduction reads them. Each design's frames are
//! reduced once to warm the caches, then `ROUNDS` times, every frame timed alone: p50, p99,
//! max and the mean (the CPU cost per frame) are printed, and each stage's mean share.
//!
//! `cargo bench --bench latency`

use cmws::design::Design;
use cmws::optics::focal::FocalGrid;
use cmws::optics::modes::ModeBasis;
use cmws::pipeline::config::{Overrides, PipelineConfig};
use cmws::pipeline::inputs::{resolve, Reader};
use cmws::pipeline::prepare::prepare;
use cmws::reduce::stage::{FrameRecord, Origin};
use cmws::sensing::{Optics, Sensor};
use fitsio::images::{ImageDescription, ImageType};
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Frames per design and timed rounds over them (`cargo test` runs a short smoke version).
const FRAMES: usize = 500;
const ROUNDS: usize = 4;
const SMOKE: (usize, usize) = (8, 1);
const SIDE: usize = 256;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A cube of `frames` frames of `design` at 4 px per lambda/D, written to `path`.
fn write_frames(design: &str, path: &Path, frames: usize) {
    let sensor =
        Sensor::build(&Design::from_file(&root().join(design)).expect("design")).expect("builds");
    let tilt = ModeBasis::zernike(&sensor.grid, &[2, 3]).orthonormalised(&sensor.aperture);
    let grid = FocalGrid {
        q: 4.0,
        x0: -(SIDE as i64 / 2),
        y0: -(SIDE as i64 / 2),
        nx: SIDE,
        ny: SIDE,
    };
    let propagator = sensor.propagator(std::slice::from_ref(&grid));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let aberration = Normal::new(0.0, 0.1).expect("normal");
    // 0.6 px of image motion: pi/2 rad RMS of Noll tip per lambda/D, 4 px per lambda/D
    let jitter = Normal::new(0.0, 0.6 * std::f64::consts::FRAC_PI_2 / 4.0).expect("normal");
    let n = sensor.basis.len();
    let mut data: Vec<u16> = Vec::with_capacity(frames * SIDE * SIDE);
    for _ in 0..frames {
        let coeffs: Vec<f64> = (0..n).map(|_| aberration.sample(&mut rng)).collect();
        let mut opd = sensor.modal_phase(&coeffs);
        opd += &tilt.phase(&[jitter.sample(&mut rng), jitter.sample(&mut rng)]);
        let psf = sensor.psf_through(&propagator, Some(&opd), Optics::Full);
        let scale = 1e6 / psf.sum();
        data.extend(psf.iter().map(|&v| {
            let noise: f64 = rng.random::<f64>() - 0.5;
            (v * scale + 100.0 + noise).round().clamp(0.0, 65535.0) as u16
        }));
    }
    let dims = [frames, SIDE, SIDE];
    let desc = ImageDescription {
        data_type: ImageType::UnsignedShort,
        dimensions: &dims,
    };
    let mut f = fitsio::FitsFile::create(path)
        .with_custom_primary(&desc)
        .overwrite()
        .open()
        .expect("creates");
    let hdu = f.primary_hdu().expect("primary");
    hdu.write_key(&mut f, "SAMPLING", 4.0).expect("key");
    hdu.write_image(&mut f, &data).expect("writes");
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((p * (sorted.len() - 1) as f64).round() as usize).min(sorted.len() - 1)]
}

fn main() {
    // `cargo bench` passes --bench; `cargo test --all-targets` does not, and gets a smoke run
    let (frames, rounds) = if std::env::args().any(|a| a == "--bench") {
        (FRAMES, ROUNDS)
    } else {
        SMOKE
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let text = std::fs::read_to_string(root().join("benches/compare/hmws6-reduce.toml"))
        .expect("pipeline");
    println!("per-frame latency, one thread, {SIDE} x {SIDE} uint16 frames in memory");
    for (design, label) in [
        ("data/designs/hmws-zernike6.toml", "6 modes"),
        ("data/designs/hmws-zernike14.toml", "14 modes"),
    ] {
        let cube = dir.path().join(format!("{}.fits", label.replace(' ', "-")));
        write_frames(design, &cube, frames);
        let text = text
            .replace(
                "../../data/designs/hmws-zernike6.toml",
                &root().join(design).display().to_string(),
            )
            .replace(
                "/dev/shm/cmws-compare/hmws6-2000.fits",
                &cube.display().to_string(),
            );
        let cfg = PipelineConfig::from_toml(&text, "latency.toml", &root(), &Overrides::default())
            .expect("pipeline");
        let sources = resolve(std::slice::from_ref(&cube)).expect("cube");
        let prepared = prepare(&cfg, &sources).expect("prepares");
        let (mut reader, _) = Reader::open(&sources[0], None).expect("opens");
        let frames: Vec<FrameRecord> = reader
            .chunk(frames)
            .expect("reads")
            .into_iter()
            .map(|r| {
                let origin = Origin {
                    file: "latency".into(),
                    frame: r.frame,
                    time_s: 0.0,
                    group: None,
                };
                r.into_record(origin).expect("decodes")
            })
            .collect();
        let copy = |f: &FrameRecord| {
            let mut c = FrameRecord::new(f.origin.clone(), f.image.clone());
            c.summary = f.summary;
            c
        };
        let mut times = Vec::with_capacity(frames.len() * rounds);
        let mut per_stage = vec![0.0; prepared.stages.len()];
        for round in 0..=rounds {
            for f in &frames {
                let mut g = copy(f);
                // each stage timed as it runs; the frame's latency is their sum
                let mut lap = Instant::now();
                let mut total = 0.0;
                for (k, s) in prepared.stages.iter().enumerate() {
                    let outcome = s.run(&mut g);
                    let now = Instant::now();
                    let dt = (now - lap).as_secs_f64() * 1e6;
                    lap = now;
                    total += dt;
                    if round > 0 {
                        per_stage[k] += dt;
                    }
                    if outcome.is_err() {
                        break;
                    }
                }
                std::hint::black_box(&g);
                if round > 0 {
                    times.push(total);
                }
            }
        }
        times.sort_by(f64::total_cmp);
        let mean = times.iter().sum::<f64>() / times.len() as f64;
        println!(
            "{label:>9}: p50 {:6.1} us   p99 {:6.1} us   max {:7.1} us   mean {:6.1} us  ({} frames)",
            percentile(&times, 0.5),
            percentile(&times, 0.99),
            times[times.len() - 1],
            mean,
            times.len()
        );
        let stages: Vec<String> = prepared
            .stages
            .iter()
            .zip(&per_stage)
            .map(|(s, t)| format!("{} {:.1}", s.label(), t / times.len() as f64))
            .collect();
        println!("           mean per stage (us): {}", stages.join(", "));
    }
}
