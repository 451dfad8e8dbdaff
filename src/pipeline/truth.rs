//! A simulated archive's truth, `truth.parquet` beside the inputs, frame by frame: what
//! the simulator put into each frame, for the analyses that set the reduction beside it.

use super::inputs::Source;
use crate::io::table::read_parquet;
use crate::reduce::reduction::{TrueFrame, Truth};
use std::collections::HashMap;

/// The truth beside the inputs (a simulated archive's `truth.parquet`), by `(file, frame)`.
/// `labels` are the sensed modes' (their columns `a_<label>`); `None` without a readable
/// `truth.parquet` holding them.
pub fn truth(sources: &[Source], labels: &[String]) -> Option<Truth> {
    let dir = sources.first()?.path.parent()?;
    let df = read_parquet(&dir.join("truth.parquet")).ok()?;
    let files = df.column("file").ok()?.str().ok()?.clone();
    let frames = df.column("frame").ok()?.i64().ok()?.clone();
    let resid = df.column("residual_rms").ok()?.f64().ok()?.clone();
    let modes: Vec<_> = labels
        .iter()
        .map(|l| df.column(&format!("a_{l}")).ok()?.f64().ok().cloned())
        .collect::<Option<_>>()?;
    let mut out = HashMap::new();
    for i in 0..df.height() {
        let coeffs: Vec<f64> = modes.iter().map(|m| m.get(i).unwrap_or(f64::NAN)).collect();
        out.insert(
            (files.get(i)?.to_string(), frames.get(i)?),
            TrueFrame {
                sensed_rms: coeffs.iter().map(|a| a * a).sum::<f64>().sqrt(),
                residual_rms: resid.get(i).unwrap_or(f64::NAN),
                coeffs,
            },
        );
    }
    Some(out)
}
