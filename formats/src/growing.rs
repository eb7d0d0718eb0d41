//! Reading a file that another program is still writing (a recorder's MCAP in streaming
//! mode): at the end of what is there, wait for more instead of ending.

use std::io::Read;
use std::time::{Duration, Instant};

/// A reader that follows a growing file: a read at the current end waits (polling every
/// `poll`) until more bytes arrive, and reports the end only after `idle` without growth.
/// The MCAP reader stops by itself at the file's end record, so a finished recording ends
/// at once; `idle` ends one whose recorder stopped without finishing it.
///
/// ```
/// use std::io::{Read, Write};
/// use std::time::Duration;
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("growing.bin");
/// let mut writer = std::fs::File::create(&path).unwrap();
/// writer.write_all(b"first ").unwrap();
/// let mut reader = priormap_formats::growing::GrowingFile::open(&path, Duration::from_millis(300)).unwrap();
/// let later = std::thread::spawn(move || {
///     std::thread::sleep(Duration::from_millis(100));
///     writer.write_all(b"second").unwrap();
/// });
/// let mut text = String::new();
/// reader.read_to_string(&mut text).unwrap();
/// later.join().unwrap();
/// assert_eq!(text, "first second");
/// ```
pub struct GrowingFile {
    file: std::fs::File,
    idle: Duration,
    poll: Duration,
}

impl GrowingFile {
    /// Opens `path` to follow, ending after `idle` without growth.
    pub fn open(path: &std::path::Path, idle: Duration) -> std::io::Result<GrowingFile> {
        Ok(GrowingFile {
            file: std::fs::File::open(path)?,
            idle,
            poll: Duration::from_millis(20),
        })
    }
}

impl Read for GrowingFile {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let waiting_since = Instant::now();
        loop {
            let n = self.file.read(buf)?;
            if n > 0 || buf.is_empty() || waiting_since.elapsed() >= self.idle {
                return Ok(n);
            }
            std::thread::sleep(self.poll);
        }
    }
}
