//! Zero-padded 2-D FFT propagation (rustfft) from a pupil grid to the centred focal grid
//! `FocalGrid::fft_layout(q, q N)`, with the 1-D plan cached per padded size.

use super::focal::FocalGrid;
use ndarray::{Array2, Axis};
use num_complex::Complex64;
use rustfft::{Fft, FftPlanner};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Caches rustfft plans by transform length.
#[derive(Default)]
pub struct FftCache {
    plans: Mutex<HashMap<usize, Arc<dyn Fft<f64>>>>,
}

impl FftCache {
    fn plan(&self, m: usize) -> Arc<dyn Fft<f64>> {
        let mut plans = self.plans.lock().expect("FFT plan cache poisoned");
        plans
            .entry(m)
            .or_insert_with(|| FftPlanner::new().plan_fft_forward(m))
            .clone()
    }

    /// The (unnormalised) focal field of an N x N pupil field at integer sampling `q`
    /// (pixels per lambda/D), over the full `q N` field, centred: `u = (i - qN/2)/q`.
    /// Only intensities are meant to be compared with [`super::mft::Mft`]: the two differ
    /// by a linear phase from the pupil pixel-centre convention.
    pub fn focal_field(
        &self,
        pupil_field: &Array2<Complex64>,
        q: usize,
    ) -> (FocalGrid, Array2<Complex64>) {
        let n = pupil_field.nrows();
        let m = q * n;
        let plan = self.plan(m);
        let mut buf = Array2::<Complex64>::zeros((m, m));
        buf.slice_mut(ndarray::s![..n, ..n]).assign(pupil_field);
        for axis in [Axis(1), Axis(0)] {
            for mut lane in buf.lanes_mut(axis) {
                let mut v: Vec<Complex64> = lane.iter().copied().collect();
                plan.process(&mut v);
                lane.iter_mut().zip(v).for_each(|(d, s)| *d = s);
            }
        }
        let shifted =
            Array2::from_shape_fn((m, m), |(j, i)| buf[[(j + m / 2) % m, (i + m / 2) % m]]);
        (FocalGrid::fft_layout(q as f64, m), shifted)
    }
}
