//! Criterion benches of the optics core: one propagation of a 128 px pupil to the focal
//! region holding all copies (the full picture grid, and the photometric patches only), and
//! full simulated calibrations of the shipped 6- and 14-mode designs.

use cmws::design::{Design, Optics, Sensor};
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

criterion_group!(benches, propagation, calibration);
criterion_main!(benches);
