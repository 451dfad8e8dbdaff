//! `cmws dm --from shm:MODES --to shm:DM --gain G [--every N] [--leak L]`: a deformable mirror
//! in the sensing basis for a loop through the streams. It follows the coefficient stream from
//! its first post (none passed over: the posts are kept in that stream's circular buffer),
//! integrates `c_k+1 = (1 - leak) c_k + g a_k` with `a_k` the mean of every `N` measurements
//! (the [`Controller`] of `cmws ncpa`'s loop, so the same arithmetic; with `N = 1` and no leak
//! the correction `cmws closed-loop` applies), and answers each measurement with the command
//! then standing (float32, one element per sensed mode, the last 256 kept), stamped with its
//! `atime`, keywords `GAIN` and `ITER` (commands posted).

use crate::io::shm::follow::{await_live, Follower, Start};
use crate::io::shm::{DataType, Keyword, ShmError, Stream, Value};
use crate::sim::control::LoopSettings;
use crate::sim::science_loop::{Controller, Correction};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// How long the mirror waits for its coefficient stream to appear.
pub const APPEAR_PATIENCE: Duration = Duration::from_secs(600);

/// The mirror's streams, gain and run length.
pub struct MirrorSpec<'a> {
    pub from: &'a str,
    pub to: &'a str,
    pub gain: f64,
    /// Measurements averaged per update (at least 1).
    pub every: usize,
    /// Share of the command forgotten at each update, in [0, 1).
    pub leak: f64,
    /// Commands to post; `None` until `stop`.
    pub commands: Option<u64>,
    pub stop: &'a AtomicBool,
    /// Told what the mirror noticed: its coefficient stream's producer ending or
    /// restarting (a restarted sensor's new stream is followed from its first post).
    pub say: &'a dyn Fn(&str),
}

/// What the mirror did.
#[derive(Debug, Clone, PartialEq)]
pub struct Mirrored {
    pub commands: u64,
    /// Coefficient posts gone from their buffer before the mirror reached them.
    pub missed: u64,
    /// Times the coefficient stream was re-created (the sensor restarted) and followed.
    pub restarts: u64,
    /// The last command (rad RMS per mode).
    pub command: Vec<f64>,
}

/// Runs the mirror until `commands` are posted or `stop` is set; `None` if stopped before
/// the coefficient stream appeared.
pub fn run(spec: &MirrorSpec) -> Result<Option<Mirrored>, ShmError> {
    let Some(input) = await_live(spec.from, spec.stop, APPEAR_PATIENCE)? else {
        return Ok(None);
    };
    let info = input.info();
    let modes = info.size[0];
    input.expect(&[DataType::F32], (modes, 1))?;
    let mut output = Stream::create(spec.to, (modes, 1), DataType::F32, 10, 2, 256)?;
    let mut follower = Follower::new(input, Start::First);
    let mut measured = vec![0u8; 4 * modes as usize];
    let settings = LoopSettings {
        gain: spec.gain,
        leak: spec.leak,
        update_frames: spec.every.max(1),
        ..LoopSettings::NONE
    };
    let mut controller = Controller::new(&Correction::Sensor(settings), modes as usize);
    let mut estimates = vec![0.0f64; modes as usize];
    let mut bytes = vec![0u8; 4 * modes as usize];
    let mut posted = 0u64;
    while spec.commands.is_none_or(|n| posted < n) {
        let read = follower.next(&mut measured, spec.stop, None);
        for notice in follower.notices() {
            (spec.say)(&notice);
        }
        let Some(read) = read? else {
            break;
        };
        for (e, m) in estimates.iter_mut().zip(measured.chunks_exact(4)) {
            *e = f64::from(f32::from_ne_bytes([m[0], m[1], m[2], m[3]]));
        }
        controller.record(Some(&estimates));
        for (c, b) in controller.latest().iter().zip(bytes.chunks_exact_mut(4)) {
            b.copy_from_slice(&(*c as f32).to_ne_bytes());
        }
        posted += 1;
        let keywords = [
            Keyword::new("GAIN", Value::Float(spec.gain), "loop gain"),
            Keyword::new("ITER", Value::Int(posted as i64), "commands posted"),
        ];
        output.write(&bytes, &keywords, Some(read.frame.atime_ns))?;
    }
    Ok(Some(Mirrored {
        commands: posted,
        missed: follower.missed,
        restarts: follower.restarts,
        command: controller.latest().to_vec(),
    }))
}
