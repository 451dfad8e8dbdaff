//! Detrending a raw frame: refuse what is not an image of the sky (non-finite pixels, an
//! all-zero readout), subtract a dark (bias included) or the electronic offset, and repair
//! masked bad pixels from their good neighbours.

use crate::io::pixels::{Pixel, Summary};
use crate::reduce::stages::detrend::trimmed;
use ndarray::{Array2, ArrayRef2};

/// One pass over a raw frame: what the detrending needs to know.
#[derive(Debug, Clone, PartialEq)]
pub struct Survey {
    pub non_finite: usize,
    pub all_zero: bool,
    /// Pixels at or above the saturation level, `(row, column)`.
    pub saturated: Vec<(usize, usize)>,
    /// Sum of the finite pixels.
    pub sum: f64,
}

pub fn survey<P: Pixel>(image: &ArrayRef2<P>, saturation: f64) -> Survey {
    let owned;
    let data: &[P] = match image.as_slice() {
        Some(d) => d,
        None => {
            owned = image.iter().copied().collect::<Vec<P>>();
            &owned
        }
    };
    // eight independent lanes, so the pass vectorises; the rare cases (non-finite or
    // saturated pixels, a zero frame) are looked at again only when the lanes say so
    const LANES: usize = 8;
    let (mut sum, mut max, mut abs) = ([0.0; LANES], [f64::MIN; LANES], [0.0; LANES]);
    let chunks = data.chunks_exact(LANES);
    let tail = chunks.remainder();
    for c in chunks {
        for i in 0..LANES {
            let v = c[i].adu();
            sum[i] += v;
            max[i] = max[i].max(v);
            abs[i] += v.abs();
        }
    }
    for (i, &v) in tail.iter().enumerate() {
        let v = v.adu();
        sum[i] += v;
        max[i] = max[i].max(v);
        abs[i] += v.abs();
    }
    let total: f64 = sum.iter().sum();
    let peak = max.iter().copied().fold(f64::MIN, f64::max);
    let nx = image.ncols().max(1);
    let mut s = Survey {
        non_finite: 0,
        all_zero: abs.iter().sum::<f64>() == 0.0,
        saturated: Vec::new(),
        sum: total,
    };
    if !total.is_finite() || !peak.is_finite() {
        s.non_finite = data.iter().filter(|v| !v.adu().is_finite()).count();
        s.sum = data.iter().map(|v| v.adu()).filter(|v| v.is_finite()).sum();
        s.all_zero = false;
    }
    if peak >= saturation || s.non_finite > 0 {
        s.saturated = data
            .iter()
            .map(|v| v.adu())
            .enumerate()
            .filter(|&(_, v)| v.is_finite() && v >= saturation)
            .map(|(i, _)| (i / nx, i % nx))
            .collect();
    }
    s
}

/// [`survey`] of a frame of whole numbers whose sum and range the reader found as it
/// decoded them: the same survey (the sum of whole numbers is exact in any order), with only
/// the rare saturated frame looked at again.
pub fn survey_summarised<P: Pixel>(
    image: &ArrayRef2<P>,
    summary: Summary,
    saturation: f64,
) -> Survey {
    let mut s = Survey {
        non_finite: 0,
        all_zero: summary.min == 0.0 && summary.max == 0.0,
        saturated: Vec::new(),
        sum: summary.sum,
    };
    if summary.max >= saturation {
        s.saturated = survey(image, saturation).saturated;
    }
    s
}

impl Survey {
    /// Why the frame cannot be reduced at all, or `None` if it can.
    pub fn unusable(&self) -> Option<String> {
        if self.non_finite > 0 {
            Some(format!("{} non-finite pixels", self.non_finite))
        } else if self.all_zero {
            Some("empty frame (every pixel is zero)".into())
        } else {
            None
        }
    }
}

/// Why a frame cannot be reduced at all, or `None` if it can.
pub fn unusable<P: Pixel>(image: &ArrayRef2<P>) -> Option<String> {
    survey(image, f64::INFINITY).unusable()
}

/// Fraction of the border's pixels dropped at each end before averaging: hot pixels and
/// cosmic rays above, dead pixels below.
const BORDER_TRIM: f64 = 0.1;

/// The electronic offset from the pixels within `width` of the frame's edges (the corners of
/// a 64 lambda/D frame, where the PSF's light has fallen to almost nothing): their mean with
/// the top and bottom tenth dropped. Not the median: a frame of whole ADUs has a whole-ADU
/// median, which flips between neighbouring values from frame to frame, and one ADU over a
/// 256 x 256 frame is a third of a bright star's flux.
pub fn border_level<P: Pixel>(image: &ArrayRef2<P>, width: usize) -> f64 {
    let (ny, nx) = image.dim();
    let w = width.min(ny / 2).min(nx / 2);
    let image = image.as_standard_layout();
    let data = image
        .as_slice()
        .expect("a standard-layout array is contiguous");
    let len = 2 * w * (nx + ny) - 4 * w * w;
    if len == 0 {
        return 0.0;
    }
    BORDER.with_borrow_mut(|words| {
        // the border gathered in one run into this thread's buffer: whole rows at the top and
        // bottom, both ends of the others (a multiset: its order does not matter below)
        words.resize((len * std::mem::size_of::<P>()).div_ceil(8), 0);
        let border = &mut bytemuck::cast_slice_mut::<u64, P>(words)[..len];
        let mut at = 0;
        let mut put = |run: &[P]| {
            border[at..at + run.len()].copy_from_slice(run);
            at += run.len();
        };
        for (y, row) in data.chunks_exact(nx).enumerate().take(ny) {
            if y < w || y + w >= ny {
                put(row);
            } else {
                put(&row[..w]);
                put(&row[nx - w..]);
            }
        }
        let cut = (BORDER_TRIM * len as f64) as usize;
        let n = len - 2 * cut;
        let sum = trimmed::sorted_sum_of_whole(border, cut, n).unwrap_or_else(|| {
            let mut v: Vec<f64> = border.iter().map(|p| p.adu()).collect();
            v.sort_unstable_by(f64::total_cmp);
            v[cut..cut + n].iter().sum::<f64>()
        });
        sum / n as f64
    })
}

thread_local! {
    /// Each thread's buffer for a frame's border pixels (in words, so that any pixel type's
    /// alignment holds).
    static BORDER: std::cell::RefCell<Vec<u64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The offset under a border `level` that also holds the star's diffracted light, `h` of the
/// frame's flux per pixel: `level = offset + h (sum - offset n)` for a frame of `n` pixels
/// summing to `sum`. The border level itself when `h` is zero (or implausibly large).
pub fn offset_below_halo(level: f64, sum: f64, n: usize, h: f64) -> f64 {
    let d = 1.0 - h * n as f64;
    if h > 0.0 && d > 0.1 {
        (level - h * sum) / d
    } else {
        level
    }
}

/// Replaces every pixel flagged in `bad` by the median of its good 8-neighbours (left as is
/// when all of them are bad).
pub fn repair(image: &mut Array2<f64>, bad: &[(usize, usize)], mask: &Array2<bool>) {
    let (ny, nx) = image.dim();
    for &(y, x) in bad {
        let mut good: Vec<f64> = Vec::with_capacity(8);
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                let (yy, xx) = (y as i64 + dy, x as i64 + dx);
                if (dy, dx) == (0, 0) || yy < 0 || xx < 0 || yy >= ny as i64 || xx >= nx as i64 {
                    continue;
                }
                let (yy, xx) = (yy as usize, xx as usize);
                if !mask[[yy, xx]] {
                    good.push(image[[yy, xx]]);
                }
            }
        }
        if !good.is_empty() {
            good.sort_by(f64::total_cmp);
            let n = good.len();
            image[[y, x]] = if n % 2 == 1 {
                good[n / 2]
            } else {
                0.5 * (good[n / 2 - 1] + good[n / 2])
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_survey_counts_sums_and_finds_saturated_pixels() {
        let mut img = Array2::from_shape_fn((5, 7), |(y, x)| (y * 7 + x) as f64);
        img[[3, 2]] = 4095.0;
        img[[4, 6]] = 5000.0;
        let s = survey(&img, 4095.0);
        assert_eq!(s.saturated, vec![(3, 2), (4, 6)]);
        let expected: f64 = img.iter().sum();
        assert_eq!(s.sum, expected);
        assert_eq!((s.non_finite, s.all_zero), (0, false));
        img[[0, 1]] = f64::NAN;
        let s = survey(&img, 4095.0);
        assert_eq!(s.non_finite, 1);
        assert_eq!(s.sum, expected - 1.0);
        assert_eq!(s.saturated.len(), 2);
    }

    #[test]
    fn the_counted_border_sum_is_the_sorted_sum_to_the_bit() {
        // whole-ADU noise about a bias with hot pixels: counted; a fraction: sorted
        let mut img = Array2::from_shape_fn((64, 64), |(y, x)| {
            (100 + (x * 7919 + y * 104_729) % 23) as f64
        });
        img[[0, 3]] = 60_000.0;
        img[[63, 1]] = 0.0;
        let mut strip = Vec::new();
        for (y, row) in img.rows().into_iter().enumerate() {
            if !(8..56).contains(&y) {
                strip.extend(row.iter().copied());
            } else {
                strip.extend(row.iter().take(8).copied());
                strip.extend(row.iter().skip(56).copied());
            }
        }
        strip.sort_unstable_by(f64::total_cmp);
        let cut = (BORDER_TRIM * strip.len() as f64) as usize;
        let kept = &strip[cut..strip.len() - cut];
        let by_sort = kept.iter().sum::<f64>() / kept.len() as f64;
        assert_eq!(border_level(&img, 8).to_bits(), by_sort.to_bits());
        assert!(
            trimmed::sorted_sum_of_whole(&strip, cut, kept.len()).is_some(),
            "counted"
        );
        assert_eq!(
            border_level(&img.mapv(|v| v as f32), 8).to_bits(),
            by_sort.to_bits(),
            "f32 frames too"
        );
        assert_eq!(
            border_level(&img.mapv(|v| crate::io::pixels::U16Be::stored(v as u16)), 8).to_bits(),
            by_sort.to_bits(),
            "16-bit frames as stored too"
        );
        img[[1, 1]] += 0.5;
        assert!(trimmed::sorted_sum_of_whole(img.as_slice().unwrap(), 0, 1).is_none());
    }

    #[test]
    fn nan_and_empty_frames_are_named_and_good_ones_pass() {
        let mut img = Array2::from_elem((8, 8), 64.0);
        assert_eq!(unusable(&img), None);
        img[[2, 3]] = f64::NAN;
        img[[4, 4]] = f64::INFINITY;
        assert_eq!(unusable(&img).unwrap(), "2 non-finite pixels");
        assert!(unusable(&Array2::<f64>::zeros((4, 4)))
            .unwrap()
            .contains("every pixel is zero"));
    }

    #[test]
    fn the_border_level_ignores_a_bright_centre_and_bad_pixels_are_repaired() {
        let mut img = Array2::from_elem((32, 32), 64.0);
        img.slice_mut(ndarray::s![4..28, 4..28]).fill(5000.0);
        assert_eq!(border_level(&img, 4), 64.0);
        // whole-ADU readout noise about 64.4: the level keeps its fraction (a median would
        // say 64), and a few hot pixels in the border do not move it
        let mut noisy = img.clone();
        for (i, v) in noisy.iter_mut().enumerate() {
            if *v == 64.0 {
                *v = [63.0, 64.0, 64.0, 65.0, 66.0][i % 5];
            }
        }
        noisy[[0, 0]] = 4095.0;
        noisy[[31, 5]] = 4095.0;
        let level = border_level(&noisy, 4);
        assert!((level - 64.4).abs() < 0.05, "{level}");
        // a star of 10,000 ADU over 1,024 pixels putting 1e-5 of its flux on each border pixel
        // lifts an offset of 64 to 64.1 there; the offset under that halo is 64 again
        let (n, flux, h) = (1024, 10_000.0, 1e-5);
        let sum = flux + 64.0 * n as f64;
        let offset = offset_below_halo(64.0 + h * flux, sum, n, h);
        assert!((offset - 64.0).abs() < 1e-9, "{offset}");
        assert_eq!(offset_below_halo(64.1, sum, n, 0.0), 64.1);
        let mut mask = Array2::from_elem((32, 32), false);
        img[[10, 10]] = 4095.0;
        img[[11, 10]] = 0.0;
        mask[[10, 10]] = true;
        mask[[11, 10]] = true;
        img[[9, 9]] = 4000.0;
        repair(&mut img, &[(10, 10), (11, 10)], &mask);
        // the six good neighbours of (10, 10): 4000 once, 5000 five times
        assert_eq!(img[[10, 10]], 5000.0);
        assert_eq!(img[[11, 10]], 5000.0);
    }
}
