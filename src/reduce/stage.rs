//! The stage framework: a frame under reduction ([`FrameRecord`]) is handed through an ordered
//! list of [`Stage`]s. A stage only computes (no I/O); it fills in its part of the record, or
//! rejects the frame with a reason, after which later stages leave it alone. A frame that is
//! merely suspect (a saturated aperture, a metric outside [-1, 1]) is flagged instead: it
//! keeps its values and is marked rejected in the products, never silently dropped.

use ndarray::Array2;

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

/// One frame and everything the stages have measured on it. Values a stage did not reach
/// are NaN (or empty).
#[derive(Debug, Clone)]
pub struct FrameRecord {
    pub origin: Origin,
    /// Pixel values (ADU), detrended in place by the first stage.
    pub image: Array2<f64>,
    /// Per-pixel level still to subtract (the electronic offset when no dark frame is given).
    pub background: f64,
    /// Pixels at or above the camera's saturation level, `(row, column)`.
    pub saturated: Vec<(usize, usize)>,
    pub shift_px: (f64, f64),
    /// Total flux above the background (ADU).
    pub flux: f64,
    /// The photometric discs as placed on this frame (kept for the jitter analysis).
    pub discs: Vec<super::photometry::Disc>,
    /// `(I_k+, I_k-)` per mode.
    pub fluxes: Vec<(f64, f64)>,
    pub metric: Vec<f64>,
    pub coeffs: Vec<f64>,
    /// `I_k+-` per wavelength bin, `[bin][mode]` (empty unless spectral binning ran).
    pub spectral: Vec<Vec<(f64, f64)>>,
    /// Per-mode aperture-mask jitter error (empty unless that stage ran).
    pub jitter: Vec<f64>,
    pub strehl: f64,
    pub sigma_s: f64,
    /// Why the frame is not used for stacks and statistics.
    pub rejection: Option<String>,
    /// Whether a stage stopped processing this frame (as opposed to flagging it).
    pub stopped: bool,
}

impl FrameRecord {
    pub fn new(origin: Origin, image: Array2<f64>) -> Self {
        Self {
            origin,
            image,
            background: 0.0,
            saturated: Vec::new(),
            shift_px: (f64::NAN, f64::NAN),
            flux: f64::NAN,
            discs: Vec::new(),
            fluxes: Vec::new(),
            metric: Vec::new(),
            coeffs: Vec::new(),
            spectral: Vec::new(),
            jitter: Vec::new(),
            strehl: f64::NAN,
            sigma_s: f64::NAN,
            rejection: None,
            stopped: false,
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
}

/// Why a stage could not process a frame; later stages skip it.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejection(pub String);

/// One reduction step on one frame. `run` does no I/O, so stages run on frames in parallel
/// and the result does not depend on the thread count.
pub trait Stage: Send + Sync {
    /// The label given in the pipeline file.
    fn label(&self) -> &str;
    fn run(&self, frame: &mut FrameRecord) -> Result<(), Rejection>;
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
    impl Stage for Marks {
        fn label(&self) -> &str {
            "mark"
        }
        fn run(&self, f: &mut FrameRecord) -> Result<(), Rejection> {
            f.flux = 1.0;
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
        let mut f = FrameRecord::new(origin.clone(), Array2::zeros((2, 2)));
        let stages: Vec<Box<dyn Stage>> = vec![Box::new(Marks), Box::new(Fails), Box::new(Marks)];
        f.flux = f64::NAN;
        run_all(&stages, &mut f);
        assert_eq!(f.flux, 1.0);
        assert_eq!(f.rejection.as_deref(), Some("check: empty frame"));
        assert!(f.stopped);
        let mut g = FrameRecord::new(origin, Array2::zeros((2, 2)));
        g.flag("saturated aperture 4+");
        g.flag("|I_5| = 1.2 > 1");
        assert_eq!(
            g.rejection.as_deref(),
            Some("saturated aperture 4+; |I_5| = 1.2 > 1")
        );
    }
}
