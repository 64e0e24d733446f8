//! `tiltscan-learn run`: the whole method on one corpus with one parameter set, written to a
//! folder with its report.
//!
//! ```text
//! OUT/
//!   run.json          the report's input (segments, topics, similarity, scores, scene points)
//!   model.tslda       the trained LDA model (for `classify`), vocabulary.txt beside it
//!   bags.ldac         one LDA-C document per segment, segments.csv saying which is which
//!   ply/NNNNNN.ply    each scene's points with segment, topic label and topic colour
//!   report/           report.html, summary.json, figures (see `report`)
//! ```
//!
//! The settings default to the thesis's recommendation (type 2 spin images, support 0.2 m,
//! raster 3 × 3, 13 levels, alpha 0.025, beta 0.05, T = K; of [`DEFAULT_CHAINS`] Gibbs chains
//! the most likely is kept) and can be changed by a TOML file
//! (see [`RunConfigFile`]); an unknown key is an error naming it.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::background::{Crop, PlaneParams};
use crate::cloud::Cloud;
use crate::evaluate::Score;
use crate::io::{self, ply::PlyEncoding};
use crate::lda::LdaParams;
use crate::method::{self, Bags, Evaluation, MethodError, PrepareParams, Prepared};
use crate::model::{self, ModelFile, TrainingRecord, VocabularyRef};
use crate::normals::NormalParams;
use crate::report::data::{
    Accuracy, ClassPairs, ClassSimilarityRow, MethodScores, RunData, RunSettings, ScenePoints,
    SegmentRow,
};
use crate::segment::SegmentParams;
use crate::similarity;
use crate::spin::{SpinKind, SpinParams};

/// An error of `run` other than the method's own.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The method failed.
    #[error(transparent)]
    Method(#[from] MethodError),
    /// The configuration file is unreadable, has an unknown key or a bad value.
    #[error("{}: {message}", path.display())]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong, with line and key where known.
        message: String,
    },
    /// A parameter is out of range.
    #[error("{0}")]
    Parameter(String),
    /// An output could not be written.
    #[error("{}: {message}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// Another process holds the output folder's [`RunLock`].
    #[error(
        "{}: another run, sweep or sweep merge{} is writing a run into this folder; let it \
         finish or stop it, or use another --out",
        dir.display(),
        pid.map_or_else(String::new, |p| format!(" (pid {p})"))
    )]
    Busy {
        /// The output folder.
        dir: PathBuf,
        /// The process holding the lock, as it wrote it into the lock file; `None` when the
        /// file does not say (yet).
        pid: Option<u32>,
    },
}

/// The lock file in a run's output folder ([`RunLock`]).
pub const RUN_LOCK_FILE: &str = "run.lock";

/// The exclusive right to write a run into an output folder: an advisory lock (`flock`) on
/// `OUT/run.lock` ([`RUN_LOCK_FILE`]; [`crate::lockfile`]), held by `run` from before it reads
/// the corpus until its report is written, and by `sweep` and `sweep merge`, which write a run
/// and a report beside the sweep. Two of them started into one folder would otherwise write
/// `run.json`, the model and the report over each other, leaving the files of two runs. The
/// lock is released when the process ends, however it ends.
#[derive(Debug)]
pub struct RunLock {
    _lock: crate::lockfile::FileLock,
}

/// Without file locks, what [`RunLock`] cannot promise.
const RUN_LOCK_UNSUPPORTED: &str = "a run needs a file system with file locks (flock), so that two runs never write into one \
     folder";

impl RunLock {
    /// Takes the lock of the output folder `out`, creating the folder and the lock file when
    /// missing; [`RunError::Busy`] when another process holds it.
    pub fn acquire(out: &Path) -> Result<Self, RunError> {
        std::fs::create_dir_all(out).map_err(|e| write_err(out)(&e))?;
        crate::lockfile::FileLock::try_acquire(&out.join(RUN_LOCK_FILE), RUN_LOCK_UNSUPPORTED)
            .map(|lock| Self { _lock: lock })
            .map_err(|e| Self::error(out, e))
    }

    /// [`RunLock::acquire`] when `out/run.lock` exists; `None`, and nothing created, when it
    /// does not (no one holds it then). For refusing a second run early, before the corpus is
    /// read, without leaving a file behind when the command is refused for another reason;
    /// [`RunLock::acquire`] takes it once the checks are done.
    pub fn acquire_if_present(out: &Path) -> Result<Option<Self>, RunError> {
        crate::lockfile::FileLock::try_acquire_existing(
            &out.join(RUN_LOCK_FILE),
            RUN_LOCK_UNSUPPORTED,
        )
        .map(|lock| lock.map(|lock| Self { _lock: lock }))
        .map_err(|e| Self::error(out, e))
    }

    fn error(out: &Path, e: crate::lockfile::LockError) -> RunError {
        match e {
            crate::lockfile::LockError::Busy { pid, .. } => RunError::Busy {
                dir: out.to_path_buf(),
                pid,
            },
            crate::lockfile::LockError::Io { path, message } => RunError::Write { path, message },
        }
    }
}

/// Gibbs chains a run trains, keeping the one of highest log-likelihood.
pub const DEFAULT_CHAINS: usize = 4;
/// Gibbs sweeps per chain. The thesis gives no number of sweeps or burn-in (only that states
/// far enough apart are averaged, §3.3): this is the project's choice, kept for its time
/// (learner/RESULTS.md: four chains of 2,000 sweeps gave 87.8 % on corpus two against 86.1 %
/// at these, seeds 1–5).
pub const DEFAULT_ITERATIONS: usize = 500;
/// Burn-in sweeps of [`DEFAULT_ITERATIONS`] (this project's choice, as the sweeps are).
pub const DEFAULT_BURN_IN: usize = 300;

/// The burn-in when `[lda] iterations` is set and `burn_in` is not: [`DEFAULT_BURN_IN`], or the same share of the iterations (3/5) when they are fewer than
/// [`DEFAULT_ITERATIONS`], so that a shorter chain alone is valid (100 iterations: 60 burn-in).
pub fn default_burn_in(iterations: usize) -> usize {
    DEFAULT_BURN_IN.min(iterations * DEFAULT_BURN_IN / DEFAULT_ITERATIONS)
}

/// Everything a run needs.
#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// Background, segmentation and normals.
    pub prepare: PrepareParams,
    /// Spin images.
    pub spin: SpinParams,
    /// LDA; `topics` is the number of classes unless the file says otherwise.
    pub lda: LdaParams,
    /// The number of classes K (LDA topics and baseline clusters).
    pub classes: usize,
    /// Words in more than this fraction of the segments are dropped as stop words
    /// ([`method::bags`]); `None` keeps every word, as the thesis did.
    pub max_document_frequency: Option<f64>,
    /// Seeds LDA.
    pub seed: u64,
    /// About this many points per scene go into `run.json` for the scene images: every point
    /// of a segment, and the background thinned to make up the rest.
    pub scene_points: usize,
}

impl RunConfig {
    /// The thesis's recommended settings for `classes` classes.
    pub fn thesis(classes: usize) -> Result<Self, RunError> {
        if classes == 0 {
            return Err(RunError::Parameter("--classes must be at least 1".into()));
        }
        let spin = SpinParams::new(SpinKind::Angles, 0.2, 3, 13)
            .map_err(|e| RunError::Parameter(e.to_string()))?;
        let mut lda = LdaParams::new(classes);
        lda.alpha = 0.025;
        lda.beta = 0.05;
        lda.iterations = DEFAULT_ITERATIONS;
        lda.burn_in = DEFAULT_BURN_IN;
        // Not the thesis's (it ran one chain): four chains, the most likely one kept, which
        // uses no labels and measured +4 points on corpus two (lda::train, RESULTS.md).
        lda.chains = DEFAULT_CHAINS;
        Ok(Self {
            prepare: PrepareParams::for_rooms()?,
            spin,
            lda,
            classes,
            max_document_frequency: Some(0.7),
            seed: 1,
            scene_points: 20_000,
        })
    }

    /// Applies a configuration file over these settings.
    pub fn apply(&mut self, file: &RunConfigFile) -> Result<(), RunError> {
        let bad = |section: &str, e: &dyn std::fmt::Display| {
            RunError::Parameter(format!("[{section}]: {e}"))
        };
        if let Some(b) = &file.background {
            let mut planes = PlaneParams::new(
                b.planes.unwrap_or(self.prepare.planes.planes()),
                b.threshold.unwrap_or(self.prepare.planes.threshold()),
                b.iterations.unwrap_or(self.prepare.planes.iterations()),
            )
            .map_err(|e| bad("background", &e))?
            .with_refinements(self.prepare.planes.refinements())
            .with_min_inliers(b.min_inliers.unwrap_or(self.prepare.planes.min_inliers()));
            let room_axes = b.room_axes.or(self.prepare.planes.room_axes());
            planes = match room_axes {
                Some(0.0) | None => planes.without_room_axes(),
                Some(t) => planes.with_room_axes(t).map_err(|_| {
                    bad(
                        "background",
                        &format!(
                            "room_axes {t}: must be 0 (remove planes of any orientation) or an \
                             angle in degrees above 0 and below 45"
                        ),
                    )
                })?,
            };
            self.prepare.planes = planes;
            if b.min_range.is_some() || b.max_range.is_some() {
                // One limit given keeps the other as it was.
                let (min, max) = self.prepare.crop.range().unwrap_or((0.0, f64::MAX));
                self.prepare.crop = Crop::none()
                    .with_range(b.min_range.unwrap_or(min), b.max_range.unwrap_or(max))
                    .map_err(|e| bad("background", &e))?;
            }
            if let Some(seed) = b.seed {
                self.prepare.seed = seed;
            }
        }
        if let Some(s) = &file.segment {
            let cur = &self.prepare.segment;
            self.prepare.segment = SegmentParams::new(
                s.gap.unwrap_or(cur.gap()),
                s.min_points.unwrap_or(cur.min_points()),
                s.max_points.unwrap_or(cur.max_points()),
            )
            .map_err(|e| bad("segment", &e))?;
            match s.vertical_gap {
                Some(v) => self.prepare.vertical_gap = v,
                // Left out, it follows a gap set above it: only a vertical gap written below
                // the gap is a mistake worth refusing.
                None => {
                    let gap = self.prepare.segment.gap();
                    if self.prepare.vertical_gap < gap {
                        self.prepare.vertical_gap = gap;
                    }
                }
            }
        }
        if let Some(n) = &file.normals
            && let Some(r) = n.radius
        {
            self.prepare.normals = NormalParams::new(r).map_err(|e| bad("normals", &e))?;
        }
        if let Some(f) = &file.features {
            let kind = match f.kind {
                Some(k) => SpinKind::from_number(k)
                    .ok_or_else(|| bad("features", &format!("type {k}: must be 1 or 2")))?,
                None => self.spin.kind(),
            };
            self.spin = SpinParams::new(
                kind,
                f.support.unwrap_or(self.spin.support()),
                f.raster.unwrap_or(self.spin.raster()),
                f.levels.unwrap_or(self.spin.levels()),
            )
            .map_err(|e| bad("features", &e))?;
            if let Some(f) = f.max_document_frequency {
                // Checked here: 1 and above would all read as "keep every word".
                if !(f > 0.0 && f <= 1.0) {
                    return Err(bad("features", &max_document_frequency_error(f)));
                }
                self.max_document_frequency = (f < 1.0).then_some(f);
            }
        }
        if let Some(l) = &file.lda {
            self.lda.alpha = l.alpha.unwrap_or(self.lda.alpha);
            self.lda.beta = l.beta.unwrap_or(self.lda.beta);
            self.lda.topics = l.topics.unwrap_or(self.lda.topics);
            self.lda.iterations = l.iterations.unwrap_or(self.lda.iterations);
            self.lda.burn_in = match (l.burn_in, l.iterations) {
                (Some(b), _) => b,
                // The default burn-in follows the iterations the file sets.
                (None, Some(n)) => default_burn_in(n),
                (None, None) => self.lda.burn_in,
            };
            if l.iterations.is_none() && self.lda.burn_in >= self.lda.iterations {
                return Err(bad(
                    "lda",
                    &format!(
                        "burn_in {}: must be below iterations, which is {} unless set; set \
                         [lda] iterations too",
                        self.lda.burn_in, self.lda.iterations
                    ),
                ));
            }
            self.seed = l.seed.unwrap_or(self.seed);
            self.lda.chains = l.chains.unwrap_or(self.lda.chains);
        }
        self.validate()
    }

    /// Checks what the parameter constructors cannot.
    pub fn validate(&self) -> Result<(), RunError> {
        if let Some(f) = self.max_document_frequency
            && !(f > 0.0 && f <= 1.0)
        {
            return Err(RunError::Parameter(format!(
                "[features]: {}",
                max_document_frequency_error(f)
            )));
        }
        let v = self.prepare.vertical_gap;
        if !(v.is_finite() && v > 0.0) {
            return Err(RunError::Parameter(format!(
                "[segment]: vertical_gap {v}: must be a positive number of metres"
            )));
        }
        let gap = self.prepare.segment.gap();
        if v < gap {
            return Err(RunError::Parameter(format!(
                "[segment]: vertical_gap {v} is below gap {gap}: the vertical gap must be at \
                 least the horizontal one (left out, it is the larger of {} and gap)",
                method::DEFAULT_VERTICAL_GAP
            )));
        }
        self.lda
            .validate()
            .map_err(|e| RunError::Parameter(format!("[lda]: {e}")))
    }

    /// The feature parameters as the model file records them.
    pub fn feature_record(&self) -> BTreeMap<String, String> {
        let mut record = feature_record(&self.spin, &self.prepare);
        record.insert(
            "stop.max_document_frequency".to_owned(),
            self.max_document_frequency
                .map_or_else(|| "none".to_owned(), |f| f.to_string()),
        );
        record.extend(preparation_record(&self.prepare));
        record
    }
}

/// The background and segmentation settings as a model file records them, under the
/// `--config` file's own names (`background.planes`, `segment.gap`, ...), so that `classify`
/// can prepare unseen scans the way the training's were ([`RunConfigFile::from_record`]).
pub fn preparation_record(prepare: &PrepareParams) -> BTreeMap<String, String> {
    let p = &prepare.planes;
    let mut record = BTreeMap::new();
    let mut put = |key: &str, value: String| {
        record.insert(key.to_owned(), value);
    };
    put("background.planes", p.planes().to_string());
    put("background.threshold", p.threshold().to_string());
    put("background.iterations", p.iterations().to_string());
    put("background.min_inliers", p.min_inliers().to_string());
    put(
        "background.room_axes",
        p.room_axes().unwrap_or(0.0).to_string(),
    );
    if let Some((min, max)) = prepare.crop.range() {
        put("background.min_range", min.to_string());
        put("background.max_range", max.to_string());
    }
    put("segment.gap", prepare.segment.gap().to_string());
    put("segment.vertical_gap", prepare.vertical_gap.to_string());
    put(
        "segment.min_points",
        prepare.segment.min_points().to_string(),
    );
    put(
        "segment.max_points",
        prepare.segment.max_points().to_string(),
    );
    record
}

fn max_document_frequency_error(f: f64) -> String {
    format!("max_document_frequency {f}: must be in (0, 1] (1 keeps every word)")
}

/// The feature parameters that make words comparable, as a model file records them: the
/// spin-image parameters ([`model::feature_parameters`]) and the normal radius.
pub fn feature_record(spin: &SpinParams, prepare: &PrepareParams) -> BTreeMap<String, String> {
    let mut record = model::feature_parameters(spin);
    record.insert(
        "normals.radius".to_owned(),
        prepare.normals.radius().to_string(),
    );
    record
}

/// The `--config` file: every key optional, unknown keys refused.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfigFile {
    /// `[background]`.
    pub background: Option<BackgroundSection>,
    /// `[segment]`.
    pub segment: Option<SegmentSection>,
    /// `[normals]`.
    pub normals: Option<NormalsSection>,
    /// `[features]`.
    pub features: Option<FeaturesSection>,
    /// `[lda]`.
    pub lda: Option<LdaSection>,
}

/// `[background]`: RANSAC planes and the range crop.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackgroundSection {
    /// Planes removed per scene.
    pub planes: Option<usize>,
    /// Inlier distance, metres.
    pub threshold: Option<f64>,
    /// RANSAC samples per plane.
    pub iterations: Option<usize>,
    /// A plane with fewer inliers is not removed.
    pub min_inliers: Option<usize>,
    /// Only floor/ceiling and walls on the room's axes are removed, within this many degrees
    /// (0 removes planes of any orientation).
    pub room_axes: Option<f64>,
    /// Points nearer to the sensor are dropped, metres.
    pub min_range: Option<f64>,
    /// Points farther from the sensor are dropped, metres.
    pub max_range: Option<f64>,
    /// RANSAC seed.
    pub seed: Option<u64>,
}

/// `[segment]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentSection {
    /// Horizontal gap, metres.
    pub gap: Option<f64>,
    /// Vertical gap, metres.
    pub vertical_gap: Option<f64>,
    /// Smallest segment.
    pub min_points: Option<usize>,
    /// Largest segment.
    pub max_points: Option<usize>,
}

/// `[normals]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NormalsSection {
    /// PCA radius, metres.
    pub radius: Option<f64>,
}

/// `[features]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeaturesSection {
    /// Spin-image type, 1 or 2.
    #[serde(rename = "type")]
    pub kind: Option<u8>,
    /// Support distance, metres.
    pub support: Option<f64>,
    /// Raster k.
    pub raster: Option<usize>,
    /// Levels v.
    pub levels: Option<usize>,
    /// Stop words: words in more than this fraction of the segments are dropped (1 keeps all).
    pub max_document_frequency: Option<f64>,
}

/// `[lda]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LdaSection {
    /// Document-topic prior.
    pub alpha: Option<f64>,
    /// Topic-word prior.
    pub beta: Option<f64>,
    /// Topics T (default: the number of classes).
    pub topics: Option<usize>,
    /// Gibbs sweeps.
    pub iterations: Option<usize>,
    /// Burn-in sweeps.
    pub burn_in: Option<usize>,
    /// Seed.
    pub seed: Option<u64>,
    /// Independent Gibbs chains, the one of highest log-likelihood kept (1: a single chain).
    pub chains: Option<usize>,
}

impl RunConfigFile {
    /// Reads and parses a configuration file.
    pub fn read(path: &Path) -> Result<Self, RunError> {
        let text = std::fs::read_to_string(path).map_err(|e| RunError::Config {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        toml::from_str(&text).map_err(|e| RunError::Config {
            path: path.to_path_buf(),
            message: toml_message(&e),
        })
    }
}

impl RunConfigFile {
    /// The background, segmentation and normals sections a model file recorded
    /// ([`preparation_record`], [`feature_record`]); `path` names the model in errors. Keys it lacks (a model
    /// from before they were recorded) stay unset.
    pub fn from_record(path: &Path, record: &BTreeMap<String, String>) -> Result<Self, RunError> {
        fn get<T: std::str::FromStr>(
            path: &Path,
            record: &BTreeMap<String, String>,
            key: &str,
        ) -> Result<Option<T>, RunError> {
            record
                .get(key)
                .map(|v| {
                    v.parse().map_err(|_| RunError::Config {
                        path: path.to_path_buf(),
                        message: format!(
                            "the model records {key} = {v:?}, which is not a valid value"
                        ),
                    })
                })
                .transpose()
        }
        let background = BackgroundSection {
            planes: get(path, record, "background.planes")?,
            threshold: get(path, record, "background.threshold")?,
            iterations: get(path, record, "background.iterations")?,
            min_inliers: get(path, record, "background.min_inliers")?,
            room_axes: get(path, record, "background.room_axes")?,
            min_range: get(path, record, "background.min_range")?,
            max_range: get(path, record, "background.max_range")?,
            seed: None,
        };
        let segment = SegmentSection {
            gap: get(path, record, "segment.gap")?,
            vertical_gap: get(path, record, "segment.vertical_gap")?,
            min_points: get(path, record, "segment.min_points")?,
            max_points: get(path, record, "segment.max_points")?,
        };
        let normals = NormalsSection {
            radius: get(path, record, "normals.radius")?,
        };
        Ok(Self {
            background: Some(background),
            segment: Some(segment),
            normals: Some(normals),
            ..Self::default()
        })
    }
}

/// A TOML parse error as the toml crate writes it: the line and column, then the line itself
/// with a caret under the bad part and what is wrong, on lines of their own (joined into one
/// line, the caret no longer points at anything).
pub(crate) fn toml_message(e: &toml::de::Error) -> String {
    e.to_string().trim_end().to_owned()
}

/// A finished run in memory.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// The configuration it ran with.
    pub config: RunConfig,
    /// The prepared corpus.
    pub prepared: Prepared,
    /// Its bags of words.
    pub bags: Bags,
    /// LDA, the baseline and their scores.
    pub evaluation: Evaluation,
    /// The report's input.
    pub data: RunData,
}

/// Runs the whole method on `corpus`.
pub fn run(corpus: &Path, config: &RunConfig) -> Result<RunOutcome, RunError> {
    config.validate()?;
    let prepared = method::prepare(corpus, &config.prepare)?;
    run_prepared(prepared, config)
}

/// Runs features, LDA and the baseline on an already prepared corpus.
pub fn run_prepared(prepared: Prepared, config: &RunConfig) -> Result<RunOutcome, RunError> {
    method::check_classes(&prepared, config.classes)?;
    let bags = method::bags(&prepared, &config.spin, config.max_document_frequency)?;
    let evaluation = method::evaluate(
        &prepared,
        &bags,
        &config.lda,
        config.classes,
        true,
        config.seed,
    )?;
    let data = run_data(&prepared, &bags, &evaluation, config)?;
    Ok(RunOutcome {
        config: config.clone(),
        prepared,
        bags,
        evaluation,
        data,
    })
}

/// Every point's topic ([`method::point_topics`]) from the run's LDA fit.
fn point_topics(
    prepared: &Prepared,
    bags: &Bags,
    evaluation: &Evaluation,
) -> Vec<Vec<Option<u16>>> {
    method::point_topics(
        prepared,
        &bags.point_words,
        &evaluation.lda.doc_topic(),
        |d| evaluation.lda.assignments(d),
    )
}

fn run_data(
    prepared: &Prepared,
    bags: &Bags,
    evaluation: &Evaluation,
    config: &RunConfig,
) -> Result<RunData, RunError> {
    let doc_topic = evaluation.lda.doc_topic();
    let segments = prepared
        .segments
        .iter()
        .enumerate()
        .map(|(d, s)| SegmentRow {
            scene: prepared.scenes[s.scene].name.clone(),
            index: s.index,
            points: s.members.len(),
            truth: s.truth.clone(),
            lda: doc_topic[d],
            theta: evaluation.lda.theta_row(d).to_vec(),
            hclust: evaluation
                .hclust
                .iter()
                .map(|(k, v)| (k.clone(), v[d]))
                .collect(),
        })
        .collect();
    let matrix = similarity::intersection_matrix(&bags.documents).map_err(MethodError::from)?;
    let similarity = (0..matrix.len()).map(|i| matrix.row(i).to_vec()).collect();
    let classes = method::class_similarity(prepared, &bags.documents)?;
    let class_similarity = classes.as_ref().and_then(|c| {
        Some(ClassSimilarityRow {
            intra: c.intra?,
            inter: c.inter.2,
            ratio: c.ratio?,
        })
    });
    let class_pairs = classes.as_ref().map(|c| class_pairs(prepared, c));
    let accuracy = evaluation.lda_score.as_ref().map(|s| Accuracy {
        lda: s.percent_correct / 100.0,
        hclust: evaluation
            .hclust_scores
            .iter()
            .map(|(k, v)| (k.clone(), v.percent_correct / 100.0))
            .collect(),
        scores: std::iter::once(("lda".to_owned(), MethodScores::of(s)))
            .chain(
                evaluation
                    .hclust_scores
                    .iter()
                    .map(|(k, v)| (k.clone(), MethodScores::of(v))),
            )
            .collect(),
    });
    let topics = point_topics(prepared, bags, evaluation);
    let scenes = prepared
        .scenes
        .iter()
        .zip(&topics)
        .map(|(scene, topic)| {
            // Every segment point, and the background thinned evenly to fill the budget.
            let n = scene.cloud.len();
            let labelled = topic.iter().filter(|t| t.is_some()).count();
            let budget = config.scene_points.saturating_sub(labelled).max(1);
            let step = (n - labelled).div_ceil(budget).max(1);
            let mut background = 0usize;
            let idx: Vec<usize> = (0..n)
                .filter(|&i| {
                    topic[i].is_some() || {
                        background += 1;
                        (background - 1).is_multiple_of(step)
                    }
                })
                .collect();
            ScenePoints {
                scene: scene.name.clone(),
                points: idx
                    .iter()
                    .map(|&i| scene.cloud.positions()[i].map(|c| c as f32))
                    .collect(),
                topic: idx.iter().map(|&i| topic[i]).collect(),
            }
        })
        .collect();
    let corpus = method::corpus_name(&prepared.corpus);
    Ok(RunData {
        corpus,
        classes: config.classes,
        settings: RunSettings {
            kind: config.spin.kind().number(),
            support: config.spin.support(),
            raster: config.spin.raster(),
            levels: config.spin.levels(),
            alpha: config.lda.alpha,
            beta: config.lda.beta,
            topics: config.lda.topics,
            iterations: config.lda.iterations,
            seed: config.seed,
            chains: config.lda.chains,
            burn_in: Some(config.lda.burn_in),
            max_document_frequency: Some(config.max_document_frequency.unwrap_or(1.0)),
        },
        segments,
        similarity,
        class_similarity,
        class_pairs,
        accuracy,
        scenes,
        damaged_scenes: prepared.damaged_scenes(),
    })
}

/// The class × class means of `classes` ([`method::class_similarity`] of `prepared`) with
/// their classes' names: its class ids are places in [`Prepared::classes`].
fn class_pairs(prepared: &Prepared, classes: &similarity::ClassSimilarity) -> ClassPairs {
    let names = prepared.classes();
    ClassPairs {
        classes: classes
            .classes
            .iter()
            .map(|&c| {
                names
                    .get(c as usize)
                    .map_or_else(|| format!("class {c}"), |n| (*n).to_owned())
            })
            .collect(),
        pairs: classes.pairs.clone(),
    }
}

/// The colour of topic `t` in the labelled PLY files: the report's colour for it, where
/// `palette` gives each topic's place in the report's palette
/// ([`crate::report::stats::TopicClasses::palette`]; a topic past its end, its own index).
pub fn topic_colour(palette: &[usize], t: u16) -> [u8; 3] {
    let t = usize::from(t);
    crate::report::svg::category_rgb(palette.get(t).copied().unwrap_or(t))
}

/// The palette of `topics` topics named by `classes` (topic → class, as `topic_classes.tsv`
/// holds them), as the report colours a run's topics: a named topic takes its class's place
/// among the classes in alphabetical order, and every other topic the next places, in topic
/// order, so that it has a colour no class has. Without names, each topic its own index.
pub fn class_palette(topics: usize, classes: &BTreeMap<usize, String>) -> Vec<usize> {
    let mut names: Vec<String> = classes.values().cloned().collect();
    names.sort_unstable();
    names.dedup();
    let matched: Vec<Option<String>> = (0..topics).map(|t| classes.get(&t).cloned()).collect();
    crate::report::stats::palette(&matched, &names)
}

/// What [`write()`] wrote.
#[derive(Debug, Clone)]
pub struct RunFiles {
    /// `run.json`.
    pub run_json: PathBuf,
    /// `model.tslda`.
    pub model: PathBuf,
    /// The labelled PLY files, one per scene.
    pub ply: Vec<PathBuf>,
}

/// Checks, before any work, that an output folder can be written: it is a folder (or does
/// not exist yet, and the nearest folder above it that does can be written into), so that a
/// read-only or mistyped `--out` fails at once instead of after the computing. Creates
/// nothing that stays: the test file is removed, and a folder that does not exist is left to
/// the writing.
pub fn check_writable(out: &Path) -> Result<(), RunError> {
    let refuse = |message: String| RunError::Write {
        path: out.to_path_buf(),
        message,
    };
    let mut dir = out;
    loop {
        match std::fs::metadata(dir) {
            Ok(m) if m.is_dir() => break,
            Ok(_) => {
                return Err(refuse(if dir == out {
                    "is a file, not a folder".into()
                } else {
                    format!("{} is a file, not a folder", dir.display())
                }));
            }
            // Not there, or under something that is not a folder (found further up).
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::NotFound | std::io::ErrorKind::NotADirectory
                ) =>
            {
                match dir.parent() {
                    Some(p) if !p.as_os_str().is_empty() => dir = p,
                    _ => {
                        dir = Path::new(".");
                        break;
                    }
                }
            }
            Err(e) => return Err(refuse(e.to_string())),
        }
    }
    let probe = dir.join(format!(".tiltscan-write-check-{}", std::process::id()));
    match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
    {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) => Err(refuse(if dir == out {
            format!("cannot write here: {e}")
        } else {
            format!("cannot be created in {}: {e}", dir.display())
        })),
    }
}

fn write_err(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> RunError + '_ {
    move |e| RunError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Removes what an earlier run wrote into `out` and a new one may not write again: the files
/// named after the scenes of the `run.json` there (`ply/NAME.ply`, and the report's
/// `report/scene_NAME.svg`, `.png` and `.ply`) and `topic_classes.tsv` (written only with
/// truth). Every other file a run writes has a fixed name and is replaced; files a run never
/// writes are left alone. Returns the files removed.
pub fn clear(out: &Path) -> Result<Vec<PathBuf>, RunError> {
    let mut stale = vec![out.join(TOPIC_CLASSES_FILE)];
    let run_json = out.join("run.json");
    match std::fs::read_to_string(&run_json) {
        Ok(text) => {
            // A run.json that does not parse was not written by a run of this version: then
            // only the fixed names are known.
            if let Ok(old) = serde_json::from_str::<RunData>(&text) {
                let mut taken = Vec::new();
                for scene in &old.scenes {
                    // Only a plain file name stands for a file in ply/: an edited run.json
                    // naming `../x` or `/x` must not remove anything outside it.
                    let plain = Path::new(&scene.scene)
                        .components()
                        .map(|c| matches!(c, std::path::Component::Normal(_)))
                        .collect::<Vec<_>>()
                        == [true];
                    if plain {
                        stale.push(out.join("ply").join(ply_name(&scene.scene)));
                    }
                    let figure = crate::report::figures::scene_name(&scene.scene, &mut taken);
                    for ext in ["svg", "png", "ply"] {
                        stale.push(out.join("report").join(format!("{figure}.{ext}")));
                    }
                }
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(write_err(&run_json)(&e)),
    }
    let mut removed = Vec::new();
    for path in stale {
        match std::fs::remove_file(&path) {
            Ok(()) => removed.push(path),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(write_err(&path)(&e)),
        }
    }
    Ok(removed)
}

/// The labelled PLY file name of a scene file name (`000012.scan` → `000012.ply`).
fn ply_name(scene: &str) -> PathBuf {
    Path::new(scene).with_extension("ply")
}

/// The labelled PLY file name of each scene, in scene order: its file name with `.ply`
/// (`000001.scan` → `000001.ply`), or, when an earlier scene took that name (scans of one file
/// name from several folders), the name with the first free suffix `-2`, `-3`, ...
/// (`000001-2.ply`). Every name is distinct, and the same scenes give the same names.
pub fn ply_names(prepared: &Prepared) -> Vec<PathBuf> {
    let mut taken = std::collections::HashSet::new();
    prepared
        .scenes
        .iter()
        .map(|scene| {
            let base = ply_name(&scene.name);
            if taken.insert(base.clone()) {
                return base;
            }
            let stem = base
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let mut k = 2usize;
            loop {
                let candidate = PathBuf::from(format!("{stem}-{k}.ply"));
                if taken.insert(candidate.clone()) {
                    return candidate;
                }
                k += 1;
            }
        })
        .collect()
}

/// Writes the run's files into `out` (created if missing), first removing what an earlier run
/// there wrote and this one would not replace ([`clear`]); the report is written separately
/// by [`crate::report::write`].
///
/// Every file is written whole or not at all ([`crate::atomic`]), and `run.json` last, once
/// the others are on disk: a run cut short (a kill, a full disk) leaves a folder without
/// `run.json`, which `sweep` takes for one without its default run and writes again, never a
/// `run.json` beside missing or cut-off files. An earlier run's `run.json` is removed first.
pub fn write(out: &Path, outcome: &RunOutcome) -> Result<RunFiles, RunError> {
    std::fs::create_dir_all(out).map_err(|e| write_err(out)(&e))?;
    clear(out)?;

    let run_json = out.join("run.json");
    let text = serde_json::to_string(&outcome.data).map_err(|e| write_err(&run_json)(&e))?;
    match std::fs::remove_file(&run_json) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(write_err(&run_json)(&e)),
    }
    let put = |path: &Path, bytes: &[u8]| {
        crate::atomic::write(path, bytes).map_err(|e| write_err(path)(&e))
    };

    let vocab_path = out.join("vocabulary.txt");
    let mut vocab_bytes = Vec::new();
    outcome
        .bags
        .vocabulary
        .write(&mut vocab_bytes, &outcome.config.spin)
        .map_err(|e| write_err(&vocab_path)(&e))?;
    put(&vocab_path, &vocab_bytes)?;
    // The stop words, for classify (written also when there are none: an earlier run's must
    // not stay beside this model).
    let stop_path = out.join(model::STOP_WORDS_FILE);
    let mut stop_bytes = Vec::new();
    let spin = &outcome.config.spin;
    crate::vocab::Vocabulary::from_words(spin.raster() * spin.raster(), &outcome.bags.stop_words)
        .map_err(|e| write_err(&stop_path)(&e))?
        .write(&mut stop_bytes, spin)
        .map_err(|e| write_err(&stop_path)(&e))?;
    put(&stop_path, &stop_bytes)?;

    let bags_path = out.join("bags.ldac");
    let mut bags_text = String::new();
    for d in &outcome.bags.documents {
        let _ = write!(bags_text, "{}", d.entries().len());
        for (w, c) in d.entries() {
            let _ = write!(bags_text, " {w}:{c}");
        }
        bags_text.push('\n');
    }
    put(&bags_path, bags_text.as_bytes())?;

    let segments_path = out.join("segments.csv");
    let mut csv = String::from("doc,scene,segment,points,truth,purity,lda_topic\n");
    let doc_topic = outcome.evaluation.lda.doc_topic();
    for (d, s) in outcome.prepared.segments.iter().enumerate() {
        let _ = writeln!(
            csv,
            "{d},{},{},{},{},{},{}",
            outcome.prepared.scenes[s.scene].name,
            s.index,
            s.members.len(),
            s.truth.as_deref().unwrap_or(""),
            s.purity.map(|p| format!("{p:.3}")).unwrap_or_default(),
            doc_topic[d]
        );
    }
    put(&segments_path, csv.as_bytes())?;

    if let Some(score) = &outcome.evaluation.lda_score {
        let path = out.join(TOPIC_CLASSES_FILE);
        put(&path, topic_classes_text(score).as_bytes())?;
    }

    let model_path = out.join("model.tslda");
    let fit = &outcome.evaluation.lda;
    let model = ModelFile {
        model: fit.model().clone(),
        vocabulary: VocabularyRef {
            size: fit.model().vocabulary(),
            fingerprint: Some(model::fingerprint(&outcome.bags.vocabulary)),
        },
        features: outcome.config.feature_record(),
        training: TrainingRecord {
            iterations: outcome.config.lda.iterations,
            burn_in: outcome.config.lda.burn_in,
            sample_lag: outcome.config.lda.sample_lag,
            chunks: fit.chunks(),
            seed: outcome.config.seed,
            documents: fit.documents(),
            tokens: fit.tokens(),
            log_likelihood_per_token: fit.log_likelihood_per_token(),
        },
    };
    model
        .save(&model_path)
        .map_err(|e| write_err(&model_path)(&e))?;

    let topics = point_topics(&outcome.prepared, &outcome.bags, &outcome.evaluation);
    // Each topic in its colour in the report (its class's, with truth).
    let palette = crate::report::stats::topic_classes(&outcome.data).palette;
    let ply = write_labelled_ply(&out.join("ply"), &outcome.prepared, &topics, &palette)?;
    // The files above are on disk (each was synced, and their names now are) before run.json
    // says the run is whole.
    crate::atomic::sync_dir(out).map_err(|e| write_err(out)(&e))?;
    put(&run_json, text.as_bytes())?;
    crate::atomic::sync_dir(out).map_err(|e| write_err(out)(&e))?;
    Ok(RunFiles {
        run_json,
        model: model_path,
        ply,
    })
}

/// The file beside the model that names each topic's class, from the training truth.
pub const TOPIC_CLASSES_FILE: &str = "topic_classes.tsv";

/// `topic<TAB>class` lines from the training score's matching (one-to-one; a topic left
/// unmatched is not listed).
fn topic_classes_text(score: &Score<String>) -> String {
    let mut text =
        String::from("# topic\tclass (best one-to-one matching on the training truth)\n");
    for (cluster, class) in &score.matching {
        if let (Some(topic), Some(class)) = (cluster.strip_prefix("topic "), class) {
            let _ = writeln!(text, "{topic}\t{class}");
        }
    }
    text
}

/// Reads a `topic_classes.tsv`: the class of each topic that has one.
pub fn read_topic_classes(path: &Path) -> Result<BTreeMap<usize, String>, RunError> {
    let text = std::fs::read_to_string(path).map_err(|e| RunError::Config {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut map = BTreeMap::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim_end();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let parsed = line
            .split_once('\t')
            .and_then(|(t, c)| t.parse::<usize>().ok().map(|t| (t, c)))
            .filter(|(_, c)| !c.is_empty());
        let Some((topic, class)) = parsed else {
            return Err(RunError::Config {
                path: path.to_path_buf(),
                message: format!("line {}: expected `topic<TAB>class`, found {line:?}", n + 1),
            });
        };
        map.insert(topic, class.to_owned());
    }
    Ok(map)
}

/// Writes `DIR/NNNNNN.ply` for every scene: its points with segment ids, topic labels and
/// topic colours ([`topic_colour`] by `palette`, the report's; background grey). `topics` is per
/// scene, per point. Each scene gets a file of its own ([`ply_names`]): scans of one file name
/// from several folders are not written over each other. Returns the files in scene order.
pub fn write_labelled_ply(
    dir: &Path,
    prepared: &Prepared,
    topics: &[Vec<Option<u16>>],
    palette: &[usize],
) -> Result<Vec<PathBuf>, RunError> {
    std::fs::create_dir_all(dir).map_err(|e| write_err(dir)(&e))?;
    let mut written = Vec::new();
    let names = ply_names(prepared);
    for (s_index, ((scene, topic), name)) in
        prepared.scenes.iter().zip(topics).zip(names).enumerate()
    {
        let path = dir.join(name);
        let mut segment = vec![None; scene.cloud.len()];
        for s in prepared.segments.iter().filter(|s| s.scene == s_index) {
            for &i in &s.members {
                segment[i] = u32::try_from(s.index).ok();
            }
        }
        let cloud = labelled_cloud(&scene.cloud, segment, topic, palette)
            .map_err(|e| write_err(&path)(&e))?;
        // The error names the file itself: once, not again in front of it.
        io::ply::write(&path, &cloud, PlyEncoding::BinaryLittleEndian).map_err(|e| match e {
            io::WriteError::Io { path, source } => write_err(&path)(&source),
            io::WriteError::Encode { path, message } => RunError::Write { path, message },
        })?;
        written.push(path);
    }
    crate::atomic::sync_dir(dir).map_err(|e| write_err(dir)(&e))?;
    Ok(written)
}

fn labelled_cloud(
    cloud: &Cloud,
    segment: Vec<Option<u32>>,
    topic: &[Option<u16>],
    palette: &[usize],
) -> Result<Cloud, crate::cloud::CloudError> {
    let mut out = cloud.clone();
    out.set_segments(segment)?;
    out.set_labels(topic.iter().map(|t| t.map(u32::from)).collect())?;
    out.set_colours(
        topic
            .iter()
            .map(|t| {
                t.map_or(crate::report::svg::BACKGROUND_RGB, |t| {
                    topic_colour(palette, t)
                })
            })
            .collect(),
    )?;
    Ok(out)
}

/// The accuracy table: LDA and each linkage.
pub fn accuracy_table(outcome: &RunOutcome) -> String {
    let mut out = String::new();
    let ev = &outcome.evaluation;
    let Some(lda) = &ev.lda_score else {
        let _ = writeln!(
            out,
            "{}: nothing to score",
            outcome.prepared.unscored_reason()
        );
        return out;
    };
    let scored = outcome.prepared.scored().len();
    let _ = writeln!(
        out,
        "{:<22} {:>9} {:>7} {:>7} {:>7}",
        "method", "accuracy", "purity", "ARI", "NMI"
    );
    let mut row = |name: &str, s: &Score<String>| {
        let _ = writeln!(
            out,
            "{name:<22} {:>8.1}% {:>6.1}% {:>7.3} {:>7.3}",
            s.percent_correct, s.purity, s.adjusted_rand_index, s.normalized_mutual_information
        );
    };
    row("LDA", lda);
    for (name, s) in &ev.hclust_scores {
        row(&format!("hierarchical, {name}"), s);
    }
    let _ = writeln!(
        out,
        "{}",
        scored_line(scored, outcome.prepared.background_segments)
    );
    out
}

/// The accuracy table's last line: how many segments were scored, and how many were not.
fn scored_line(scored: usize, background: usize) -> String {
    let were = if background == 1 { "was" } else { "were" };
    format!(
        "scored {} with an object class ({background} more {were} mostly background)",
        crate::report::figures::count(scored, "segment", "segments")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scored_line_counts_in_the_singular_too() {
        assert_eq!(
            scored_line(82, 0),
            "scored 82 segments with an object class (0 more were mostly background)"
        );
        assert_eq!(
            scored_line(1, 1),
            "scored 1 segment with an object class (1 more was mostly background)"
        );
    }

    fn applied(text: &str) -> Result<RunConfig, RunError> {
        let mut config = RunConfig::thesis(5)?;
        config.apply(&toml::from_str(text).unwrap())?;
        Ok(config)
    }

    /// [`crate::method::toy_prepared`] as two scans of the same file name from two folders
    /// (and a third of another name), three segments each but for the third.
    fn same_named_scans() -> Prepared {
        let mut p = method::toy_prepared();
        let mut second = p.scenes[0].clone();
        second.path = PathBuf::from("other/scenes/000000.scan");
        let mut third = p.scenes[0].clone();
        third.path = PathBuf::from("other/scenes/000000-2.scan");
        third.name = "000000-2.scan".into();
        p.scenes.extend([second, third]);
        for s in &mut p.segments[3..] {
            s.scene = 1;
        }
        p
    }

    /// run.json's class × class means name their rows by the classes in alphabetical order,
    /// not in the order the segments first show them: the first segment is the one "zebra".
    #[test]
    fn class_pairs_name_each_row_by_its_class() {
        use crate::ldac::Document;
        let mut prepared = method::toy_prepared();
        prepared.segments[0].truth = Some("zebra".into());
        // Segments 2 and 4 are balls, 1, 3 and 5 boxes.
        let documents = [
            Document::from_counts([(1, 1), (2, 1)]), // zebra
            Document::from_counts([(2, 1)]),         // box
            Document::from_counts([(1, 1)]),         // ball
            Document::from_counts([(2, 1), (3, 1)]), // box
            Document::from_counts([(1, 1)]),         // ball
            Document::from_counts([(3, 1)]),         // box
        ];
        let classes = method::class_similarity(&prepared, &documents)
            .unwrap()
            .unwrap();
        let pairs = class_pairs(&prepared, &classes);
        assert_eq!(pairs.classes, ["ball", "box", "zebra"]);
        let third = 1.0 / 3.0;
        let close = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) => (a - b).abs() < 1e-12,
            (a, b) => a == b,
        };
        let want = [
            [Some(1.0), Some(0.0), Some(0.5)],
            [Some(0.0), Some(third), Some(third)],
            // One zebra: no pair of distinct zebras.
            [Some(0.5), Some(third), None],
        ];
        for (a, row) in want.iter().enumerate() {
            for (b, &v) in row.iter().enumerate() {
                assert!(
                    close(pairs.pairs[a][b], v),
                    "{a} {b}: {:?}",
                    pairs.pairs[a][b]
                );
            }
        }
        // The box's ratio against the zebra: (1/3) / (1/3).
        assert!(close(pairs.ratio(1, 2), Some(1.0)));
        assert_eq!(pairs.ratio(2, 0), None);
        assert_eq!(pairs.class_ratio(0).map(|(b, _)| b), Some(2));
    }

    #[test]
    fn labelled_ply_files_of_scans_of_one_name_get_names_of_their_own() {
        let tmp = tempfile::tempdir().unwrap();
        let prepared = same_named_scans();
        let topics: Vec<Vec<Option<u16>>> = prepared
            .scenes
            .iter()
            .map(|s| vec![Some(1); s.cloud.len()])
            .collect();
        let written = write_labelled_ply(tmp.path(), &prepared, &topics, &[]).unwrap();
        let names: Vec<String> = written
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        // In the order given; a name taken is suffixed, and the suffixed name is not reused.
        assert_eq!(names, ["000000.ply", "000000-2.ply", "000000-2-2.ply"]);
        let on_disk = std::fs::read_dir(tmp.path()).unwrap().count();
        assert_eq!(on_disk, 3);
    }

    /// The labelled PLYs colour a topic as the report does: by its class's place among the
    /// classes in alphabetical order, whichever topic LDA gave the class, and a topic without a
    /// class after every class (they followed the topic number).
    #[test]
    fn labelled_ply_colours_follow_the_class_a_topic_is_named_by() {
        let named = |pairs: &[(usize, &str)]| -> BTreeMap<usize, String> {
            pairs.iter().map(|&(t, c)| (t, c.to_owned())).collect()
        };
        let a = class_palette(3, &named(&[(0, "human"), (1, "box"), (2, "chair")]));
        let b = class_palette(3, &named(&[(0, "chair"), (1, "human"), (2, "box")]));
        assert_eq!(a, [2, 0, 1]);
        assert_eq!(b, [1, 2, 0]);
        for class in ["box", "chair", "human"] {
            let ta = [(0, "human"), (1, "box"), (2, "chair")]
                .iter()
                .find(|p| p.1 == class)
                .unwrap()
                .0;
            let tb = [(0, "chair"), (1, "human"), (2, "box")]
                .iter()
                .find(|p| p.1 == class)
                .unwrap()
                .0;
            assert_eq!(
                topic_colour(&a, ta as u16),
                topic_colour(&b, tb as u16),
                "{class}"
            );
        }
        // Topics 1 and 3 have no class: the places after the two classes, in topic order.
        assert_eq!(
            class_palette(4, &named(&[(0, "box"), (2, "ball")])),
            [1, 2, 0, 3]
        );
        assert_eq!(class_palette(2, &BTreeMap::new()), [0, 1]);

        // The run's own palette is the report's, and the files carry it.
        let tmp = tempfile::tempdir().unwrap();
        let prepared = method::toy_prepared();
        let topics: Vec<Vec<Option<u16>>> = prepared
            .scenes
            .iter()
            .map(|s| vec![Some(1); s.cloud.len()])
            .collect();
        let written = write_labelled_ply(tmp.path(), &prepared, &topics, &[5, 3]).unwrap();
        let cloud = io::read(&written[0]).unwrap().cloud;
        assert_eq!(
            cloud.colours().unwrap()[0],
            crate::report::svg::category_rgb(3)
        );
    }

    #[test]
    fn a_models_record_gives_back_the_preparation_it_was_trained_with() {
        let trained = applied(
            "[background]\nplanes = 2\nthreshold = 0.05\nroom_axes = 0\nmin_range = 0.5\n\
             [segment]\ngap = 0.1\nvertical_gap = 0.3\nmin_points = 200\n\
             [normals]\nradius = 0.04",
        )
        .unwrap();
        let record = trained.feature_record();
        assert_eq!(record["segment.gap"], "0.1");
        assert_eq!(record["background.room_axes"], "0");
        // The crop's upper limit stays the default when only the lower one is set.
        assert_eq!(record["background.max_range"], "8");
        let mut classify = RunConfig::thesis(5).unwrap();
        assert_ne!(classify.prepare, trained.prepare);
        classify
            .apply(&RunConfigFile::from_record(Path::new("m.tslda"), &record).unwrap())
            .unwrap();
        assert_eq!(classify.prepare, trained.prepare);

        // A model from before the keys were recorded changes nothing.
        let mut old = RunConfig::thesis(5).unwrap();
        old.apply(&RunConfigFile::from_record(Path::new("m.tslda"), &BTreeMap::new()).unwrap())
            .unwrap();
        assert_eq!(old, RunConfig::thesis(5).unwrap());

        let mut bad = record.clone();
        bad.insert("segment.min_points".into(), "many".into());
        let e = RunConfigFile::from_record(Path::new("m.tslda"), &bad)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("m.tslda") && e.contains("segment.min_points"),
            "{e}"
        );
    }

    #[test]
    fn background_section_keeps_what_it_does_not_name() {
        let default = RunConfig::thesis(5).unwrap();
        assert_eq!(default.prepare.planes.room_axes(), Some(10.0));
        let c = applied("[background]\nthreshold = 0.05").unwrap();
        assert_eq!(c.prepare.planes.threshold(), 0.05);
        assert_eq!(c.prepare.planes.room_axes(), Some(10.0));
        assert_eq!(c.prepare.planes.min_inliers(), 2000);
        let c = applied("[background]\nroom_axes = 5.0\nmin_inliers = 500").unwrap();
        assert_eq!(c.prepare.planes.room_axes(), Some(5.0));
        assert_eq!(c.prepare.planes.min_inliers(), 500);
        let c = applied("[background]\nroom_axes = 0.0").unwrap();
        assert_eq!(c.prepare.planes.room_axes(), None);
        let c = applied("[background]\nroom_axes = 0").unwrap();
        assert_eq!(c.prepare.planes.room_axes(), None);
        for bad in ["50.0", "45", "-5", "nan"] {
            let e = applied(&format!("[background]\nroom_axes = {bad}"))
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            // The message says what is accepted: 0 too.
            assert!(
                e.starts_with("[background]: room_axes ") && e.contains("must be 0 (remove planes"),
                "{bad}: {e:?}"
            );
        }
    }

    #[test]
    fn the_default_burn_in_follows_the_iterations_a_file_sets() {
        let thesis = RunConfig::thesis(5).unwrap();
        assert_eq!((thesis.lda.iterations, thesis.lda.burn_in), (500, 300));
        for (text, iterations, burn_in) in [
            ("[lda]\nalpha = 0.1", 500, 300),
            ("[lda]\niterations = 100", 100, 60),
            ("[lda]\niterations = 500", 500, 300),
            ("[lda]\niterations = 2000", 2000, 300),
            ("[lda]\niterations = 1", 1, 0),
            ("[lda]\niterations = 100\nburn_in = 10", 100, 10),
            ("[lda]\nburn_in = 100", 500, 100),
        ] {
            let c = applied(text).unwrap_or_else(|e| panic!("{text:?}: {e}"));
            assert_eq!(
                (c.lda.iterations, c.lda.burn_in),
                (iterations, burn_in),
                "{text:?}"
            );
        }
        let e = applied("[lda]\nburn_in = 600").err().map(|e| e.to_string());
        assert!(
            e.as_deref()
                .is_some_and(|e| e.starts_with("[lda]: burn_in 600")
                    && e.contains("which is 500 unless set")),
            "{e:?}"
        );
        let e = applied("[lda]\niterations = 100\nburn_in = 100")
            .err()
            .map(|e| e.to_string());
        assert!(e.is_some_and(|e| e.starts_with("[lda]")));
    }

    #[test]
    fn a_bad_value_names_its_section() {
        for (text, section) in [
            ("[background]\nthreshold = -1", "[background]"),
            ("[segment]\ngap = 0", "[segment]"),
            ("[normals]\nradius = -0.1", "[normals]"),
            ("[features]\nlevels = 0", "[features]"),
            ("[features]\ntype = 3", "[features]: type 3"),
            (
                "[features]\nmax_document_frequency = 0",
                "[features]: max_document_frequency 0",
            ),
            (
                "[features]\nmax_document_frequency = 1.5",
                "[features]: max_document_frequency 1.5: must be in (0, 1]",
            ),
            ("[segment]\nvertical_gap = 0", "[segment]: vertical_gap 0"),
            ("[lda]\nalpha = -1", "[lda]"),
        ] {
            let e = applied(text)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            assert!(e.starts_with(section), "{text:?} gave {e:?}");
        }
    }

    /// `examples/run.toml` says its values are the defaults: applied over the defaults, it
    /// must change nothing, or a user copying it gets other results than without it.
    #[test]
    fn the_example_config_holds_the_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/run.toml");
        let file = RunConfigFile::read(&path).unwrap();
        let mut config = RunConfig::thesis(5).unwrap();
        config.apply(&file).unwrap();
        assert_eq!(config, RunConfig::thesis(5).unwrap());
    }

    #[test]
    fn a_toml_error_keeps_its_lines_and_caret() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.toml");
        std::fs::write(&path, "[lda]\niterations = \"x\"\n").unwrap();
        let e = RunConfigFile::read(&path).unwrap_err().to_string();
        let lines: Vec<&str> = e.lines().collect();
        assert!(
            lines[0].contains("run.toml") && lines[0].contains("line 2"),
            "{e}"
        );
        // The caret stands under the bad value, on the line below the quoted line.
        let quoted = lines.iter().position(|l| l.ends_with("iterations = \"x\""));
        let caret = lines.iter().position(|l| l.trim_end().ends_with("^^^"));
        assert!(quoted.is_some() && caret == quoted.map(|q| q + 1), "{e}");
        let (q, c) = (lines[quoted.unwrap()], lines[caret.unwrap()]);
        assert_eq!(c.find('^'), q.find('"'), "{e}");
    }

    /// A folder nothing can be created in, even by root (CI runs as root, so permissions
    /// cannot show it): /proc.
    #[cfg(target_os = "linux")]
    #[test]
    fn an_out_nothing_can_be_written_in_is_refused() {
        let e = check_writable(Path::new("/proc/tiltscan-out")).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with("/proc/tiltscan-out: cannot be created in /proc: "),
            "{msg}"
        );
        let e = check_writable(Path::new("/proc")).unwrap_err();
        assert!(
            e.to_string().starts_with("/proc: cannot write here: "),
            "{e}"
        );
        let tmp = tempfile::tempdir().unwrap();
        check_writable(tmp.path()).unwrap();
        check_writable(&tmp.path().join("a/b/c")).unwrap();
        assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 0);
    }

    #[test]
    fn a_vertical_gap_below_the_gap_is_refused_with_the_rule() {
        let e = applied("[segment]\ngap = 0.1\nvertical_gap = 0.05").unwrap_err();
        assert_eq!(
            e.to_string(),
            "[segment]: vertical_gap 0.05 is below gap 0.1: the vertical gap must be at least \
             the horizontal one (left out, it is the larger of 0.3 and gap)"
        );
        assert!(applied("[segment]\ngap = 0.1\nvertical_gap = 0.1").is_ok());
        // A gap above the default vertical gap, with the vertical gap left out: it follows.
        let c = applied("[segment]\ngap = 0.4").unwrap();
        assert_eq!(c.prepare.vertical_gap, 0.4);
    }
}
