//! .tlog recording: each frame as it went over the wire, preceded by a
//! big-endian u64 of microseconds since the Unix epoch (the format QGroundControl
//! writes and pymavlink's `mavutil.mavlink_connection("x.tlog")` reads).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::error::InputError;

/// A .tlog being written. Cheap to share: one lock per frame.
#[derive(Debug)]
pub struct Tlog {
    path: PathBuf,
    file: Mutex<std::io::BufWriter<std::fs::File>>,
}

impl Tlog {
    /// Opens `path` for appending (created if missing; its directory must
    /// exist): a second flight recorded to the same file follows the first
    /// (a .tlog is a plain sequence of stamped frames, so the two read as
    /// one) instead of overwriting it.
    pub fn create(path: &Path) -> Result<Self, InputError> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|source| InputError::Write {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Tlog {
            path: path.to_path_buf(),
            file: Mutex::new(std::io::BufWriter::new(file)),
        })
    }

    /// Appends one frame, stamped now. I/O errors are logged once per call
    /// and otherwise ignored: recording must never stop a flight.
    pub fn record(&self, frame: &[u8]) {
        let usec = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_micros() as u64)
            .unwrap_or(0);
        if let Ok(mut f) = self.file.lock() {
            if let Err(e) = f
                .write_all(&usec.to_be_bytes())
                .and_then(|_| f.write_all(frame))
            {
                tracing::warn!("tlog {}: {e}", self.path.display());
            }
        }
    }

    /// Flushes buffered frames to disk.
    pub fn flush(&self) {
        if let Ok(mut f) = self.file.lock() {
            if let Err(e) = f.flush() {
                tracing::warn!("tlog {}: {e}", self.path.display());
            }
        }
    }
}

impl Drop for Tlog {
    fn drop(&mut self) {
        self.flush();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_recording_follows_the_first() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.tlog");
        for frame in [&[1u8, 2, 3][..], &[4, 5]] {
            let t = Tlog::create(&p).unwrap();
            t.record(frame);
            t.flush();
        }
        let b = std::fs::read(&p).unwrap();
        assert_eq!(b.len(), 8 + 3 + 8 + 2);
        assert_eq!(&b[8..11], &[1, 2, 3]);
        assert_eq!(&b[19..], &[4, 5]);
    }
}
