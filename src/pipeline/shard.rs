//! Splitting a reduction across machines: `--shard i/n` reduces the i-th of n contiguous
//! parts of the archive, cut only between stacks (between focus positions, or between time
//! windows) and between flux-outlier blocks, so every stack and every block is made whole by
//! exactly one shard and `cmws merge` only has to concatenate. The plan needs every frame's time and stacking key up front, so shards are
//! for FITS inputs.

use super::inputs::{Container, Reader, Source, SourceInfo};
use super::PipelineError;
use crate::reduce::analysis::stacks::StackBy;
use crate::reduce::outliers::FluxOutliers;

/// Shard `index` (1-based) of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}`: expected i/n, e.g. 2/8"))?;
        let (index, count) = (
            i.trim()
                .parse::<usize>()
                .map_err(|e| format!("`{s}`: {e}"))?,
            n.trim()
                .parse::<usize>()
                .map_err(|e| format!("`{s}`: {e}"))?,
        );
        if count == 0 || index == 0 || index > count {
            return Err(format!("`{s}`: need 1 <= i <= n"));
        }
        Ok(Self { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// The frames a shard reduces: per source, a half-open range of frame indices.
pub type Plan = Vec<std::ops::Range<usize>>;

/// A frame's place in the archive: its source, its plane, its stacking unit (consecutive
/// frames with the same unit belong to one stack; without stacking each frame is its own
/// unit) and its flux-outlier block within the source.
#[derive(Debug, Clone, Copy)]
struct Place {
    source: usize,
    plane: usize,
    unit: i64,
    block: usize,
}

impl Place {
    /// Whether a cut between `self` and the frame before it would split a stack or a block.
    fn joins(&self, before: &Place) -> bool {
        self.unit == before.unit || (self.source == before.source && self.block == before.block)
    }
}

/// Every frame's [`Place`], in archive order.
fn units(
    sources: &[Source],
    infos: &[SourceInfo],
    night_start_s: f64,
    by: Option<&StackBy>,
    outliers: Option<&FluxOutliers>,
) -> Result<Vec<Place>, PipelineError> {
    let mut out = Vec::new();
    let mut run = 0i64;
    let mut last_key: Option<u64> = None;
    for (si, (s, info)) in sources.iter().zip(infos).enumerate() {
        if s.container != Container::Fits {
            return Err(PipelineError::Input {
                path: s.path.display().to_string(),
                message:
                    "--shard needs FITS inputs (an MCAP stream's frames are not known up front)"
                        .into(),
            });
        }
        let (r, _) = Reader::open(s, None)?;
        let frames = r.frames().unwrap_or(0);
        let start = info.start_s.map_or(0.0, |t| t - night_start_s);
        let step = info.frame_s.unwrap_or(0.0);
        for k in 0..frames {
            let unit = match by {
                Some(StackBy::Window(w)) => ((start + k as f64 * step) / w).floor() as i64,
                Some(StackBy::Key(_)) => {
                    // frames without the key join no stack and break no run
                    if let Some(key) = info.group.map(f64::to_bits) {
                        if last_key.is_some_and(|prev| prev != key) {
                            run += 1;
                        }
                        last_key = Some(key);
                    }
                    run
                }
                None => out.len() as i64,
            };
            out.push(Place {
                source: si,
                plane: k,
                unit,
                block: outliers.map_or(k, |o| o.block_of(k, Some(frames))),
            });
        }
    }
    Ok(out)
}

/// The frame ranges of `shard`: the archive's units split into `count` contiguous groups of
/// about equal frame counts, never inside a stack or a flux-outlier block.
pub fn plan(
    shard: Shard,
    sources: &[Source],
    infos: &[SourceInfo],
    night_start_s: f64,
    by: Option<&StackBy>,
    outliers: Option<&FluxOutliers>,
) -> Result<Plan, PipelineError> {
    let frames = units(sources, infos, night_start_s, by, outliers)?;
    let (lo, hi) = bounds(&frames, shard);
    let mut plan: Plan = vec![0..0; sources.len()];
    for &Place {
        source: si,
        plane: k,
        ..
    } in &frames[lo..hi]
    {
        let r = &mut plan[si];
        if r.start == r.end {
            *r = k..k + 1;
        } else {
            r.end = k + 1;
        }
    }
    Ok(plan)
}

/// The shard's frames, `lo..hi` in archive order: its cuts are the first frames at or after
/// each i/n of the archive that begin both a stack and a block.
fn bounds(frames: &[Place], shard: Shard) -> (usize, usize) {
    let total = frames.len();
    let cut = |i: usize| -> usize {
        let mut at = (total * i / shard.count).min(total);
        while at > 0 && at < total && frames[at].joins(&frames[at - 1]) {
            at += 1;
        }
        at.min(total)
    };
    (cut(shard.index - 1), cut(shard.index))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cuts_fall_between_flux_outlier_blocks_and_between_stacks() {
        let blocks = FluxOutliers {
            sigma: 5.0,
            fraction: 0.05,
            frames: 20,
        };
        // one 50-frame file, unstacked: blocks 0..20 and 20..50 (the short tail joins)
        let file: Vec<Place> = (0..50)
            .map(|k| Place {
                source: 0,
                plane: k,
                unit: k as i64,
                block: blocks.block_of(k, Some(50)),
            })
            .collect();
        let of = |i| bounds(&file, Shard { index: i, count: 3 });
        assert_eq!([of(1), of(2), of(3)], [(0, 20), (20, 50), (50, 50)]);
        let stacked = |frames: usize| -> Vec<Place> {
            file.iter()
                .map(|p| Place {
                    unit: (p.plane / frames) as i64,
                    ..*p
                })
                .collect()
        };
        // stacks of 7 frames across the blocks: a cut needs a new stack and a new block, and
        // no frame after the first begins both (stack 2 is 14..21, block 1 begins at 20)
        let sevens = stacked(7);
        let of = |i| bounds(&sevens, Shard { index: i, count: 2 });
        assert_eq!([of(1), of(2)], [(0, 50), (50, 50)]);
        // stacks of 10: block 1 begins with stack 2
        assert_eq!(bounds(&stacked(10), Shard { index: 1, count: 3 }), (0, 20));
    }

    #[test]
    fn shards_parse_and_bad_ones_are_named() {
        assert_eq!(
            "2/8".parse::<Shard>().unwrap(),
            Shard { index: 2, count: 8 }
        );
        for bad in ["0/4", "5/4", "3", "a/b", "1/0"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }
}
