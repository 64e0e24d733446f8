//! Crash-safe storage of scenes in a corpus directory.
//!
//! The policy, so that a daemon killed at any instant never leaves a file that looks complete
//! but isn't:
//!
//! 1. A scene is written to `scenes/NNNNNN.scan.partial`, created exclusively, one whole record
//!    per `write` call. The scene format checksums every record, so a record torn by the kill is
//!    recognised and dropped by every reader.
//! 2. Records reach the OS at once, in order, written by the caller (a killed process loses
//!    nothing the kernel has). The file is fsynced every [`StoreOptions::sync_every_scans`]
//!    scans, which bounds what a power cut can take, on a thread of the scene's own: an fsync
//!    on an SD card can take hundreds of milliseconds, and the caller (the capture engine, on
//!    the one thread of the service's runtime) must go on reading the scanner and polling the
//!    hinge meanwhile. A sync that falls due while the last one still runs starts with the
//!    first scan written after that one ends.
//! 3. A failed write or sync fails the scene: the error is returned by the next
//!    [`SceneFile::append`] or by [`SceneFile::close`] (a sync's error arrives after the scans
//!    written while it ran), and the scene is left as it is, a `.partial` without a footer, for
//!    recovery to close as interrupted. Nothing written before the failure is removed.
//! 4. Closing waits for the sync in flight, then writes the footer, fsyncs, renames `.partial`
//!    to `.scan` and fsyncs the directory. Only a closed scene has the `.scan` name.
//!    [`Corpus::begin_scene`] (which fsyncs the directory) and [`SceneFile::close`] block until
//!    the disk is done: async callers run them on a blocking thread, as the engine does.
//! 5. On start-up, [`Corpus::recover`] turns every `.partial` left by a crash into a closed scene
//!    marked *interrupted* (cut back to its last intact record), or removes it when its header
//!    is torn, what a crash while writing it leaves (an empty file, part of the magic, the
//!    preamble and part of the header record: the cut-off kinds of
//!    [`HeaderDamage`](tiltscan_protocol::scene::HeaderDamage)). A `.partial` it cannot read for
//!    any other reason (not a scene file, a newer format version, a damaged header) is never
//!    deleted: it is renamed to `NNNNNN.scan.partial.unreadable` (`.unreadable.2`, `.3`, ...
//!    if that name is taken), a name nothing writes to, and its number stays in use.
//! 6. One writer per corpus: [`CorpusLock`] holds an exclusive lock on `corpus.lock` in the
//!    corpus directory for as long as the [`Corpus`] or any of its open scenes lives. A second
//!    daemon (or a `tiltscand capture`) pointed at the same directory is refused before it
//!    touches a file; without the lock its start-up recovery would close the first one's scene
//!    in flight while it is still being written. The lock is the kernel's (`flock`), so a
//!    killed daemon leaves no stale lock behind, only the file.

use std::fmt;
use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, mpsc};
use std::thread;

use tiltscan_protocol::corpus::{
    self, CORPUS_FILE, CorpusInfo, SCENES_DIR, SceneFileName, parse_scene_file_name,
};

/// The file in a corpus directory holding the number the next scene gets (one past the
/// highest ever given), so that numbers stay unique when scenes are moved off the robot.
/// Readers of the corpus do not need it.
pub const NEXT_SCENE_FILE: &str = "next_scene";
use tiltscan_protocol::scene::{
    HeaderError, RangeUnit, Record, ScanRecord, SceneError, SceneHeader, SceneOutcome, SceneReader,
    SceneWriteError, SceneWriter, Strategy, Tail,
};

/// A storage error, naming the file it concerns.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StoreError {
    /// A file-system operation failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// The existing `corpus.toml` cannot be used.
    #[error("{}: {reason}", path.display())]
    BadCorpus {
        /// The `corpus.toml`.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Another process holds the corpus's lock.
    #[error(
        "{}: the corpus is being written by another process{}; stop it, or capture into \
         another directory",
        path.display(),
        holder.map(|pid| format!(" (pid {pid})")).unwrap_or_default()
    )]
    Locked {
        /// The lock file.
        path: PathBuf,
        /// The process id the holder wrote into the lock file, if it could be read.
        holder: Option<u32>,
    },
    /// A record could not be encoded.
    #[error("{}: {source}", path.display())]
    Encode {
        /// The scene file.
        path: PathBuf,
        /// The underlying error.
        source: SceneWriteError,
    },
}

/// How a capture with `new` would differ from the corpus described by `old`, if it would.
fn mismatch(old: &CorpusInfo, new: &CorpusInfo) -> Option<String> {
    let field = |i: &CorpusInfo| {
        let f = &i.scanner.field;
        format!(
            "{} values {:.2}° apart from {:.2}°{}",
            f.count,
            f64::from(f.step_centideg) / 100.0,
            f64::from(f.first_centideg) / 100.0,
            if i.scanner.interlaced {
                ", interlaced"
            } else {
                ""
            }
        )
    };
    let coding = |i: &CorpusInfo| {
        let units = match i.scanner.units {
            RangeUnit::Centimetre => "cm",
            RangeUnit::Millimetre => "mm",
        };
        format!(
            "in {units}, measuring mode {:02X}h",
            i.scanner.measuring_mode
        )
    };
    let sweep = |i: &CorpusInfo| {
        let c = &i.capture;
        format!(
            "{} over {:.2}°..{:.2}° by {:.2}°",
            match c.strategy {
                Strategy::StepAndScan => "a step-and-scan",
                Strategy::ContinuousSweep => "a sweep",
            },
            c.pitch_from_rad.to_degrees(),
            c.pitch_to_rad.to_degrees(),
            c.pitch_step_rad.to_degrees()
        )
    };
    [
        ("scans have", field(old), field(new)),
        ("ranges are", coding(old), coding(new)),
        ("scenes are", sweep(old), sweep(new)),
    ]
    .into_iter()
    .find(|(_, a, b)| a != b)
    .map(|(what, a, b)| format!("the corpus's {what} {a}, this capture's {b}"))
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// How eagerly scene files are synced to stable storage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StoreOptions {
    /// Fsync the scene file after this many scans (0: only when the scene is closed).
    pub sync_every_scans: u32,
}

impl Default for StoreOptions {
    /// About once a second at the LMS291's 0.25° scan rate.
    fn default() -> Self {
        Self {
            sync_every_scans: 16,
        }
    }
}

/// Fsyncs a directory so that a rename or a new entry in it is durable.
pub fn sync_dir(dir: &Path) -> Result<(), StoreError> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io_err(dir))
}

/// Writes `bytes` to `path` atomically: a temporary file, fsync, rename, fsync the directory.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(".tmp");
    let tmp = dir.join(tmp_name);
    let mut f = File::create(&tmp).map_err(io_err(&tmp))?;
    f.write_all(bytes)
        .and_then(|()| f.sync_all())
        .map_err(io_err(&tmp))?;
    fs::rename(&tmp, path).map_err(io_err(path))?;
    sync_dir(dir)
}

/// The exclusive lock on a corpus directory: one writer at a time. Released when the last
/// [`Corpus`] clone and [`SceneFile`] holding it are dropped, or when the process dies.
#[derive(Debug)]
pub struct CorpusLock {
    root: PathBuf,
    // Held for its lock, which lives as long as the open file.
    file: File,
}

impl Drop for CorpusLock {
    fn drop(&mut self) {
        // Still held here, so no other holder's pid is cut: a corpus nobody writes names no
        // process. (A killed writer's pid stays, but its lock does not.)
        let _ = self.file.set_len(0);
    }
}

impl CorpusLock {
    /// Takes the lock of the corpus at `root` (created if needed), or fails at once with
    /// [`StoreError::Locked`] if another process (or another open of it in this one) holds it.
    /// Writes this process's id into the lock file, for the message the next one gets (best
    /// effort: a full disk must not keep the corpus from being opened).
    pub fn acquire(root: &Path) -> Result<Self, StoreError> {
        fs::create_dir_all(root).map_err(io_err(root))?;
        let path = root.join(corpus::LOCK_FILE);
        // Not truncated on open: the holder's pid stays readable until the lock is ours.
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io_err(&path))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => {
                let mut text = String::new();
                // The pid is only for the message: an unreadable one is left out.
                // At most a line's worth: `pid N` is all a lock file holds.
                let holder = (&mut file)
                    .take(64)
                    .read_to_string(&mut text)
                    .ok()
                    .and_then(|_| text.trim().strip_prefix("pid ")?.parse().ok());
                return Err(StoreError::Locked { path, holder });
            }
            Err(fs::TryLockError::Error(e)) => return Err(io_err(&path)(e)),
        }
        // The lock is the kernel's; the pid is only for the next one's message. On a full disk
        // it cannot be written, and the service must still start, so that `ctl status` can say
        // what is wrong.
        if let Err(e) = file
            .set_len(0)
            .and_then(|()| writeln!(file, "pid {}", std::process::id()))
        {
            tracing::warn!(path = %path.display(), %e, "cannot write the pid into the corpus lock");
        }
        Ok(Self {
            root: root.to_path_buf(),
            file,
        })
    }

    /// [`CorpusLock::acquire`] when the directory `root` exists; `None`, and nothing created,
    /// when it does not (nobody can be writing a corpus that is not there). For refusing a busy
    /// corpus before the devices are set up without leaving an empty directory behind when they
    /// fail: [`Corpus::open_or_create`] takes the lock of a new one.
    pub fn acquire_if_present(root: &Path) -> Result<Option<Self>, StoreError> {
        if root.is_dir() {
            Self::acquire(root).map(Some)
        } else {
            Ok(None)
        }
    }

    /// The corpus directory locked.
    pub fn root(&self) -> &Path {
        &self.root
    }
}

/// What [`Corpus::recover`] did with a scene left behind by a crash.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Recovered {
    /// Closed as interrupted, keeping this many scans.
    Closed {
        /// The closed scene file.
        path: PathBuf,
        /// The scans kept.
        scans: u32,
    },
    /// Removed: its header was torn, so not even that had reached the disk.
    Removed {
        /// The removed file.
        path: PathBuf,
    },
    /// Unreadable for another reason than a crash (not a scene file, a newer format version, a
    /// damaged header): renamed, never deleted, its number kept in use.
    SetAside {
        /// The `.partial` file as it was found.
        path: PathBuf,
        /// Its new name, `NNNNNN.scan.partial.unreadable[.K]`.
        to: PathBuf,
        /// Why it cannot be read.
        reason: String,
    },
}

/// What a `.partial` that cannot be read is renamed to (then `.2`, `.3`, ... if taken).
pub const UNREADABLE_SUFFIX: &str = ".unreadable";

/// The scene number of a `NNNNNN.scan.partial.unreadable[.K]` name.
fn parse_unreadable_name(name: &str) -> Option<u64> {
    let (stem, rest) = name.split_once(UNREADABLE_SUFFIX)?;
    if !(rest.is_empty()
        || rest
            .strip_prefix('.')
            .is_some_and(|k| !k.is_empty() && k.bytes().all(|b| b.is_ascii_digit())))
    {
        return None;
    }
    match parse_scene_file_name(stem)? {
        SceneFileName::Partial(n) => Some(n),
        SceneFileName::Closed(_) => None,
    }
}

/// What [`Corpus::with_sync_hook`] runs before each fsync of a scene file.
type SyncHook = Arc<dyn Fn(&Path) -> io::Result<()> + Send + Sync>;

#[derive(Clone, Default)]
struct Hook(Option<SyncHook>);

impl fmt::Debug for Hook {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(if self.0.is_some() { "Hook(..)" } else { "None" })
    }
}

impl Hook {
    /// Runs the hook, then syncs `file` (its data only, or `all` of it).
    fn sync(&self, path: &Path, file: &File, all: bool) -> Result<(), StoreError> {
        let synced = match &self.0 {
            Some(hook) => hook(path),
            None => Ok(()),
        }
        .and_then(|()| {
            if all {
                file.sync_all()
            } else {
                file.sync_data()
            }
        });
        synced.map_err(|e| StoreError::Io {
            path: path.to_path_buf(),
            source: io::Error::new(e.kind(), format!("fsync: {e}")),
        })
    }
}

/// A corpus directory opened for writing.
#[derive(Debug, Clone)]
pub struct Corpus {
    root: PathBuf,
    scenes: PathBuf,
    options: StoreOptions,
    hook: Hook,
    lock: Arc<CorpusLock>,
}

impl Corpus {
    /// Opens the corpus at `root`, creating it (and its `corpus.toml`) if needed, and takes its
    /// lock ([`CorpusLock::acquire`]). An existing `corpus.toml` is kept as it is: it describes
    /// the corpus, the scene headers describe each scene.
    pub fn open_or_create(
        root: &Path,
        info: &CorpusInfo,
        options: StoreOptions,
    ) -> Result<Self, StoreError> {
        Self::open_locked(CorpusLock::acquire(root)?, info, options)
    }

    /// [`Corpus::open_or_create`] with a lock taken earlier, so that a program can find out
    /// that the corpus is busy before it sets up the devices whose description `info` is.
    pub fn open_locked(
        lock: CorpusLock,
        info: &CorpusInfo,
        options: StoreOptions,
    ) -> Result<Self, StoreError> {
        let root = lock.root().to_path_buf();
        let root = root.as_path();
        let scenes = root.join(SCENES_DIR);
        fs::create_dir_all(&scenes).map_err(io_err(&scenes))?;
        let info_path = root.join(CORPUS_FILE);
        match fs::read_to_string(&info_path) {
            Ok(text) => {
                let existing = CorpusInfo::from_toml(&text).map_err(|e| StoreError::BadCorpus {
                    path: info_path.clone(),
                    reason: e.to_string(),
                })?;
                // corpus.toml describes every scene in the corpus; scenes of another variant or
                // sweep would make it lie.
                if let Some(reason) = mismatch(&existing, info) {
                    return Err(StoreError::BadCorpus {
                        path: info_path,
                        reason: format!("{reason}; capture into another directory"),
                    });
                }
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                let text = info.to_toml().map_err(|e| StoreError::BadCorpus {
                    path: info_path.clone(),
                    reason: e.to_string(),
                })?;
                write_atomically(&info_path, text.as_bytes())?;
            }
            Err(e) => return Err(io_err(&info_path)(e)),
        }
        sync_dir(root)?;
        Ok(Self {
            root: root.to_path_buf(),
            scenes,
            options,
            hook: Hook::default(),
            lock: Arc::new(lock),
        })
    }

    /// Runs `hook` with the file's path before every fsync of a scene file, on the thread that
    /// syncs (the scene's sync thread, or the one closing it); an error it returns is the
    /// fsync's. For tests: a card whose fsyncs hang or fail.
    pub fn with_sync_hook(
        mut self,
        hook: impl Fn(&Path) -> io::Result<()> + Send + Sync + 'static,
    ) -> Self {
        self.hook = Hook(Some(Arc::new(hook)));
        self
    }

    /// The corpus directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    fn scene_files(&self) -> Result<Vec<(SceneFileName, PathBuf)>, StoreError> {
        let mut out = Vec::new();
        for entry in fs::read_dir(&self.scenes).map_err(io_err(&self.scenes))? {
            let entry = entry.map_err(io_err(&self.scenes))?;
            if let Some(name) = entry.file_name().to_str().and_then(parse_scene_file_name) {
                out.push((name, entry.path()));
            }
        }
        out.sort();
        Ok(out)
    }

    /// The number the next scene gets: one past the highest number in use, closed, partial or
    /// set aside as unreadable, and never below the corpus's [`NEXT_SCENE_FILE`], so that
    /// scenes moved off the robot (to free its disk) do not have their numbers given again.
    /// Reads the whole `scenes/` directory once (25 ms for 100,000 scenes, measured on the
    /// development machine in a release build): call it off the runtime thread.
    pub fn next_scene_number(&self) -> Result<u64, StoreError> {
        let mut present = 0;
        for entry in fs::read_dir(&self.scenes).map_err(io_err(&self.scenes))? {
            let entry = entry.map_err(io_err(&self.scenes))?;
            let Some(name) = entry.file_name().to_str().map(str::to_owned) else {
                continue;
            };
            let number = parse_scene_file_name(&name)
                .map(|n| n.number())
                .or_else(|| parse_unreadable_name(&name));
            if let Some(n) = number {
                present = present.max(n.saturating_add(1));
            }
        }
        Ok(present.max(self.recorded_next()?.unwrap_or(0)))
    }

    /// The number [`NEXT_SCENE_FILE`] holds, if the file is there.
    fn recorded_next(&self) -> Result<Option<u64>, StoreError> {
        let path = self.root.join(NEXT_SCENE_FILE);
        match fs::read_to_string(&path) {
            Ok(text) => text
                .trim()
                .parse::<u64>()
                .map(Some)
                .map_err(|_| StoreError::BadCorpus {
                    path: path.clone(),
                    reason: format!(
                        "{:?} is not a scene number (the number the next scene gets); put the \
                         number one past the highest scene ever captured here, or remove the \
                         file if no scene was ever moved away",
                        text.trim()
                    ),
                }),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(io_err(&path)(e)),
        }
    }

    /// Records that `number` is taken: [`NEXT_SCENE_FILE`] becomes `number + 1` if that is
    /// higher, by a rename, so the file always holds one whole number. Not fsynced: until the
    /// kernel writes it, the scene file itself keeps its number in use.
    fn record_taken(&self, number: u64) -> Result<(), StoreError> {
        let next = number.saturating_add(1);
        if self.recorded_next()?.is_some_and(|n| n >= next) {
            return Ok(());
        }
        let path = self.root.join(NEXT_SCENE_FILE);
        let tmp = self.root.join(format!("{NEXT_SCENE_FILE}.tmp"));
        fs::write(&tmp, format!("{next}\n")).map_err(io_err(&tmp))?;
        fs::rename(&tmp, &path).map_err(io_err(&path))
    }

    /// Closes or removes every `.partial` scene left by a crash. Call before capturing.
    pub fn recover(&self) -> Result<Vec<Recovered>, StoreError> {
        let mut done = Vec::new();
        for (name, path) in self.scene_files()? {
            if let SceneFileName::Partial(n) = name {
                done.push(self.recover_one(n, &path)?);
            }
        }
        Ok(done)
    }

    fn recover_one(&self, n: u64, path: &Path) -> Result<Recovered, StoreError> {
        let file = File::open(path).map_err(io_err(path))?;
        let mut reader = match SceneReader::open(io::BufReader::new(file)) {
            Ok(r) => r,
            Err(HeaderError {
                error: SceneError::Io { source, .. },
                ..
            }) => return Err(io_err(path)(source)),
            // Removed only when cut off inside its header (nothing, part of the magic, the
            // preamble, part of the header record): what a crash while writing it leaves, with
            // nothing of the scene's to lose. Lost blocks (only zero bytes, a bad checksum or
            // length) may be a crash's doing, or not: kept, like anything else not written by
            // a crashed writer of this format.
            Err(HeaderError {
                damage: Some(damage),
                ..
            }) if damage.is_cut_off() => {
                fs::remove_file(path).map_err(io_err(path))?;
                sync_dir(&self.scenes)?;
                return Ok(Recovered::Removed {
                    path: path.to_path_buf(),
                });
            }
            Err(HeaderError { error, .. }) => {
                let to = self.set_aside(path)?;
                return Ok(Recovered::SetAside {
                    path: path.to_path_buf(),
                    to,
                    reason: error.to_string(),
                });
            }
        };
        let mut scans = 0u32;
        let mut footer = None;
        while let Some(rec) = reader.next_record() {
            match rec {
                Record::Scan(_) => scans += 1,
                Record::Footer(f) => footer = Some(f),
            }
        }
        let keep = reader.offset();
        let why = match reader.tail() {
            Some(Tail::Truncated { offset, reason }) => {
                format!(
                    "the capture stopped without closing the scene; cut at byte {offset}: {reason}"
                )
            }
            _ => "the capture stopped without closing the scene".to_string(),
        };
        drop(reader);
        let mut file = OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(io_err(path))?;
        file.set_len(keep).map_err(io_err(path))?;
        if footer.is_none() {
            io::Seek::seek(&mut file, io::SeekFrom::End(0)).map_err(io_err(path))?;
            file = SceneWriter::resume(file, scans)
                .finish(now_wall_ns(), SceneOutcome::Interrupted { reason: why })
                .map_err(|source| StoreError::Encode {
                    path: path.to_path_buf(),
                    source,
                })?;
        }
        file.sync_all().map_err(io_err(path))?;
        let closed = self.scenes.join(corpus::scene_file_name(n));
        fs::rename(path, &closed).map_err(io_err(&closed))?;
        sync_dir(&self.scenes)?;
        Ok(Recovered::Closed {
            path: closed,
            scans,
        })
    }

    /// Renames an unreadable `.partial` to the first free `.unreadable[.K]` name beside it.
    fn set_aside(&self, path: &Path) -> Result<PathBuf, StoreError> {
        let mut base = path.file_name().unwrap_or_default().to_os_string();
        base.push(UNREADABLE_SUFFIX);
        let mut k = 1u32;
        let to = loop {
            let mut name = base.clone();
            if k > 1 {
                name.push(format!(".{k}"));
            }
            let to = self.scenes.join(name);
            // One daemon writes a corpus, so nothing creates the name between this look and the
            // rename; never overwriting what an earlier recovery set aside is what matters.
            match fs::symlink_metadata(&to) {
                Err(e) if e.kind() == io::ErrorKind::NotFound => break to,
                Err(e) => return Err(io_err(&to)(e)),
                Ok(_) => k += 1,
            }
        };
        fs::rename(path, &to).map_err(io_err(&to))?;
        sync_dir(&self.scenes)?;
        Ok(to)
    }

    /// Starts scene `header.scene` as a `.partial` file, writes its header and fsyncs the
    /// directory (blocking: see the module's point 4), and starts its sync thread.
    pub fn begin_scene(&self, header: &SceneHeader) -> Result<SceneFile, StoreError> {
        let partial = self.scenes.join(corpus::partial_file_name(header.scene));
        let closed = self.scenes.join(corpus::scene_file_name(header.scene));
        if closed.exists() {
            return Err(io_err(&closed)(io::Error::new(
                io::ErrorKind::AlreadyExists,
                "scene already exists",
            )));
        }
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&partial)
            .map_err(io_err(&partial))?;
        let syncer = file
            .try_clone()
            .and_then(|f| Syncer::spawn(f, partial.clone(), self.hook.clone()))
            .map_err(io_err(&partial))?;
        let writer = SceneWriter::new(Flushing(BufWriter::new(file)), header).map_err(|e| {
            StoreError::Encode {
                path: partial.clone(),
                source: e,
            }
        })?;
        sync_dir(&self.scenes)?;
        self.record_taken(header.scene)?;
        Ok(SceneFile {
            writer,
            partial,
            closed,
            dir: self.scenes.clone(),
            sync_every: self.options.sync_every_scans,
            since_sync: 0,
            syncer,
            hook: self.hook.clone(),
            failed: false,
            _lock: Arc::clone(&self.lock),
        })
    }
}

/// A `BufWriter` that hands every record to the OS as soon as it is written, so a killed
/// process loses at most the record it was writing.
#[derive(Debug)]
struct Flushing(BufWriter<File>);

impl Write for Flushing {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0.write(buf)
    }

    fn write_all(&mut self, buf: &[u8]) -> io::Result<()> {
        self.0.write_all(buf)?;
        self.0.flush()
    }

    fn flush(&mut self) -> io::Result<()> {
        self.0.flush()
    }
}

/// The wall clock in nanoseconds since the Unix epoch (0 if the clock is before it).
pub fn now_wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// The thread that fsyncs a scene file while it is written, through a file handle of its own
/// (a duplicate of the writer's), so that the writer never waits for the disk.
#[derive(Debug)]
struct Syncer {
    /// One request at a time; dropped to end the thread.
    requests: Option<mpsc::SyncSender<()>>,
    results: mpsc::Receiver<Result<(), StoreError>>,
    thread: Option<thread::JoinHandle<()>>,
    in_flight: bool,
}

fn sync_thread_gone(path: &Path) -> StoreError {
    io_err(path)(io::Error::other("fsync: the scene's sync thread stopped"))
}

impl Syncer {
    fn spawn(file: File, path: PathBuf, hook: Hook) -> io::Result<Self> {
        let (requests, wanted) = mpsc::sync_channel::<()>(1);
        let (done, results) = mpsc::channel();
        let thread = thread::Builder::new()
            .name("scene-sync".into())
            .spawn(move || {
                for () in wanted {
                    let synced = hook.sync(&path, &file, false);
                    let failed = synced.is_err();
                    if done.send(synced).is_err() || failed {
                        return;
                    }
                }
            })?;
        Ok(Self {
            requests: Some(requests),
            results,
            thread: Some(thread),
            in_flight: false,
        })
    }

    /// Whether a sync is still running; the error of the one that ran, if it failed.
    fn busy(&mut self, path: &Path) -> Result<bool, StoreError> {
        if self.in_flight {
            match self.results.try_recv() {
                Ok(synced) => {
                    self.in_flight = false;
                    synced?;
                }
                Err(mpsc::TryRecvError::Empty) => {}
                Err(mpsc::TryRecvError::Disconnected) => return Err(sync_thread_gone(path)),
            }
        }
        Ok(self.in_flight)
    }

    /// Starts a sync of everything written so far; only when none is running.
    fn start(&mut self, path: &Path) -> Result<(), StoreError> {
        match self.requests.as_ref().map(|r| r.try_send(())) {
            Some(Ok(())) => {
                self.in_flight = true;
                Ok(())
            }
            _ => Err(sync_thread_gone(path)),
        }
    }

    /// Waits for the sync in flight and ends the thread; the sync's error, if it failed.
    fn finish(mut self, path: &Path) -> Result<(), StoreError> {
        self.requests = None;
        let synced = if self.in_flight {
            self.results
                .recv()
                .unwrap_or_else(|_| Err(sync_thread_gone(path)))
        } else {
            Ok(())
        };
        let ended = match self.thread.take().map(thread::JoinHandle::join) {
            Some(Err(_)) => Err(sync_thread_gone(path)),
            _ => Ok(()),
        };
        synced.and(ended)
    }
}

/// A scene being written.
#[derive(Debug)]
pub struct SceneFile {
    writer: SceneWriter<Flushing>,
    partial: PathBuf,
    closed: PathBuf,
    dir: PathBuf,
    sync_every: u32,
    since_sync: u32,
    syncer: Syncer,
    hook: Hook,
    /// A write or sync failed: the scene takes nothing more and is never closed.
    failed: bool,
    /// The corpus stays locked while one of its scenes is open.
    _lock: Arc<CorpusLock>,
}

impl SceneFile {
    /// Appends one scan: written to the OS before this returns, fsynced in the background. An
    /// error (this write's, or a background sync's that failed since the last call) fails the
    /// scene for good; see the module's point 3.
    pub fn append(&mut self, scan: &ScanRecord) -> Result<(), StoreError> {
        if self.failed {
            return Err(self.earlier_failure());
        }
        let appended = self.write_and_sync(scan);
        self.failed = appended.is_err();
        appended
    }

    fn write_and_sync(&mut self, scan: &ScanRecord) -> Result<(), StoreError> {
        let busy = self.syncer.busy(&self.partial)?;
        self.writer
            .write_scan(scan)
            .map_err(|source| StoreError::Encode {
                path: self.partial.clone(),
                source,
            })?;
        self.since_sync = self.since_sync.saturating_add(1);
        if self.sync_every > 0 && self.since_sync >= self.sync_every && !busy {
            self.syncer.start(&self.partial)?;
            self.since_sync = 0;
        }
        Ok(())
    }

    fn earlier_failure(&self) -> StoreError {
        io_err(&self.partial)(io::Error::other(
            "an earlier write or fsync of this scene failed; it is left as .partial",
        ))
    }

    /// The number of scans written.
    pub fn scans(&self) -> u32 {
        self.writer.scans()
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.partial
    }

    /// Waits for the sync in flight, writes the footer, syncs, and gives the scene its final
    /// name; returns that name. Blocks until the disk is done. After a failed write or sync
    /// (this close's or an earlier one's) the scene is left as `.partial`, and if the failure
    /// came before the footer, without one.
    pub fn close(self, outcome: SceneOutcome) -> Result<PathBuf, StoreError> {
        if self.failed {
            return Err(self.earlier_failure());
        }
        let Self {
            writer,
            partial,
            closed,
            dir,
            syncer,
            hook,
            ..
        } = self;
        syncer.finish(&partial)?;
        let sink = writer
            .finish(now_wall_ns(), outcome)
            .map_err(|source| StoreError::Encode {
                path: partial.clone(),
                source,
            })?;
        let file = sink
            .0
            .into_inner()
            .map_err(|e| io_err(&partial)(e.into_error()))?;
        hook.sync(&partial, &file, true)?;
        drop(file);
        fs::rename(&partial, &closed).map_err(io_err(&closed))?;
        sync_dir(&dir)?;
        Ok(closed)
    }
}
