//! A file read while another process still writes it: at its end a read waits for more
//! bytes (looking every [`LOOK`]) instead of returning end-of-file, until `stop` is set.

use std::fs::File;
use std::io::Read;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// How often a read at the end of the file looks for more bytes.
pub const LOOK: Duration = Duration::from_millis(2);

/// A file followed as it grows.
pub struct GrowingFile {
    file: File,
    stop: Arc<AtomicBool>,
}

impl GrowingFile {
    pub fn new(file: File, stop: Arc<AtomicBool>) -> Self {
        Self { file, stop }
    }
}

impl Read for GrowingFile {
    /// Reads what is there; at the end, waits for the writer, and returns end-of-file only
    /// once `stop` is set.
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        loop {
            let n = self.file.read(buf)?;
            if n > 0 || buf.is_empty() || self.stop.load(Ordering::Relaxed) {
                return Ok(n);
            }
            std::thread::sleep(LOOK);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn a_read_at_the_end_waits_for_the_writer_until_stopped() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("growing");
        let mut writer = File::create(&path).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let mut reader = GrowingFile::new(File::open(&path).unwrap(), stop.clone());
        let late = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(30));
            writer.write_all(b"abc").unwrap();
            writer
        });
        let mut got = [0u8; 3];
        reader.read_exact(&mut got).unwrap();
        assert_eq!(&got, b"abc");
        drop(late.join().unwrap());
        stop.store(true, Ordering::Relaxed);
        assert_eq!(
            reader.read(&mut got).unwrap(),
            0,
            "end of file once stopped"
        );
    }
}
