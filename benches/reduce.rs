//! Criterion benches of the reduction: the shipped focus-scan pipeline over 2,007 frames of
//! 256 x 256 uint16 (nine cubes of 223 frames, made once under `target/bench-data/`), next to
//! merely reading the same cubes in 32-frame chunks. Throughput is in frames per second.
//! `CMWS_BENCH_DATA=/dev/shm/cmws-bench` puts the archive in memory (tmpfs), for machines whose
//! page cache does not keep it.

use cmws::pipeline::config::{Overrides, PipelineConfig};
use cmws::pipeline::inputs::{resolve, Reader};
use cmws::pipeline::runner::run_frames;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;
use std::path::PathBuf;

const FRAMES_PER_POSITION: usize = 223;

fn archive() -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::var_os("CMWS_BENCH_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target/bench-data"))
        .join("defocus-scan-2007");
    if !dir.join("truth.parquet").exists() {
        let mut sc = cmws::sim::scenario::Scenario::from_file(
            &root.join("data/scenarios/defocus-scan.toml"),
            true,
        )
        .expect("shipped scenario");
        sc.limit_frames(FRAMES_PER_POSITION);
        cmws::products::archive::simulate(sc, &dir, cmws::products::archive::Format::Fits, &|_| {})
            .expect("bench archive");
    }
    dir
}

fn reduction(c: &mut Criterion) {
    let dir = archive();
    let sources = resolve(std::slice::from_ref(&dir)).expect("archive");
    let frames = 9 * FRAMES_PER_POSITION;
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let cfg = PipelineConfig::from_file(
        &root.join("pipelines/defocus-scan.toml"),
        &Overrides::default(),
    )
    .expect("shipped pipeline");
    let mut g = c.benchmark_group("reduce_2007_frames_256px");
    g.sample_size(10);
    g.throughput(Throughput::Elements(frames as u64));
    g.bench_function("read_only", |b| {
        b.iter(|| {
            let mut n = 0usize;
            for s in &sources {
                let (mut r, _) = Reader::open(s, None).expect("opens");
                loop {
                    let chunk = r.chunk(32).expect("reads");
                    if chunk.is_empty() {
                        break;
                    }
                    n += chunk.len();
                    for f in chunk {
                        black_box(f.plane.decode().expect("decodes"));
                    }
                }
            }
            assert_eq!(n, frames);
        })
    });
    g.bench_function("defocus_scan_pipeline", |b| {
        b.iter(|| black_box(run_frames(&cfg, sources.clone(), &|_| {}).expect("reduces")))
    });
    g.finish();
}

criterion_group!(benches, reduction);
criterion_main!(benches);
