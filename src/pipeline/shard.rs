//! Splitting a reduction across machines: `--shard i/n` reduces the i-th of n contiguous
//! parts of the archive, cut only between stacks (between focus positions, or between time
//! windows), so every stack is made whole by exactly one shard and `cmws merge` only has to
//! concatenate. The plan needs every frame's time and stacking key up front, so shards are
//! for FITS inputs.

use super::inputs::{Container, Reader, Source, SourceInfo};
use super::PipelineError;
use crate::reduce::stacks::StackBy;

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

/// The stacking unit of every frame, in archive order: consecutive frames with the same unit
/// belong to one stack (or, without stacking, each frame is its own unit).
fn units(
    sources: &[Source],
    infos: &[SourceInfo],
    night_start_s: f64,
    by: Option<&StackBy>,
) -> Result<Vec<(usize, usize, i64)>, PipelineError> {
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
            out.push((si, k, unit));
        }
    }
    Ok(out)
}

/// The frame ranges of `shard`: the archive's units split into `count` contiguous groups of
/// about equal frame counts.
pub fn plan(
    shard: Shard,
    sources: &[Source],
    infos: &[SourceInfo],
    night_start_s: f64,
    by: Option<&StackBy>,
) -> Result<Plan, PipelineError> {
    let frames = units(sources, infos, night_start_s, by)?;
    let total = frames.len();
    // cut points: the first frame of a unit at or after each i/n of the archive
    let cut = |i: usize| -> usize {
        let target = total * i / shard.count;
        let mut at = target.min(total);
        while at > 0 && at < total && frames[at].2 == frames[at - 1].2 {
            at += 1;
        }
        at.min(total)
    };
    let (lo, hi) = (cut(shard.index - 1), cut(shard.index));
    let mut plan: Plan = vec![0..0; sources.len()];
    for &(si, k, _) in &frames[lo..hi] {
        let r = &mut plan[si];
        if r.start == r.end {
            *r = k..k + 1;
        } else {
            r.end = k + 1;
        }
    }
    Ok(plan)
}

#[cfg(test)]
mod tests {
    use super::*;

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
