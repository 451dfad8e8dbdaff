//! Following a stream frame by frame: every frame in `cnt0` order, from the stream's circular
//! buffer while the reader is behind (as cmws's writers keep it), a frame gone from it
//! counted as missed; waiting on the reader's own semaphore when there is nothing new, never
//! spinning. And waiting for a stream that a live process has yet to create.

use super::{Frame, ShmError, Stream, Wait};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long a read waits for a write under way before naming its writer stuck.
pub const WRITE_PATIENCE: Duration = Duration::from_millis(100);
/// How often a wait wakes to look at `stop`.
const WAKE: Duration = Duration::from_millis(100);
/// How often a stream yet to appear is looked for.
const LOOK: Duration = Duration::from_millis(20);

/// Where a [`Follower`] starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// The stream's current frame if it has one, else the next posted.
    Current,
    /// Its first frame (`cnt0` 1), from the buffer: nothing posted is passed over.
    First,
}

/// A frame read, and whether the reader was behind (a later frame had been posted: it came
/// from the circular buffer, not as the stream's current frame).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Read {
    pub frame: Frame,
    pub kept: bool,
}

/// A stream read frame by frame.
pub struct Follower {
    pub stream: Stream,
    /// The last frame read (`cnt0`); `None` before the first.
    last: Option<u64>,
    /// Frames gone from the buffer before they were reached.
    pub missed: u64,
}

impl Follower {
    pub fn new(stream: Stream, start: Start) -> Self {
        let last = match start {
            Start::Current => stream.cnt0().checked_sub(1),
            Start::First => Some(0),
        };
        Self {
            stream,
            last,
            missed: 0,
        }
    }

    /// Passes over every frame posted so far; returns how many had not been read.
    pub fn skip_to_now(&mut self) -> u64 {
        let now = self.stream.cnt0();
        let skipped = now.saturating_sub(self.last.unwrap_or(now));
        self.last = Some(now);
        skipped
    }

    /// The oldest frame the circular buffer holds (the current frame when there is no
    /// buffer); a write overwriting it now makes its read fail, not tear.
    fn oldest_kept(&self) -> u64 {
        let history = u64::from(self.stream.info().history.max(1));
        let now = self.stream.cnt0();
        (now + 1).saturating_sub(history).max(1)
    }

    /// Copies the next frame into `dst` (one frame's bytes), or `None` once `stop` is set
    /// or `until` has passed.
    pub fn next(
        &mut self,
        dst: &mut [u8],
        stop: &AtomicBool,
        until: Option<Instant>,
    ) -> Result<Option<Read>, ShmError> {
        loop {
            if stop.load(Ordering::Relaxed) || until.is_some_and(|u| Instant::now() > u) {
                return Ok(None);
            }
            let waiting = self.last.is_none_or(|l| self.stream.cnt0() <= l);
            // posts of frames already taken from the buffer return at once, and loop
            if waiting && self.stream.wait(WAKE)? != Wait::Posted {
                continue;
            }
            if let Some(l) = self.last {
                if self.stream.cnt0() <= l {
                    continue;
                }
                let now = self.stream.cnt0();
                if let Some(frame) = self.stream.read_kept(l + 1, dst)? {
                    self.last = Some(frame.cnt0);
                    let kept = frame.cnt0 < now;
                    return Ok(Some(Read { frame, kept }));
                }
                // gone from the buffer: on from the oldest frame it still holds
                let oldest = self.oldest_kept();
                if oldest > l + 1 {
                    if let Some(frame) = self.stream.read_kept(oldest, dst)? {
                        self.missed += oldest - l - 1;
                        self.last = Some(oldest);
                        return Ok(Some(Read { frame, kept: true }));
                    }
                }
            }
            let frame = self.stream.read(dst, WRITE_PATIENCE)?;
            if self.last.is_some_and(|l| frame.cnt0 <= l) {
                continue;
            }
            if let Some(l) = self.last {
                self.missed += frame.cnt0 - l - 1;
            }
            self.last = Some(frame.cnt0);
            return Ok(Some(Read { frame, kept: false }));
        }
    }
}

/// Opens stream `name` once it exists and a live process created it (a file left by a
/// process that has ended is waited past); `None` if `stop` is set or `patience` runs out.
pub fn await_live(
    name: &str,
    stop: &AtomicBool,
    patience: Duration,
) -> Result<Option<Stream>, ShmError> {
    let path = Stream::path_of(name)?;
    let start = Instant::now();
    while !stop.load(Ordering::Relaxed) && start.elapsed() < patience {
        if path.exists() {
            let stream = Stream::open(name)?;
            let pid = stream.info().creator_pid;
            if Path::new(&format!("/proc/{pid}")).exists() {
                return Ok(Some(stream));
            }
        }
        std::thread::sleep(LOOK);
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::super::tests::name;
    use super::super::DataType;
    use super::*;

    #[test]
    fn a_follower_from_the_first_frame_reads_every_post_in_order_from_the_buffer() {
        let n = name("follow");
        let mut w = Stream::create(&n, (2, 1), DataType::F32, 2, 0, 8).unwrap();
        for k in 1..=5u8 {
            w.write(&[k; 8], &[], None).unwrap();
        }
        let stop = AtomicBool::new(false);
        let mut from_first = Follower::new(Stream::open(&n).unwrap(), Start::First);
        let mut current = Follower::new(Stream::open(&n).unwrap(), Start::Current);
        let mut out = [0u8; 8];
        for k in 1..=5u64 {
            let r = from_first.next(&mut out, &stop, None).unwrap().unwrap();
            assert_eq!((r.frame.cnt0, r.kept, out[0]), (k, k < 5, k as u8));
        }
        let r = current.next(&mut out, &stop, None).unwrap().unwrap();
        assert_eq!((r.frame.cnt0, out[0]), (5, 5));
        // twelve more posts overrun the eight-frame buffer: four are missed, in order
        for k in 6..=17u8 {
            w.write(&[k; 8], &[], None).unwrap();
        }
        let got: Vec<u64> = (0..8)
            .map(|_| {
                from_first
                    .next(&mut out, &stop, None)
                    .unwrap()
                    .unwrap()
                    .frame
                    .cnt0
            })
            .collect();
        assert_eq!(got, (10..=17).collect::<Vec<_>>());
        assert_eq!(from_first.missed, 4);
        assert_eq!(current.skip_to_now(), 12);
        // nothing new: the follower waits until its deadline, or a stop
        let soon = Instant::now() + Duration::from_millis(30);
        assert_eq!(from_first.next(&mut out, &stop, Some(soon)).unwrap(), None);
        assert!(Instant::now() >= soon);
        stop.store(true, Ordering::Relaxed);
        assert_eq!(from_first.next(&mut out, &stop, None).unwrap(), None);
        drop((from_first, current));
        w.destroy().unwrap();
    }

    #[test]
    fn a_stream_left_by_an_ended_process_is_not_taken_for_a_live_one() {
        let n = name("await");
        let stop = AtomicBool::new(false);
        let quick = Duration::from_millis(60);
        assert!(await_live(&n, &stop, quick).unwrap().is_none(), "absent");
        let w = Stream::create(&n, (2, 1), DataType::F32, 1, 0, 0).unwrap();
        assert!(await_live(&n, &stop, quick).unwrap().is_some(), "live");
        drop(w);
        // the creator's pid rewritten to one no process has (above the kernel's pid_max)
        let file = Stream::path_of(&n).unwrap();
        let mut bytes = std::fs::read(&file).unwrap();
        let live = Stream::open(&n).unwrap().info().creator_pid.to_ne_bytes();
        let at = bytes
            .windows(4)
            .position(|w| w == live)
            .expect("the creator's pid in the metadata");
        bytes[at..at + 4].copy_from_slice(&i32::MAX.to_ne_bytes());
        std::fs::write(&file, &bytes).unwrap();
        assert_eq!(Stream::open(&n).unwrap().info().creator_pid, i32::MAX);
        assert!(await_live(&n, &stop, quick).unwrap().is_none(), "stale");
        std::fs::remove_file(&file).unwrap();
    }
}
