//! File helpers every command shares: atomic writes, an early check that an
//! output can be written, and one typed TOML reader whose errors name the
//! file, the line and the field.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use serde::de::DeserializeOwned;

use crate::error::InputError;

/// Temporary files made by this process so far: makes every temp name unique.
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A fresh name in `path`'s directory for a temporary sibling of `path`
/// (`.r.json.PID.N.tmp`): unique per process and call, so `r.json` and
/// `r.png` written side by side never share one.
fn temp_sibling(path: &Path) -> PathBuf {
    let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    let name = path
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.{n}.tmp", std::process::id()))
}

/// Writes `bytes` to `path` atomically: a unique temporary file in the same
/// directory, then a rename, so readers see the old file or the new one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), InputError> {
    let tmp = temp_sibling(path);
    let werr = |source| InputError::Write {
        path: path.to_path_buf(),
        source,
    };
    std::fs::write(&tmp, bytes).map_err(werr)?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        werr(e)
    })
}

/// Fails early, before any work, if `path` cannot be written. Leaves the
/// file system as it found it: an existing file is opened but not changed,
/// a missing one is probed through a temporary sibling that is removed.
pub fn check_writable(path: &Path) -> Result<(), InputError> {
    let werr = |source| InputError::Write {
        path: path.to_path_buf(),
        source,
    };
    if path.exists() {
        return std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .map(|_| ())
            .map_err(werr);
    }
    let probe = temp_sibling(path);
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .map_err(werr)?;
    std::fs::remove_file(&probe).map_err(werr)
}

/// Reads `path` as a TOML document of type `T`; errors carry the file and
/// the parser's line, column and field.
pub fn read_toml<T: DeserializeOwned>(path: &Path) -> Result<T, InputError> {
    let text = std::fs::read_to_string(path).map_err(|source| InputError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    toml::from_str(&text).map_err(|e| InputError::Parse {
        path: path.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn siblings_get_distinct_temp_names() {
        let dir = Path::new("/some/dir");
        let a = temp_sibling(&dir.join("r.json"));
        let b = temp_sibling(&dir.join("r.png"));
        let c = temp_sibling(&dir.join("r.json"));
        assert_ne!(a, b);
        assert_ne!(a, c);
        assert_eq!(a.parent(), Some(dir));
    }

    #[test]
    fn write_atomic_replaces_and_leaves_no_temp_files() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        write_atomic(&dir.path().join("r.png"), b"png").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    }

    #[test]
    fn check_writable_creates_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.json");
        check_writable(&p).unwrap();
        assert!(!p.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        assert!(check_writable(&dir.path().join("missing/r.json")).is_err());
        std::fs::write(&p, b"keep").unwrap();
        check_writable(&p).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"keep");
    }

    #[test]
    fn read_toml_names_file_line_and_field() {
        #[derive(Debug, serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        #[allow(dead_code)]
        struct T {
            a: u32,
        }
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.toml");
        std::fs::write(&p, "a = 1\nb = 2\n").unwrap();
        let msg = read_toml::<T>(&p).unwrap_err().to_string();
        assert!(
            msg.contains("t.toml") && msg.contains("line 2") && msg.contains('b'),
            "{msg}"
        );
        std::fs::write(&p, "a = 3\n").unwrap();
        assert_eq!(read_toml::<T>(&p).unwrap().a, 3);
    }
}
