//! Frames held in memory through a pipeline's per-frame stages, for the Python package and
//! any caller that has frames rather than files: set up once on the first frame as a stream
//! is ([`prepare_stream`]: the pipeline gives the geometry), then any number of frames
//! reduced in parallel, results in the frames' order (the same on any thread count).

use super::prepare::{prepare_stream, Prepared};
use super::{PipelineConfig, PipelineError};
use crate::io::pixels::Pixels;
use crate::reduce::stage::{run_all, FrameRecord, Origin};
use crate::reduce::stages::photometry::usable_reading;
use rayon::prelude::*;

/// One frame's result: its coefficients (rad RMS per sensed mode), or why it was flagged.
pub type FrameReading = Result<Vec<f64>, String>;

/// A pipeline set up for frames of one shape.
pub struct InMemory {
    prepared: Prepared,
    dims: (usize, usize),
}

impl InMemory {
    /// Sets `cfg` up on `first` (its geometry is placed on this frame where the pipeline
    /// gives none); `source` names the frames in messages.
    pub fn new(cfg: &PipelineConfig, first: Pixels, source: &str) -> Result<Self, PipelineError> {
        let dims = first.dim();
        let mut record = FrameRecord::new(origin(source, 0), first);
        let prepared = prepare_stream(cfg, &mut record, source)?;
        Ok(Self { prepared, dims })
    }

    /// The pipeline's stages and what they were built with.
    pub fn prepared(&self) -> &Prepared {
        &self.prepared
    }

    /// The frame shape the stages were set up for (rows, columns).
    pub fn dims(&self) -> (usize, usize) {
        self.dims
    }

    /// Reduces frames `0..count`, each made by `frame(k)` (of [`Self::dims`]) when its turn
    /// comes, in parallel on the current rayon pool.
    pub fn reconstruct(
        &self,
        count: usize,
        frame: impl Fn(usize) -> Pixels + Sync,
        source: &str,
    ) -> Vec<FrameReading> {
        (0..count)
            .into_par_iter()
            .map(|k| self.reading(FrameRecord::new(origin(source, k), frame(k))))
            .collect()
    }

    fn reading(&self, mut record: FrameRecord) -> FrameReading {
        run_all(&self.prepared.stages, &mut record);
        usable_reading(&record).map(|r| r.coeffs.clone())
    }
}

fn origin(source: &str, frame: usize) -> Origin {
    Origin {
        file: source.to_string(),
        frame,
        time_s: 0.0,
        group: None,
    }
}
