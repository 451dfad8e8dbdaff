//! Following a stream frame by frame: every frame in `cnt0` order, from the stream's circular
//! buffer while the reader is behind (as cmws's writers keep it), a frame gone from it
//! counted as missed; waiting on the reader's own semaphore when there is nothing new, never
//! spinning. While it waits it watches the producer: a producer that ends is noticed, and a
//! stream re-created under the same name (a restarted producer: a new file) is followed from
//! its first frame. And waiting for a stream that a live process has yet to create.

use super::{Frame, ShmError, Stream, Wait};
use std::os::unix::fs::MetadataExt;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long a read waits for a write under way before naming its writer stuck.
pub const WRITE_PATIENCE: Duration = Duration::from_millis(100);
/// How often a wait wakes to look at `stop`.
const WAKE: Duration = Duration::from_millis(100);
/// How often a stream yet to appear is looked for.
const LOOK: Duration = Duration::from_millis(20);
/// How long a stream's file may fail to open while its producer creates it.
const CREATING: Duration = Duration::from_secs(1);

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
    /// Frames gone from the buffer before they were reached, or posted to a stream that
    /// was re-created before they were read.
    pub missed: u64,
    /// Times the stream was re-created (its producer restarted) and followed.
    pub restarts: u64,
    /// The file the stream is mapped from (device and inode).
    file: Option<(u64, u64)>,
    /// The producer has been seen to end (said once).
    producer_gone: bool,
    /// What was noticed and not yet said: a producer that ended, a stream re-created.
    notices: Vec<String>,
}

/// The device and inode of stream `name`'s file, if it is there.
fn file_of(name: &str) -> Option<(u64, u64)> {
    let m = std::fs::metadata(Stream::path_of(name).ok()?).ok()?;
    Some((m.dev(), m.ino()))
}

/// Whether process `pid` is running.
pub fn alive(pid: i32) -> bool {
    pid > 0 && Path::new(&format!("/proc/{pid}")).exists()
}

impl Follower {
    pub fn new(stream: Stream, start: Start) -> Self {
        let last = match start {
            Start::Current => stream.cnt0().checked_sub(1),
            Start::First => Some(0),
        };
        Self {
            file: file_of(stream.name()),
            stream,
            last,
            missed: 0,
            restarts: 0,
            producer_gone: false,
            notices: Vec::new(),
        }
    }

    /// What was noticed since the last call (a producer that ended, a stream re-created),
    /// as sentences naming the stream.
    pub fn notices(&mut self) -> Vec<String> {
        std::mem::take(&mut self.notices)
    }

    /// Whether the stream's producer has been seen to end (and not restarted).
    pub fn producer_gone(&self) -> bool {
        self.producer_gone
    }

    /// Looks at the producer while nothing is posted: a new file under the stream's name is
    /// a restarted producer, followed from its first frame once its creator is running (an
    /// image of another shape or type is refused); a creator that has ended is noticed.
    fn watch_producer(&mut self) -> Result<(), ShmError> {
        let name = self.stream.name().to_string();
        let file = file_of(&name);
        if file.is_some() && file != self.file {
            // a file being created may not open yet: looked at again at the next wake
            let Ok(fresh) = Stream::open(&name) else {
                return Ok(());
            };
            let (old, new) = (self.stream.info(), fresh.info());
            // adopted once its creator runs and has posted a frame (its metadata whole)
            if !alive(new.creator_pid) || new.cnt0 == 0 {
                return Ok(());
            }
            if (new.naxis, new.size, new.datatype) != (old.naxis, old.size, old.datatype) {
                return Err(ShmError::Field {
                    stream: name,
                    field: "size",
                    found: format!(
                        "{:?} of type code {} after its producer restarted",
                        new.size, new.datatype
                    ),
                    expected: format!("{:?} of type code {}, as before", old.size, old.datatype),
                });
            }
            let unread = old.cnt0.saturating_sub(self.last.unwrap_or(old.cnt0));
            self.missed += unread;
            self.notices.push(format!(
                "stream `{name}`: re-created by pid {} (its producer restarted): following the \
                 new stream from its first frame; {unread} frames of the old one unread",
                new.creator_pid
            ));
            self.stream = fresh;
            self.file = file;
            self.last = Some(0);
            self.restarts += 1;
            self.producer_gone = false;
            return Ok(());
        }
        let pid = self.stream.info().creator_pid;
        if !self.producer_gone && !alive(pid) {
            self.producer_gone = true;
            self.notices.push(format!(
                "stream `{name}`: its producer (pid {pid}) has ended; waiting for it to restart"
            ));
        }
        Ok(())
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
            if waiting {
                match self.stream.wait(WAKE)? {
                    Wait::Posted => {}
                    Wait::TimedOut => {
                        self.watch_producer()?;
                        continue;
                    }
                    Wait::Interrupted => continue,
                }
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
                // gone from the buffer: on from the oldest frame it still holds whole (the
                // one after, where a writer's next post is about to take the oldest's slot)
                let oldest = self.oldest_kept();
                for from in [oldest, oldest + 1].into_iter().filter(|&f| f > l + 1) {
                    if let Some(frame) = self.stream.read_kept(from, dst)? {
                        self.missed += from - l - 1;
                        self.last = Some(from);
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
    let start = Instant::now();
    let until = start + patience;
    Ok(match wait_for_live(name, stop, Some(until))? {
        Awaited::Live(stream) => Some(stream),
        _ => None,
    })
}

/// What waiting for a live stream found.
pub enum Awaited {
    Live(Stream),
    /// No stream file appeared.
    Absent,
    /// The file is there, but its creator (this pid) has ended.
    Dead(i32),
    /// `stop` was set.
    Stopped,
}

/// Opens stream `name` once it exists and its creator is running; when `until` passes (or
/// `stop` is set) first, what was there instead.
pub fn wait_for_live(
    name: &str,
    stop: &AtomicBool,
    until: Option<Instant>,
) -> Result<Awaited, ShmError> {
    let path = Stream::path_of(name)?;
    // since when the file has been there but would not open
    let mut unopened: Option<Instant> = None;
    loop {
        let mut found = Awaited::Absent;
        if !path.exists() {
            unopened = None;
        } else {
            match Stream::open(name) {
                Ok(stream) => {
                    unopened = None;
                    let pid = stream.info().creator_pid;
                    if alive(pid) {
                        return Ok(Awaited::Live(stream));
                    }
                    found = Awaited::Dead(pid);
                }
                // a file its producer is still creating opens a moment later
                Err(e) if unopened.is_some_and(|t| t.elapsed() > CREATING) => return Err(e),
                Err(_) => {
                    unopened.get_or_insert_with(Instant::now);
                }
            }
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(Awaited::Stopped);
        }
        // a file that would not open is given its moment even past `until`
        if unopened.is_none() && until.is_some_and(|u| Instant::now() >= u) {
            return Ok(found);
        }
        std::thread::sleep(LOOK);
    }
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
