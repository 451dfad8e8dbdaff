//! The stage framework: a frame under reduction ([`FrameRecord`]) is handed through an ordered
//! list of [`Stage`]s. A stage only computes (no I/O); it fills in its part of the record, or
//! rejects the frame with a reason, after which later stages leave it alone. A frame that is
//! merely suspect (a saturated aperture, a metric outside [-1, 1]) is flagged instead: it
//! keeps its values and is marked rejected in the products, never silently dropped.

use crate::io::pixels::{Pixels, Summary};
use ndarray::Array2;
use std::any::Any;

/// Where a frame came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Origin {
    /// The file holding it (name relative to the input it was found under).
    pub file: String,
    /// Its plane in a cube, or its message index in an MCAP stream.
    pub frame: usize,
    /// Seconds since the start of the night's first file.
    pub time_s: f64,
    /// The value of the stacking header key (e.g. FOCUSPOS), when the file has it.
    pub group: Option<f64>,
}

/// One frame under reduction: its pixels and their zero level, which every stage reads, and
/// what the stages measured on it, each stage's result a value of the stage's own type (see
/// [`FrameRecord::put`]). A stage that did not reach the frame left no value.
pub struct FrameRecord {
    pub origin: Origin,
    /// Pixel values (ADU) as read; a dark or a bad-pixel repair is applied in place by the
    /// first stage (which makes them `f64`), the offset is not (see `background`).
    pub image: Pixels,
    /// What the reader found while decoding the pixels (their sum and range), when it could.
    pub summary: Option<Summary>,
    /// Per-pixel level still to subtract (the electronic offset when no dark frame is given).
    pub background: f64,
    /// Why the frame is not used for stacks and statistics.
    pub rejection: Option<String>,
    /// Whether a stage stopped processing this frame (as opposed to flagging it).
    pub stopped: bool,
    /// The stages' results, kept with the row.
    kept: Vec<Box<dyn Any + Send + Sync>>,
    /// Working values later stages of the same frame read, dropped with the image.
    scratch: Vec<Box<dyn Any + Send + Sync>>,
}

impl FrameRecord {
    pub fn new(origin: Origin, image: impl Into<Pixels>) -> Self {
        Self {
            origin,
            image: image.into(),
            summary: None,
            background: 0.0,
            rejection: None,
            stopped: false,
            kept: Vec::new(),
            scratch: Vec::new(),
        }
    }

    /// Adds a reason to reject the frame (reasons accumulate, separated by "; ").
    pub fn flag(&mut self, reason: impl Into<String>) {
        let reason = reason.into();
        self.rejection = Some(match self.rejection.take() {
            Some(r) => format!("{r}; {reason}"),
            None => reason,
        });
    }

    /// Whether the frame went through the stages unflagged and unstopped.
    pub fn usable(&self) -> bool {
        self.rejection.is_none() && !self.stopped
    }

    /// Records a stage's result, kept with the frame's row (replacing one of the same type).
    pub fn put<T: Any + Send + Sync>(&mut self, value: T) {
        Self::store(&mut self.kept, value);
    }

    /// Records a working value for later stages of this frame, dropped by [`Self::shed`].
    pub fn put_scratch<T: Any + Send + Sync>(&mut self, value: T) {
        Self::store(&mut self.scratch, value);
    }

    fn store<T: Any + Send + Sync>(into: &mut Vec<Box<dyn Any + Send + Sync>>, value: T) {
        into.retain(|v| !v.is::<T>());
        into.push(Box::new(value));
    }

    /// The result of type `T`, if a stage recorded one.
    pub fn get<T: Any>(&self) -> Option<&T> {
        self.kept
            .iter()
            .chain(&self.scratch)
            .find_map(|v| v.downcast_ref::<T>())
    }

    /// Takes the image (for its buffer to be reused) and drops the working values once the
    /// frame is filed: the row keeps its origin, its rejection and the stages' kept results.
    pub fn shed(&mut self) -> Pixels {
        self.scratch = Vec::new();
        self.summary = None;
        std::mem::replace(&mut self.image, Pixels::F64(Array2::zeros((0, 0))))
    }
}

/// Why a stage could not process a frame; later stages skip it.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejection(pub String);

/// One reduction step on one frame. `run` does no I/O, so stages run on frames in parallel
/// and the result does not depend on the thread count.
pub trait Stage: Send + Sync + AsAny {
    /// The label given in the pipeline file.
    fn label(&self) -> &str;
    fn run(&self, frame: &mut FrameRecord) -> Result<(), Rejection>;
}

/// A value as [`Any`], so a stage's concrete type can be recovered from `dyn Stage` (an
/// analysis finding the stage whose reference it models).
pub trait AsAny {
    fn as_any(&self) -> &dyn Any;
    fn as_any_mut(&mut self) -> &mut dyn Any;
}

impl<T: Any> AsAny for T {
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn as_any_mut(&mut self) -> &mut dyn Any {
        self
    }
}

/// Runs `stages` in order on `frame`; a rejection is recorded and stops the rest.
pub fn run_all(stages: &[Box<dyn Stage>], frame: &mut FrameRecord) {
    for s in stages {
        if let Err(Rejection(reason)) = s.run(frame) {
            frame.flag(format!("{}: {reason}", s.label()));
            frame.stopped = true;
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Fails;
    impl Stage for Fails {
        fn label(&self) -> &str {
            "check"
        }
        fn run(&self, _: &mut FrameRecord) -> Result<(), Rejection> {
            Err(Rejection("empty frame".into()))
        }
    }
    struct Marks;
    struct Marked(usize);
    impl Stage for Marks {
        fn label(&self) -> &str {
            "mark"
        }
        fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
            f.put(Marked(f.get::<Marked>().map_or(1, |m| m.0 + 1)));
            Ok(())
        }
    }

    #[test]
    fn a_rejection_is_recorded_with_its_stage_and_stops_later_stages() {
        let origin = Origin {
            file: "a.fits".into(),
            frame: 3,
            time_s: 0.06,
            group: None,
        };
        let mut f = FrameRecord::new(origin.clone(), Array2::<f64>::zeros((2, 2)));
        let stages: Vec<Box<dyn Stage>> = vec![Box::new(Marks), Box::new(Fails), Box::new(Marks)];
        run_all(&stages, &mut f);
        assert_eq!(
            f.get::<Marked>().map(|m| m.0),
            Some(1),
            "the third stage did not run"
        );
        assert_eq!(f.rejection.as_deref(), Some("check: empty frame"));
        assert!(f.stopped);
        let mut g = FrameRecord::new(origin, Array2::<f64>::zeros((2, 2)));
        g.flag("saturated aperture 4+");
        g.flag("|I_5| = 1.2 > 1");
        assert_eq!(
            g.rejection.as_deref(),
            Some("saturated aperture 4+; |I_5| = 1.2 > 1")
        );
    }
}
