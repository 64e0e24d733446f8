//! `sweep`: the thesis's parameter study (§5.3) over one prepared corpus.
//!
//! The grid is every combination of a feature setting (spin-image type, support distance,
//! raster resolution, discretisation levels) with every LDA prior pair (alpha, beta); each
//! feature setting is also clustered hierarchically with the three linkages. The thesis's grid
//! ([`Grid::thesis`]) has 2 × 5 × 4 × 11 = 440 feature settings and 440 × 7 × 7 = 21,560 LDA
//! runs.
//!
//! - The corpus is prepared once (background, segments, normals); the words of each feature
//!   setting are computed once and cached in `sweep/features/` as LDA-C, so a resumed sweep
//!   does not compute them again.
//! - Runs go in parallel over the rayon pool (each LDA run single-threaded, seeded with the
//!   run's seed, so a row does not depend on the order or the number of threads). A grid's
//!   `seeds` repeats every LDA run once per seed (the rows record theirs); without it each
//!   run takes the `--config` seed.
//! - Every finished run is appended to `sweep/results.jsonl` as one [`SweepRow`] and flushed;
//!   a sweep started again on the same folder skips the rows already there. A last line cut
//!   off by a kill is dropped and redone, with a warning naming the file and the line. Before
//!   any work the rows there are checked as `report` checks them ([`crate::report`]): a row
//!   that is not a run of the grid, or a second row for a run, is refused with its line.
//! - `--shard I/N` takes the feature settings whose index in grid order is `I − 1` modulo `N`
//!   (with all their runs), so shards share no feature computation; [`merge`] joins the shards'
//!   folders into one, in grid order.
//! - The default run beside a sweep (the whole method at the thesis's settings, for the report;
//!   written by `tiltscan-learn sweep`, not by [`sweep`]) is written once per sweep: by a whole
//!   sweep, and of a sharded one by shard 1/N only ([`writes_default_run`]); [`merge`] copies it
//!   from whichever shard folder has it (the lowest shard; a folder of a version before this one
//!   has one in every shard), and [`merge_with_run`] refuses a merge that would have none.
//!
//! - One process at a time writes into a sweep folder: [`sweep`] and [`merge`] hold its
//!   [`SweepLock`] (an advisory lock on `sweep/lock`, released when the process ends), and a
//!   second one is refused ([`SweepError::Busy`]), naming the folder and the holder's pid.
//!
//! `sweep/sweep.json` records the corpus (a fingerprint of its scene files, and one of the
//! truth its rows are scored against), the grid, the fixed settings (LDA's, the stop words,
//! and the `--config`'s background, segmentation, normals and topics) and the shard: a folder
//! is resumed only by the same sweep, and a `run.json` in it must be a run of the same segments
//! ([`check_out`]).

use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::fs::OpenOptions;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::hclust;
use crate::lda::{self, LdaParams};
use crate::ldac::{self, Document};
use crate::lockfile::{FileLock, LockError};
use crate::method::{self, LINKAGES, MethodError, Prepared};
use crate::report::data::{DamagedScene, RunData, SweepRow};
use crate::run::RunConfig;
use crate::spin::{SpinKind, SpinParams};

/// The sweep's folder inside the output folder (where `report` looks for it).
pub const SWEEP_DIR: &str = "sweep";
/// The results file in [`SWEEP_DIR`].
pub const RESULTS_FILE: &str = "results.jsonl";
/// The record of what the sweep is, in [`SWEEP_DIR`].
pub const SPEC_FILE: &str = "sweep.json";
/// The run beside the sweep (written by `run`, or by `sweep` as its default run: by a whole
/// sweep, and by shard 1/N of a sharded one; [`writes_default_run`]).
pub const RUN_FILE: &str = "run.json";
/// The cached words of each feature setting, in [`SWEEP_DIR`].
pub const FEATURES_DIR: &str = "features";
/// The lock file in [`SWEEP_DIR`] ([`SweepLock`]): whoever holds its lock is the one process
/// writing into the folder, and its process id is in it.
pub const LOCK_FILE: &str = "lock";

/// Why a sweep could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    /// The grid file is unreadable or has an unknown key or a bad value.
    #[error("{}: {message}", path.display())]
    Grid {
        /// The file (or `thesis grid`).
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// `--shard` is not `I/N` with 1 ≤ I ≤ N.
    #[error("--shard {0:?}: expected I/N with 1 <= I <= N, e.g. 3/8")]
    Shard(String),
    /// A file of the sweep could not be read or written.
    #[error("{}: {message}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A line of a results file is not a sweep row.
    #[error("{}: line {line}: {message}", path.display())]
    Results {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The folder holds another sweep.
    #[error(
        "{}: this folder holds another sweep ({message}); use a new --out or remove the folder",
        path.display()
    )]
    OtherSweep {
        /// The spec file.
        path: PathBuf,
        /// What differs.
        message: String,
    },
    /// `run` into a folder holding a sweep of other segments (other background or
    /// segmentation settings): written there, the run would stop the sweep from resuming and
    /// mix into its report.
    #[error(
        "{}: this folder holds a sweep of other segments ({message}); a run written here would \
         stop that sweep from resuming and mix into its report: use another --out, or the \
         sweep's [background] and [segment] settings",
        path.display()
    )]
    SweepOfOtherSegments {
        /// The sweep's spec file.
        path: PathBuf,
        /// What differs.
        message: String,
    },
    /// The folder holds a run (`run.json`) of other segments: another corpus, or other
    /// background, segmentation or normal settings.
    #[error(
        "{}: this folder holds a run of another corpus or of other [background]/[segment] \
         settings ({message}); use a new --out or remove the folder",
        path.display()
    )]
    OtherRun {
        /// The run file.
        path: PathBuf,
        /// What differs.
        message: String,
    },
    /// The folder's `run.json` is not a run: cut off or damaged. This version writes it last
    /// and whole ([`crate::run::write`]); one written before could be cut off by a kill or a
    /// full disk.
    #[error(
        "{}: not a whole run ({message}): cut off or damaged; remove it and {} (or use a new \
         --out)",
        path.display(),
        if *default_run {
            "the sweep writes the default run again"
        } else {
            "the shard goes on without it (of a sharded sweep only shard 1 writes the default run)"
        }
    )]
    UnreadableRun {
        /// The run file.
        path: PathBuf,
        /// What the JSON parser found.
        message: String,
        /// Whether the sweep writes the default run into the folder ([`writes_default_run`]):
        /// not in the folder of shard 2..N (one written by an earlier version has a run).
        default_run: bool,
    },
    /// Another process (a sweep or `sweep merge`) holds the folder's [`SweepLock`].
    #[error(
        "{}: another sweep or sweep merge{} is writing into this folder; let it finish or stop \
         it, or use another --out",
        dir.display(),
        pid.map_or_else(String::new, |p| format!(" (pid {p})"))
    )]
    Busy {
        /// The sweep folder (`OUT/sweep`).
        dir: PathBuf,
        /// The process holding the lock, as it wrote it into the lock file; `None` when the
        /// file does not say (yet).
        pid: Option<u32>,
    },
    /// Merging found shards missing, repeated or from different sweeps.
    #[error("merge: {0}")]
    Merge(String),
    /// [`merge_with_run`] found no default run to put beside the merged sweep: none in the
    /// shard folders (of a sharded sweep only shard 1/N writes it) and none in `--out`.
    #[error(
        "merge: no default run (run.json) for the merged sweep's report: shard 1/{count} ({}) \
         has none, nor has any other shard folder or {}; of a sharded sweep only shard 1 writes \
         it, before its first run. Run shard 1 again (tiltscan-learn sweep {corpus} --out {} \
         --shard 1/{count}, with the same --grid and --config: its runs are done, so it only \
         writes the default run), then merge again",
        first.display(),
        out.display(),
        first.display()
    )]
    NoDefaultRun {
        /// Shard 1's folder.
        first: PathBuf,
        /// The number of shards.
        count: usize,
        /// The corpus, as the sweep recorded it.
        corpus: String,
        /// The merge's output folder.
        out: PathBuf,
    },
    /// The corpus has nothing to score against: no ground truth, or only background segments
    /// (the second field says which).
    #[error("{0}: a sweep scores every run against the truth, and there is nothing to score: {1}")]
    NoTruth(String, String),
    /// The method failed.
    #[error(transparent)]
    Method(#[from] MethodError),
    /// The run beside the sweep could not be written, or another process is writing one
    /// ([`crate::run::RunLock`]).
    #[error(transparent)]
    Run(#[from] crate::run::RunError),
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> SweepError + '_ {
    move |e| SweepError::Io {
        path: path.to_path_buf(),
        message: if e.kind() == std::io::ErrorKind::StorageFull {
            // Every row and cache written so far is whole (appended and flushed, or renamed
            // into place), and a sweep started again resumes after them.
            format!(
                "{e}: the disk is full; free space and run the same command again (a sweep \
                 resumes after the runs written so far, which are kept)"
            )
        } else {
            e.to_string()
        },
    }
}

/// The exclusive right to write into `OUT/sweep/`: an advisory lock (`flock`) on
/// `OUT/sweep/lock` ([`LOCK_FILE`]), held by [`sweep`] and [`merge`] while they read and write
/// the folder, so that two processes never append to (or truncate, or replace) one
/// `results.jsonl`. The operating system releases the lock when the process ends, however it
/// ends: a lock file left by a killed sweep blocks nothing. The file itself stays (removing it
/// would let a third process lock a new file while a second still waits on the old one); while
/// held it holds the holder's process id, for the message of [`SweepError::Busy`].
#[derive(Debug)]
pub struct SweepLock {
    _lock: FileLock,
    out: PathBuf,
}

impl SweepLock {
    /// Takes the lock of the sweep folder of the output folder `out`, creating `out/sweep/` and
    /// the lock file when missing; [`SweepError::Busy`] when another process holds it. Held
    /// until the value is dropped.
    pub fn acquire(out: &Path) -> Result<Self, SweepError> {
        let dir = out.join(SWEEP_DIR);
        std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
        let lock = FileLock::try_acquire(
            &dir.join(LOCK_FILE),
            "a sweep needs a file system with file locks (flock), so that two sweeps never write \
             into one folder",
        )
        .map_err(|e| match e {
            LockError::Busy { pid, .. } => SweepError::Busy { dir, pid },
            LockError::Io { path, message } => SweepError::Io { path, message },
        })?;
        Ok(Self {
            _lock: lock,
            out: out.to_path_buf(),
        })
    }

    /// [`SweepLock::acquire`] when `out/sweep/` exists; `None` (and nothing created) when it
    /// does not. For refusing a second sweep early, before anything is written.
    pub fn acquire_if_present(out: &Path) -> Result<Option<Self>, SweepError> {
        if out.join(SWEEP_DIR).is_dir() {
            Self::acquire(out).map(Some)
        } else {
            Ok(None)
        }
    }

    /// The output folder whose `sweep/` this lock is of.
    pub fn out(&self) -> &Path {
        &self.out
    }
}

/// The parameter grid. In a `--grid` TOML file every key is optional and defaults to the
/// thesis's values; unknown keys are refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Grid {
    /// Spin-image types (1, 2).
    pub types: Vec<u8>,
    /// Support distances in metres.
    pub supports: Vec<f64>,
    /// Raster resolutions k (k × k bins).
    pub rasters: Vec<usize>,
    /// Discretisation levels v.
    pub levels: Vec<usize>,
    /// LDA document-topic priors.
    pub alphas: Vec<f64>,
    /// LDA topic-word priors.
    pub betas: Vec<f64>,
    /// Also cluster each feature setting hierarchically (single, average, complete).
    pub linkages: bool,
    /// Stop-word thresholds (`[features] max_document_frequency` of `run`): each feature
    /// setting is taken once per value, dropping the words found in more than that fraction
    /// of the segments; 1 keeps every word (the thesis). Empty (the default): the `--config`
    /// value (0.7 unless set), and rows without a threshold.
    #[serde(
        skip_serializing_if = "Vec::is_empty",
        deserialize_with = "given_non_empty"
    )]
    pub max_document_frequencies: Vec<f64>,
    /// LDA seeds: every LDA run is repeated once per seed. Empty (the default): one run per
    /// prior pair, with the `--config` seed, and rows without a seed.
    #[serde(
        skip_serializing_if = "Vec::is_empty",
        deserialize_with = "given_non_empty"
    )]
    pub seeds: Vec<u64>,
}

/// A list whose absence means something (the `--config` value): given, it must hold a value,
/// or `seeds = []` would quietly run as if the key were left out.
fn given_non_empty<'de, D, T>(deserializer: D) -> Result<Vec<T>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de>,
{
    let values = Vec::<T>::deserialize(deserializer)?;
    if values.is_empty() {
        return Err(serde::de::Error::custom(
            "empty; give at least one value, or leave the key out for the --config value",
        ));
    }
    Ok(values)
}

impl Default for Grid {
    fn default() -> Self {
        Self::thesis()
    }
}

impl Grid {
    /// The thesis's grid (§5.3): types 1 and 2; support 0.1–0.5 m; rasters 3, 4, 5, 7; 11
    /// levels from 2 to 94 (about 1.47 apart, with the values the thesis names: 2, 3, 6, 9, 13,
    /// 27, 42, 63, 94); alpha and beta from 0.0125 to 0.8 in 7 doublings (0.025 and 0.05, the
    /// thesis's recommendation, among them).
    pub fn thesis() -> Self {
        let priors = vec![0.0125, 0.025, 0.05, 0.1, 0.2, 0.4, 0.8];
        Self {
            types: vec![1, 2],
            supports: vec![0.1, 0.2, 0.3, 0.4, 0.5],
            rasters: vec![3, 4, 5, 7],
            levels: vec![2, 3, 4, 6, 9, 13, 19, 27, 42, 63, 94],
            alphas: priors.clone(),
            betas: priors,
            linkages: true,
            max_document_frequencies: Vec::new(),
            seeds: Vec::new(),
        }
    }

    /// Reads a grid file.
    pub fn read(path: &Path) -> Result<Self, SweepError> {
        let text = std::fs::read_to_string(path).map_err(|e| SweepError::Grid {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let grid: Self = toml::from_str(&text).map_err(|e| SweepError::Grid {
            path: path.to_path_buf(),
            message: crate::run::toml_message(&e),
        })?;
        grid.validate().map_err(|message| SweepError::Grid {
            path: path.to_path_buf(),
            message,
        })?;
        Ok(grid)
    }

    /// Checks every value, naming the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        let lists = [
            ("types", self.types.len()),
            ("supports", self.supports.len()),
            ("rasters", self.rasters.len()),
            ("levels", self.levels.len()),
            ("alphas", self.alphas.len()),
            ("betas", self.betas.len()),
        ];
        if let Some((name, _)) = lists.iter().find(|(_, n)| *n == 0) {
            return Err(format!("{name}: empty; give at least one value"));
        }
        // Each list's values on their own first, named by the list (`types: 3 is not ...`),
        // then the settings they make together.
        if let Some(t) = self
            .types
            .iter()
            .find(|t| SpinKind::from_number(**t).is_none())
        {
            return Err(format!("types: {t} is not a spin-image type (1 or 2)"));
        }
        for (name, bad) in [
            (
                "supports",
                self.supports.iter().find_map(|&s| {
                    SpinParams::new(SpinKind::Angles, s, 3, 13)
                        .err()
                        .map(|e| (s.to_string(), e))
                }),
            ),
            (
                "rasters",
                self.rasters.iter().find_map(|&r| {
                    SpinParams::new(SpinKind::Angles, 0.2, r, 13)
                        .err()
                        .map(|e| (r.to_string(), e))
                }),
            ),
            (
                "levels",
                self.levels.iter().find_map(|&v| {
                    SpinParams::new(SpinKind::Angles, 0.2, 3, v)
                        .err()
                        .map(|e| (v.to_string(), e))
                }),
            ),
        ] {
            if let Some((value, e)) = bad {
                return Err(format!("{name}: {value}: {e}"));
            }
        }
        for set in self.feature_sets() {
            set.spin().map_err(|e| format!("{set}: {e}"))?;
        }
        for (name, values) in [("alphas", &self.alphas), ("betas", &self.betas)] {
            if let Some(v) = values.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(format!("{name}: {v} is not a positive number"));
            }
        }
        if let Some(v) = self
            .max_document_frequencies
            .iter()
            .find(|v| !(**v > 0.0 && **v <= 1.0))
        {
            return Err(format!(
                "max_document_frequencies: {v} is not in (0, 1] (1 keeps every word)"
            ));
        }
        // The first value given a second time, by list.
        fn repeat<T: std::fmt::Display, K: Eq + std::hash::Hash>(
            values: &[T],
            key: impl Fn(&T) -> K,
        ) -> Option<String> {
            let mut seen = HashSet::new();
            values
                .iter()
                .find(|v| !seen.insert(key(v)))
                .map(ToString::to_string)
        }
        let bits = |x: &f64| x.to_bits();
        let repeated = [
            ("types", repeat(&self.types, |v| *v)),
            ("supports", repeat(&self.supports, bits)),
            ("rasters", repeat(&self.rasters, |v| *v)),
            ("levels", repeat(&self.levels, |v| *v)),
            ("alphas", repeat(&self.alphas, bits)),
            ("betas", repeat(&self.betas, bits)),
            (
                "max_document_frequencies",
                repeat(&self.max_document_frequencies, bits),
            ),
            ("seeds", repeat(&self.seeds, |v| *v)),
        ];
        if let Some((name, Some(value))) = repeated.iter().find(|(_, r)| r.is_some()) {
            return Err(format!("{name}: {value} is repeated; give each value once"));
        }
        Ok(())
    }

    /// The feature settings in grid order (type, support, raster, levels, stop-word threshold;
    /// last varies fastest).
    pub fn feature_sets(&self) -> Vec<FeatureSet> {
        let thresholds: Vec<Option<f64>> = if self.max_document_frequencies.is_empty() {
            vec![None]
        } else {
            self.max_document_frequencies
                .iter()
                .copied()
                .map(Some)
                .collect()
        };
        let mut sets = Vec::new();
        for &kind in &self.types {
            for &support in &self.supports {
                for &raster in &self.rasters {
                    for &levels in &self.levels {
                        for &max_document_frequency in &thresholds {
                            sets.push(FeatureSet {
                                kind,
                                support,
                                raster,
                                levels,
                                max_document_frequency,
                            });
                        }
                    }
                }
            }
        }
        sets
    }

    /// Runs per feature setting: the prior pairs (times the seeds), plus the linkages.
    pub fn runs_per_set(&self) -> usize {
        self.lda_runs_per_set() + if self.linkages { LINKAGES.len() } else { 0 }
    }

    /// LDA runs per feature setting: the prior pairs, times the seeds when there are any.
    pub fn lda_runs_per_set(&self) -> usize {
        self.alphas.len() * self.betas.len() * self.seeds.len().max(1)
    }

    /// LDA runs in the whole grid.
    pub fn lda_runs(&self) -> usize {
        self.feature_sets().len() * self.lda_runs_per_set()
    }

    /// The seeds of each LDA run: the grid's, or `[None]` (the `--config` seed).
    fn run_seeds(&self) -> Vec<Option<u64>> {
        if self.seeds.is_empty() {
            vec![None]
        } else {
            self.seeds.iter().copied().map(Some).collect()
        }
    }
}

/// One feature setting of the grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureSet {
    /// Spin-image type.
    pub kind: u8,
    /// Support distance in metres.
    pub support: f64,
    /// Raster resolution.
    pub raster: usize,
    /// Discretisation levels.
    pub levels: usize,
    /// The grid's stop-word threshold (1: none); `None`: the `--config` one.
    pub max_document_frequency: Option<f64>,
}

impl std::fmt::Display for FeatureSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "type {} support {} raster {} levels {}",
            self.kind, self.support, self.raster, self.levels
        )?;
        match self.max_document_frequency {
            Some(m) => write!(f, " max df {m}"),
            None => Ok(()),
        }
    }
}

impl FeatureSet {
    /// Its spin-image parameters.
    pub fn spin(&self) -> Result<SpinParams, String> {
        let kind = SpinKind::from_number(self.kind)
            .ok_or_else(|| format!("type {}: must be 1 or 2", self.kind))?;
        SpinParams::new(kind, self.support, self.raster, self.levels).map_err(|e| e.to_string())
    }

    /// The name of its cache file.
    pub fn cache_name(&self) -> String {
        let stop = self
            .max_document_frequency
            .map_or_else(String::new, |m| format!("-m{m}"));
        format!(
            "t{}-s{}-r{}-v{}{stop}.ldac",
            self.kind, self.support, self.raster, self.levels
        )
    }

    /// The stop-word threshold its words are cut at, given the `--config` one (`None`: keep
    /// every word).
    pub fn stop_words(&self, base: Option<f64>) -> Option<f64> {
        match self.max_document_frequency {
            Some(m) => (m < 1.0).then_some(m),
            None => base,
        }
    }

    fn of_row(row: &SweepRow) -> Self {
        Self {
            kind: row.kind,
            support: row.support,
            raster: row.raster,
            levels: row.levels,
            max_document_frequency: row.max_document_frequency,
        }
    }

    fn same(&self, other: &Self) -> bool {
        self.kind == other.kind
            && self.support.to_bits() == other.support.to_bits()
            && self.raster == other.raster
            && self.levels == other.levels
            && self.max_document_frequency.map(f64::to_bits)
                == other.max_document_frequency.map(f64::to_bits)
    }
}

/// A deterministic share of the grid: feature settings `index − 1` modulo `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// 1-based.
    pub index: usize,
    /// The number of shards.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = SweepError;
    fn from_str(s: &str) -> Result<Self, SweepError> {
        let bad = || SweepError::Shard(s.to_owned());
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// Whether feature setting `set` (its index in grid order) is this shard's.
    pub fn takes(&self, set: usize) -> bool {
        set % self.count == self.index - 1
    }
}

/// Whether a sweep of `shard` writes the default run beside its results: a whole sweep
/// (`None`) and shard 1/N do; shards 2..N do not, so that a sweep of N shards computes and
/// stores it once, not N times ([`merge`] takes shard 1's). Shard 1 always has work: it takes
/// the grid's first feature setting.
pub fn writes_default_run(shard: Option<Shard>) -> bool {
    shard.is_none_or(|s| s.index == 1)
}

/// What a sweep is: everything its rows depend on. Written to `sweep/sweep.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepSpec {
    /// The corpus, as given.
    pub corpus: String,
    /// What tells the corpus from another ([`Prepared::fingerprint`]); absent in sweeps
    /// written before it was recorded, which are told apart by their segments only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub corpus_fingerprint: Option<String>,
    /// The grid.
    pub grid: Grid,
    /// Classes K (topics and clusters).
    pub classes: usize,
    /// Gibbs sweeps per LDA run.
    pub iterations: usize,
    /// Of which burn-in.
    pub burn_in: usize,
    /// LDA seed of every run.
    pub seed: u64,
    /// Gibbs chains per LDA run, the most likely kept (sweeps written before chains existed
    /// ran one).
    #[serde(default = "one_chain")]
    pub chains: usize,
    /// The stop-word threshold.
    pub max_document_frequency: Option<f64>,
    /// Segments in the prepared corpus (a different preparation is another sweep).
    pub segments: usize,
    /// The share of the grid; `None` for the whole of it.
    pub shard: Option<Shard>,
    /// The scene files that were damaged or cut off (only their intact scans were used);
    /// absent when there were none. Not compared when a sweep is resumed: the segments are.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub damaged_scenes: Vec<DamagedScene>,
    /// The settings a `--config` may change that no grid value covers, under the config
    /// file's names ([`fixed_settings`]: `background.*`, `segment.*`, `normals.radius`,
    /// `lda.topics`); empty in sweeps written before they were recorded, which are then not
    /// compared on them.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub fixed: BTreeMap<String, String>,
    /// What tells the truth the rows are scored against from other truth
    /// ([`truth_fingerprint`]); absent in sweeps written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth_fingerprint: Option<String>,
}

/// The settings of `base` that a sweep holds fixed beyond those [`SweepSpec`] names in fields
/// of their own, under the `--config` file's names: the background and segmentation
/// ([`crate::run::preparation_record`], and the RANSAC seed), the normal radius, and the
/// topics T.
pub fn fixed_settings(base: &RunConfig) -> BTreeMap<String, String> {
    let mut fixed = crate::run::preparation_record(&base.prepare);
    fixed.insert("background.seed".into(), base.prepare.seed.to_string());
    fixed.insert(
        "normals.radius".into(),
        base.prepare.normals.radius().to_string(),
    );
    fixed.insert("lda.topics".into(), base.lda.topics.to_string());
    fixed
}

/// A fingerprint of the truth `prepared`'s segments are scored against: each segment's scene,
/// index and class. Relabelling a scene's truth between a sweep's start and its resumption
/// changes it.
pub fn truth_fingerprint(prepared: &Prepared) -> String {
    let mut hasher = crc32fast::Hasher::new();
    let mut labelled = 0usize;
    for s in &prepared.segments {
        hasher.update(prepared.scenes[s.scene].name.as_bytes());
        hasher.update(&[0]);
        hasher.update(&(s.index as u64).to_le_bytes());
        match &s.truth {
            Some(class) => {
                labelled += 1;
                hasher.update(&[1]);
                hasher.update(class.as_bytes());
            }
            None => hasher.update(&[0]),
        }
        hasher.update(&[0]);
    }
    format!(
        "{labelled} of {} segments with a class, crc {:08x}",
        prepared.segments.len(),
        hasher.finalize()
    )
}

fn one_chain() -> usize {
    1
}

impl SweepSpec {
    /// The spec of a sweep of `grid` over `prepared` with the fixed settings of `base`.
    pub fn new(
        corpus: &str,
        grid: &Grid,
        base: &RunConfig,
        prepared: &Prepared,
        shard: Option<Shard>,
    ) -> Self {
        Self {
            corpus: corpus.to_owned(),
            corpus_fingerprint: Some(prepared.fingerprint()),
            grid: grid.clone(),
            classes: base.classes,
            iterations: base.lda.iterations,
            burn_in: base.lda.burn_in,
            seed: base.seed,
            chains: base.lda.chains,
            max_document_frequency: base.max_document_frequency,
            segments: prepared.segments.len(),
            shard,
            damaged_scenes: prepared.damaged_scenes(),
            fixed: fixed_settings(base),
            truth_fingerprint: Some(truth_fingerprint(prepared)),
        }
    }

    /// Reads a `sweep.json`.
    pub fn read(path: &Path) -> Result<Self, SweepError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        serde_json::from_str(&text).map_err(|e| SweepError::Io {
            path: path.to_path_buf(),
            message: format!("not a sweep's {SPEC_FILE}: {e}"),
        })
    }

    /// The result rows the whole sweep writes: every run of its grid, or of its shard.
    pub fn runs(&self) -> usize {
        rows_of(&todo(&self.grid, self.shard, &HashSet::new()))
    }

    /// The identities of those rows.
    pub(crate) fn run_keys(&self) -> HashSet<RowKey> {
        todo(&self.grid, self.shard, &HashSet::new())
            .iter()
            .flat_map(|(set, jobs)| jobs.iter().flat_map(|j| j.rows(set)))
            .map(|r| key(&r))
            .collect()
    }

    /// The first difference from `other` that makes them different sweeps (the corpus path
    /// may differ; its scene files may not), with both values: this one's as `its`, the
    /// other's after `whose` ("this sweep's").
    fn difference(&self, other: &Self, whose: &str) -> Option<String> {
        if let Some(message) = self.other_corpus(other) {
            return Some(message);
        }
        let shard = |s: &Option<Shard>| {
            s.map_or_else(|| "none (the whole grid)".to_owned(), |s| s.to_string())
        };
        let stop = |m: &Option<f64>| m.map_or_else(|| "none".to_owned(), |m| m.to_string());
        let (a, b) = (self, other);
        let list = |v: &dyn std::fmt::Debug| format!("{v:?}");
        let (ga, gb) = (&a.grid, &b.grid);
        let fields: [(&str, &str, String, String); 17] = [
            ("grid's types", "are", list(&ga.types), list(&gb.types)),
            (
                "grid's supports",
                "are",
                list(&ga.supports),
                list(&gb.supports),
            ),
            (
                "grid's rasters",
                "are",
                list(&ga.rasters),
                list(&gb.rasters),
            ),
            ("grid's levels", "are", list(&ga.levels), list(&gb.levels)),
            ("grid's alphas", "are", list(&ga.alphas), list(&gb.alphas)),
            ("grid's betas", "are", list(&ga.betas), list(&gb.betas)),
            (
                "grid's linkages",
                "are",
                list(&ga.linkages),
                list(&gb.linkages),
            ),
            (
                "grid's max_document_frequencies",
                "are",
                list(&ga.max_document_frequencies),
                list(&gb.max_document_frequencies),
            ),
            ("grid's seeds", "are", list(&ga.seeds), list(&gb.seeds)),
            (
                "classes",
                "are",
                a.classes.to_string(),
                b.classes.to_string(),
            ),
            (
                "iterations",
                "are",
                a.iterations.to_string(),
                b.iterations.to_string(),
            ),
            (
                "burn-in",
                "is",
                a.burn_in.to_string(),
                b.burn_in.to_string(),
            ),
            ("seed", "is", a.seed.to_string(), b.seed.to_string()),
            ("chains", "are", a.chains.to_string(), b.chains.to_string()),
            (
                "stop-word threshold (max_document_frequency)",
                "is",
                stop(&a.max_document_frequency),
                stop(&b.max_document_frequency),
            ),
            (
                "segments",
                "are",
                a.segments.to_string(),
                b.segments.to_string(),
            ),
            ("shard", "is", shard(&a.shard), shard(&b.shard)),
        ];
        if let Some((name, verb, ours, theirs)) = fields.iter().find(|(_, _, x, y)| x != y) {
            return Some(format!("its {name} {verb} {ours}, {whose} {theirs}"));
        }
        // Recorded since 2026-12-15: compared when both sweeps have them.
        if !a.fixed.is_empty() && !b.fixed.is_empty() {
            let none = String::from("not set");
            let keys: BTreeSet<&String> = a.fixed.keys().chain(b.fixed.keys()).collect();
            for k in keys {
                let (x, y) = (
                    a.fixed.get(k).unwrap_or(&none),
                    b.fixed.get(k).unwrap_or(&none),
                );
                if x != y {
                    return Some(format!("its {k} is {x}, {whose} {y}"));
                }
            }
        }
        if let (Some(x), Some(y)) = (&a.truth_fingerprint, &b.truth_fingerprint)
            && x != y
        {
            return Some(format!(
                "its rows were scored against other truth: {x}, {whose} {y}"
            ));
        }
        // Equal in every field shown, unequal as values: a float's bits (0.0 and -0.0).
        (self.comparable() != other.comparable()).then(|| "its settings differ".to_owned())
    }

    /// This spec without what [`SweepSpec::difference`] does not compare as a value: the
    /// corpus's path, fingerprint and damaged scenes, and the fixed settings and truth (compared
    /// above only when both sweeps recorded them).
    fn comparable(&self) -> Self {
        Self {
            corpus: String::new(),
            corpus_fingerprint: None,
            damaged_scenes: Vec::new(),
            fixed: BTreeMap::new(),
            truth_fingerprint: None,
            ..self.clone()
        }
    }
}

impl SweepSpec {
    /// Whether `other` is of another corpus than this sweep (both fingerprints known, and
    /// different), and which.
    fn other_corpus(&self, other: &Self) -> Option<String> {
        match (&self.corpus_fingerprint, &other.corpus_fingerprint) {
            (Some(a), Some(b)) if a != b => Some(format!(
                "of the corpus {} ({a}); this one is {} ({b})",
                self.corpus, other.corpus
            )),
            _ => None,
        }
    }

    /// Reads `path`, a `sweep.json`; `None` when there is none.
    fn read_if_present(path: &Path) -> Result<Option<Self>, SweepError> {
        match std::fs::read_to_string(path) {
            Ok(text) => serde_json::from_str(&text)
                .map(Some)
                .map_err(|e| SweepError::OtherSweep {
                    path: path.to_path_buf(),
                    message: format!("unreadable: {e}"),
                }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(io_err(path)(e)),
        }
    }
}

/// Checks that the output folder `out` holds nothing of another sweep or corpus before the
/// sweep `spec` writes there: its `sweep/sweep.json`, if any, must be this sweep's (the same
/// corpus, grid and fixed settings; see [`SweepError::OtherSweep`]), and its `run.json`, if
/// any, a run of the same segments ([`SweepError::OtherRun`]). Otherwise the report would mix
/// them.
pub fn check_out(spec: &SweepSpec, prepared: &Prepared, out: &Path) -> Result<(), SweepError> {
    let segments: Vec<(String, usize, usize)> = prepared
        .segments
        .iter()
        .map(|s| {
            (
                prepared.scenes[s.scene].name.clone(),
                s.index,
                s.members.len(),
            )
        })
        .collect();
    check_out_against(spec, &segments, "this corpus", out)
}

/// [`check_out`] with the segments (scene file name, index in the scene, points) the run beside
/// the sweep is of, `whose` naming them in a message.
fn check_out_against(
    spec: &SweepSpec,
    segments: &[(String, usize, usize)],
    whose: &str,
    out: &Path,
) -> Result<(), SweepError> {
    check_sweep_spec(spec, out)?;
    let run_path = out.join(RUN_FILE);
    let other = |message| SweepError::OtherRun {
        path: run_path.clone(),
        message,
    };
    let unreadable = |message| SweepError::UnreadableRun {
        path: run_path.clone(),
        message,
        default_run: writes_default_run(spec.shard),
    };
    let Some(run) = read_run_if_present(&run_path, unreadable)? else {
        return Ok(());
    };
    if run.segments.len() != segments.len() {
        return Err(other(format!(
            "it has {} segments, {whose} {}",
            run.segments.len(),
            segments.len()
        )));
    }
    for (d, (row, (scene, index, points))) in run.segments.iter().zip(segments).enumerate() {
        if row.scene != *scene || row.index != *index || row.points != *points {
            return Err(other(format!(
                "its segment {d} is {} #{} of {} points, {whose}'s is {scene} #{index} of \
                 {points} points",
                row.scene, row.index, row.points,
            )));
        }
    }
    Ok(())
}

/// Checks that `out/sweep/sweep.json`, if there is one, is of the sweep `spec`.
fn check_sweep_spec(spec: &SweepSpec, out: &Path) -> Result<(), SweepError> {
    let spec_path = out.join(SWEEP_DIR).join(SPEC_FILE);
    if let Some(theirs) = SweepSpec::read_if_present(&spec_path)?
        && let Some(message) = theirs.difference(spec, "this sweep's")
    {
        return Err(SweepError::OtherSweep {
            path: spec_path,
            message,
        });
    }
    Ok(())
}

/// Reads `path`, a `run.json`; `None` when there is none, `unreadable` naming what is wrong
/// with one that is not a run.
fn read_run_if_present(
    path: &Path,
    unreadable: impl Fn(String) -> SweepError,
) -> Result<Option<RunData>, SweepError> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_err(path)(e)),
    };
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| unreadable(e.to_string()))
}

/// Checks, before [`merge`] writes the sweep `merged` into `out`, what [`check_out`] checks
/// before a sweep: `out` holds no other sweep, and no run of other segments than the run the
/// shards ran beside them (the `run.json` of `source`, the shard folder whose run the merge
/// copies; without one, as many segments as the sweep's).
fn check_merge_out(
    merged: &SweepSpec,
    source: Option<&Path>,
    out: &Path,
) -> Result<(), SweepError> {
    let theirs = match source {
        Some(source) => {
            let run_path = source.join(RUN_FILE);
            read_run_if_present(&run_path, |message| SweepError::Io {
                path: run_path.clone(),
                message: format!(
                    "not a whole run: {message}; remove it and run shard 1 of the sweep \
                     again, which writes the default run (its runs are done)"
                ),
            })?
        }
        None => None,
    };
    if let Some(run) = theirs {
        let segments: Vec<(String, usize, usize)> = run
            .segments
            .iter()
            .map(|s| (s.scene.clone(), s.index, s.points))
            .collect();
        return check_out_against(merged, &segments, "the shards' run", out);
    }
    // No run beside the shards: only the number of segments is known.
    check_sweep_spec(merged, out)?;
    let out_run = out.join(RUN_FILE);
    let other = |message| SweepError::OtherRun {
        path: out_run.clone(),
        message,
    };
    let unreadable = |message| SweepError::UnreadableRun {
        path: out_run.clone(),
        message,
        default_run: true,
    };
    match read_run_if_present(&out_run, unreadable)? {
        Some(run) if run.segments.len() != merged.segments => Err(other(format!(
            "it has {} segments, the shards' sweep {}",
            run.segments.len(),
            merged.segments
        ))),
        _ => Ok(()),
    }
}

/// Refuses a merge into one of its own shard folders: `out` the same folder as an input (by
/// their canonical paths; an `out` not there yet is none of them).
fn check_out_is_no_input(inputs: &[PathBuf], out: &Path) -> Result<(), SweepError> {
    let Ok(target) = out.canonicalize() else {
        return Ok(());
    };
    for input in inputs {
        if input.canonicalize().is_ok_and(|i| i == target) {
            return Err(SweepError::Merge(format!(
                "--out {} is the shard folder {} it would merge: merging into it would replace \
                 that shard's results; give a new --out",
                out.display(),
                input.display()
            )));
        }
    }
    Ok(())
}

/// Checks that the output folder `out` holds no sweep of another corpus than `prepared`, nor
/// one of other segments, before `run` writes there: a sweep checks the run beside it by its
/// segments, so a run of others would stop it from resuming. (A sweep of the same segments
/// with other feature or LDA settings is fine: the report shows the run beside it.)
pub fn check_corpus(prepared: &Prepared, out: &Path) -> Result<(), SweepError> {
    let spec_path = out.join(SWEEP_DIR).join(SPEC_FILE);
    let Some(theirs) = SweepSpec::read_if_present(&spec_path)? else {
        return Ok(());
    };
    let ours = SweepSpec {
        corpus: prepared.corpus.display().to_string(),
        corpus_fingerprint: Some(prepared.fingerprint()),
        ..theirs.clone()
    };
    if let Some(message) = theirs.other_corpus(&ours) {
        return Err(SweepError::OtherSweep {
            path: spec_path,
            message,
        });
    }
    let other_segments = |message| SweepError::SweepOfOtherSegments {
        path: spec_path.clone(),
        message,
    };
    if theirs.segments != prepared.segments.len() {
        return Err(other_segments(format!(
            "it has {} segments, this run {}",
            theirs.segments,
            prepared.segments.len()
        )));
    }
    let ours = truth_fingerprint(prepared);
    match theirs.truth_fingerprint {
        Some(t) if t != ours => Err(other_segments(format!(
            "its segments and their classes are {t}, this run's {ours}"
        ))),
        _ => Ok(()),
    }
}

/// A row's identity: which run it is (everything but the results).
pub(crate) fn key(row: &SweepRow) -> RowKey {
    (
        row.kind,
        row.support.to_bits(),
        row.raster,
        row.levels,
        row.max_document_frequency.map(f64::to_bits),
        row.method.clone(),
        row.alpha.map(f64::to_bits),
        row.beta.map(f64::to_bits),
        row.seed,
    )
}

/// Reads a results file. A last line without its line break that does not parse was cut off
/// by a kill: it is left out, and the returned length (the bytes of the complete lines) tells
/// where to cut the file before appending. Any other bad line is an error.
pub fn read_results(path: &Path) -> Result<(Vec<SweepRow>, u64), SweepError> {
    let text = results_text(path)?;
    parse_results(&text, path)
}

/// The text of a results file; empty when there is none yet.
fn results_text(path: &Path) -> Result<String, SweepError> {
    match std::fs::read_to_string(path) {
        Ok(t) => Ok(t),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(String::new()),
        Err(e) => Err(io_err(path)(e)),
    }
}

/// [`read_results`] on the file's text.
fn parse_results(text: &str, path: &Path) -> Result<(Vec<SweepRow>, u64), SweepError> {
    let parsed = parse_numbered(text, path)?;
    Ok((
        parsed.rows.into_iter().map(|(_, row)| row).collect(),
        parsed.good,
    ))
}

/// A results file's text as parsed by [`parse_numbered`].
pub(crate) struct Numbered {
    /// Each row with its 1-based line.
    pub(crate) rows: Vec<(usize, SweepRow)>,
    /// The bytes of the complete lines (where to cut the file before appending).
    pub(crate) good: u64,
    /// The 1-based line of a last line cut off mid-row (without its line break, not a row),
    /// which is left out.
    pub(crate) torn: Option<usize>,
}

/// [`parse_results`], each row with its 1-based line, and the line of a cut-off last line.
fn parse_numbered(text: &str, path: &Path) -> Result<Numbered, SweepError> {
    numbered_rows(text).map_err(|(line, message)| SweepError::Results {
        path: path.to_path_buf(),
        line,
        message,
    })
}

/// [`parse_numbered`] without the file: a line that is not a row as its 1-based number and
/// what is wrong (`report` reads a results file the same way).
pub(crate) fn numbered_rows(text: &str) -> Result<Numbered, (usize, String)> {
    let mut rows = Vec::new();
    let mut good = 0u64;
    let mut torn = None;
    let mut offset = 0usize;
    for (n, line) in text.split_inclusive('\n').enumerate() {
        offset += line.len();
        let complete = line.ends_with('\n');
        let body = line.trim();
        if body.is_empty() {
            if complete {
                good = offset as u64;
            }
            continue;
        }
        match serde_json::from_str::<SweepRow>(body) {
            Ok(row) => {
                // A complete row without its line break is kept; the break is added before
                // appending.
                rows.push((n + 1, row));
                good = offset as u64;
            }
            Err(_) if !complete => {
                torn = Some(n + 1);
                break;
            }
            Err(e) => return Err((n + 1, e.to_string())),
        }
    }
    Ok(Numbered { rows, good, torn })
}

/// Sorts rows in grid order: type, support, raster, levels, stop-word threshold, then LDA by
/// (alpha, beta, seed) and the linkages by name.
pub fn sort_rows(rows: &mut [SweepRow]) {
    rows.sort_by(|a, b| {
        let fa = |r: &SweepRow| (r.kind, r.raster, r.levels);
        a.kind
            .cmp(&b.kind)
            .then(a.support.total_cmp(&b.support))
            .then(fa(a).cmp(&fa(b)))
            .then(
                a.max_document_frequency
                    .unwrap_or(0.0)
                    .total_cmp(&b.max_document_frequency.unwrap_or(0.0)),
            )
            .then((a.method != "lda").cmp(&(b.method != "lda")))
            .then(a.method.cmp(&b.method))
            .then(a.alpha.unwrap_or(0.0).total_cmp(&b.alpha.unwrap_or(0.0)))
            .then(a.beta.unwrap_or(0.0).total_cmp(&b.beta.unwrap_or(0.0)))
            .then(a.seed.cmp(&b.seed))
    });
}

/// How far a sweep has come, for a progress display.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Runs (result rows) finished by this invocation.
    pub done: usize,
    /// Runs (result rows) this invocation has to do; 0 when every run of the sweep (or its
    /// shard) is already in the results file.
    pub todo: usize,
    /// Runs of the sweep (or its shard) that were already in the results file.
    pub resumed: usize,
}

/// What the caller of [`sweep_locked`] is told, and asked, while the sweep runs.
#[derive(Clone, Copy)]
pub struct Hooks<'a> {
    /// Called once before the first run and after every run.
    pub progress: &'a (dyn Fn(Progress) + Sync),
    /// Called, before any run, with what the caller should be told: a cut-off last line of
    /// the results file that is dropped (also in [`SweepOutcome::dropped_line`]).
    pub warn: &'a dyn Fn(&str),
    /// Asked before each feature setting and each run; `true` stops the sweep there: runs in
    /// progress finish and are written, no other starts, and the sweep returns with
    /// [`SweepOutcome::stopped`] (a SIGINT, in `tiltscan-learn sweep`).
    pub stop: &'a (dyn Fn() -> bool + Sync),
}

impl Hooks<'_> {
    /// No progress, no warnings, never stopped.
    pub const NONE: Hooks<'static> = Hooks {
        progress: &|_| {},
        warn: &|_| {},
        stop: &|| false,
    };
}

/// What a sweep did.
#[derive(Debug, Clone)]
pub struct SweepOutcome {
    /// The results file.
    pub results: PathBuf,
    /// Runs that were already there (resumed).
    pub resumed: usize,
    /// The 1-based line of the results file's last line, cut off mid-row (by a kill), that
    /// was dropped and its run done again.
    pub dropped_line: Option<usize>,
    /// Runs this invocation added.
    pub added: usize,
    /// Whether the sweep stopped before its last run because [`Hooks::stop`] said so: the runs
    /// done are in the results file, and the same sweep started again does the rest.
    pub stopped: bool,
    /// Feature settings whose words were computed (not read from the cache).
    pub features_computed: usize,
    /// Seconds.
    pub seconds: f64,
}

/// The runs of this sweep (its shard of the grid) that `done` does not hold yet, per feature
/// setting.
fn todo(grid: &Grid, shard: Option<Shard>, done: &HashSet<RowKey>) -> Vec<(FeatureSet, Vec<Job>)> {
    let mut out = Vec::new();
    for (i, set) in grid.feature_sets().into_iter().enumerate() {
        if shard.is_some_and(|s| !s.takes(i)) {
            continue;
        }
        let mut jobs = Vec::new();
        for &alpha in &grid.alphas {
            for &beta in &grid.betas {
                for seed in grid.run_seeds() {
                    jobs.push(Job::Lda { alpha, beta, seed });
                }
            }
        }
        if grid.linkages {
            jobs.push(Job::Linkages);
        }
        jobs.retain(|job| job.rows(&set).iter().any(|r| !done.contains(&key(r))));
        if !jobs.is_empty() {
            out.push((set, jobs));
        }
    }
    out
}

/// The result rows the jobs of [`todo`] write that `done` does not hold.
fn missing_rows(work: &[(FeatureSet, Vec<Job>)], done: &HashSet<RowKey>) -> usize {
    work.iter()
        .flat_map(|(set, jobs)| jobs.iter().flat_map(|j| j.rows(set)))
        .filter(|r| !done.contains(&key(r)))
        .count()
}

/// The result rows the jobs of [`todo`] write.
fn rows_of(work: &[(FeatureSet, Vec<Job>)]) -> usize {
    work.iter()
        .map(|(set, jobs)| jobs.iter().map(|j| j.rows(set).len()).sum::<usize>())
        .sum()
}

/// The identity of a run: [`key`].
pub(crate) type RowKey = (
    u8,
    u64,
    usize,
    usize,
    Option<u64>,
    String,
    Option<u64>,
    Option<u64>,
    Option<u64>,
);

/// One unit of work on a feature setting.
#[derive(Debug, Clone, Copy)]
enum Job {
    Lda {
        alpha: f64,
        beta: f64,
        /// The grid's seed; `None`: the `--config` seed, not recorded in the row.
        seed: Option<u64>,
    },
    /// The three linkages at once (they share the distance matrix).
    Linkages,
}

impl Job {
    /// The rows the job writes, with empty results (for their keys).
    fn rows(&self, set: &FeatureSet) -> Vec<SweepRow> {
        let row = |method: &str, alpha, beta, seed| SweepRow {
            kind: set.kind,
            support: set.support,
            raster: set.raster,
            levels: set.levels,
            max_document_frequency: set.max_document_frequency,
            method: method.to_owned(),
            alpha,
            beta,
            seed,
            accuracy: 0.0,
            purity: None,
            intra: None,
            inter: None,
            ratio: None,
            seconds: 0.0,
        };
        match *self {
            Job::Lda { alpha, beta, seed } => vec![row("lda", Some(alpha), Some(beta), seed)],
            Job::Linkages => LINKAGES
                .iter()
                .map(|(n, _)| row(n, None, None, None))
                .collect(),
        }
    }
}

/// Runs the sweep of `grid` (or its `shard`) over `prepared` with the fixed settings of `base`
/// into `out/sweep/`, resuming what is there. `progress` is called after every run. The
/// folder's [`SweepLock`] is taken (after checking that the folder holds nothing of another
/// sweep, so that a refused sweep creates nothing) and held until the sweep ends: a sweep
/// already running there is [`SweepError::Busy`].
pub fn sweep(
    corpus: &str,
    prepared: &Prepared,
    base: &RunConfig,
    grid: &Grid,
    shard: Option<Shard>,
    out: &Path,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<SweepOutcome, SweepError> {
    checked_spec(corpus, prepared, base, grid, shard, out)?;
    let lock = SweepLock::acquire(out)?;
    let hooks = Hooks {
        progress,
        ..Hooks::NONE
    };
    sweep_locked(&lock, corpus, prepared, base, grid, shard, hooks)
}

/// Checks the rows already in `out`'s results file, as [`sweep_locked`] checks them before
/// any run: each a run of the sweep `spec`, each once (a last line cut off is not a row). For a
/// caller with work of its own to do before the sweep (the default run), so that a bad row is
/// refused before that work too.
pub fn check_results(spec: &SweepSpec, out: &Path) -> Result<(), SweepError> {
    let results = out.join(SWEEP_DIR).join(RESULTS_FILE);
    let text = results_text(&results)?;
    check_rows(spec, &results, &parse_numbered(&text, &results)?.rows)
}

/// Every row must be a run of this sweep, each once, as `report` will check: a row of another
/// grid would be taken for work done (and the report refuse the file at the end).
fn check_rows(
    spec: &SweepSpec,
    results: &Path,
    rows: &[(usize, SweepRow)],
) -> Result<(), SweepError> {
    let grid_keys = spec.run_keys();
    let mut check = crate::report::RowCheck::new(Some(&grid_keys));
    for (line, row) in rows {
        check
            .row(*line, row)
            .map_err(|message| SweepError::Results {
                path: results.to_path_buf(),
                line: *line,
                message,
            })?;
    }
    Ok(())
}

/// [`sweep`] into the folder of `lock` (`lock.out()`), for a caller that took the lock
/// earlier to hold it over more than the sweep (`tiltscan-learn sweep` writes the default run
/// under it), with its [`Hooks`]: progress, warnings, and when to stop.
pub fn sweep_locked(
    lock: &SweepLock,
    corpus: &str,
    prepared: &Prepared,
    base: &RunConfig,
    grid: &Grid,
    shard: Option<Shard>,
    hooks: Hooks<'_>,
) -> Result<SweepOutcome, SweepError> {
    let Hooks {
        progress,
        warn,
        stop,
    } = hooks;
    let start = Instant::now();
    let out = lock.out();
    // Again under the lock: the folder may have changed since a check before it.
    let spec = checked_spec(corpus, prepared, base, grid, shard, out)?;
    let dir = out.join(SWEEP_DIR);
    let features_dir = dir.join(FEATURES_DIR);
    std::fs::create_dir_all(&features_dir).map_err(io_err(&features_dir))?;
    let spec_path = dir.join(SPEC_FILE);
    if !spec_path.is_file() {
        let text = serde_json::to_string_pretty(&spec).map_err(|e| SweepError::Io {
            path: spec_path.clone(),
            message: e.to_string(),
        })?;
        write_atomically(&spec_path, text.as_bytes())?;
    }

    let results = dir.join(RESULTS_FILE);
    let text = results_text(&results)?;
    let Numbered { rows, good, torn } = parse_numbered(&text, &results)?;
    check_rows(&spec, &results, &rows)?;
    if let Some(line) = torn {
        warn(&format!(
            "{}: line {line} is cut off (the sweep was stopped while writing it): dropped, and \
             its run is done again",
            results.display()
        ));
    }
    // A complete last row without its line break gets one before the next row.
    let needs_break = good > 0 && !text[..good as usize].ends_with('\n');
    drop(text);
    let done: HashSet<RowKey> = rows.iter().map(|(_, row)| key(row)).collect();
    let file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&results)
        .map_err(io_err(&results))?;
    let length = file.metadata().map_err(io_err(&results))?.len();
    if good < length {
        file.set_len(good).map_err(io_err(&results))?;
    }
    let mut writer = BufWriter::new(file);
    if needs_break {
        writer.write_all(b"\n").map_err(io_err(&results))?;
    }
    let writer = Mutex::new(writer);

    let work = todo(grid, shard, &done);
    // The rows still missing: a job partly done (a linkage row cut off by a kill, the other
    // two there) writes only its missing rows.
    let total = missing_rows(&work, &done);
    let resumed = done.len();
    let finished = AtomicUsize::new(0);
    let computed = AtomicUsize::new(0);
    progress(Progress {
        done: 0,
        todo: total,
        resumed,
    });

    // Appends the rows of `new` not there yet; how many.
    let append = |new: &[SweepRow]| -> Result<usize, SweepError> {
        let mut lines = String::new();
        let mut count = 0;
        for row in new.iter().filter(|row| !done.contains(&key(row))) {
            count += 1;
            let line = serde_json::to_string(row).map_err(|e| SweepError::Io {
                path: results.clone(),
                message: e.to_string(),
            })?;
            lines.push_str(&line);
            lines.push('\n');
        }
        // Whole lines under the lock, so rows of parallel runs never interleave.
        let mut w = writer
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        w.write_all(lines.as_bytes()).map_err(io_err(&results))?;
        w.flush().map_err(io_err(&results))?;
        Ok(count)
    };

    // Once asked to stop, no feature setting or run starts.
    let stopped = AtomicBool::new(false);
    let stopping = || {
        if !stopped.load(Ordering::SeqCst) && stop() {
            stopped.store(true, Ordering::SeqCst);
        }
        stopped.load(Ordering::SeqCst)
    };
    work.par_iter().try_for_each(|(set, jobs)| {
        if stopping() {
            return Ok(());
        }
        let (docs, fresh) = feature_documents(prepared, base, set, &features_dir)?;
        if fresh {
            computed.fetch_add(1, Ordering::Relaxed);
        }
        let similarity = method::class_similarity(prepared, &docs)?;
        let (intra, inter, ratio) = similarity
            .as_ref()
            .map_or((None, None, None), |s| (s.intra, Some(s.inter.2), s.ratio));
        jobs.par_iter().try_for_each(|job| {
            if stopping() {
                return Ok(());
            }
            let mut rows = run_job(prepared, base, &docs, set, *job)?;
            for r in &mut rows {
                r.intra = intra;
                r.inter = inter;
                r.ratio = ratio;
            }
            let added = append(&rows)?;
            let done = finished.fetch_add(added, Ordering::Relaxed) + added;
            progress(Progress {
                done,
                todo: total,
                resumed,
            });
            Ok::<(), SweepError>(())
        })
    })?;
    let mut w = writer
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    w.flush().map_err(io_err(&results))?;
    w.get_ref().sync_all().map_err(io_err(&results))?;
    Ok(SweepOutcome {
        results,
        resumed,
        dropped_line: torn,
        added: finished.into_inner(),
        stopped: stopped.into_inner(),
        features_computed: computed.into_inner(),
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The spec of the sweep, after checking that it can run into `out` ([`check_out`]).
fn checked_spec(
    corpus: &str,
    prepared: &Prepared,
    base: &RunConfig,
    grid: &Grid,
    shard: Option<Shard>,
    out: &Path,
) -> Result<SweepSpec, SweepError> {
    if prepared.scored().is_empty() {
        return Err(SweepError::NoTruth(
            corpus.to_owned(),
            prepared.unscored_reason(),
        ));
    }
    grid.validate().map_err(|message| SweepError::Grid {
        path: PathBuf::from("grid"),
        message,
    })?;
    method::check_classes(prepared, base.classes)?;
    let spec = SweepSpec::new(corpus, grid, base, prepared, shard);
    check_out(&spec, prepared, out)?;
    Ok(spec)
}

/// The documents of one feature setting: from the cache, or computed and cached. The flag
/// says whether they were computed.
fn feature_documents(
    prepared: &Prepared,
    base: &RunConfig,
    set: &FeatureSet,
    cache: &Path,
) -> Result<(Vec<Document>, bool), SweepError> {
    let path = cache.join(set.cache_name());
    if let Ok(docs) = ldac::read_file(&path)
        && docs.len() == prepared.segments.len()
    {
        return Ok((docs, false));
    }
    let spin = set.spin().map_err(|message| SweepError::Grid {
        path: PathBuf::from("grid"),
        message: format!("{set}: {message}"),
    })?;
    let bags = method::bags(prepared, &spin, set.stop_words(base.max_document_frequency))?;
    let mut bytes = Vec::new();
    ldac::write(&mut bytes, &bags.documents).map_err(io_err(&path))?;
    write_atomically(&path, &bytes)?;
    Ok((bags.documents, true))
}

fn run_job(
    prepared: &Prepared,
    base: &RunConfig,
    docs: &[Document],
    set: &FeatureSet,
    job: Job,
) -> Result<Vec<SweepRow>, SweepError> {
    let mut rows = job.rows(set);
    match job {
        Job::Lda { alpha, beta, seed } => {
            let start = Instant::now();
            let params = LdaParams {
                alpha,
                beta,
                // One chunk: single-threaded, and the same numbers on every machine.
                chunks: Some(1),
                // Only the final log-likelihood is wanted.
                trace_every: base.lda.iterations.max(1),
                ..base.lda.clone()
            };
            let fit =
                lda::train(docs, &params, seed.unwrap_or(base.seed)).map_err(MethodError::from)?;
            let score = method::score_labels(prepared, &fit.doc_topic())?;
            rows[0].accuracy = score.as_ref().map_or(0.0, |s| s.percent_correct / 100.0);
            rows[0].purity = score.map(|s| s.purity / 100.0);
            rows[0].seconds = start.elapsed().as_secs_f64();
        }
        Job::Linkages => {
            let k = base.classes.min(docs.len());
            for (row, (_, linkage)) in rows.iter_mut().zip(LINKAGES) {
                let start = Instant::now();
                let labels = hclust::cluster(docs, linkage, k).map_err(MethodError::from)?;
                let score = method::score_labels(prepared, &labels)?;
                row.accuracy = score.as_ref().map_or(0.0, |s| s.percent_correct / 100.0);
                row.purity = score.map(|s| s.purity / 100.0);
                row.seconds = start.elapsed().as_secs_f64();
            }
        }
    }
    Ok(rows)
}

/// Writes `path` through a temporary file and a rename, so a kill leaves the old file or the
/// new one.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), SweepError> {
    crate::atomic::write(path, bytes).map_err(io_err(path))
}

/// What [`merge`] joined. Holds `out`'s [`SweepLock`] and [`crate::run::RunLock`] until
/// dropped, so that the caller can write the report over the merge before another sweep or run
/// writes into `out`.
#[derive(Debug)]
pub struct Merged {
    /// The merged results file.
    pub results: PathBuf,
    /// Rows written.
    pub rows: usize,
    /// Shards joined.
    pub shards: usize,
    /// The shards' results files that held identical duplicate rows (a second row for a run,
    /// with the same results but for the time taken), and how many of them each held: they
    /// were dropped, each run merged once.
    pub duplicates: Vec<(PathBuf, usize)>,
    /// The shard folder whose run files (the default run, `run.json` and the rest) were copied
    /// to `out`: the lowest shard that has a `run.json`, shard 1 in a sweep of this version.
    /// `None` when no shard folder has one (`out`'s own run, if any, is left as it was).
    pub run_from: Option<PathBuf>,
    _locks: (SweepLock, crate::run::RunLock),
}

/// Joins the `sweep/` folders of the shard output folders `inputs` into `out/sweep/`: the
/// shards must be of one sweep, each shard exactly once and all of them there; rows are written
/// in grid order, each run once. A shard's second row for a run is dropped when its results are
/// the first's (counted in [`Merged::duplicates`]) and refused with its line when they differ.
/// The default run's files (`run.json` and the rest beside it) are copied to `out` from the
/// lowest shard whose folder has a `run.json` ([`Merged::run_from`]): shard 1's, the only one
/// that writes it ([`writes_default_run`]), or, of shards written by a version that wrote it in
/// every shard, still shard 1's. So `report out` shows the run with the whole sweep; without a
/// run in any shard folder nothing is copied (see [`merge_with_run`], which refuses that unless
/// `out` has one). `out`'s [`SweepLock`] and
/// [`crate::run::RunLock`] are taken before writing and held by the [`Merged`] returned: a
/// sweep or merge writing into `out` is [`SweepError::Busy`], a run writing into it
/// [`crate::run::RunError::Busy`] (in [`SweepError::Run`]). `out` is checked as
/// [`check_out`] checks a sweep's folder, before anything is written: one holding another sweep
/// ([`SweepError::OtherSweep`]; the same shards merged again are the same sweep) or a run of
/// other segments than the shards' ([`SweepError::OtherRun`]) is refused, and so is one of the
/// shard folders itself ([`SweepError::Merge`]), whose results the merge would replace.
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<Merged, SweepError> {
    merge_inner(inputs, out, false)
}

/// [`merge`], for a merge whose report needs the default run (`tiltscan-learn sweep merge`):
/// when no shard folder has a `run.json` and neither has `out`, the merge is refused before
/// anything is written ([`SweepError::NoDefaultRun`], naming shard 1's folder and the command
/// that writes its run).
pub fn merge_with_run(inputs: &[PathBuf], out: &Path) -> Result<Merged, SweepError> {
    merge_inner(inputs, out, true)
}

fn merge_inner(inputs: &[PathBuf], out: &Path, need_run: bool) -> Result<Merged, SweepError> {
    if inputs.is_empty() {
        return Err(SweepError::Merge("no shard folders given".into()));
    }
    check_out_is_no_input(inputs, out)?;
    let mut spec: Option<SweepSpec> = None;
    // Each shard's folder, by its index.
    let mut seen: BTreeMap<usize, &PathBuf> = BTreeMap::new();
    let mut rows = Vec::new();
    let mut duplicates = Vec::new();
    for input in inputs {
        let path = input.join(SWEEP_DIR).join(SPEC_FILE);
        let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
        let theirs: SweepSpec = serde_json::from_str(&text).map_err(|e| SweepError::Io {
            path: path.clone(),
            message: e.to_string(),
        })?;
        let Some(shard) = theirs.shard else {
            return Err(SweepError::Merge(format!(
                "{} is a whole sweep, not a shard",
                input.display()
            )));
        };
        if let Some(first) = &spec {
            let whole = |s: &SweepSpec| SweepSpec {
                shard: s.shard.map(|s| Shard { index: 1, ..s }),
                ..s.clone()
            };
            if let Some(d) =
                whole(&theirs).difference(&whole(first), &format!("{}'s", inputs[0].display()))
            {
                return Err(SweepError::Merge(format!(
                    "{} is of another sweep than {} ({d})",
                    input.display(),
                    inputs[0].display()
                )));
            }
        }
        if seen.insert(shard.index, input).is_some() {
            return Err(SweepError::Merge(format!(
                "shard {shard} is given twice ({})",
                input.display()
            )));
        }
        let results = input.join(SWEEP_DIR).join(RESULTS_FILE);
        let (shard_rows, dropped) = distinct_rows(&results)?;
        if dropped > 0 {
            duplicates.push((results.clone(), dropped));
        }
        let expected = rows_of(&todo(&theirs.grid, Some(shard), &HashSet::new()));
        let sets = theirs.grid.feature_sets();
        if let Some(stray) = shard_rows.iter().map(FeatureSet::of_row).find(|set| {
            let index = sets.iter().position(|s| s.same(set));
            !index.is_some_and(|i| shard.takes(i))
        }) {
            return Err(SweepError::Merge(format!(
                "{} holds a row of {stray}, which is not shard {shard}'s",
                results.display()
            )));
        }
        if shard_rows.len() != expected {
            return Err(SweepError::Merge(format!(
                "shard {shard} ({}) has {} of its {expected} runs: let it finish (run it again \
                 to resume)",
                input.display(),
                shard_rows.len()
            )));
        }
        rows.extend(shard_rows);
        spec.get_or_insert(theirs);
    }
    let Some(spec) = spec else {
        return Err(SweepError::Merge("no shard folders given".into()));
    };
    let count = spec.shard.map_or(1, |s| s.count);
    // A shard that takes no feature setting (more shards than settings) has nothing to merge,
    // and `tiltscan-learn sweep` writes no folder for it.
    let sets = spec.grid.feature_sets().len();
    let missing: Vec<String> = (1..=count)
        .filter(|i| !seen.contains_key(i))
        .filter(|&index| (0..sets).any(|k| Shard { index, count }.takes(k)))
        .map(|i| format!("{i}/{count}"))
        .collect();
    if !missing.is_empty() {
        return Err(SweepError::Merge(format!(
            "shards missing: {}",
            missing.join(", ")
        )));
    }
    sort_rows(&mut rows);
    let merged = SweepSpec {
        shard: None,
        ..spec
    };
    // The default run: the lowest shard's that has one (shard 1's, the one that writes it).
    let run_source = || -> Result<Option<&Path>, SweepError> {
        for folder in seen.values() {
            if is_file(&folder.join(RUN_FILE))? {
                return Ok(Some(folder.as_path()));
            }
        }
        Ok(None)
    };
    let check_run = |source: Option<&Path>| -> Result<(), SweepError> {
        if need_run && source.is_none() && !is_file(&out.join(RUN_FILE))? {
            return Err(SweepError::NoDefaultRun {
                first: seen.get(&1).map_or_else(PathBuf::new, |f| f.to_path_buf()),
                count,
                corpus: merged.corpus.clone(),
                out: out.to_path_buf(),
            });
        }
        Ok(())
    };
    let source = run_source()?;
    check_run(source)?;
    // `out` holds nothing of another sweep or run (the rule of `sweep`): checked before
    // anything is written, and again under the lock.
    check_merge_out(&merged, source, out)?;

    // Nothing is written before the shards are checked; then nothing while a sweep (or
    // another merge) writes into `out`.
    // The run files copied beside the merge, and the report the caller writes: not while a
    // `run` writes its own into `out`. Taken first: a refused merge creates no `sweep/`.
    let run_lock = crate::run::RunLock::acquire(out)?;
    let lock = SweepLock::acquire(out)?;
    check_out_is_no_input(inputs, out)?;
    let source = run_source()?;
    check_run(source)?;
    check_merge_out(&merged, source, out)?;
    let dir = out.join(SWEEP_DIR);
    let text = serde_json::to_string_pretty(&merged).map_err(|e| SweepError::Io {
        path: dir.join(SPEC_FILE),
        message: e.to_string(),
    })?;
    write_atomically(&dir.join(SPEC_FILE), text.as_bytes())?;
    let mut lines = String::new();
    for row in &rows {
        let line = serde_json::to_string(row).map_err(|e| SweepError::Io {
            path: dir.join(RESULTS_FILE),
            message: e.to_string(),
        })?;
        lines.push_str(&line);
        lines.push('\n');
    }
    let results = dir.join(RESULTS_FILE);
    write_atomically(&results, lines.as_bytes())?;
    if let Some(source) = source {
        copy_run(source, out)?;
    }
    Ok(Merged {
        results,
        rows: rows.len(),
        shards: seen.len(),
        duplicates,
        run_from: source.map(Path::to_path_buf),
        _locks: (lock, run_lock),
    })
}

/// Whether `path` is a file; `false` when there is nothing there.
fn is_file(path: &Path) -> Result<bool, SweepError> {
    match std::fs::metadata(path) {
        Ok(meta) => Ok(meta.is_file()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
        Err(e) => Err(io_err(path)(e)),
    }
}

/// The rows of the results file `path`, each run once, and how many rows were dropped as
/// identical duplicates: a second row for a run is dropped when it has the same results as the
/// first (all but `seconds`, the time it took: two processes computing one run agree on
/// everything else), and refused with its line otherwise.
fn distinct_rows(path: &Path) -> Result<(Vec<SweepRow>, usize), SweepError> {
    let text = results_text(path)?;
    let numbered = parse_numbered(&text, path)?.rows;
    let mut first: std::collections::HashMap<RowKey, (usize, usize)> =
        std::collections::HashMap::new();
    let mut rows: Vec<SweepRow> = Vec::with_capacity(numbered.len());
    let mut dropped = 0;
    for (line, row) in numbered {
        let Some(&(first_line, index)) = first.get(&key(&row)) else {
            first.insert(key(&row), (line, rows.len()));
            rows.push(row);
            continue;
        };
        match other_results(&rows[index], &row) {
            None => dropped += 1,
            Some(difference) => {
                return Err(SweepError::Results {
                    path: path.to_path_buf(),
                    line,
                    message: format!(
                        "{} with other results ({difference}): the file was written by two \
                         processes at once or edited; remove the wrong row, or run the shard \
                         again into a new folder",
                        crate::report::second_row(first_line, &row)
                    ),
                });
            }
        }
    }
    Ok((rows, dropped))
}

/// How the results of `second`, a second row for the run of `first`, differ from `first`'s:
/// the first field that does, with both values; `None` when they agree but for the time taken.
fn other_results(first: &SweepRow, second: &SweepRow) -> Option<String> {
    let show = |v: Option<f64>| v.map_or_else(|| "none".to_owned(), |v| v.to_string());
    let fields = [
        ("accuracy", Some(first.accuracy), Some(second.accuracy)),
        ("purity", first.purity, second.purity),
        ("intra", first.intra, second.intra),
        ("inter", first.inter, second.inter),
        ("ratio", first.ratio, second.ratio),
    ];
    fields
        .iter()
        .find(|(_, a, b)| a.map(f64::to_bits) != b.map(f64::to_bits))
        .map(|(name, a, b)| format!("{name} {}, not {}", show(*b), show(*a)))
}

/// Copies the run files of `from` (every file at its top level, and `ply/`) into `to`, the
/// way [`crate::run::write`] writes them: `to`'s `run.json` removed first, each file copied
/// whole or not at all ([`crate::atomic`]), and `run.json` last, so that a merge cut short
/// leaves no `run.json` beside missing or cut-off files and the next merge copies them again.
fn copy_run(from: &Path, to: &Path) -> Result<(), SweepError> {
    if from == to {
        return Ok(());
    }
    let run_json = to.join(RUN_FILE);
    match std::fs::remove_file(&run_json) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(io_err(&run_json)(e)),
    }
    let copy = |src: &Path, dst: &Path| crate::atomic::copy(src, dst).map_err(io_err(dst));
    let sync = |dir: &Path| crate::atomic::sync_dir(dir).map_err(io_err(dir));
    let mut has_run = false;
    let entries = std::fs::read_dir(from).map_err(io_err(from))?;
    for entry in entries {
        let entry = entry.map_err(io_err(from))?;
        let src = entry.path();
        let name = entry.file_name();
        let kind = entry.file_type().map_err(io_err(&src))?;
        if kind.is_file() && name == RUN_FILE {
            has_run = true;
        } else if kind.is_file()
            // A shard's lock file is its own (and `to`'s is held by the merge); a `.partial`
            // is what a shard's own run left cut off.
            && name != crate::run::RUN_LOCK_FILE
            && !name.to_string_lossy().ends_with(".partial")
        {
            copy(&src, &to.join(&name))?;
        } else if kind.is_dir() && name == "ply" {
            let dst = to.join("ply");
            std::fs::create_dir_all(&dst).map_err(io_err(&dst))?;
            for ply in std::fs::read_dir(&src).map_err(io_err(&src))? {
                let ply = ply.map_err(io_err(&src))?;
                if !ply.file_name().to_string_lossy().ends_with(".partial") {
                    copy(&ply.path(), &dst.join(ply.file_name()))?;
                }
            }
            sync(&dst)?;
        }
    }
    if has_run {
        sync(to)?;
        copy(&from.join(RUN_FILE), &run_json)?;
        sync(to)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_thesis_grid_has_its_21560_lda_runs() {
        let g = Grid::thesis();
        assert_eq!(g.feature_sets().len(), 440);
        assert_eq!(g.lda_runs(), 21_560);
        assert_eq!(g.runs_per_set(), 52);
        assert!(g.validate().is_ok());
    }

    /// The spec of a sweep of `grid` (or its `shard`) over a corpus "c" of three segments.
    fn test_spec(grid: Grid, shard: Option<Shard>) -> SweepSpec {
        SweepSpec {
            corpus: "c".into(),
            grid,
            classes: 2,
            iterations: 10,
            burn_in: 5,
            seed: 1,
            chains: 1,
            max_document_frequency: None,
            segments: 3,
            shard,
            corpus_fingerprint: None,
            damaged_scenes: Vec::new(),
            fixed: Default::default(),
            truth_fingerprint: None,
        }
    }

    #[test]
    fn a_spec_counts_the_runs_of_its_grid_or_shard() {
        let spec = |shard| test_spec(Grid::thesis(), shard);
        assert_eq!(spec(None).runs(), 440 * 52);
        assert_eq!(spec(None).run_keys().len(), 440 * 52);
        let shards: usize = (1..=3)
            .map(|index| spec(Some(Shard { index, count: 3 })).runs())
            .sum();
        assert_eq!(shards, 440 * 52);
        assert_eq!(spec(Some(Shard { index: 1, count: 3 })).runs(), 147 * 52);
    }

    #[test]
    fn shards_partition_the_feature_sets() {
        let g = Grid::thesis();
        let n = g.feature_sets().len();
        let shards: Vec<Shard> = (1..=7).map(|i| Shard { index: i, count: 7 }).collect();
        for set in 0..n {
            assert_eq!(shards.iter().filter(|s| s.takes(set)).count(), 1);
        }
        assert_eq!(
            "3/8".parse::<Shard>().unwrap(),
            Shard { index: 3, count: 8 }
        );
        for bad in ["0/3", "4/3", "3", "a/b", "1/0"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn grid_files_name_their_bad_keys() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("grid.toml");
        std::fs::write(&path, "types = [2]\nsuport = [0.2]\n").unwrap();
        let e = Grid::read(&path).unwrap_err().to_string();
        assert!(e.contains("grid.toml") && e.contains("suport"), "{e}");
        // The toml crate's lines stay lines: the quoted line, then a caret under the key.
        let lines: Vec<&str> = e.lines().collect();
        assert!(
            lines[0].starts_with(&format!("{}: ", path.display())),
            "{e}"
        );
        let quoted = lines.iter().position(|l| l.ends_with("suport = [0.2]"));
        assert!(
            quoted.is_some_and(|q| lines[q + 1].trim_end().ends_with("^^^^^^")),
            "{e}"
        );
        std::fs::write(&path, "types = [3]\n").unwrap();
        let e = Grid::read(&path).unwrap_err().to_string();
        assert!(
            e.contains("types: 3 is not a spin-image type (1 or 2)"),
            "{e}"
        );
        std::fs::write(&path, "alphas = []\n").unwrap();
        assert!(
            Grid::read(&path)
                .unwrap_err()
                .to_string()
                .contains("alphas: empty")
        );
        // Lists whose absence means "the --config value" are refused empty too, not run as if
        // left out.
        for key in ["seeds", "max_document_frequencies"] {
            std::fs::write(&path, format!("{key} = []\n")).unwrap();
            let e = Grid::read(&path).unwrap_err().to_string();
            assert!(
                e.contains(&format!("{key} = []")) && e.contains("empty"),
                "{e}"
            );
        }
        std::fs::write(&path, "types = [2]\nsupports = [0.2]\nrasters = [3]\n").unwrap();
        let g = Grid::read(&path).unwrap();
        assert_eq!(g.feature_sets().len(), 11);
        assert_eq!(g.alphas.len(), 7);
    }

    fn row(levels: usize, method: &str, alpha: Option<f64>) -> SweepRow {
        SweepRow {
            kind: 2,
            support: 0.2,
            raster: 3,
            levels,
            method: method.into(),
            alpha,
            beta: alpha,
            accuracy: 0.5,
            max_document_frequency: None,
            seed: None,
            purity: None,
            intra: None,
            inter: None,
            ratio: None,
            seconds: 1.0,
        }
    }

    #[test]
    fn a_cut_off_last_line_is_dropped_and_a_bad_middle_line_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("results.jsonl");
        let a = serde_json::to_string(&row(3, "lda", Some(0.1))).unwrap();
        let b = serde_json::to_string(&row(4, "single", None)).unwrap();
        let text = format!("{a}\n{b}\n{}", &a[..a.len() / 2]);
        std::fs::write(&path, &text).unwrap();
        let (rows, good) = read_results(&path).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(good as usize, a.len() + b.len() + 2);
        std::fs::write(&path, format!("{a}\nnot json\n{b}\n")).unwrap();
        let e = read_results(&path).unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
        // A complete last row without its line break is kept.
        std::fs::write(&path, format!("{a}\n{b}")).unwrap();
        let (rows, good) = read_results(&path).unwrap();
        assert_eq!((rows.len(), good as usize), (2, a.len() + b.len() + 1));
    }

    #[test]
    fn one_sweep_folder_one_lock_holder_and_a_dead_ones_file_blocks_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        assert!(SweepLock::acquire_if_present(&out).unwrap().is_none());
        assert!(!out.exists(), "acquire_if_present created the folder");
        let held = SweepLock::acquire(&out).unwrap();
        let lock_path = out.join(SWEEP_DIR).join(LOCK_FILE);
        let pid = std::process::id();
        assert_eq!(
            std::fs::read_to_string(&lock_path).unwrap(),
            format!("{pid}\n")
        );
        // flock is per open file: a second taker, even in this process, is refused.
        for second in [
            SweepLock::acquire(&out).map(|_| ()),
            SweepLock::acquire_if_present(&out).map(|_| ()),
        ] {
            let e = second.unwrap_err();
            assert!(
                matches!(e, SweepError::Busy { pid: Some(p), .. } if p == pid),
                "{e}"
            );
            let e = e.to_string();
            let folder = out.join(SWEEP_DIR).display().to_string();
            assert!(
                e.starts_with(&folder) && e.contains(&format!("(pid {pid})")),
                "{e}"
            );
        }
        drop(held);
        assert_eq!(std::fs::read_to_string(&lock_path).unwrap(), "");
        // A lock file left by a killed process (its pid still in it): no one holds the lock.
        std::fs::write(&lock_path, "4194999\n").unwrap();
        let again = SweepLock::acquire_if_present(&out).unwrap().unwrap();
        assert_eq!(again.out(), out);
        assert_eq!(
            std::fs::read_to_string(&lock_path).unwrap(),
            format!("{pid}\n")
        );
    }

    /// A shard folder `dir` of a one-shard sweep with two LDA runs, its results file holding
    /// `lines` (rows of [`shard_rows`], as JSON, or any text).
    fn shard_folder(dir: &Path, lines: &[String]) -> PathBuf {
        let spec = test_spec(merge_grid(), Some(Shard { index: 1, count: 1 }));
        let sweep_dir = dir.join(SWEEP_DIR);
        std::fs::create_dir_all(&sweep_dir).unwrap();
        std::fs::write(
            sweep_dir.join(SPEC_FILE),
            serde_json::to_string(&spec).unwrap(),
        )
        .unwrap();
        std::fs::write(sweep_dir.join(RESULTS_FILE), lines.join("\n") + "\n").unwrap();
        dir.to_path_buf()
    }

    fn merge_grid() -> Grid {
        Grid {
            types: vec![2],
            supports: vec![0.2],
            rasters: vec![3],
            levels: vec![5],
            alphas: vec![0.1, 0.2],
            betas: vec![0.05],
            linkages: false,
            max_document_frequencies: Vec::new(),
            seeds: Vec::new(),
        }
    }

    /// The two rows of [`shard_folder`]'s sweep, with results.
    fn shard_rows() -> Vec<SweepRow> {
        let mut rows: Vec<SweepRow> = todo(&merge_grid(), None, &HashSet::new())
            .iter()
            .flat_map(|(set, jobs)| jobs.iter().flat_map(|j| j.rows(set)))
            .collect();
        for (r, accuracy) in rows.iter_mut().zip([0.75, 0.5]) {
            r.accuracy = accuracy;
            r.seconds = 2.0;
        }
        rows
    }

    fn json(row: &SweepRow) -> String {
        serde_json::to_string(row).unwrap()
    }

    #[test]
    fn merge_drops_identical_duplicate_rows_and_refuses_conflicting_ones() {
        let tmp = tempfile::tempdir().unwrap();
        let [a, b] = <[SweepRow; 2]>::try_from(shard_rows()).unwrap();
        // The same run written again by a second process: the same results, another time.
        let again = SweepRow {
            seconds: 3.5,
            ..b.clone()
        };
        let shard = shard_folder(
            &tmp.path().join("same"),
            &[json(&a), json(&b), json(&again), json(&a)],
        );
        let out = tmp.path().join("out");
        let m = merge(std::slice::from_ref(&shard), &out).unwrap();
        assert_eq!(m.rows, 2);
        let results = shard.join(SWEEP_DIR).join(RESULTS_FILE);
        assert_eq!(m.duplicates, [(results, 2)]);
        let (merged, _) = read_results(&m.results).unwrap();
        assert_eq!(
            merged,
            [a.clone(), b.clone()],
            "the first of each run is kept"
        );

        // Another result for a run: two processes or an edit; named by file, line and run.
        let other = SweepRow {
            accuracy: 0.25,
            ..b.clone()
        };
        let shard = shard_folder(
            &tmp.path().join("other"),
            &[json(&b), json(&a), json(&other)],
        );
        let e = merge(std::slice::from_ref(&shard), &tmp.path().join("out2"))
            .unwrap_err()
            .to_string();
        let results = shard.join(SWEEP_DIR).join(RESULTS_FILE);
        assert!(
            e.starts_with(&format!("{}: line 3: ", results.display())),
            "{e}"
        );
        assert!(
            e.contains(
                "a second row for the run of line 1 (type 2, support 0.2, raster 3, \
                        levels 5, lda alpha 0.2 beta 0.05) with other results (accuracy 0.25, \
                        not 0.5)"
            ),
            "{e}"
        );
        assert!(!tmp.path().join("out2").exists(), "a refused merge wrote");
    }

    /// With more shards than feature settings, the shards that take none are not needed.
    #[test]
    fn merge_needs_only_the_shards_that_take_a_feature_setting() {
        let tmp = tempfile::tempdir().unwrap();
        let rows = shard_rows();
        let shard = shard_folder(&tmp.path().join("shard"), &[json(&rows[0]), json(&rows[1])]);
        // merge_grid has one feature setting: shard 1/3 takes it, 2/3 and 3/3 none.
        let spec = test_spec(merge_grid(), Some(Shard { index: 1, count: 3 }));
        std::fs::write(
            shard.join(SWEEP_DIR).join(SPEC_FILE),
            serde_json::to_string(&spec).unwrap(),
        )
        .unwrap();
        let merged = merge(std::slice::from_ref(&shard), &tmp.path().join("out")).unwrap();
        assert_eq!((merged.rows, merged.shards), (2, 1));
    }

    #[test]
    fn only_a_whole_sweep_and_shard_1_write_the_default_run() {
        assert!(writes_default_run(None));
        assert!(writes_default_run(Some(Shard { index: 1, count: 1 })));
        assert!(writes_default_run(Some(Shard {
            index: 1,
            count: 40
        })));
        for index in 2..=40 {
            assert!(!writes_default_run(Some(Shard { index, count: 40 })));
        }
    }

    /// A run of `corpus` with the three segments of [`test_spec`]'s corpus, as JSON.
    fn tiny_run(corpus: &str) -> String {
        let segments = (0..3)
            .map(|index| crate::report::data::SegmentRow {
                scene: "000000.scan".into(),
                index,
                points: 10,
                truth: None,
                lda: 0,
                theta: vec![0.5, 0.5],
                hclust: BTreeMap::new(),
            })
            .collect();
        let run = RunData {
            corpus: corpus.into(),
            classes: 2,
            settings: crate::report::data::RunSettings {
                kind: 2,
                support: 0.2,
                raster: 3,
                levels: 13,
                alpha: 0.025,
                beta: 0.05,
                topics: 2,
                iterations: 10,
                seed: 1,
                chains: 1,
                burn_in: None,
                max_document_frequency: None,
            },
            segments,
            similarity: vec![vec![1.0; 3]; 3],
            class_similarity: None,
            class_pairs: None,
            accuracy: None,
            scenes: Vec::new(),
            damaged_scenes: Vec::new(),
        };
        serde_json::to_string(&run).unwrap()
    }

    /// [`merge_grid`] with two feature settings (levels 5 and 9): one per shard of two.
    fn two_set_grid() -> Grid {
        Grid {
            levels: vec![5, 9],
            ..merge_grid()
        }
    }

    /// The folders of shards 1/2 and 2/2 of a finished sweep of [`two_set_grid`], without a
    /// run; and all its rows.
    fn two_shards(dir: &Path) -> ([PathBuf; 2], Vec<SweepRow>) {
        let mut all = Vec::new();
        let folders = [1, 2].map(|index| {
            let shard = Shard { index, count: 2 };
            let folder = dir.join(format!("shard-{index}"));
            let sweep_dir = folder.join(SWEEP_DIR);
            std::fs::create_dir_all(&sweep_dir).unwrap();
            let spec = test_spec(two_set_grid(), Some(shard));
            std::fs::write(
                sweep_dir.join(SPEC_FILE),
                serde_json::to_string(&spec).unwrap(),
            )
            .unwrap();
            let rows: Vec<SweepRow> = todo(&spec.grid, Some(shard), &HashSet::new())
                .iter()
                .flat_map(|(set, jobs)| jobs.iter().flat_map(|j| j.rows(set)))
                .collect();
            let text: String = rows.iter().map(|r| json(r) + "\n").collect();
            std::fs::write(sweep_dir.join(RESULTS_FILE), text).unwrap();
            all.extend(rows);
            folder
        });
        sort_rows(&mut all);
        (folders, all)
    }

    /// Shard 1 alone writes the default run: the merge copies it, in whatever order the shard
    /// folders are given, and of shard folders that each have one (written by an earlier
    /// version) it copies shard 1's.
    #[test]
    fn merge_copies_the_default_run_from_shard_1_in_any_order() {
        let tmp = tempfile::tempdir().unwrap();
        let ([one, two], all) = two_shards(tmp.path());
        std::fs::create_dir_all(one.join("ply")).unwrap();
        std::fs::write(one.join("ply").join("000000.ply"), "ply of shard 1").unwrap();
        std::fs::write(one.join("model.tslda"), "model of shard 1").unwrap();
        std::fs::write(one.join(RUN_FILE), tiny_run("one")).unwrap();
        let out = tmp.path().join("out");
        let m = merge_with_run(&[two.clone(), one.clone()], &out).unwrap();
        assert_eq!(m.run_from.as_deref(), Some(one.as_path()));
        let (rows, _) = read_results(&m.results).unwrap();
        assert_eq!(rows, all);
        drop(m);
        let read = |p: PathBuf| std::fs::read_to_string(p).unwrap();
        assert_eq!(read(out.join(RUN_FILE)), tiny_run("one"));
        assert_eq!(read(out.join("model.tslda")), "model of shard 1");
        assert_eq!(read(out.join("ply").join("000000.ply")), "ply of shard 1");

        // Shards of an earlier version: a run in each; shard 1's is copied, given second.
        std::fs::write(two.join(RUN_FILE), tiny_run("two")).unwrap();
        std::fs::write(two.join("model.tslda"), "model of shard 2").unwrap();
        let out = tmp.path().join("old");
        let m = merge(&[two.clone(), one.clone()], &out).unwrap();
        assert_eq!(m.run_from.as_deref(), Some(one.as_path()));
        assert_eq!(read(out.join(RUN_FILE)), tiny_run("one"));
        assert_eq!(read(out.join("model.tslda")), "model of shard 1");
        drop(m);
        // Without shard 1's, the next shard's that has one.
        std::fs::remove_file(one.join(RUN_FILE)).unwrap();
        let out = tmp.path().join("second");
        let m = merge_with_run(&[one.clone(), two.clone()], &out).unwrap();
        assert_eq!(m.run_from.as_deref(), Some(two.as_path()));
        assert_eq!(read(out.join(RUN_FILE)), tiny_run("two"));
    }

    /// With no default run in any shard folder (shard 1's removed, or never written), the merge
    /// for a report is refused before anything is written, naming shard 1's folder and the
    /// command that writes its run; with a run in `--out` it keeps that one. [`merge`] alone
    /// merges the rows without a run.
    #[test]
    fn a_merge_without_a_default_run_anywhere_is_refused_before_writing() {
        let tmp = tempfile::tempdir().unwrap();
        let ([one, two], all) = two_shards(tmp.path());
        let out = tmp.path().join("out");
        let e = merge_with_run(&[two.clone(), one.clone()], &out).unwrap_err();
        assert!(
            matches!(e, SweepError::NoDefaultRun { count: 2, .. }),
            "{e}"
        );
        assert_eq!(
            e.to_string(),
            format!(
                "merge: no default run (run.json) for the merged sweep's report: shard 1/2 ({}) \
                 has none, nor has any other shard folder or {}; of a sharded sweep only shard 1 \
                 writes it, before its first run. Run shard 1 again (tiltscan-learn sweep c \
                 --out {} --shard 1/2, with the same --grid and --config: its runs are done, so \
                 it only writes the default run), then merge again",
                one.display(),
                out.display(),
                one.display()
            )
        );
        assert!(!out.exists(), "a refused merge wrote");

        // A run in --out (of the sweep's three segments): kept.
        std::fs::create_dir_all(&out).unwrap();
        std::fs::write(out.join(RUN_FILE), tiny_run("mine")).unwrap();
        let m = merge_with_run(&[one.clone(), two.clone()], &out).unwrap();
        assert_eq!(m.run_from, None);
        drop(m);
        assert_eq!(
            std::fs::read_to_string(out.join(RUN_FILE)).unwrap(),
            tiny_run("mine")
        );

        let bare = tmp.path().join("bare");
        let m = merge(&[one, two], &bare).unwrap();
        assert_eq!((m.run_from.clone(), m.rows), (None, all.len()));
        assert!(!bare.join(RUN_FILE).exists());
    }

    /// A `run.json` cut off by an earlier version, in the folder of shard 2..N, which writes no
    /// default run: removing it lets the shard go on without one, and the message says so.
    #[test]
    fn a_cut_off_run_in_a_shard_folder_says_what_removing_it_does() {
        let tmp = tempfile::tempdir().unwrap();
        let run = tiny_run("c");
        std::fs::write(tmp.path().join(RUN_FILE), &run[..run.len() / 2]).unwrap();
        let message = |shard| {
            let spec = test_spec(merge_grid(), shard);
            let e = check_out_against(&spec, &[], "this corpus", tmp.path()).unwrap_err();
            assert!(matches!(e, SweepError::UnreadableRun { .. }), "{e}");
            e.to_string()
        };
        for shard in [None, Some(Shard { index: 1, count: 3 })] {
            let e = message(shard);
            assert!(
                e.ends_with(
                    "cut off or damaged; remove it and the sweep writes the default run again \
                     (or use a new --out)"
                ),
                "{e}"
            );
        }
        let e = message(Some(Shard { index: 2, count: 3 }));
        assert!(
            e.ends_with(
                "cut off or damaged; remove it and the shard goes on without it (of a sharded \
                 sweep only shard 1 writes the default run) (or use a new --out)"
            ),
            "{e}"
        );
    }

    #[test]
    fn merge_into_a_folder_being_written_is_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let rows = shard_rows();
        let shard = shard_folder(&tmp.path().join("shard"), &[json(&rows[0]), json(&rows[1])]);
        let out = tmp.path().join("out");
        let held = SweepLock::acquire(&out).unwrap();
        let e = merge(std::slice::from_ref(&shard), &out).unwrap_err();
        assert!(matches!(e, SweepError::Busy { .. }), "{e}");
        assert!(!out.join(SWEEP_DIR).join(RESULTS_FILE).exists());
        drop(held);
        // A run writing into `out`: refused too.
        let held = crate::run::RunLock::acquire(&out).unwrap();
        let e = merge(std::slice::from_ref(&shard), &out).unwrap_err();
        assert!(
            matches!(e, SweepError::Run(crate::run::RunError::Busy { .. })),
            "{e}"
        );
        drop(held);
        // The shard's own run lock file is not copied over `out`'s, which the merge holds
        // (with this process's id in it) until its result is dropped.
        let lock_file = out.join(crate::run::RUN_LOCK_FILE);
        std::fs::write(shard.join(crate::run::RUN_LOCK_FILE), "4194999\n").unwrap();
        let merged = merge(&[shard], &out).unwrap();
        assert_eq!(merged.rows, 2);
        let pid = format!("{}\n", std::process::id());
        assert_eq!(std::fs::read_to_string(&lock_file).unwrap(), pid);
        assert!(
            crate::run::RunLock::acquire(&out).is_err(),
            "released early"
        );
        drop(merged);
        assert_eq!(std::fs::read_to_string(&lock_file).unwrap(), "");
    }

    #[test]
    fn rows_sort_in_grid_order() {
        let mut rows = vec![
            row(4, "single", None),
            row(3, "average", None),
            row(3, "lda", Some(0.2)),
            row(3, "lda", Some(0.1)),
        ];
        sort_rows(&mut rows);
        let order: Vec<(usize, &str)> =
            rows.iter().map(|r| (r.levels, r.method.as_str())).collect();
        assert_eq!(
            order,
            [(3, "lda"), (3, "lda"), (3, "average"), (4, "single")]
        );
        assert_eq!(rows[0].alpha, Some(0.1));
    }

    /// The grid of 5 runs on [`crate::method::toy_prepared`]: two LDA runs and the three linkages.
    fn toy_grid() -> Grid {
        Grid {
            types: vec![2],
            supports: vec![0.2],
            rasters: vec![3],
            levels: vec![13],
            alphas: vec![0.1, 0.2],
            betas: vec![0.05],
            linkages: true,
            max_document_frequencies: Vec::new(),
            seeds: Vec::new(),
        }
    }

    fn toy_config() -> RunConfig {
        let mut base = RunConfig::thesis(2).unwrap();
        base.lda.iterations = 10;
        base.lda.burn_in = 5;
        base.lda.chains = 1;
        base
    }

    /// [`sweep_locked`] of [`toy_grid`] over `prepared` into the folder of `lock`.
    fn toy_sweep_locked(lock: &SweepLock, prepared: &Prepared, hooks: Hooks<'_>) -> SweepOutcome {
        sweep_locked(
            lock,
            "toy",
            prepared,
            &toy_config(),
            &toy_grid(),
            None,
            hooks,
        )
        .unwrap()
    }

    /// A finished sweep of [`toy_grid`] in `out`; its results file's rows in grid order.
    fn toy_sweep(prepared: &Prepared, out: &Path) -> Vec<SweepRow> {
        let outcome = sweep(
            "toy",
            prepared,
            &toy_config(),
            &toy_grid(),
            None,
            out,
            &|_| {},
        )
        .unwrap();
        assert_eq!(outcome.added, 5);
        let (mut rows, _) = read_results(&outcome.results).unwrap();
        sort_rows(&mut rows);
        rows
    }

    #[test]
    fn a_resumed_sweep_refuses_a_row_its_grid_does_not_have_before_any_work() {
        let tmp = tempfile::tempdir().unwrap();
        let prepared = method::toy_prepared();
        let out = tmp.path().join("out");
        let rows = toy_sweep(&prepared, &out);
        let results = out.join(SWEEP_DIR).join(RESULTS_FILE);
        // A valid row, but of levels 9: not a run of this sweep.
        let foreign = SweepRow {
            levels: 9,
            ..rows[0].clone()
        };
        let mut text: String = rows.iter().map(|r| json(r) + "\n").collect();
        text.push_str(&(json(&foreign) + "\n"));
        std::fs::write(&results, &text).unwrap();
        let called = AtomicBool::new(false);
        let e = sweep(
            "toy",
            &prepared,
            &toy_config(),
            &toy_grid(),
            None,
            &out,
            &|_| called.store(true, Ordering::Relaxed),
        )
        .unwrap_err()
        .to_string();
        // The report's words for it.
        assert_eq!(
            e,
            format!(
                "{}: line 6: a run the sweep's grid (in sweep.json) does not have: type 2, \
                 support 0.2, raster 3, levels 9, lda alpha 0.1 beta 0.05",
                results.display()
            )
        );
        assert!(!called.into_inner(), "the refused sweep started");
        assert_eq!(std::fs::read_to_string(&results).unwrap(), text);
    }

    /// [`Hooks::stop`] (a SIGINT in the CLI) stops the sweep between runs: the runs done are
    /// written, [`SweepOutcome::stopped`] says so, and the same sweep started again does the
    /// rest, to the rows of a sweep never stopped.
    #[test]
    fn a_sweep_asked_to_stop_ends_after_the_run_in_progress_and_resumes() {
        let tmp = tempfile::tempdir().unwrap();
        let prepared = method::toy_prepared();
        let mut whole = toy_sweep(&prepared, &tmp.path().join("whole"));
        let out = tmp.path().join("out");
        let finished = AtomicUsize::new(0);
        // One thread: the run in progress when the stop is asked is the only one.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let lock = SweepLock::acquire(&out).unwrap();
        let outcome = pool.install(|| {
            toy_sweep_locked(
                &lock,
                &prepared,
                Hooks {
                    progress: &|p| finished.store(p.done, Ordering::SeqCst),
                    stop: &|| finished.load(Ordering::SeqCst) > 0,
                    ..Hooks::NONE
                },
            )
        });
        drop(lock);
        assert!(outcome.stopped);
        // One job's rows: an LDA run's one, or the linkage job's three.
        assert!(matches!(outcome.added, 1 | 3), "{}", outcome.added);
        let (written, _) = read_results(&outcome.results).unwrap();
        assert_eq!(written.len(), outcome.added);

        let again = toy_sweep_locked(&SweepLock::acquire(&out).unwrap(), &prepared, Hooks::NONE);
        assert!(!again.stopped);
        assert_eq!(
            (again.resumed, again.added),
            (outcome.added, 5 - outcome.added)
        );
        let (mut rows, _) = read_results(&again.results).unwrap();
        sort_rows(&mut rows);
        for r in rows.iter_mut().chain(whole.iter_mut()) {
            r.seconds = 0.0;
        }
        assert_eq!(rows, whole);
    }

    #[test]
    fn a_partly_done_linkage_job_counts_only_its_missing_rows() {
        let tmp = tempfile::tempdir().unwrap();
        let prepared = method::toy_prepared();
        let out = tmp.path().join("out");
        let rows = toy_sweep(&prepared, &out);
        assert_eq!(rows[4].method, "single");
        let results = out.join(SWEEP_DIR).join(RESULTS_FILE);
        // The last line (the third linkage's) cut off mid-row by a kill.
        let mut text: String = rows[..4].iter().map(|r| json(r) + "\n").collect();
        let last = json(&rows[4]);
        text.push_str(&last[..last.len() / 2]);
        std::fs::write(&results, &text).unwrap();
        let seen = Mutex::new(Vec::new());
        let warnings = Mutex::new(Vec::new());
        let lock = SweepLock::acquire(&out).unwrap();
        let outcome = toy_sweep_locked(
            &lock,
            &prepared,
            Hooks {
                progress: &|p| {
                    seen.lock().unwrap().push((p.done, p.todo, p.resumed));
                },
                warn: &|w| warnings.lock().unwrap().push(w.to_owned()),
                ..Hooks::NONE
            },
        );
        assert_eq!(seen.into_inner().unwrap(), [(0, 1, 4), (1, 1, 4)]);
        assert_eq!((outcome.added, outcome.resumed), (1, 4));
        // The dropped line is said, once, with the file and the line.
        assert_eq!(outcome.dropped_line, Some(5));
        assert_eq!(
            warnings.into_inner().unwrap(),
            [format!(
                "{}: line 5 is cut off (the sweep was stopped while writing it): dropped, and \
                 its run is done again",
                results.display()
            )]
        );
        let (again, _) = read_results(&results).unwrap();
        assert_eq!(again.len(), 5);
    }

    #[test]
    fn a_repeated_grid_value_and_another_sweeps_setting_are_named_with_their_values() {
        let grid = Grid {
            alphas: vec![0.1, 0.2, 0.1],
            ..Grid::thesis()
        };
        assert_eq!(
            grid.validate().unwrap_err(),
            "alphas: 0.1 is repeated; give each value once"
        );
        let grid = Grid {
            levels: vec![3, 5, 5],
            ..Grid::thesis()
        };
        assert_eq!(
            grid.validate().unwrap_err(),
            "levels: 5 is repeated; give each value once"
        );
        let ours = test_spec(merge_grid(), Some(Shard { index: 1, count: 2 }));
        let theirs = SweepSpec {
            shard: Some(Shard { index: 2, count: 2 }),
            ..ours.clone()
        };
        assert_eq!(
            theirs.difference(&ours, "this sweep's").unwrap(),
            "its shard is 2/2, this sweep's 1/2"
        );
        let theirs = SweepSpec {
            iterations: 99,
            ..ours.clone()
        };
        assert_eq!(
            theirs.difference(&ours, "this sweep's").unwrap(),
            "its iterations are 99, this sweep's 10"
        );
        let mut grid = merge_grid();
        grid.levels = vec![9];
        let theirs = SweepSpec {
            grid,
            ..ours.clone()
        };
        assert_eq!(
            theirs.difference(&ours, "this sweep's").unwrap(),
            "its grid's levels are [9], this sweep's [5]"
        );
        let theirs = SweepSpec {
            shard: None,
            ..ours.clone()
        };
        assert_eq!(
            theirs.difference(&ours, "this sweep's").unwrap(),
            "its shard is none (the whole grid), this sweep's 1/2"
        );
    }

    /// The settings a `--config` may change that the grid does not cover (the normals' radius
    /// among them) and the truth the rows were scored against tell sweeps apart; a sweep
    /// written before they were recorded is compared without them.
    #[test]
    fn fixed_settings_and_truth_tell_sweeps_apart_when_both_recorded_them() {
        let base = RunConfig::thesis(2).unwrap();
        let fixed = fixed_settings(&base);
        assert_eq!(fixed["normals.radius"], "0.15");
        assert_eq!(fixed["lda.topics"], "2");
        assert_eq!(fixed["segment.gap"], "0.08");
        assert!(fixed.contains_key("background.seed"));
        let ours = SweepSpec {
            fixed: fixed.clone(),
            truth_fingerprint: Some("3 of 3 segments with a class, crc 00000001".into()),
            ..test_spec(merge_grid(), None)
        };
        assert_eq!(ours.difference(&ours.clone(), "this sweep's"), None);

        let mut wider = base.clone();
        wider.prepare.normals = crate::normals::NormalParams::new(0.3).unwrap();
        let theirs = SweepSpec {
            fixed: fixed_settings(&wider),
            ..ours.clone()
        };
        assert_eq!(
            theirs.difference(&ours, "this sweep's").unwrap(),
            "its normals.radius is 0.3, this sweep's 0.15"
        );
        let theirs = SweepSpec {
            truth_fingerprint: Some("3 of 3 segments with a class, crc 00000002".into()),
            ..ours.clone()
        };
        assert_eq!(
            theirs.difference(&ours, "this sweep's").unwrap(),
            "its rows were scored against other truth: 3 of 3 segments with a class, crc \
             00000002, this sweep's 3 of 3 segments with a class, crc 00000001"
        );
        // Written before either was recorded: the same sweep.
        let old = SweepSpec {
            fixed: BTreeMap::new(),
            truth_fingerprint: None,
            ..ours.clone()
        };
        assert_eq!(old.difference(&ours, "this sweep's"), None);
        assert_eq!(ours.difference(&old, "this sweep's"), None);
        let text = serde_json::to_string(&old).unwrap();
        assert!(!text.contains("fixed") && !text.contains("truth"), "{text}");
    }
}
