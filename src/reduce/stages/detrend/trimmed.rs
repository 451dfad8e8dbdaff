//! Exact trimmed sums of whole-number samples (a raw integer readout): the sum, in ascending
//! order, of the values between two ranks, found without sorting. The values become 16-bit
//! offsets above the least; the two bounding order statistics are found by bisection on
//! counts (each count one vectorised pass), and the kept values are then the ones strictly
//! between them plus the right number of each bound. Such whole numbers add exactly in any
//! order, so the result is the sorted sum to the bit.

use crate::io::pixels::Pixel;
use crate::vectorise::vectorised;
use std::cell::RefCell;

/// Widest range of whole-number values [`sorted_sum_of_whole`] handles (offsets are `u16`).
const COUNTED_RANGE: f64 = 65_536.0;

/// Offsets counted per block: a block's count or sum fits the block's accumulator.
const BLOCK: usize = 1 << 12;

thread_local! {
    /// Each thread's offsets of the values it is summing.
    static OFFSETS: RefCell<Vec<u16>> = const { RefCell::new(Vec::new()) };
}

/// The sum, in ascending order, of the `n` values after the `skip` smallest of `values`,
/// when every value is a whole number within [`COUNTED_RANGE`] of the smallest and no sum of
/// them reaches 2^53 (else `None`, for the caller to sort); `skip + n` at most the count.
pub fn sorted_sum_of_whole<P: Pixel>(values: &[P], skip: usize, n: usize) -> Option<f64> {
    // one pass: the range, and whether every value is whole (a whole value too large for the
    // test, reported as not whole, fails the exactness test below anyway)
    let r = P::survey_whole(values);
    let (lo, hi) = (r.lo, r.hi);
    // every partial sum, in any order, a whole number below 2^53: exact
    let exact = lo.abs().max(hi.abs()) * (values.len() as f64) < 9_007_199_254_740_992.0;
    if !(r.whole && hi - lo < COUNTED_RANGE && exact) || n == 0 || skip + n > values.len() {
        return None;
    }
    OFFSETS.with_borrow_mut(|offsets| {
        offsets.clear();
        // below COUNTED_RANGE above `lo`: fits a u16
        offsets.extend(values.iter().map(|p| p.whole_above(lo) as u16));
        let above = trimmed_offset_sum(offsets, (hi - lo) as u16, skip, n);
        // n lo and the offsets' sum are whole numbers, as is their sum, all below 2^53
        Some(n as f64 * lo + above as f64)
    })
}

/// The sum of the sorted `offsets[skip..skip + n]` (`n` > 0), none above `top`.
fn trimmed_offset_sum(offsets: &[u16], top: u16, skip: usize, n: usize) -> u64 {
    let first = rank(offsets, top, skip);
    let last = rank(offsets, top, skip + n - 1);
    if first == last {
        return n as u64 * u64::from(first);
    }
    // the kept values equal to `first` run from rank `skip` to the last of them, those equal
    // to `last` from the first of them to rank `skip + n - 1`; all between are kept
    let up_to_first = at_most(offsets, first);
    let below_last = at_most(offsets, last - 1);
    (up_to_first - skip) as u64 * u64::from(first)
        + sum_between(offsets, first, last)
        + (skip + n - below_last) as u64 * u64::from(last)
}

/// The offset of rank `k` (zero-based) in ascending order: the least `t` with more than `k`
/// offsets at most `t` (no offset is above `top`).
fn rank(offsets: &[u16], top: u16, k: usize) -> u16 {
    let (mut lo, mut hi) = (0u16, top);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if at_most(offsets, mid) > k {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    lo
}

/// How many offsets are at most `t`.
fn at_most(offsets: &[u16], t: u16) -> usize {
    vectorised(
        #[inline(always)]
        || {
            offsets
                .chunks(BLOCK)
                .map(|b| usize::from(b.iter().fold(0u16, |c, &v| c + u16::from(v <= t))))
                .sum()
        },
    )
}

/// The sum of the offsets strictly between `a` and `b`.
fn sum_between(offsets: &[u16], a: u16, b: u16) -> u64 {
    vectorised(
        #[inline(always)]
        || {
            offsets
                .chunks(BLOCK)
                .map(|blk| {
                    let s = blk.iter().fold(0u32, |s, &v| {
                        s + if v > a && v < b { u32::from(v) } else { 0 }
                    });
                    u64::from(s)
                })
                .sum()
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sorted sum, by sorting.
    fn by_sort(values: &[f64], skip: usize, n: usize) -> f64 {
        let mut v = values.to_vec();
        v.sort_unstable_by(f64::total_cmp);
        v[skip..skip + n].iter().sum()
    }

    #[test]
    fn the_trimmed_sum_is_the_sorted_sum_at_every_rank() {
        // runs of equal values, a wide outlier, negatives: every window of ranks
        let mut values: Vec<f64> = (0..997).map(|i| ((i * 7919) % 31) as f64 - 5.0).collect();
        values.extend([60_000.0, -3000.0, 12.0, 12.0]);
        for skip in [0, 1, 99, 100, 500, 999] {
            for n in [1, 2, 50, values.len() - skip - 1, values.len() - skip] {
                if skip + n > values.len() || n == 0 {
                    continue;
                }
                let got = sorted_sum_of_whole(&values, skip, n).expect("whole, narrow");
                assert_eq!(
                    got.to_bits(),
                    by_sort(&values, skip, n).to_bits(),
                    "{skip} {n}"
                );
            }
        }
    }

    #[test]
    fn one_value_and_constant_samples_are_summed() {
        assert_eq!(sorted_sum_of_whole(&[7.0f64], 0, 1), Some(7.0));
        assert_eq!(sorted_sum_of_whole(&[3.0f32; 10], 2, 6), Some(18.0));
    }

    #[test]
    fn fractions_wide_ranges_and_bad_ranks_are_left_to_the_caller() {
        assert!(sorted_sum_of_whole(&[1.0, 2.5, 3.0], 0, 2).is_none());
        assert!(sorted_sum_of_whole(&[0.0, 70_000.0], 0, 1).is_none());
        assert!(sorted_sum_of_whole(&[1.0, 2.0], 1, 2).is_none());
        assert!(sorted_sum_of_whole(&[1.0, 2.0], 0, 0).is_none());
        assert!(sorted_sum_of_whole(&[f64::NAN, 2.0], 0, 1).is_none());
    }

    #[test]
    fn counts_and_sums_cross_block_edges() {
        // more values than a block's u16 count holds at once
        let values: Vec<u16> = (0..3 * BLOCK + 17).map(|i| (i % 5) as u16).collect();
        let threes = values.iter().filter(|&&v| v <= 3).count();
        assert_eq!(at_most(&values, 3), threes);
        let mid: u64 = values
            .iter()
            .filter(|&&v| v > 0 && v < 4)
            .map(|&v| u64::from(v))
            .sum();
        assert_eq!(sum_between(&values, 0, 4), mid);
    }
}
