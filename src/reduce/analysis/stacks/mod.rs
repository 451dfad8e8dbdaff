//! Stacking: consecutive frames that share a header key's value (a focus position), or fall
//! in the same time window, form a stack. A stack keeps the mean, spread and standard error
//! of the accepted frames' coefficients (the error allowing for consecutive frames'
//! correlation, [`crate::reduce::analysis::stacks::autocorr`]), and a shift-and-add image (each frame moved by its
//! whole-pixel shift) whose mask-jitter error gives the stack's error bar (paper Fig. 9).
//! Only the open stack holds an image, so memory does not grow with the archive; the stacks'
//! images add up to the archive's registered co-add ([`Coadd`]).

pub mod autocorr;

use crate::io::pixels::Pixel;
use crate::reduce::analysis::stacks::autocorr::LaggedMoments;
use crate::reduce::reduction::Model;
use crate::reduce::stage::FrameRecord;
use crate::reduce::stages::jitter::errors as jitter;
use crate::reduce::stages::photometry::fluxes::{copy_fluxes, metric};
use crate::reduce::stages::photometry::Reading;
use crate::reduce::stages::register::shift_of;
use crate::reduce::stages::strehl::StrehlReading;
use crate::reduce::stages::{no_columns, Invalid, Kind, Measure, Params};
use crate::with_pixels;
use ndarray::{Array2, ArrayRef2};
use serde::{Deserialize, Serialize};

pub const KIND: Kind = Kind {
    name: "stack",
    parse: crate::reduce::stages::parse::<StackParams>,
    columns: no_columns,
    columns_always: false,
    measures: &[],
    units: &[
        ("std_*", "rad RMS"),
        ("sem_*", "rad RMS"),
        ("coadded_*", "rad RMS"),
        ("jitter_*", "rad RMS"),
    ],
    required: false,
};

/// The `stack` kind's parameters: exactly one of `by` and `window_s`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StackParams {
    /// A header key whose value groups frames (e.g. FOCUSPOS) ...
    pub by: Option<String>,
    /// ... or time windows of this many seconds.
    pub window_s: Option<f64>,
}

impl StackParams {
    /// What makes a stack.
    pub fn by(&self) -> StackBy {
        match (&self.by, self.window_s) {
            (Some(k), _) => StackBy::Key(k.clone()),
            (None, w) => StackBy::Window(w.unwrap_or(f64::NAN)),
        }
    }
}

impl Params for StackParams {
    fn check(&self) -> Result<(), Invalid> {
        match (&self.by, self.window_s) {
            (Some(_), None) => Ok(()),
            (None, Some(w)) => Invalid::unless_positive("window_s", w),
            _ => Err(Invalid::new(
                "",
                "by / window_s",
                "give exactly one of `by` and `window_s`",
            )),
        }
    }
}

/// What makes a stack.
#[derive(Debug, Clone, PartialEq)]
pub enum StackBy {
    /// The value of this header key (carried as the frame's group).
    Key(String),
    /// Time windows of this many seconds from the start of the night.
    Window(f64),
}

impl StackBy {
    /// The stack a frame belongs to (frames without the key belong to none).
    pub fn key(&self, f: &FrameRecord) -> Option<f64> {
        match self {
            Self::Key(_) => f.origin.group,
            Self::Window(w) => Some((f.origin.time_s / w).floor() * w),
        }
    }
}

/// A finished stack.
#[derive(Debug, Clone, PartialEq)]
pub struct Stack {
    pub index: usize,
    /// The key's value, or the window's start (s).
    pub key: f64,
    pub frames: usize,
    pub rejected: usize,
    pub time_s: f64,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    /// Standard error of the mean: `std sqrt(tau / N)`, `tau` the readings' integrated
    /// autocorrelation time in frames.
    pub sem: Vec<f64>,
    /// Coefficients of the shift-and-add image.
    pub coadded: Vec<f64>,
    /// Mask-jitter error of the shift-and-add image.
    pub jitter: Vec<f64>,
    /// RMS of the accepted frames' Marechal error (NaN without a Strehl stage).
    pub sigma_s_rms: f64,
    /// The stages' per-frame measures (e.g. the dark-hole contrast) over the accepted frames.
    pub measures: Vec<MeasureStat>,
}

/// A per-frame measure over a stack's accepted frames that have it.
#[derive(Debug, Clone, PartialEq)]
pub struct MeasureStat {
    pub name: &'static str,
    pub mean: f64,
    /// Standard error of the mean, allowing for consecutive frames' correlation.
    pub sem: f64,
}

struct Open {
    key: f64,
    frames: usize,
    rejected: usize,
    time_sum: f64,
    coeffs: LaggedMoments,
    image: Option<Array2<f64>>,
    background: f64,
    residual: (f64, f64),
    sigma_s_sq: (f64, usize),
    measures: Vec<LaggedMoments>,
}

/// The registered co-add of every accepted frame of the stacks: each frame moved by its
/// whole-pixel shift, as in a stack's image, the background taken off.
#[derive(Debug, Clone, PartialEq)]
pub struct Coadd {
    /// The mean registered frame above the background (ADU per frame).
    pub image: Array2<f64>,
    pub frames: usize,
    /// Where the star sits in it: the geometry's offset plus the frames' mean sub-pixel
    /// residual after the whole-pixel shifts (0-based pixel, x and y).
    pub star_px: (f64, f64),
}

/// The running sum behind a [`Coadd`]: the stacks' images, their backgrounds, frames and
/// residuals.
struct Sum {
    image: Array2<f64>,
    background: f64,
    frames: usize,
    residual: (f64, f64),
}

/// Builds stacks from frames handed over in archive order.
pub struct Stacker {
    by: StackBy,
    n_modes: usize,
    /// The per-frame measures every stack carries.
    measures: Vec<&'static Measure>,
    open: Option<Open>,
    done: Vec<Stack>,
    all: Option<Sum>,
}

impl Stacker {
    pub fn new(by: StackBy, n_modes: usize, measures: Vec<&'static Measure>) -> Self {
        Self {
            by,
            n_modes,
            measures,
            open: None,
            done: Vec::new(),
            all: None,
        }
    }

    /// Adds a reduced frame (its image still attached), in archive order.
    pub fn add(&mut self, f: &FrameRecord, model: &Model) {
        let Some(key) = self.by.key(f) else { return };
        if self.open.as_ref().is_some_and(|o| o.key != key) {
            self.close(model);
        }
        let n = self.n_modes;
        let o = self.open.get_or_insert_with(|| Open {
            key,
            frames: 0,
            rejected: 0,
            time_sum: 0.0,
            coeffs: LaggedMoments::new(n),
            image: None,
            background: 0.0,
            residual: (0.0, 0.0),
            sigma_s_sq: (0.0, 0),
            measures: self
                .measures
                .iter()
                .map(|_| LaggedMoments::new(1))
                .collect(),
        });
        o.frames += 1;
        o.time_sum += f.origin.time_s;
        let coeffs = f.get::<Reading>().map(|r| &r.coeffs);
        let Some(coeffs) = coeffs.filter(|c| f.rejection.is_none() && c.len() == n) else {
            o.rejected += 1;
            return;
        };
        o.coeffs.push(coeffs);
        let s = shift_of(f);
        let (ix, iy) = (s.0.round(), s.1.round());
        let img = o.image.get_or_insert_with(|| Array2::zeros(f.image.dim()));
        let (dx, dy) = (-(ix as i64), -(iy as i64));
        with_pixels!(&f.image, frame => add_shifted(img, frame, dx, dy, f.background));
        o.background += f.background;
        if let Some(sigma_s) = f
            .get::<StrehlReading>()
            .map(|r| r.sigma_s)
            .filter(|s| s.is_finite())
        {
            o.sigma_s_sq.0 += sigma_s * sigma_s;
            o.sigma_s_sq.1 += 1;
        }
        for (m, acc) in self.measures.iter().zip(&mut o.measures) {
            if let Some(v) = (m.value)(f).filter(|v| v.is_finite()) {
                acc.push(&[v]);
            }
        }
        o.residual.0 += s.0 - ix;
        o.residual.1 += s.1 - iy;
    }

    fn close(&mut self, model: &Model) {
        let Some(o) = self.open.take() else { return };
        let used = (o.frames - o.rejected) as f64;
        if let Some(img) = o.image.as_ref().filter(|_| used > 0.0) {
            let all = self.all.get_or_insert_with(|| Sum {
                image: Array2::zeros(img.dim()),
                background: 0.0,
                frames: 0,
                residual: (0.0, 0.0),
            });
            all.image += img;
            all.background += o.background;
            all.frames += o.frames - o.rejected;
            all.residual.0 += o.residual.0;
            all.residual.1 += o.residual.1;
        }
        let n = self.n_modes;
        let nan = vec![f64::NAN; n];
        let (mean, std, sem, coadded, jit) = match &o.image {
            Some(img) if used > 0.0 => {
                let c = &o.coeffs;
                let mean: Vec<f64> = (0..n).map(|k| c.mean(k)).collect();
                let std: Vec<f64> = (0..n).map(|k| c.std(k)).collect();
                let sem = (0..n).map(|k| c.standard_error(k)).collect();
                let shift = (o.residual.0 / used, o.residual.1 / used);
                let f = copy_fluxes(
                    img,
                    &model.positions,
                    &model.geometry,
                    shift,
                    model.radius_lod,
                    o.background,
                );
                let coadded = model.rm.reconstruct(&metric(&f));
                let jit = jitter::spread(
                    img,
                    &model.sensor,
                    &model.rm,
                    &model.geometry,
                    shift,
                    o.background,
                );
                (mean, std, sem, coadded, jit)
            }
            _ => (nan.clone(), nan.clone(), nan.clone(), nan.clone(), nan),
        };
        self.done.push(Stack {
            index: self.done.len(),
            key: o.key,
            frames: o.frames,
            rejected: o.rejected,
            time_s: o.time_sum / o.frames as f64,
            mean,
            std,
            sem,
            coadded,
            jitter: jit,
            measures: self
                .measures
                .iter()
                .zip(&o.measures)
                .map(|(m, acc)| MeasureStat {
                    name: m.name,
                    mean: acc.mean(0),
                    sem: acc.standard_error(0),
                })
                .collect(),
            sigma_s_rms: if o.sigma_s_sq.1 > 0 {
                (o.sigma_s_sq.0 / o.sigma_s_sq.1 as f64).sqrt()
            } else {
                f64::NAN
            },
        });
    }

    /// Closes the open stack and returns them all in order, with the co-add of their
    /// accepted frames (none without one).
    pub fn finish(mut self, model: &Model) -> (Vec<Stack>, Option<Coadd>) {
        self.close(model);
        let coadd = self.all.map(|s| {
            let n = s.frames as f64;
            let (x, y) = model.geometry.offset_px;
            Coadd {
                image: s.image.mapv(|v| (v - s.background) / n),
                frames: s.frames,
                star_px: (x + s.residual.0 / n, y + s.residual.1 / n),
            }
        });
        (self.done, coadd)
    }
}

/// Adds `img` moved by whole pixels (`dx` columns, `dy` rows) to `acc`; where the moved
/// image does not reach, `fill` is added instead.
pub fn add_shifted<P: Pixel>(
    acc: &mut Array2<f64>,
    img: &ArrayRef2<P>,
    dx: i64,
    dy: i64,
    fill: f64,
) {
    let (ny, nx) = img.dim();
    let x0 = dx.clamp(0, nx as i64) as usize;
    let x1 = (nx as i64 + dx.min(0)).clamp(x0 as i64, nx as i64) as usize;
    let src0 = (x0 as i64 - dx).max(0) as usize;
    for y in 0..ny {
        let sy = y as i64 - dy;
        let mut dst = acc.row_mut(y);
        let dst = dst
            .as_slice_mut()
            .expect("rows of a standard array are contiguous");
        if sy < 0 || sy >= ny as i64 {
            dst.iter_mut().for_each(|v| *v += fill);
            continue;
        }
        let src = img.row(sy as usize);
        let src = &src
            .as_slice()
            .expect("rows of a standard array are contiguous")[src0..src0 + (x1 - x0)];
        let (left, rest) = dst.split_at_mut(x0);
        let (mid, right) = rest.split_at_mut(x1 - x0);
        left.iter_mut().for_each(|v| *v += fill);
        mid.iter_mut().zip(src).for_each(|(d, s)| *d += s.adu());
        right.iter_mut().for_each(|v| *v += fill);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn whole_pixel_shifts_move_the_image_and_fill_the_edge() {
        let mut img = Array2::zeros((5, 5));
        img[[2, 2]] = 1.0;
        let mut m = Array2::from_elem((5, 5), 10.0);
        add_shifted(&mut m, &img, 1, -2, 7.0);
        assert_eq!(m[[0, 3]], 11.0);
        assert_eq!(m[[2, 2]], 10.0);
        assert_eq!(m[[4, 0]], 17.0);
        assert_eq!(m[[0, 0]], 17.0, "column 0 is not reached by a shift of +1");
    }
}
