//! Atomic file replacement: write a temporary file beside the target, then rename.
//!
//! A command with several outputs stages them all ([`stage`]) and renames them only
//! when every one is written ([`Staged::commit`]), so it writes all or none. Every
//! temporary file is registered while it exists, so a signal handler can remove them
//! ([`remove_temporary_files`]); [`check_writable`] finds an unwritable output before
//! any work.

use crate::IoError;
use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

/// Distinguishes temporary files of concurrent writers in one process.
static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// The temporary files that exist now (for [`remove_temporary_files`]).
static LIVE_TEMPORARIES: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// Removes every temporary file this process is writing (from a SIGINT/SIGTERM
/// handler, before exiting): an interrupted write leaves the old output as it was and
/// no temporary file beside it.
pub fn remove_temporary_files() {
    if let Ok(mut live) = LIVE_TEMPORARIES.lock() {
        for p in live.drain(..) {
            let _ = fs::remove_file(p);
        }
    }
}

fn register(p: &Path) {
    if let Ok(mut live) = LIVE_TEMPORARIES.lock() {
        live.push(p.to_path_buf());
    }
}

fn unregister(p: &Path) {
    if let Ok(mut live) = LIVE_TEMPORARIES.lock() {
        live.retain(|q| q != p);
    }
}

/// Checks, before any work, that `path` can be written: it has a file name, is not a
/// directory, and a file can be created in its directory (or, when the directory does
/// not exist yet, its nearest existing ancestor is a writable directory). Creates and
/// removes one probe file; creates no directory. The error names `path`.
pub fn check_writable(path: &Path) -> Result<(), IoError> {
    let fail = |msg: String| {
        Err(IoError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other(msg),
        })
    };
    let Some(name) = path.file_name() else {
        return fail("the output path has no file name".into());
    };
    if path.is_dir() {
        return fail("is a directory, not a file name".into());
    }
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut existing = dir.as_path();
    loop {
        match fs::metadata(existing) {
            Ok(m) if m.is_dir() => break,
            Ok(_) => {
                return fail(format!(
                    "{} is a regular file, not a directory",
                    existing.display()
                ));
            }
            Err(_) => match existing.parent() {
                Some(p) if !p.as_os_str().is_empty() => existing = p,
                _ => {
                    existing = Path::new(".");
                    break;
                }
            },
        }
    }
    let mut probe = std::ffi::OsString::from(".");
    probe.push(name);
    probe.push(format!(".probe-{}", std::process::id()));
    let probe = existing.join(probe);
    match File::create_new(&probe) {
        Ok(_) => {
            let _ = fs::remove_file(&probe);
            Ok(())
        }
        Err(e) => fail(format!(
            "cannot create a file in {}: {e}",
            existing.display()
        )),
    }
}

/// A written and synced temporary file, renamed over its target by
/// [`commit`](Staged::commit) (dropped uncommitted, it is removed).
#[derive(Debug)]
pub struct Staged {
    path: PathBuf,
    guard: TempFile,
}

impl Staged {
    /// The target path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Renames the temporary file over the target.
    pub fn commit(mut self) -> Result<(), IoError> {
        let tmp = self
            .guard
            .path
            .clone()
            .expect("a staged file has a temporary");
        fs::rename(&tmp, &self.path).map_err(IoError::io(&self.path))?;
        unregister(&tmp);
        self.guard.path = None;
        Ok(())
    }
}

/// Commits staged files in order (all were written: a rename fails only if the
/// file system changes under the command).
pub fn commit_all(staged: Vec<Staged>) -> Result<(), IoError> {
    for s in staged {
        s.commit()?;
    }
    Ok(())
}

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
    stage(path, write)?.commit()
}

/// [`write_atomically`] up to the rename: the written, synced temporary file.
pub fn stage(
    path: &Path,
    write: impl FnOnce(File) -> Result<File, IoError>,
) -> Result<Staged, IoError> {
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
    // A temporary file that cannot be created is reported under the user's path.
    let file = File::create_new(&tmp_path).map_err(IoError::io(path))?;
    register(&tmp_path);
    let guard = TempFile {
        path: Some(tmp_path.clone()),
    };
    let file = write(file)?;
    file.sync_all().map_err(IoError::io(path))?;
    drop(file);
    Ok(Staged {
        path: path.to_path_buf(),
        guard,
    })
}

/// Removes the temporary file on drop unless disarmed (also on panic).
#[derive(Debug)]
struct TempFile {
    path: Option<PathBuf>,
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if let Some(p) = self.path.take() {
            let _ = fs::remove_file(&p);
            unregister(&p);
        }
    }
}
