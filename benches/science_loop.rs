//! Criterion bench of the loop on the science image (`cmws ncpa`): the ideal scenario's
//! closed loop (sensor A with its compensated APP, 256 x 256 frames, monochromatic, one
//! update every 5 frames, one frame of delay), 250 frames made behind the mirror, read through
//! the pipeline's per-frame stages and corrected, without writing them. Throughput in frames
//! per second; the target is 250 (five times real time at 50 Hz) on 2 cores.

use cmws::pipeline::config::{Overrides, PipelineConfig};
use cmws::pipeline::science_loop::{single_segment, ScienceLoop};
use cmws::sim::observe::Observer;
use cmws::sim::scenario::Scenario;
use cmws::sim::science_loop::Correction;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::path::PathBuf;

const FRAMES: usize = 250;

fn closed_loop(c: &mut Criterion) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut sc = Scenario::from_file(&root.join("data/scenarios/ncpa-ideal.toml"), false)
        .expect("shipped scenario");
    sc.limit_frames(FRAMES);
    let settings = sc.control.expect("a [loop] table");
    let seg = single_segment(&sc).expect("one segment").clone();
    let cfg = PipelineConfig::from_file(
        &root.join("pipelines/ncpa-ideal.toml"),
        &Overrides::default(),
    )
    .expect("shipped pipeline");
    let observer = Observer::new(sc).expect("observer");
    let science = ScienceLoop::new(&observer, &cfg, &seg).expect("the loop's set-up");
    let mut g = c.benchmark_group("science_loop");
    g.sample_size(10);
    g.throughput(Throughput::Elements(FRAMES as u64));
    g.bench_function("ideal_closed_250_frames", |b| {
        b.iter(|| {
            let run = science
                .run(Correction::Sensor(settings), 1.0, None, &|| {})
                .expect("loop");
            assert_eq!(run.frames.len(), FRAMES);
        })
    });
    g.finish();
}

criterion_group!(benches, closed_loop);
criterion_main!(benches);
