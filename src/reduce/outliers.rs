//! Flux outliers: a frame whose total flux is far from its neighbours' is flagged (a byte
//! slip in a cube, a cosmic-ray shower, a cloud edge, a shutter glitch), since every
//! normalised quantity of the frame inherits the error. The neighbours are the frames of the
//! same block of a file (`frames` consecutive planes; a file's short last block joins the one
//! before it), so a frame's verdict depends on the file alone: not on chunking, thread count
//! or where `--shard` cuts the archive (the cuts fall between blocks). Scintillation makes
//! the flux log-normal, so the test is on `ln F`: a frame is an outlier when it lies more
//! than `sigma` robust standard deviations (1.4826 x the median absolute deviation) from the
//! block's median, and more than `fraction` away in flux (a floor: on a bench the scatter is
//! photon noise alone and a 5-sigma excursion may be a percent).

use crate::reduce::stage::FrameRecord;
use crate::reduce::stages::detrend::Flux;

/// Frames a block needs before its fluxes are judged.
pub const MIN_FRAMES: usize = 20;

/// The test's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FluxOutliers {
    /// Robust standard deviations of `ln F` beyond which a frame is flagged.
    pub sigma: f64,
    /// Least relative flux deviation flagged.
    pub fraction: f64,
    /// Frames per block.
    pub frames: usize,
}

impl FluxOutliers {
    /// The block of plane `k` of a file of `planes` planes (unknown for a stream: its blocks
    /// run on, the last one as long as the stream leaves it).
    pub fn block_of(&self, k: usize, planes: Option<usize>) -> usize {
        let b = k / self.frames;
        match planes {
            Some(n) if n >= self.frames => b.min(n / self.frames - 1),
            Some(_) => 0,
            None => b,
        }
    }

    /// Flags the outliers among `block`, the frames of one block (the frames a stage stopped
    /// or that have no flux are not counted).
    pub fn flag(&self, block: &mut [FrameRecord]) {
        let judged: Vec<(usize, f64)> = block
            .iter()
            .enumerate()
            .filter(|(_, f)| !f.stopped)
            .filter_map(|(i, f)| f.get::<Flux>().map(|x| (i, x.0)))
            .filter(|(_, v)| *v > 0.0 && v.is_finite())
            .map(|(i, v)| (i, v.ln()))
            .collect();
        if judged.len() < MIN_FRAMES {
            return;
        }
        let logs: Vec<f64> = judged.iter().map(|x| x.1).collect();
        let centre = median(logs.clone());
        let mad = median(logs.iter().map(|v| (v - centre).abs()).collect());
        // 1.4826 x MAD is the standard deviation of a normal distribution
        let limit = (self.sigma * 1.4826 * mad).max((1.0 + self.fraction).ln());
        for &(i, v) in &judged {
            if (v - centre).abs() > limit {
                block[i].flag(format!(
                    "flux {:.4} x its block's median ({} frames, limit x{:.3} either way)",
                    (v - centre).exp(),
                    judged.len(),
                    limit.exp()
                ));
            }
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_unstable_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reduce::stage::Origin;
    use ndarray::Array2;

    fn frame(k: usize, flux: f64) -> FrameRecord {
        let mut f = FrameRecord::new(
            Origin {
                file: "a.fits".into(),
                frame: k,
                time_s: k as f64 * 0.02,
                group: None,
            },
            Array2::<f64>::zeros((1, 1)),
        );
        f.put(Flux(flux));
        f
    }

    const TEST: FluxOutliers = FluxOutliers {
        sigma: 5.0,
        fraction: 0.05,
        frames: 64,
    };

    #[test]
    fn a_slipped_frame_is_flagged_and_scintillation_is_not() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        // log-normal scintillation of 10 % RMS: its largest excursion in 64 frames is ~2.5
        // sigma, inside 5 sigma; a frame at x6.6 (a byte inserted in the cube) is not
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let scint = Normal::new(0.0, 0.1).unwrap();
        let mut block: Vec<FrameRecord> = (0..64)
            .map(|k| frame(k, 1e6 * f64::exp(scint.sample(&mut rng))))
            .collect();
        block[17].put(Flux(6.6e6));
        TEST.flag(&mut block);
        let flagged: Vec<usize> = (0..64).filter(|&k| block[k].rejection.is_some()).collect();
        assert_eq!(flagged, vec![17]);
        assert!(block[17].rejection.as_deref().unwrap().contains("flux"));
    }

    #[test]
    fn a_steady_bench_flags_only_beyond_the_floor() {
        // photon noise of 0.1 %: 5 robust sigma is 0.5 %, so the 5 % floor decides
        let mut block: Vec<FrameRecord> = (0..32)
            .map(|k| frame(k, 1e6 * (1.0 + 1e-3 * ((k * 7919) % 13) as f64 / 13.0)))
            .collect();
        block[3].put(Flux(1.03e6));
        block[9].put(Flux(0.8e6));
        TEST.flag(&mut block);
        let flagged: Vec<usize> = (0..32).filter(|&k| block[k].rejection.is_some()).collect();
        assert_eq!(flagged, vec![9]);
    }

    #[test]
    fn too_few_frames_are_not_judged_and_blocks_follow_the_file() {
        let mut block: Vec<FrameRecord> = (0..MIN_FRAMES - 1).map(|k| frame(k, 1e6)).collect();
        block[0].put(Flux(1e7));
        TEST.flag(&mut block);
        assert!(block.iter().all(|f| f.rejection.is_none()));
        // 150 planes in blocks of 64: 0..64, then 64..150 (the short tail joins its block)
        assert_eq!(TEST.block_of(63, Some(150)), 0);
        assert_eq!(TEST.block_of(64, Some(150)), 1);
        assert_eq!(TEST.block_of(149, Some(150)), 1);
        assert_eq!(TEST.block_of(40, Some(50)), 0);
        assert_eq!(TEST.block_of(200, None), 3);
    }
}
