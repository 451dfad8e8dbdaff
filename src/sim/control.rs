//! A scenario's `[loop]` table: how a loop closed on its science frames corrects them
//! (`cmws ncpa`). An integrator in the sensed modes, `c_k+1 = (1 - leak) c_k + gain a_k`, `a_k`
//! the mean of the estimates of `update_frames` frames, applied `delay_frames` frames after the
//! last of them ends (the read-out and the computation of a real loop), and the part of the
//! run from `settled_after_s` on over which its contrast is averaged.

use crate::design::config::Checker;
use crate::design::ConfigError;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawLoop {
    gain: f64,
    #[serde(default)]
    leak: f64,
    #[serde(default = "one")]
    update_frames: i64,
    #[serde(default = "one")]
    delay_frames: i64,
    settled_after_s: f64,
}

fn one() -> i64 {
    1
}

/// The loop a scenario's `[loop]` table asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopSettings {
    /// Integrator gain, in (0, 2).
    pub gain: f64,
    /// Share of the command forgotten at each update, in [0, 1).
    pub leak: f64,
    /// Frames whose mean estimate makes one update (at least 1).
    pub update_frames: usize,
    /// Whole frames exposed between the end of an update's last frame and the first frame
    /// with its command (at least 1).
    pub delay_frames: usize,
    /// Start (s) of the settled part of a run, over which its contrast is averaged.
    pub settled_after_s: f64,
}

impl LoopSettings {
    /// No gain, one frame per update and of delay: the base of settings that give only some
    /// fields (the mirror takes its gain, leak and update interval).
    pub const NONE: Self = Self {
        gain: 0.0,
        leak: 0.0,
        update_frames: 1,
        delay_frames: 1,
        settled_after_s: 0.0,
    };

    /// The command a frame is made with is decided by the updates whose frames end at least
    /// `delay_frames` frames before it: frame `k` sees the updates of blocks `b` with
    /// `(b + 1) update_frames + delay_frames <= k`.
    pub fn updates_before(&self, frame: usize) -> usize {
        frame.saturating_sub(self.delay_frames) / self.update_frames
    }

    pub(super) fn from_raw(
        c: &Checker,
        raw: &RawLoop,
        duration_s: f64,
    ) -> Result<Self, ConfigError> {
        if !(raw.gain > 0.0 && raw.gain < 2.0) {
            return Err(c.invalid(
                "loop.gain",
                raw.gain,
                "must lie between 0 and 2 (an integrator is unstable at 2 or more)",
            ));
        }
        if !(0.0..1.0).contains(&raw.leak) {
            return Err(c.invalid("loop.leak", raw.leak, "must lie in [0, 1)"));
        }
        if raw.update_frames < 1 {
            return Err(c.invalid(
                "loop.update_frames",
                raw.update_frames,
                "must be at least 1 frame per update",
            ));
        }
        if raw.delay_frames < 1 {
            return Err(c.invalid(
                "loop.delay_frames",
                raw.delay_frames,
                "must be at least 1 (a frame is read out and reduced before its correction)",
            ));
        }
        if !(raw.settled_after_s >= 0.0 && raw.settled_after_s < duration_s) {
            return Err(c.invalid(
                "loop.settled_after_s",
                raw.settled_after_s,
                &format!("must lie in [0, {duration_s}) s, within the run"),
            ));
        }
        Ok(Self {
            gain: raw.gain,
            leak: raw.leak,
            update_frames: raw.update_frames as usize,
            delay_frames: raw.delay_frames as usize,
            settled_after_s: raw.settled_after_s,
        })
    }
}
