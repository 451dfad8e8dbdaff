//! Criterion benches of the optics core: one propagation of a 128 px pupil to the focal
//! region holding all copies (the full picture grid, and the photometric patches only), and
//! full simulated calibrations of the shipped 6- and 14-mode designs, and the sensor-A
//! convergence map of paper Fig. 6 (150 closed loops of 20 iterations), and synthetic-archive
//! generation (one 32-frame chunk of the default broadband scenario).

use cmws::design::Design;
use cmws::sensing::{Optics, Sensor};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::hint::black_box;
use std::path::PathBuf;

fn sensor(name: &str) -> Sensor {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("data/designs")
        .join(name);
    Sensor::build(&Design::from_file(&p).expect("shipped design")).expect("builds")
}

fn propagation(c: &mut Criterion) {
    let mut g = c.benchmark_group("propagation_128px");
    for name in ["hmws-zernike6.toml", "hmws-zernike14.toml"] {
        let s = sensor(name);
        let opd = s.modal_phase(&vec![0.1; s.basis.len()]);
        let grid = s.picture_grid();
        g.bench_with_input(BenchmarkId::new("full_focal_region", name), &s, |b, s| {
            b.iter(|| black_box(s.psf(Some(&opd), &grid, Optics::Full)))
        });
        g.bench_with_input(BenchmarkId::new("photometric_patches", name), &s, |b, s| {
            b.iter(|| black_box(s.fluxes(Some(&opd))))
        });
    }
    g.finish();
}

fn calibration(c: &mut Criterion) {
    let mut g = c.benchmark_group("calibration");
    for (name, props) in [("hmws-zernike6.toml", 13), ("hmws-zernike14.toml", 29)] {
        let s = sensor(name);
        g.bench_function(
            BenchmarkId::new(format!("{props}_propagations"), name),
            |b| b.iter(|| black_box(s.calibrate())),
        );
    }
    g.finish();
}

fn convergence_map(c: &mut Criterion) {
    let s = sensor("cmws-zernike6-app180.toml");
    let rm = s.calibrate();
    let amplitudes: Vec<f64> = (1..=15).map(|i| 0.1 * i as f64).collect();
    let gains: Vec<f64> = (1..=10).map(|i| 0.1 * i as f64).collect();
    let mut g = c.benchmark_group("convergence_map");
    g.sample_size(10);
    g.bench_function("sensor_a_15x10x20", |b| {
        b.iter(|| {
            black_box(cmws::sim::convergence::map(
                &s,
                &rm,
                &amplitudes,
                &gains,
                &[1.0; 6],
                20,
                &|| {},
            ))
        })
    });
    g.finish();
}

fn archive_generation(c: &mut Criterion) {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/scenarios/broadband-seeing.toml");
    let scenario =
        cmws::sim::scenario::Scenario::from_file(&path, false).expect("shipped scenario");
    let observer = cmws::sim::observe::Observer::new(scenario).expect("builds");
    let segment = observer.scenario.segments[0].clone();
    let mut g = c.benchmark_group("archive");
    g.sample_size(10);
    // one parallel chunk of the default broadband archive (256 x 256, 14 wavelengths)
    g.bench_function("broadband_frames_x32", |b| {
        b.iter(|| {
            use rayon::prelude::*;
            let frames: Vec<_> = (0..32)
                .into_par_iter()
                .map(|k| observer.frame(&segment, k))
                .collect();
            black_box(frames)
        })
    });
    g.finish();
}

criterion_group!(
    benches,
    propagation,
    calibration,
    convergence_map,
    archive_generation
);
criterion_main!(benches);
