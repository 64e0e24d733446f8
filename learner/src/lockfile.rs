//! Advisory locks on files, so that two processes never write into one output folder.
//!
//! A [`FileLock`] is an exclusive `flock` on a file, taken without waiting. The operating
//! system releases it when the process ends, however it ends, so a lock file left by a killed
//! process blocks nothing. The file itself stays: removing it would let a third process lock a
//! new file while a second still waits on the old one. While held, the file holds the holder's
//! process id, so that a refused process can say who holds it.
//!
//! [`crate::sweep::SweepLock`] (`OUT/sweep/lock`) and [`crate::run::RunLock`] (`OUT/run.lock`)
//! are built on it.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Why a [`FileLock`] was not taken.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another open file holds the lock: another process, or another taker in this one.
    #[error("{}: held by {}", path.display(), pid.map_or_else(|| "another process".to_owned(), |p| format!("pid {p}")))]
    Busy {
        /// The lock file.
        path: PathBuf,
        /// The holder's process id, as it wrote it into the file; `None` when the file does
        /// not say (yet: in the instant between its locking and its writing).
        pid: Option<u32>,
    },
    /// The file could not be created, opened, locked or written.
    #[error("{}: {message}", path.display())]
    Io {
        /// The lock file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// An exclusive advisory lock on a file, held until dropped (or the process ends).
#[derive(Debug)]
pub struct FileLock {
    file: File,
}

impl FileLock {
    /// Takes the lock of `path` without waiting, creating the file (not its folder) when
    /// missing, and writes this process's id into it. `unsupported` is the advice for a file
    /// system without locks (who needs them, and why), after `cannot lock it (ERROR); `.
    pub fn try_acquire(path: &Path, unsupported: &str) -> Result<Self, LockError> {
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            // Not truncated on opening: the file may be another holder's, with its pid.
            .truncate(false)
            .open(path)
            .map_err(|e| io_error(path, &e))?;
        Self::lock(file, path, unsupported)
    }

    /// [`FileLock::try_acquire`] when `path` exists; `None`, and nothing created, when it does
    /// not. No one holds a lock file that is not there (a holder creates it), so this refuses
    /// a second process early without leaving a file behind for a command refused later.
    pub fn try_acquire_existing(path: &Path, unsupported: &str) -> Result<Option<Self>, LockError> {
        match OpenOptions::new().read(true).write(true).open(path) {
            Ok(file) => Self::lock(file, path, unsupported).map(Some),
            // Not there, or under something that is not a folder: no one holds it.
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::NotFound | std::io::ErrorKind::NotADirectory
                ) =>
            {
                Ok(None)
            }
            Err(e) => Err(io_error(path, &e)),
        }
    }

    /// Locks the opened lock file `file` at `path` and writes this process's id into it.
    fn lock(mut file: File, path: &Path, unsupported: &str) -> Result<Self, LockError> {
        let io = |e: std::io::Error| io_error(path, &e);
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                // Read without the lock: the holder may not have written its pid yet.
                let mut text = String::new();
                let pid = std::io::Read::read_to_string(&mut file, &mut text)
                    .ok()
                    .and_then(|_| text.trim().parse().ok());
                return Err(LockError::Busy {
                    path: path.to_path_buf(),
                    pid,
                });
            }
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(LockError::Io {
                    path: path.to_path_buf(),
                    message: format!("cannot lock it ({e}); {unsupported}"),
                });
            }
        }
        file.set_len(0).map_err(io)?;
        writeln!(file, "{}", std::process::id()).map_err(io)?;
        Ok(Self { file })
    }
}

fn io_error(path: &Path, e: &std::io::Error) -> LockError {
    LockError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

impl Drop for FileLock {
    fn drop(&mut self) {
        // Still held here: no pid of a process that is gone stays behind. Closing the file
        // releases the lock.
        let _ = self.file.set_len(0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_holder_at_a_time_and_a_dead_ones_file_blocks_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("lock");
        let held = FileLock::try_acquire(&path, "this").unwrap();
        let pid = std::process::id();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), format!("{pid}\n"));
        // flock is per open file: a second taker, even in this process, is refused.
        let e = FileLock::try_acquire(&path, "this").unwrap_err();
        assert!(
            matches!(e, LockError::Busy { pid: Some(p), .. } if p == pid),
            "{e}"
        );
        assert_eq!(
            e.to_string(),
            format!("{}: held by pid {pid}", path.display())
        );
        drop(held);
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "");
        // A file left by a killed process, its pid still in it: no one holds the lock.
        std::fs::write(&path, "4194999\n").unwrap();
        let _again = FileLock::try_acquire(&path, "this").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), format!("{pid}\n"));
    }

    #[test]
    fn an_existing_lock_file_only_is_taken_early() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("lock");
        assert!(
            FileLock::try_acquire_existing(&path, "this")
                .unwrap()
                .is_none()
        );
        assert!(!path.exists(), "created");
        // Under a file, not a folder: not there either.
        let file = dir.path().join("file");
        std::fs::write(&file, "x").unwrap();
        let under = FileLock::try_acquire_existing(&file.join("lock"), "this");
        assert!(under.unwrap().is_none());
        let held = FileLock::try_acquire(&path, "this").unwrap();
        let e = FileLock::try_acquire_existing(&path, "this").unwrap_err();
        assert!(matches!(e, LockError::Busy { .. }), "{e}");
        drop(held);
        let again = FileLock::try_acquire_existing(&path, "this").unwrap();
        assert!(again.is_some());
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            format!("{}\n", std::process::id())
        );
    }

    #[test]
    fn a_lock_file_that_cannot_be_made_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing").join("lock");
        let e = FileLock::try_acquire(&path, "this").unwrap_err();
        assert!(matches!(e, LockError::Io { .. }), "{e}");
        assert!(
            e.to_string().starts_with(&path.display().to_string()),
            "{e}"
        );
    }
}
