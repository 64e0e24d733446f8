//! The report's input contract: what `tiltscan-learn run` writes as `DIR/run.json` and what
//! `tiltscan-learn sweep` appends to `DIR/sweep/results.jsonl`, and the `summary.json` the
//! report writes.
//!
//! Fractions (accuracies) are in 0..1; similarities are histogram intersections in 0..1.
//! Maps are `BTreeMap`s so that the JSON, and everything rendered from it, is deterministic.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// One run of the whole method on one corpus with one parameter set (`DIR/run.json`).
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct RunData {
    /// The corpus's name: what its `corpus.toml` calls it (`name`), or its folder's name
    /// ([`crate::method::corpus_name`]).
    pub corpus: String,
    /// The number of classes asked for (`--classes K`).
    pub classes: usize,
    /// The feature and LDA parameters of the run.
    pub settings: RunSettings,
    /// Every segment (document), in corpus order; `similarity` and `theta` follow this order.
    pub segments: Vec<SegmentRow>,
    /// Segments × segments histogram intersection, row-major in `segments` order.
    pub similarity: Vec<Vec<f64>>,
    /// Intra/inter-class similarity of the run; `None` without ground truth.
    pub class_similarity: Option<ClassSimilarityRow>,
    /// The class × class intersections behind `class_similarity`; `None` without ground truth
    /// or with fewer than two classes, and in runs written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class_pairs: Option<ClassPairs>,
    /// Accuracy of LDA and of each linkage; `None` without ground truth.
    pub accuracy: Option<Accuracy>,
    /// Each scene's points with their topic, for the per-scene images.
    pub scenes: Vec<ScenePoints>,
    /// The scene files that were damaged or cut off (only their intact scans were used);
    /// absent when there were none, and in runs written before it was recorded.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub damaged_scenes: Vec<DamagedScene>,
}

/// A scene file that was damaged or cut off: reading stopped at a torn or corrupt record, or
/// the file ends without the footer that closes a scene. The intact scans before the damage
/// were used. (A scene closed as interrupted is not damaged.)
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq, Eq)]
pub struct DamagedScene {
    /// The scene's file name (as in [`SegmentRow::scene`]), or its path where scenes come from
    /// several folders (`classify`).
    pub scene: String,
    /// The byte offset of the damage: the first record not used, or the end of the file when
    /// only the footer is missing.
    pub offset: u64,
    /// The intact scans before it, which were used.
    pub scans: usize,
    /// Why reading stopped there.
    pub reason: String,
}

/// The parameters of one run.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct RunSettings {
    /// Spin-image type: 1 (Johnson's point counts) or 2 (mean normal angles).
    pub kind: u8,
    /// Support distance in metres.
    pub support: f64,
    /// Raster resolution k (k × k bins).
    pub raster: usize,
    /// Discretisation levels v.
    pub levels: usize,
    /// LDA's document-topic Dirichlet prior.
    pub alpha: f64,
    /// LDA's topic-word Dirichlet prior.
    pub beta: f64,
    /// The number of LDA topics T.
    pub topics: usize,
    /// Gibbs sampling iterations.
    pub iterations: usize,
    /// The seed of the run's RNG.
    pub seed: u64,
    /// Gibbs chains trained, the most likely kept (runs written before chains existed had one).
    #[serde(default = "one_chain")]
    pub chains: usize,
    /// Gibbs sweeps before the samples are kept; `None` in runs written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub burn_in: Option<usize>,
    /// Stop words: words in more than this fraction of the segments were dropped (1: every
    /// word kept); `None` in runs written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_document_frequency: Option<f64>,
}

fn one_chain() -> usize {
    1
}

/// One segment (document) of a run.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct SegmentRow {
    /// The file name of the scene the segment came from.
    pub scene: String,
    /// The segment's index within its scene.
    pub index: usize,
    /// The number of points in the segment.
    pub points: usize,
    /// The segment's true class label, when the corpus has ground truth.
    pub truth: Option<String>,
    /// LDA's class for the segment: its most probable topic.
    pub lda: usize,
    /// The segment's topic distribution (length `settings.topics`, sums to 1).
    pub theta: Vec<f64>,
    /// The baseline's cluster per linkage name ("single", "average", "complete").
    pub hclust: BTreeMap<String, usize>,
}

/// The thesis's class summary of the similarity matrix.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct ClassSimilarityRow {
    /// Mean intra-class histogram intersection (higher is better).
    pub intra: f64,
    /// Mean inter-class intersection of the most similar pair of classes (lower is better).
    pub inter: f64,
    /// `inter / intra` (lower is better separated).
    pub ratio: f64,
}

/// The mean histogram intersection of each pair of true classes (thesis figures 5.9 and
/// 5.11–5.13), over the scored segments.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct ClassPairs {
    /// The classes, in alphabetical order: the rows and columns of `pairs`.
    pub classes: Vec<String>,
    /// `pairs[a][b]`: the mean intersection of a segment of class `a` and one of class `b`
    /// (symmetric); on the diagonal, class `a`'s intra-class similarity, the mean over its pairs
    /// of distinct segments. `null` where undefined: the diagonal of a class of one segment.
    pub pairs: Vec<Vec<Option<f64>>>,
}

impl ClassPairs {
    /// The intra-class similarity of class `a` (an index into `classes`).
    pub fn intra(&self, a: usize) -> Option<f64> {
        self.pairs.get(a)?.get(a).copied().flatten()
    }

    /// The ratio of row class `a` against column class `b` (`a` ≠ `b`): their inter-class
    /// similarity over `a`'s intra-class similarity. Above 1, `a`'s segments are more like
    /// `b`'s than like each other. `None` on the diagonal, for a class of one segment, or where
    /// `a`'s segments share no word.
    pub fn ratio(&self, a: usize, b: usize) -> Option<f64> {
        let intra = self.intra(a).filter(|&v| v > 0.0)?;
        let inter = self.pairs.get(a)?.get(b).copied().flatten()?;
        (a != b).then(|| inter / intra)
    }

    /// The ratio of class `a` against its most similar other class, and that class's index:
    /// as the thesis reads its figures (lower is better separated; see
    /// [`crate::similarity::ClassSimilarity::class_ratio`]).
    pub fn class_ratio(&self, a: usize) -> Option<(usize, f64)> {
        let intra = self.intra(a).filter(|&v| v > 0.0)?;
        let (b, inter) = self
            .pairs
            .get(a)?
            .iter()
            .enumerate()
            .filter(|&(b, _)| b != a)
            .filter_map(|(b, v)| v.map(|v| (b, v)))
            .max_by(|x, y| x.1.total_cmp(&y.1))?;
        Some((b, inter / intra))
    }
}

/// Accuracy after the best one-to-one matching of clusters to classes.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct Accuracy {
    /// LDA's accuracy, a fraction in 0..1.
    pub lda: f64,
    /// The baseline's accuracy per linkage name, fractions in 0..1.
    pub hclust: BTreeMap<String, f64>,
    /// Every score of each method (`lda` and the linkage names), as `run` prints them; empty
    /// in runs written before they were recorded.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub scores: BTreeMap<String, MethodScores>,
}

/// One method's scores against the truth.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct MethodScores {
    /// Segments right after the best one-to-one matching of clusters to classes (0..1).
    pub accuracy: f64,
    /// Segments in their cluster's most frequent class (0..1; two clusters may stand for one
    /// class): never below `accuracy`.
    pub purity: f64,
    /// Adjusted Rand index (1: the same partition; about 0: chance).
    pub adjusted_rand_index: f64,
    /// Normalised mutual information (arithmetic mean of the entropies; 0..1).
    pub normalized_mutual_information: f64,
}

impl MethodScores {
    /// The scores of `s`, with its percentages as fractions.
    pub fn of<L>(s: &crate::evaluate::Score<L>) -> Self {
        Self {
            accuracy: s.percent_correct / 100.0,
            purity: s.purity / 100.0,
            adjusted_rand_index: s.adjusted_rand_index,
            normalized_mutual_information: s.normalized_mutual_information,
        }
    }
}

/// One scene's points and the topic of each, for the per-scene image.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct ScenePoints {
    /// The scene's file name (as in [`SegmentRow::scene`]).
    pub scene: String,
    /// Points in the robot frame (x forward, y left, z up, metres); possibly subsampled.
    pub points: Vec<[f32; 3]>,
    /// Each point's sampled topic; `None` for background or unsegmented points.
    pub topic: Vec<Option<u16>>,
}

/// One run of a sweep: one line of `DIR/sweep/results.jsonl`.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct SweepRow {
    /// Spin-image type, 1 or 2.
    pub kind: u8,
    /// Support distance in metres.
    pub support: f64,
    /// Raster resolution k.
    pub raster: usize,
    /// Discretisation levels v.
    pub levels: usize,
    /// The stop-word threshold, when the sweep's grid lists `max_document_frequencies` (1:
    /// every word kept); `None` for a grid without them (every row then used the sweep's one
    /// threshold, in `sweep.json`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_document_frequency: Option<f64>,
    /// "lda", or the linkage "single", "average" or "complete".
    pub method: String,
    /// LDA's alpha; `None` for the baseline.
    pub alpha: Option<f64>,
    /// LDA's beta; `None` for the baseline.
    pub beta: Option<f64>,
    /// The LDA seed, when the sweep's grid lists `seeds`; `None` for the baseline and for a
    /// grid without seeds (every run then took the sweep's one seed, in `sweep.json`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Accuracy, a fraction in 0..1 (the best one-to-one matching of clusters to classes).
    pub accuracy: f64,
    /// Purity, a fraction in 0..1: each cluster taken as its most frequent class. Absent in
    /// results written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub purity: Option<f64>,
    /// Mean intra-class intersection of this feature set (the same for every method on it).
    pub intra: Option<f64>,
    /// Inter-class intersection of the most similar pair of classes of this feature set.
    pub inter: Option<f64>,
    /// `inter / intra`.
    pub ratio: Option<f64>,
    /// Wall-clock seconds the run took.
    pub seconds: f64,
}

/// The headline numbers, written as `summary.json` beside `report.html`. Of the folder of
/// shard 2..N of a sweep, which has no run, the run's numbers are `null` (`lda_accuracy`,
/// `intra`, `inter`, `ratio`, `settings`) and `hclust_accuracy` is empty, and `corpus`,
/// `segments` and `classes` are the sweep's (`sweep/sweep.json`).
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct Summary {
    /// The corpus's name.
    pub corpus: String,
    /// The number of segments (documents).
    pub segments: usize,
    /// The number of classes asked for.
    pub classes: usize,
    /// LDA's accuracy (0..1); `None` without ground truth or without a run.
    #[serde(default)]
    pub lda_accuracy: Option<f64>,
    /// The baseline's accuracy per linkage (0..1); each `None` without ground truth; empty
    /// without a run.
    #[serde(default)]
    pub hclust_accuracy: BTreeMap<String, Option<f64>>,
    /// Every score of each method (`lda` and the linkage names: accuracy, purity, ARI, NMI);
    /// empty without ground truth, and for runs written before they were recorded.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub scores: BTreeMap<String, MethodScores>,
    /// Mean intra-class intersection; `None` without ground truth.
    pub intra: Option<f64>,
    /// Inter-class intersection of the most similar pair of classes; `None` without truth.
    pub inter: Option<f64>,
    /// `inter / intra`; `None` without ground truth.
    pub ratio: Option<f64>,
    /// Each class's own ratio ([`ClassPairs::class_ratio`]): its inter-class similarity with
    /// its most similar other class over its intra-class similarity (above 1: its segments are
    /// more like that class's than like each other). A class of one segment has none. Empty
    /// (and left out) without ground truth, and for runs written before the class × class
    /// means were recorded.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub class_ratios: BTreeMap<String, f64>,
    /// The run's parameters; `None` without a run.
    #[serde(default)]
    pub settings: Option<RunSettings>,
    /// The sweep's runs read (rows of `sweep/results.jsonl`); `None` when there is no sweep.
    #[serde(default)]
    pub sweep_runs: Option<usize>,
    /// The runs of the sweep's whole grid (or of the shard the folder holds), from
    /// `sweep/sweep.json`: more than `sweep_runs` while the sweep is unfinished, when every
    /// statistic below covers only the runs done. `None` without a sweep or that file.
    #[serde(default)]
    pub sweep_grid_runs: Option<usize>,
    /// The sweep's statistics per method; `None` when there is no sweep.
    pub sweep: Option<BTreeMap<String, SweepStats>>,
    /// The sweep's statistics per method and spin-image type (method → type → stats); `None`
    /// when there is no sweep.
    pub sweep_by_type: Option<BTreeMap<String, BTreeMap<u8, SweepStats>>>,
    /// LDA's accuracy per feature setting of the sweep (type, support, raster, levels and,
    /// where the sweep varied it, the stop-word threshold), averaged over its priors and
    /// seeds, the best mean first; `None` when there is no sweep.
    #[serde(default)]
    pub sweep_lda_settings: Option<Vec<SettingAccuracy>>,
    /// The feature settings the thesis would keep (LDA mean of at least
    /// [`crate::report::stats::THESIS_SETTING_CUT`], §5.3.2) and their runs' accuracy; `None`
    /// when there is no sweep or no LDA row.
    #[serde(default)]
    pub sweep_lda_selected: Option<SettingSelection>,
    /// The figure and point-cloud files the report wrote beside `report.html`, by name
    /// (`NAME.svg`, `NAME.png`, `scene_NAME.ply`), in the order written. A report written
    /// again into the same folder removes those of them it does not write again (the figures of
    /// a scene no longer in the run, of a sweep no longer there). Empty in summaries written
    /// before it was recorded, and in [`crate::report::summary`]'s (only
    /// [`crate::report::render`] knows the files).
    #[serde(default)]
    pub files: Vec<String>,
}

/// LDA's accuracy on one feature setting of a sweep, over all its runs (priors and seeds).
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct SettingAccuracy {
    /// Spin-image type, 1 or 2.
    pub kind: u8,
    /// Support distance in metres.
    pub support: f64,
    /// Raster resolution k.
    pub raster: usize,
    /// Discretisation levels v.
    pub levels: usize,
    /// The stop-word threshold, when the sweep varied it ([`SweepRow::max_document_frequency`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_document_frequency: Option<f64>,
    /// The LDA runs on this setting.
    pub runs: usize,
    /// Their mean accuracy (0..1).
    pub mean: f64,
    /// Their best accuracy (0..1).
    pub best: f64,
}

/// The feature settings whose LDA mean reaches a cut, as the thesis chose its region of
/// feature settings (§5.3.2: "only includes the parameter combinations with an average of 70%
/// and above"), and the accuracy of all their runs.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct SettingSelection {
    /// The cut: a setting is kept when its mean LDA accuracy is at least this (0..1).
    pub cut: f64,
    /// The feature settings kept.
    pub settings: usize,
    /// The feature settings with LDA runs in the sweep.
    pub of: usize,
    /// The LDA runs of the kept settings.
    pub runs: usize,
    /// Their mean accuracy (0..1); `None` when no setting is kept.
    pub mean: Option<f64>,
    /// Their best accuracy (0..1); `None` when no setting is kept.
    pub best: Option<f64>,
    /// Those runs that reach 90 % (the accuracy is at least 0.9).
    pub runs_at_90: usize,
}

/// Accuracy statistics of one method over a sweep.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct SweepStats {
    /// The number of runs.
    pub runs: usize,
    /// Mean accuracy (0..1).
    pub mean: f64,
    /// Best accuracy (0..1).
    pub best: f64,
    /// The first row (in file order) that reached the best accuracy.
    pub best_row: SweepRow,
}
