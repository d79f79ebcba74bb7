//! Atomic file replacement: write a temporary file beside the target, then rename.

use crate::IoError;
use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Distinguishes temporary files of concurrent writers in one process.
static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Creates missing parent directories, lets `write` fill a new temporary file
/// `.<name>.tmp-<pid>-<n>` in the target's directory (returning the file when done),
/// syncs it and renames it over `path`. On any error, or a panic inside `write`, the
/// temporary file is removed and an existing `path` is left as it was.
///
/// Every error it returns itself is an [`IoError::Io`] (naming the directory, the
/// temporary file or `path`); `write` may return any.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(File) -> Result<File, IoError>,
) -> Result<(), IoError> {
    let file_name = path.file_name().ok_or_else(|| IoError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "the output path has no file name",
        ),
    })?;
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    fs::create_dir_all(&dir).map_err(IoError::io(&dir))?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(file_name);
    tmp_name.push(format!(
        ".tmp-{}-{}",
        std::process::id(),
        TMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let tmp_path = dir.join(tmp_name);
    let file = File::create_new(&tmp_path).map_err(IoError::io(&tmp_path))?;
    let mut guard = TempFile {
        path: Some(tmp_path.clone()),
    };
    let file = write(file)?;
    file.sync_all().map_err(IoError::io(&tmp_path))?;
    drop(file);
    fs::rename(&tmp_path, path).map_err(IoError::io(path))?;
    guard.path = None;
    Ok(())
}

/// Removes the temporary file on drop unless disarmed (also on panic).
struct TempFile {
    path: Option<PathBuf>,
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if let Some(p) = self.path.take() {
            let _ = fs::remove_file(p);
        }
    }
}
