//! The loop of paper Sec. 3 closed across processes, in lock-step (`cmws simulate SCENARIO
//! --to shm:FRAMES --dm shm:DM [--delay D]`). The producer makes each frame behind the
//! deformable mirror's command (the sensed modes' coefficients, taken off the upstream
//! wavefront), posts it, and waits for the mirror's answer to that frame before making the
//! next. Frame `k` is made behind the answer to frame `k - 1 - D` (none before): with `D = 0`
//! one correction per frame, as `cmws closed-loop` iterates; with `D` frames of delay and the
//! mirror updating every `N` measurements (`cmws dm --every N`), the loop `cmws ncpa` runs in
//! one process at `delay_frames = D`, `update_frames = N`. A mirror command answers
//! a frame when it carries the frame's `atime` (cmws's sensor and mirror pass it on). The
//! run keeps the truth of every frame and the estimates read back from the mirror's steps
//! and gain (`(c_k+1 - c_k) / g`); `products::stream_loop` writes it.

use crate::io::shm::follow::{await_live, Follower, Start};
use crate::io::shm::{DataType, Keyword, ShmError, Stream, Value};
use crate::sim::closed_loop::{LoopRun, LoopStep, CONVERGED_RAD};
use crate::sim::live::player::{PlayError, HISTORY};
use crate::sim::observe::Observer;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long the producer waits for the mirror to answer a frame (the first answer waits for
/// the sensor's set-up and the mirror's start).
pub const REPLY_PATIENCE: Duration = Duration::from_secs(120);

/// The streams of a loop and its length.
pub struct LoopSpec<'a> {
    pub frames: &'a str,
    pub dm: &'a str,
    /// Corrections to make (frames posted: one more).
    pub iterations: usize,
    /// Frames between the one an answer is to and the first made behind it.
    pub delay: usize,
    pub stop: &'a AtomicBool,
}

/// What a loop through the streams did.
#[derive(Debug, Clone)]
pub struct LoopPlayed {
    pub run: LoopRun,
    /// The mirror's gain (its `GAIN` keyword).
    pub gain: f64,
    /// Frame posted to the mirror's answer posted, per frame (us).
    pub loop_latency_us: Vec<f64>,
}

/// Plays the loop of `observer`'s scenario through the streams; `tick()` per frame.
pub fn play(
    observer: &Observer,
    spec: &LoopSpec,
    tick: &dyn Fn(),
) -> Result<LoopPlayed, PlayError> {
    let sc = &observer.scenario;
    let modes = observer.sensor.basis.len();
    let (ny, nx) = (observer.grid.ny as u32, observer.grid.nx as u32);
    let mut frames = Stream::create(spec.frames, (nx, ny), DataType::U16, 10, 3, HISTORY)?;
    let mut mirror: Option<Follower> = None;
    let zeros = vec![0.0; modes];
    // answers[j]: the mirror's command answering frame j
    let mut answers: Vec<Vec<f64>> = Vec::with_capacity(spec.iterations + 1);
    let mut reply = vec![0u8; 4 * modes];
    let mut gain = f64::NAN;
    let (mut steps, mut loop_latency_us) = (Vec::new(), Vec::new());
    for k in 0..=spec.iterations {
        let index = k % sc.total_frames();
        let segment = sc.segment_of(index);
        let command = match k.checked_sub(1 + spec.delay) {
            Some(j) => &answers[j],
            None => &zeros,
        };
        let frame = observer.frame_corrected(segment, index, Some(command));
        let bytes: Vec<u8> = frame.image.iter().flat_map(|v| v.to_ne_bytes()).collect();
        let keywords = [Keyword::new(
            "LOOPITER",
            Value::Int(k as i64),
            "corrections applied to this frame",
        )];
        frames.write(&bytes, &keywords, None)?;
        let posted = frames.info();
        let follower = match &mut mirror {
            Some(f) => f,
            None => {
                let dm = await_live(spec.dm, spec.stop, REPLY_PATIENCE)?
                    .ok_or_else(|| no_reply(spec.dm, k, REPLY_PATIENCE))?;
                dm.expect(&[DataType::F32], (modes as u32, 1))?;
                mirror.insert(Follower::new(dm, Start::First))
            }
        };
        let answer = answer_to(follower, posted.atime_ns, &mut reply, spec, k)?;
        if gain.is_nan() {
            gain = mirror_gain(&follower.stream)?;
        }
        loop_latency_us.push((answer - posted.writetime_ns) as f64 * 1e-3);
        let next: Vec<f64> = reply
            .chunks_exact(4)
            .map(|b| f64::from(f32::from_ne_bytes([b[0], b[1], b[2], b[3]])))
            .collect();
        let truth = frame.truth;
        // the mirror's step on reading this frame, over its gain: the estimate itself for
        // one update per measurement and no leak
        let previous = answers.last().unwrap_or(&zeros);
        steps.push(LoopStep {
            iteration: k,
            residual_rms: truth.sensed.iter().map(|r| r * r).sum::<f64>().sqrt(),
            strehl: truth.strehl,
            estimates: next
                .iter()
                .zip(previous)
                .map(|(n, c)| (n - c) / gain)
                .collect(),
            residual: truth.sensed,
        });
        answers.push(next);
        tick();
    }
    let converged_at = steps
        .iter()
        .find(|s| s.residual_rms < CONVERGED_RAD)
        .map(|s| s.iteration);
    let run = LoopRun {
        steps,
        converged_at,
    };
    Ok(LoopPlayed {
        run,
        gain,
        loop_latency_us,
    })
}

/// Waits for the mirror command stamped with the frame's `atime` (read into `reply`);
/// returns the command's `writetime`.
fn answer_to(
    mirror: &mut Follower,
    atime_ns: i64,
    reply: &mut [u8],
    spec: &LoopSpec,
    k: usize,
) -> Result<i64, PlayError> {
    let until = Instant::now() + REPLY_PATIENCE;
    loop {
        let Some(read) = mirror.next(reply, spec.stop, Some(until))? else {
            if spec.stop.load(Ordering::Relaxed) {
                return Err(PlayError::Stopped);
            }
            return Err(no_reply(spec.dm, k, REPLY_PATIENCE));
        };
        if read.frame.atime_ns == atime_ns {
            return Ok(read.frame.writetime_ns);
        }
    }
}

fn no_reply(dm: &str, k: usize, waited: Duration) -> PlayError {
    PlayError::NoReply {
        stream: dm.into(),
        iteration: k,
        waited,
    }
}

/// The mirror's loop gain, from its `GAIN` keyword.
fn mirror_gain(dm: &Stream) -> Result<f64, ShmError> {
    dm.keywords()
        .into_iter()
        .find_map(|k| match (k.name.as_str(), k.value) {
            ("GAIN", Value::Float(g)) if g.is_finite() && g > 0.0 => Some(g),
            _ => None,
        })
        .ok_or_else(|| ShmError::Field {
            stream: dm.name().into(),
            field: "kw GAIN",
            found: "absent".into(),
            expected: "the mirror's loop gain, a positive float".into(),
        })
}
