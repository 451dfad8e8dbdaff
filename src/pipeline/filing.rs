//! Filing reduced frames, in archive order: each block of a file is held until it is
//! complete and the flux-outlier test has judged it ([`crate::reduce::outliers`]), then its
//! frames go into the stacker (which co-adds their images) and the row list (the images
//! handed back for reuse; without a stacker, as soon as they arrive). Without the test a
//! frame is filed as soon as it arrives.

use crate::io::pixels::Pixels;
use crate::reduce::analysis::stacks::{Coadd, Stack, Stacker};
use crate::reduce::outliers::FluxOutliers;
use crate::reduce::reduction::Model;
use crate::reduce::stage::FrameRecord;

/// Where the frames of a chunk came from: the source's index and its plane count, if known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SourceRef {
    pub index: usize,
    pub planes: Option<usize>,
}

pub struct Filing<'a> {
    outliers: Option<FluxOutliers>,
    stacker: Option<Stacker>,
    model: &'a Model,
    /// The frames of the block not yet complete, and the block's (source, block) key.
    pending: Vec<FrameRecord>,
    pending_key: Option<(usize, usize)>,
    rows: Vec<FrameRecord>,
    /// The filed frames' pixels, for the reader to reuse.
    spare: Vec<Pixels>,
}

impl<'a> Filing<'a> {
    pub fn new(outliers: Option<FluxOutliers>, stacker: Option<Stacker>, model: &'a Model) -> Self {
        Self {
            outliers,
            stacker,
            model,
            pending: Vec::new(),
            pending_key: None,
            rows: Vec::new(),
            spare: Vec::new(),
        }
    }

    /// Files the reduced frames of one chunk of `source`.
    pub fn file(&mut self, source: SourceRef, frames: Vec<FrameRecord>) {
        let Some(outliers) = self.outliers else {
            frames.into_iter().for_each(|f| self.commit(f));
            return;
        };
        for mut f in frames {
            let key = (
                source.index,
                outliers.block_of(f.origin.frame, source.planes),
            );
            if self.pending_key.is_some_and(|k| k != key) {
                self.close_block();
            }
            self.pending_key = Some(key);
            if self.stacker.is_none() {
                // the test reads the stages' results, and only a stacker reads the pixels:
                // without one they are free for the reader now, not once the block is judged
                self.spare.push(f.shed());
            }
            self.pending.push(f);
        }
    }

    /// The pixels of the frames filed since the last call, for reuse.
    pub fn take_spare(&mut self) -> Vec<Pixels> {
        std::mem::take(&mut self.spare)
    }

    /// The rows, the stacks and their co-add, once every chunk is filed.
    pub fn finish(mut self) -> (Vec<FrameRecord>, Vec<Stack>, Option<Coadd>) {
        self.close_block();
        let (stacks, coadd) = self
            .stacker
            .map_or_else(|| (Vec::new(), None), |s| s.finish(self.model));
        (self.rows, stacks, coadd)
    }

    fn close_block(&mut self) {
        let mut block = std::mem::take(&mut self.pending);
        if let Some(o) = &self.outliers {
            o.flag(&mut block);
        }
        block.into_iter().for_each(|f| self.commit(f));
        self.pending_key = None;
    }

    fn commit(&mut self, mut f: FrameRecord) {
        if let Some(s) = self.stacker.as_mut() {
            s.add(&f, self.model);
        }
        if !f.image.is_empty() {
            self.spare.push(f.shed());
        }
        self.rows.push(f);
    }
}
