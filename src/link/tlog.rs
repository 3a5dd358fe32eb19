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
    /// Creates (truncates) `path`.
    pub fn create(path: &Path) -> Result<Self, InputError> {
        let file = std::fs::File::create(path).map_err(|source| InputError::Write {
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
