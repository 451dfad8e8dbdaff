//! The product of a loop through the streams (`cmws simulate SCENARIO --to shm:FRAMES --dm
//! shm:DM --out DIR`, played by [`crate::sim::live::lock_step`]): written as `cmws
//! closed-loop` writes its loop (`loop.csv`, its pictures) with the truth of every frame, and
//! `loop.json`.

use super::closed_loop::{write_loop_pictures, write_loop_table};
use super::schema::StreamLoopJson;
use crate::io::atomic::{self, ProductKind, StagedDir};
use crate::io::json::to_text;
use crate::sim::live::lock_step::{play, LoopPlayed, LoopSpec};
use crate::sim::live::player::PlayError;
use crate::sim::observe::Observer;
use crate::sim::scenario::Scenario;
use std::path::{Path, PathBuf};

/// Plays the loop and writes its products into `out`; `tick()` per frame.
pub fn play_loop(
    scenario: Scenario,
    spec: &LoopSpec,
    out: &Path,
    tick: &dyn Fn(),
) -> Result<(LoopPlayed, PathBuf), PlayError> {
    let stage = StagedDir::new(out, ProductKind::StreamLoop, &[scenario.source.as_path()])?;
    let observer = Observer::new(scenario)?;
    let sc = &observer.scenario;
    let played = play(&observer, spec, tick)?;
    let (run, gain, loop_latency_us) = (&played.run, played.gain, &played.loop_latency_us);
    write_loop_table(&observer.sensor, run, &stage)?;
    write_loop_pictures(&observer.sensor, run, &stage)?;
    let mut sorted = loop_latency_us.clone();
    sorted.sort_by(f64::total_cmp);
    let summary = StreamLoopJson {
        cmws_version: crate::VERSION.into(),
        design: observer.sensor.design.name.clone(),
        scenario: sc.name.clone(),
        frames_stream: spec.frames.into(),
        dm_stream: spec.dm.into(),
        gain,
        iterations: spec.iterations,
        initial_residual_rms: run.steps[0].residual_rms,
        converged_at: run.converged_at,
        final_residual_rms: run.final_residual(),
        final_strehl: run.steps.last().map(|s| s.strehl),
        loop_latency_median_us: sorted[sorted.len() / 2],
        loop_latency_max_us: sorted[sorted.len() - 1],
    };
    atomic::write_file(&stage.path("loop.json"), to_text(&summary).as_bytes())?;
    let dir = stage.commit()?;
    Ok((played, dir))
}
