//! Files written whole or not at all. Each is written to `NAME.partial` beside it, flushed to
//! disk and renamed over `NAME`, so that a kill, a crash or a full disk leaves the old file or
//! the new one, never a cut-off one under the real name. A `.partial` left behind is never read
//! and is written over by the next attempt.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// The temporary name `path` is written under: `path` with `.partial` appended
/// (`run.json` → `run.json.partial`).
pub fn partial_name(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".partial");
    PathBuf::from(name)
}

/// Writes `bytes` to `path` atomically.
pub fn write(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_with(path, |w| w.write_all(bytes))
}

/// Writes `path` atomically with what `fill` writes into a buffered writer. When `fill` or
/// the writing fails, the `.partial` is removed (as far as it can be) and `path` is untouched.
pub fn write_with(
    path: &Path,
    fill: impl FnOnce(&mut BufWriter<File>) -> io::Result<()>,
) -> io::Result<()> {
    let partial = partial_name(path);
    let result = (|| {
        let mut out = BufWriter::new(File::create(&partial)?);
        fill(&mut out)?;
        let file = out.into_inner().map_err(io::IntoInnerError::into_error)?;
        file.sync_all()?;
        drop(file);
        std::fs::rename(&partial, path)
    })();
    if result.is_err() {
        // A full disk: the space the cut-off copy holds is given back.
        let _ = std::fs::remove_file(&partial);
    }
    result
}

/// Copies the file `from` to `to` atomically.
pub fn copy(from: &Path, to: &Path) -> io::Result<()> {
    let mut source = File::open(from)?;
    write_with(to, |w| io::copy(&mut source, w).map(drop))
}

/// Flushes a folder's entries (the renames into it) to disk. Best effort where the platform
/// cannot open a folder for this.
pub fn sync_dir(dir: &Path) -> io::Result<()> {
    match File::open(dir) {
        Ok(d) => d.sync_all(),
        // Windows cannot open a folder as a file; its renames are durable as they are.
        Err(_) if cfg!(windows) => Ok(()),
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_write_replaces_the_file_whole() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("run.json");
        write(&path, b"old").unwrap();
        write(&path, b"new contents").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new contents");
        assert!(!partial_name(&path).exists());
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_partial() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("model.tslda");
        write(&path, b"old").unwrap();
        let err = write_with(&path, |w| {
            w.write_all(b"half")?;
            Err(io::Error::other("disk full"))
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "disk full");
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert!(!partial_name(&path).exists());
    }

    /// /dev/full fails every write with ENOSPC, as a full disk does.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_copy_that_cannot_be_written_leaves_nothing_under_the_name() {
        let tmp = tempfile::tempdir().unwrap();
        let from = tmp.path().join("from");
        std::fs::write(&from, vec![7u8; 100_000]).unwrap();
        let to = tmp.path().join("to");
        std::os::unix::fs::symlink("/dev/full", partial_name(&to)).unwrap();
        let err = copy(&from, &to).unwrap_err();
        assert_eq!(err.raw_os_error(), Some(28), "{err}");
        assert!(!to.exists());
        copy(&from, &to).unwrap();
        assert_eq!(std::fs::read(&to).unwrap(), vec![7u8; 100_000]);
        sync_dir(tmp.path()).unwrap();
    }
}
