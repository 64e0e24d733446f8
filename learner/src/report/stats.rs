//! The numbers behind the figures and tables: segment order by class, the confusion of topics
//! and classes, and the sweep's aggregates. Pure functions, deterministic (floats are grouped
//! by their bits and sorted with `total_cmp`).

use std::collections::BTreeMap;

use super::data::{RunData, SettingAccuracy, SettingSelection, SweepRow, SweepStats};

/// The label of segments without ground truth.
pub const NO_TRUTH: &str = "(no truth)";

/// A run of consecutive segments (in display order) with one true class.
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    /// The class label ([`NO_TRUTH`] for segments without one).
    pub label: String,
    /// The first position in display order.
    pub start: usize,
    /// One past the last position.
    pub end: usize,
}

/// Segment indices ordered by true class (alphabetically, segments without truth last), then
/// scene, then index within the scene; and the class groups of that order.
pub fn class_order(run: &RunData) -> (Vec<usize>, Vec<Group>) {
    let mut order: Vec<usize> = (0..run.segments.len()).collect();
    order.sort_by(|&a, &b| {
        let (sa, sb) = (&run.segments[a], &run.segments[b]);
        // `None` sorts first in Option's order; the report wants it last.
        (sa.truth.is_none(), &sa.truth, &sa.scene, sa.index, a).cmp(&(
            sb.truth.is_none(),
            &sb.truth,
            &sb.scene,
            sb.index,
            b,
        ))
    });
    let groups = groups_of(&order, |i| {
        run.segments[i]
            .truth
            .clone()
            .unwrap_or_else(|| NO_TRUTH.to_string())
    });
    (order, groups)
}

/// The runs of consecutive positions of `order` whose segments have the same `label`.
fn groups_of(order: &[usize], label: impl Fn(usize) -> String) -> Vec<Group> {
    let mut groups: Vec<Group> = Vec::new();
    for (pos, &i) in order.iter().enumerate() {
        let label = label(i);
        match groups.last_mut() {
            Some(g) if g.label == label => g.end = pos + 1,
            _ => groups.push(Group {
                label,
                start: pos,
                end: pos + 1,
            }),
        }
    }
    groups
}

/// How the figures order the segments: by true class when any segment has one, else by LDA
/// topic (a corpus from the robot has no truth, and one group of all segments shows nothing).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Grouping {
    /// [`class_order`].
    ByClass,
    /// [`topic_order`].
    ByTopic,
}

/// Segment indices ordered by LDA topic (its most probable, `lda`), then scene, then index
/// within the scene; and the groups of that order, labelled `topic T`.
pub fn topic_order(run: &RunData) -> (Vec<usize>, Vec<Group>) {
    let mut order: Vec<usize> = (0..run.segments.len()).collect();
    order.sort_by(|&a, &b| {
        let (sa, sb) = (&run.segments[a], &run.segments[b]);
        (sa.lda, &sa.scene, sa.index, a).cmp(&(sb.lda, &sb.scene, sb.index, b))
    });
    let groups = groups_of(&order, |i| format!("topic {}", run.segments[i].lda));
    (order, groups)
}

/// The order the figures show the segments in, its groups, and which grouping it is: by true
/// class ([`class_order`]) when any segment has ground truth, else by LDA topic
/// ([`topic_order`]).
pub fn segment_order(run: &RunData) -> (Vec<usize>, Vec<Group>, Grouping) {
    if run.segments.iter().any(|s| s.truth.is_some()) {
        let (order, groups) = class_order(run);
        (order, groups, Grouping::ByClass)
    } else {
        let (order, groups) = topic_order(run);
        (order, groups, Grouping::ByTopic)
    }
}

/// The number of topics to show: the settings' count, widened to every topic a segment or a
/// point uses ([`super::load`] refuses those, but the figures take any data).
pub fn topic_count(run: &RunData) -> usize {
    run.segments
        .iter()
        .map(|s| s.theta.len().max(s.lda.saturating_add(1)))
        .chain(
            run.scenes
                .iter()
                .flat_map(|sc| sc.topic.iter().flatten().map(|&t| usize::from(t) + 1)),
        )
        .fold(run.settings.topics, usize::max)
}

/// Counts of segments per (true class, LDA topic): the classes in alphabetical order and one
/// row of `topics` counts each. Segments without truth are left out.
pub fn confusion(run: &RunData) -> (Vec<String>, Vec<Vec<usize>>) {
    let topics = topic_count(run);
    let mut table: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
    for s in &run.segments {
        if let Some(label) = &s.truth {
            table.entry(label).or_insert_with(|| vec![0; topics])[s.lda] += 1;
        }
    }
    let labels = table.keys().map(|k| (*k).to_string()).collect();
    (labels, table.into_values().collect())
}

/// What the figures call and colour each topic: its class by the best one-to-one matching of
/// topics to true classes, and its place in the palette.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicClasses {
    /// Per topic (of [`topic_count`]), the class it is matched to: the one-to-one matching of
    /// the topics to the true classes with the most segments right (the Hungarian method, as
    /// the run's accuracy and `topic_classes.tsv` match them), over the segments that have a
    /// class. `None` without truth, and for the topics left over when there are more topics
    /// than classes (or that no segment has).
    pub matched: Vec<Option<String>>,
    /// Per topic, the class most of its segments have (`None` without truth or segments).
    pub majority: Vec<Option<String>>,
    /// Per topic, its colour's index in the palette: with truth, that of its class among the
    /// true classes in alphabetical order, so that a class has one colour in every run of a
    /// corpus whichever topic LDA gave it, and for a topic matched to no class the next
    /// indices after every class's, in topic order, so that it has a colour no class has;
    /// without truth, the topic's own index.
    pub palette: Vec<usize>,
}

/// Each topic's place in the palette ([`TopicClasses::palette`]): a topic `matched` to a class
/// takes that class's place in `classes` (sorted), and every other topic the next places, in
/// topic order, so that it has a colour no class has.
pub fn palette(matched: &[Option<String>], classes: &[String]) -> Vec<usize> {
    let mut spare = classes.len();
    matched
        .iter()
        .map(|class| {
            match class
                .as_deref()
                .and_then(|c| classes.iter().position(|k| k == c))
            {
                Some(k) => k,
                None => {
                    spare += 1;
                    spare - 1
                }
            }
        })
        .collect()
}

/// The classes and palette of the topics of `run` ([`TopicClasses`]).
pub fn topic_classes(run: &RunData) -> TopicClasses {
    let topics = topic_count(run);
    let with_truth: Vec<(usize, &str)> = run
        .segments
        .iter()
        .filter_map(|s| Some((s.lda, s.truth.as_deref()?)))
        .collect();
    let mut majority: Vec<BTreeMap<&str, usize>> = vec![BTreeMap::new(); topics];
    for &(t, class) in &with_truth {
        *majority[t].entry(class).or_default() += 1;
    }
    let majority: Vec<Option<String>> = majority
        .into_iter()
        .map(|counts| {
            counts
                .into_iter()
                .max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(a.0)))
                .map(|(class, _)| class.to_string())
        })
        .collect();
    // Labelled as the run labels them, so that ties fall as they fell there.
    let predicted: Vec<String> = with_truth
        .iter()
        .map(|(t, _)| format!("topic {t}"))
        .collect();
    let truth: Vec<String> = with_truth.iter().map(|(_, c)| (*c).to_string()).collect();
    let Ok(score) = crate::evaluate::score(&predicted, &truth) else {
        return TopicClasses {
            matched: vec![None; topics],
            majority,
            palette: (0..topics).collect(),
        };
    };
    let mut matched: Vec<Option<String>> = vec![None; topics];
    for (topic, class) in &score.matching {
        let t = topic
            .strip_prefix("topic ")
            .and_then(|t| t.parse::<usize>().ok());
        if let (Some(t), Some(class)) = (t, class)
            && let Some(slot) = matched.get_mut(t)
        {
            *slot = Some(class.clone());
        }
    }
    let palette = palette(&matched, &score.classes);
    TopicClasses {
        matched,
        majority,
        palette,
    }
}

/// The methods of a sweep in display order: "lda", the three linkages, then any other name.
pub fn methods(rows: &[SweepRow]) -> Vec<String> {
    const KNOWN: [&str; 4] = ["lda", "single", "average", "complete"];
    let mut others: Vec<&str> = rows
        .iter()
        .map(|r| r.method.as_str())
        .filter(|m| !KNOWN.contains(m))
        .collect();
    others.sort_unstable();
    others.dedup();
    KNOWN
        .iter()
        .copied()
        .filter(|k| rows.iter().any(|r| r.method == *k))
        .chain(others)
        .map(str::to_string)
        .collect()
}

/// The feature types present in a sweep, ascending.
pub fn kinds(rows: &[SweepRow]) -> Vec<u8> {
    let mut k: Vec<u8> = rows.iter().map(|r| r.kind).collect();
    k.sort_unstable();
    k.dedup();
    k
}

/// Runs, mean and best accuracy per method (the first row in file order wins ties).
pub fn sweep_stats(rows: &[SweepRow]) -> BTreeMap<String, SweepStats> {
    let mut out = BTreeMap::new();
    for method in methods(rows) {
        let mine: Vec<&SweepRow> = rows.iter().filter(|r| r.method == method).collect();
        let Some(first) = mine.first() else { continue };
        let mut best = *first;
        for r in &mine {
            if r.accuracy > best.accuracy {
                best = r;
            }
        }
        let mean = mine.iter().map(|r| r.accuracy).sum::<f64>() / mine.len() as f64;
        out.insert(
            method,
            SweepStats {
                runs: mine.len(),
                mean,
                best: best.accuracy,
                best_row: best.clone(),
            },
        );
    }
    out
}

/// [`sweep_stats`] for each spin-image type: method → type → statistics.
pub fn sweep_stats_by_type(rows: &[SweepRow]) -> BTreeMap<String, BTreeMap<u8, SweepStats>> {
    let mut out: BTreeMap<String, BTreeMap<u8, SweepStats>> = BTreeMap::new();
    for kind in kinds(rows) {
        let mine: Vec<SweepRow> = rows.iter().filter(|r| r.kind == kind).cloned().collect();
        for (method, st) in sweep_stats(&mine) {
            out.entry(method).or_default().insert(kind, st);
        }
    }
    out
}

/// A feature setting: support distance, raster, levels and, when the sweep varied it, the
/// stop-word threshold. Ordered by support (numerically), then raster, levels, threshold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureSet {
    /// Support distance in metres.
    pub support: f64,
    /// Raster resolution.
    pub raster: usize,
    /// Discretisation levels.
    pub levels: usize,
    /// The stop-word threshold of the row ([`SweepRow::max_document_frequency`]).
    pub max_document_frequency: Option<f64>,
}

impl FeatureSet {
    /// The feature setting a sweep row ran on.
    pub fn of(row: &SweepRow) -> Self {
        Self {
            support: row.support,
            raster: row.raster,
            levels: row.levels,
            max_document_frequency: row.max_document_frequency,
        }
    }

    /// The order of feature settings: by support (numerically), raster, levels, threshold.
    pub fn cmp_key(&self, other: &Self) -> std::cmp::Ordering {
        self.support
            .total_cmp(&other.support)
            .then(self.raster.cmp(&other.raster))
            .then(self.levels.cmp(&other.levels))
            .then(
                self.max_document_frequency
                    .unwrap_or(0.0)
                    .total_cmp(&other.max_document_frequency.unwrap_or(0.0)),
            )
    }
}

/// Intra, inter and ratio of one feature setting of one type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassSeparation {
    /// Mean intra-class intersection.
    pub intra: f64,
    /// Inter-class intersection of the most similar pair of classes.
    pub inter: f64,
    /// inter / intra.
    pub ratio: f64,
}

/// The feature settings that have class-similarity values (sorted), and per type the value of
/// each (the mean over the rows of that setting, which should all agree), `None` where that
/// type has no row for it.
pub fn class_separation(
    rows: &[SweepRow],
) -> (Vec<FeatureSet>, BTreeMap<u8, Vec<Option<ClassSeparation>>>) {
    let with: Vec<(&SweepRow, FeatureSet, ClassSeparation)> = rows
        .iter()
        .filter_map(|r| {
            Some((
                r,
                FeatureSet::of(r),
                ClassSeparation {
                    intra: r.intra?,
                    inter: r.inter?,
                    ratio: r.ratio?,
                },
            ))
        })
        .collect();
    let mut sets: Vec<FeatureSet> = with.iter().map(|(_, f, _)| *f).collect();
    sets.sort_by(FeatureSet::cmp_key);
    sets.dedup_by(|a, b| a.cmp_key(b).is_eq());
    let mut out = BTreeMap::new();
    for kind in kinds(rows) {
        let values = sets
            .iter()
            .map(|set| {
                let mine: Vec<&ClassSeparation> = with
                    .iter()
                    .filter(|(r, f, _)| r.kind == kind && f.cmp_key(set).is_eq())
                    .map(|(_, _, c)| c)
                    .collect();
                (!mine.is_empty()).then(|| {
                    let n = mine.len() as f64;
                    ClassSeparation {
                        intra: mine.iter().map(|c| c.intra).sum::<f64>() / n,
                        inter: mine.iter().map(|c| c.inter).sum::<f64>() / n,
                        ratio: mine.iter().map(|c| c.ratio).sum::<f64>() / n,
                    }
                })
            })
            .collect::<Vec<_>>();
        if values.iter().any(Option::is_some) {
            out.insert(kind, values);
        }
    }
    (sets, out)
}

/// The thesis's cut for its region of feature settings (§5.3.2): "the following step only
/// includes the parameter combinations with an average of 70% and above".
pub const THESIS_SETTING_CUT: f64 = 0.70;

/// LDA's accuracy per feature setting and type, over each setting's runs (its priors and
/// seeds): the best mean first; equal means by type, then in [`FeatureSet`] order.
pub fn lda_by_setting(rows: &[SweepRow]) -> Vec<SettingAccuracy> {
    let mut groups: Vec<(u8, FeatureSet, Vec<f64>)> = Vec::new();
    for r in rows.iter().filter(|r| r.method == "lda") {
        let set = FeatureSet::of(r);
        match groups
            .iter_mut()
            .find(|(k, f, _)| *k == r.kind && f.cmp_key(&set).is_eq())
        {
            Some((_, _, acc)) => acc.push(r.accuracy),
            None => groups.push((r.kind, set, vec![r.accuracy])),
        }
    }
    groups.sort_by(|(ka, fa, _), (kb, fb, _)| ka.cmp(kb).then(fa.cmp_key(fb)));
    let mut out: Vec<SettingAccuracy> = groups
        .into_iter()
        .map(|(kind, set, acc)| SettingAccuracy {
            kind,
            support: set.support,
            raster: set.raster,
            levels: set.levels,
            max_document_frequency: set.max_document_frequency,
            runs: acc.len(),
            mean: acc.iter().sum::<f64>() / acc.len() as f64,
            best: acc.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        })
        .collect();
    // Stable: equal means keep the order above.
    out.sort_by(|a, b| b.mean.total_cmp(&a.mean));
    out
}

/// Whether `row` is an LDA run on one of the `kept` settings.
fn in_settings(row: &SweepRow, kept: &[SettingAccuracy]) -> bool {
    let set = FeatureSet::of(row);
    row.method == "lda"
        && kept
            .iter()
            .any(|s| s.kind == row.kind && FeatureSet::from(s).cmp_key(&set).is_eq())
}

impl From<&SettingAccuracy> for FeatureSet {
    fn from(s: &SettingAccuracy) -> Self {
        Self {
            support: s.support,
            raster: s.raster,
            levels: s.levels,
            max_document_frequency: s.max_document_frequency,
        }
    }
}

/// The LDA rows of the feature settings whose mean in `by` (the [`lda_by_setting`] of `rows`)
/// is at least `cut`.
pub fn selected_lda_rows(rows: &[SweepRow], by: &[SettingAccuracy], cut: f64) -> Vec<SweepRow> {
    let kept = kept_settings(by, cut);
    rows.iter()
        .filter(|r| in_settings(r, &kept))
        .cloned()
        .collect()
}

/// The settings of `by` whose mean is at least `cut`.
fn kept_settings(by: &[SettingAccuracy], cut: f64) -> Vec<SettingAccuracy> {
    by.iter().filter(|s| s.mean >= cut).copied().collect()
}

/// The thesis's choice of feature settings made on this sweep: those whose LDA mean in `by`
/// (the [`lda_by_setting`] of `rows`) is at least `cut`, and the accuracy of all their runs.
/// `None` without LDA rows.
pub fn select_settings(
    rows: &[SweepRow],
    by: &[SettingAccuracy],
    cut: f64,
) -> Option<SettingSelection> {
    if by.is_empty() {
        return None;
    }
    let kept = kept_settings(by, cut);
    let acc: Vec<f64> = rows
        .iter()
        .filter(|r| in_settings(r, &kept))
        .map(|r| r.accuracy)
        .collect();
    Some(SettingSelection {
        cut,
        settings: kept.len(),
        of: by.len(),
        runs: acc.len(),
        mean: (!acc.is_empty()).then(|| acc.iter().sum::<f64>() / acc.len() as f64),
        best: acc.iter().copied().reduce(f64::max),
        // 74 of 82 segments is 0.902; nine of ten, 0.9 to the last bit.
        runs_at_90: acc.iter().filter(|a| **a >= 0.9 - 1e-12).count(),
    })
}

/// The number of bins of the accuracy histograms (5 percentage points each).
pub const HISTOGRAM_BINS: usize = 20;

/// Counts of accuracies in 20 bins of 5 points: [0, 5), [5, 10), …, [95, 100] (the last one
/// closed, so a perfect run counts in it).
pub fn histogram(accuracies: impl IntoIterator<Item = f64>) -> [usize; HISTOGRAM_BINS] {
    let mut bins = [0; HISTOGRAM_BINS];
    for a in accuracies {
        let b =
            ((a.clamp(0.0, 1.0) * HISTOGRAM_BINS as f64).floor() as usize).min(HISTOGRAM_BINS - 1);
        bins[b] += 1;
    }
    bins
}

/// Sorted distinct values (by `total_cmp`).
pub fn distinct(values: impl IntoIterator<Item = f64>) -> Vec<f64> {
    let mut v: Vec<f64> = values.into_iter().collect();
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| a.total_cmp(b).is_eq());
    v
}

/// Mean LDA accuracy over a grid of (alpha, beta).
#[derive(Debug, Clone, PartialEq)]
pub struct AlphaBeta {
    /// The alphas of all LDA rows, sorted (shared by every type).
    pub alphas: Vec<f64>,
    /// The betas of all LDA rows, sorted (shared by every type).
    pub betas: Vec<f64>,
    /// `means[beta][alpha]`: the mean accuracy, `None` where there was no run.
    pub means: Vec<Vec<Option<f64>>>,
    /// The number of runs that went into the grid.
    pub runs: usize,
}

/// Mean LDA accuracy per (alpha, beta) for one feature type, over all its other parameters.
pub fn alpha_beta(rows: &[SweepRow], kind: u8) -> AlphaBeta {
    let lda: Vec<(f64, f64, &SweepRow)> = rows
        .iter()
        .filter(|r| r.method == "lda")
        .filter_map(|r| Some((r.alpha?, r.beta?, r)))
        .collect();
    let alphas = distinct(lda.iter().map(|(a, _, _)| *a));
    let betas = distinct(lda.iter().map(|(_, b, _)| *b));
    let mut sums = vec![vec![(0.0, 0usize); alphas.len()]; betas.len()];
    let mut runs = 0;
    for (a, b, r) in &lda {
        if r.kind != kind {
            continue;
        }
        runs += 1;
        let ia = alphas.iter().position(|x| x.total_cmp(a).is_eq());
        let ib = betas.iter().position(|x| x.total_cmp(b).is_eq());
        if let (Some(ia), Some(ib)) = (ia, ib) {
            sums[ib][ia].0 += r.accuracy;
            sums[ib][ia].1 += 1;
        }
    }
    let means = sums
        .into_iter()
        .map(|row| {
            row.into_iter()
                .map(|(s, n)| (n > 0).then(|| s / n as f64))
                .collect()
        })
        .collect();
    AlphaBeta {
        alphas,
        betas,
        means,
        runs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::data::{RunSettings, SegmentRow};

    fn row(kind: u8, method: &str, alpha: Option<f64>, accuracy: f64) -> SweepRow {
        SweepRow {
            kind,
            support: 0.2,
            raster: 3,
            levels: 13,
            method: method.into(),
            alpha,
            beta: alpha.map(|_| 0.05),
            accuracy,
            max_document_frequency: None,
            seed: None,
            purity: None,
            intra: Some(0.6),
            inter: Some(0.3),
            ratio: Some(0.5),
            seconds: 1.0,
        }
    }

    fn segment(scene: &str, index: usize, truth: Option<&str>, lda: usize) -> SegmentRow {
        SegmentRow {
            scene: scene.into(),
            index,
            points: 10,
            truth: truth.map(str::to_string),
            lda,
            theta: vec![0.5, 0.5],
            hclust: BTreeMap::new(),
        }
    }

    fn run(segments: Vec<SegmentRow>) -> RunData {
        RunData {
            corpus: "c".into(),
            classes: 2,
            settings: RunSettings {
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
            similarity: vec![],
            class_similarity: None,
            class_pairs: None,
            accuracy: None,
            scenes: vec![],
            damaged_scenes: vec![],
        }
    }

    #[test]
    fn class_order_groups_by_truth_then_scene_with_unlabelled_last() {
        let r = run(vec![
            segment("b", 0, Some("box"), 0),
            segment("a", 1, None, 1),
            segment("a", 0, Some("ball"), 1),
            segment("a", 2, Some("box"), 0),
            segment("a", 0, Some("box"), 0),
        ]);
        let (order, groups) = class_order(&r);
        assert_eq!(order, vec![2, 4, 3, 0, 1]);
        let g: Vec<(&str, usize, usize)> = groups
            .iter()
            .map(|g| (g.label.as_str(), g.start, g.end))
            .collect();
        assert_eq!(g, vec![("ball", 0, 1), ("box", 1, 4), (NO_TRUTH, 4, 5)]);
    }

    #[test]
    fn without_any_truth_the_segments_are_grouped_by_their_lda_topic() {
        let r = run(vec![
            segment("b", 0, None, 2),
            segment("a", 1, None, 0),
            segment("a", 0, None, 2),
            segment("b", 1, None, 0),
        ]);
        let (order, groups, grouping) = segment_order(&r);
        assert_eq!(grouping, Grouping::ByTopic);
        assert_eq!(order, vec![1, 3, 2, 0]);
        let g: Vec<(&str, usize, usize)> = groups
            .iter()
            .map(|g| (g.label.as_str(), g.start, g.end))
            .collect();
        assert_eq!(g, vec![("topic 0", 0, 2), ("topic 2", 2, 4)]);
        // One segment with truth is enough to group by class.
        let mut some = r.clone();
        some.segments[0].truth = Some("box".into());
        let (order, groups, grouping) = segment_order(&some);
        assert_eq!(grouping, Grouping::ByClass);
        assert_eq!((order, groups), class_order(&some));
    }

    #[test]
    fn confusion_counts_by_hand() {
        let r = run(vec![
            segment("s", 0, Some("box"), 0),
            segment("s", 1, Some("box"), 0),
            segment("s", 2, Some("ball"), 1),
            segment("s", 3, Some("box"), 1),
            segment("s", 4, None, 1),
            // A topic past the settings' count widens the table instead of panicking.
            segment("s", 5, Some("ball"), 3),
        ]);
        let (labels, table) = confusion(&r);
        assert_eq!(labels, vec!["ball", "box"]);
        assert_eq!(table, vec![vec![0, 1, 0, 1], vec![2, 1, 0, 0]]);
    }

    #[test]
    fn histogram_bins_by_hand() {
        let h = histogram([0.0, 0.049, 0.05, 0.5, 0.999, 1.0, 1.3, -0.2]);
        let mut want = [0; HISTOGRAM_BINS];
        want[0] = 3;
        want[1] = 1;
        want[10] = 1;
        want[19] = 3;
        assert_eq!(h, want);
    }

    #[test]
    fn stats_mean_best_and_method_order() {
        let rows = vec![
            row(1, "complete", None, 0.5),
            row(2, "lda", Some(0.1), 0.75),
            row(2, "lda", Some(0.2), 1.0),
            row(1, "lda", Some(0.1), 1.0),
            row(2, "single", None, 0.25),
        ];
        assert_eq!(methods(&rows), vec!["lda", "single", "complete"]);
        let s = sweep_stats(&rows);
        let lda = &s["lda"];
        assert_eq!(lda.runs, 3);
        assert!((lda.mean - 0.916_666_666_666_666_6).abs() < 1e-12);
        assert_eq!(lda.best, 1.0);
        // Ties go to the first row in file order.
        assert_eq!(lda.best_row.alpha, Some(0.2));
        assert_eq!(s["single"].runs, 1);
        let by = sweep_stats_by_type(&rows);
        assert_eq!(by["lda"][&2].runs, 2);
        assert_eq!(by["lda"][&2].mean, 0.875);
        assert_eq!(by["lda"][&1].best, 1.0);
        assert_eq!(by["complete"].keys().collect::<Vec<_>>(), vec![&1]);
    }

    #[test]
    fn alpha_beta_means_by_hand() {
        let mut rows = vec![
            row(2, "lda", Some(0.1), 0.5),
            row(2, "lda", Some(0.1), 1.0),
            row(2, "lda", Some(0.2), 0.25),
            row(1, "lda", Some(0.4), 0.0),
            row(2, "single", None, 0.0),
        ];
        rows[2].beta = Some(0.8);
        let g = alpha_beta(&rows, 2);
        assert_eq!(g.alphas, vec![0.1, 0.2, 0.4]);
        assert_eq!(g.betas, vec![0.05, 0.8]);
        assert_eq!(g.means[0], vec![Some(0.75), None, None]);
        assert_eq!(g.means[1], vec![None, Some(0.25), None]);
        assert_eq!(g.runs, 3);
    }

    /// An LDA row of type `kind` on support `support` and `levels` levels.
    fn lda_on(kind: u8, support: f64, levels: usize, accuracy: f64) -> SweepRow {
        SweepRow {
            support,
            levels,
            ..row(kind, "lda", Some(0.1), accuracy)
        }
    }

    #[test]
    fn lda_by_setting_means_and_ranks_by_hand() {
        let rows = vec![
            lda_on(2, 0.2, 13, 0.5),
            lda_on(2, 0.1, 9, 0.9),
            lda_on(2, 0.2, 13, 0.7),
            lda_on(1, 0.2, 13, 0.6),
            // The baseline is not LDA's.
            SweepRow {
                support: 0.1,
                levels: 9,
                ..row(2, "complete", None, 0.0)
            },
            lda_on(2, 0.1, 9, 0.8),
            // Ties with type 1's 0.6: ranked after it (types first, then the settings' order).
            lda_on(2, 0.3, 6, 0.6),
        ];
        let by = lda_by_setting(&rows);
        let got: Vec<(u8, f64, usize, usize)> = by
            .iter()
            .map(|a| (a.kind, a.support, a.levels, a.runs))
            .collect();
        assert_eq!(
            got,
            [
                (2, 0.1, 9, 2),
                (1, 0.2, 13, 1),
                (2, 0.2, 13, 2),
                (2, 0.3, 6, 1)
            ]
        );
        assert!((by[0].mean - 0.85).abs() < 1e-12 && by[0].best == 0.9);
        assert!((by[2].mean - 0.6).abs() < 1e-12 && by[2].best == 0.7);
        assert!(lda_by_setting(&[row(2, "single", None, 1.0)]).is_empty());
    }

    #[test]
    fn the_thesis_keeps_the_settings_whose_mean_reaches_the_cut() {
        let rows = vec![
            lda_on(2, 0.1, 9, 0.9),
            lda_on(2, 0.1, 9, 0.5),
            lda_on(2, 0.2, 13, 0.95),
            lda_on(2, 0.2, 13, 0.6),
            lda_on(2, 0.5, 13, 0.3),
            row(2, "average", None, 1.0),
        ];
        // Means: 0.7 (kept: the cut is inclusive), 0.775 (kept), 0.3 (not).
        let sel = select_settings(&rows, &lda_by_setting(&rows), 0.7).unwrap();
        assert_eq!(
            (sel.settings, sel.of, sel.runs, sel.runs_at_90),
            (2, 3, 4, 2)
        );
        assert!((sel.mean.unwrap() - 0.7375).abs() < 1e-12);
        assert_eq!(sel.best, Some(0.95));
        let kept = selected_lda_rows(&rows, &lda_by_setting(&rows), 0.7);
        assert_eq!(kept, rows[..4].to_vec());
        // Nothing reaches a cut of 0.9: nothing kept, and no mean.
        let none = select_settings(&rows, &lda_by_setting(&rows), 0.9).unwrap();
        assert_eq!((none.settings, none.of, none.runs), (0, 3, 0));
        assert_eq!((none.mean, none.best), (None, None));
        assert!(selected_lda_rows(&rows, &lda_by_setting(&rows), 0.9).is_empty());
        assert_eq!(
            select_settings(&rows[5..], &lda_by_setting(&rows[5..]), 0.7),
            None
        );
    }

    #[test]
    fn separation_sorted_per_kind() {
        let mut a = row(2, "lda", Some(0.1), 0.5);
        a.support = 0.3;
        let mut b = row(1, "single", None, 0.5);
        b.support = 0.1;
        b.intra = Some(0.8);
        let mut c = row(1, "average", None, 0.5);
        c.support = 0.1;
        c.intra = Some(0.6);
        let mut none = row(2, "lda", Some(0.1), 0.5);
        none.intra = None;
        let (sets, per_kind) = class_separation(&[a, b, c, none]);
        assert_eq!(
            sets.iter().map(|s| s.support).collect::<Vec<_>>(),
            vec![0.1, 0.3]
        );
        let one = &per_kind[&1];
        assert!((one[0].map(|c| c.intra).unwrap_or(0.0) - 0.7).abs() < 1e-12);
        assert_eq!(one[1], None);
        assert_eq!(per_kind[&2][0], None);
        assert!(per_kind[&2][1].is_some());
    }

    #[test]
    fn separation_keeps_stop_word_thresholds_apart() {
        let mut cut = row(2, "lda", Some(0.1), 0.5);
        cut.max_document_frequency = Some(0.5);
        cut.intra = Some(0.4);
        let mut all = cut.clone();
        all.max_document_frequency = Some(1.0);
        all.intra = Some(0.9);
        let (sets, per_kind) = class_separation(&[all, cut]);
        let thresholds: Vec<Option<f64>> = sets.iter().map(|s| s.max_document_frequency).collect();
        assert_eq!(thresholds, [Some(0.5), Some(1.0)]);
        let intra: Vec<f64> = per_kind[&2].iter().flatten().map(|c| c.intra).collect();
        assert_eq!(intra, [0.4, 0.9]);
    }
}

#[cfg(test)]
mod props {
    use super::*;
    use crate::report::data::{RunSettings, SegmentRow};
    use proptest::prelude::*;
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn arb_row() -> impl Strategy<Value = SweepRow> {
        (
            1u8..3,
            prop::sample::select(vec![0.1, 0.2, 0.3]),
            prop::sample::select(vec![3usize, 5]),
            prop::sample::select(vec![
                "lda".to_string(),
                "single".to_string(),
                "other".to_string(),
            ]),
            prop::option::of(prop::sample::select(vec![0.012, 0.05, 0.8])),
            0.0f64..=1.0,
        )
            .prop_map(
                |(kind, support, raster, method, alpha, accuracy)| SweepRow {
                    kind,
                    support,
                    raster,
                    levels: 13,
                    method,
                    alpha,
                    beta: alpha.map(|a| a * 2.0),
                    accuracy,
                    max_document_frequency: None,
                    seed: None,
                    purity: None,
                    intra: alpha.map(|_| 0.5),
                    inter: Some(0.2),
                    ratio: Some(0.4),
                    seconds: 1.0,
                },
            )
    }

    proptest! {
        #[test]
        fn histogram_counts_every_value_in_its_bin(
            values in prop::collection::vec(-0.5f64..1.5, 0..200),
        ) {
            let h = histogram(values.iter().copied());
            prop_assert_eq!(h.iter().sum::<usize>(), values.len());
            for v in values.iter().filter(|v| (0.0..1.0).contains(*v)) {
                let b = (v * 20.0).floor() as usize;
                prop_assert!(h[b] > 0);
            }
        }

        #[test]
        fn class_order_is_a_permutation_cut_into_groups(
            truths in prop::collection::vec(prop::option::of(0u8..4), 0..40),
        ) {
            let run = RunData {
                corpus: "p".into(),
                classes: 4,
                settings: RunSettings { kind: 2, support: 0.2, raster: 3, levels: 13, alpha: 0.1,
                    beta: 0.1, topics: 1, iterations: 1, seed: 0, chains: 1, burn_in: None, max_document_frequency: None },
                segments: truths.iter().enumerate().map(|(i, t)| SegmentRow {
                    scene: format!("{}", i % 3), index: i, points: 1,
                    truth: t.map(|c| format!("c{c}")), lda: 0, theta: vec![1.0],
                    hclust: BTreeMap::new(),
                }).collect(),
                similarity: vec![], class_similarity: None, class_pairs: None, accuracy: None, scenes: vec![],
                damaged_scenes: vec![],
            };
            let (order, groups) = class_order(&run);
            let mut sorted = order.clone();
            sorted.sort_unstable();
            prop_assert_eq!(sorted, (0..truths.len()).collect::<Vec<_>>());
            let mut next = 0;
            for (k, g) in groups.iter().enumerate() {
                prop_assert_eq!(g.start, next);
                prop_assert!(g.end > g.start);
                next = g.end;
                for &i in &order[g.start..g.end] {
                    let label = run.segments[i].truth.clone().unwrap_or_else(|| NO_TRUTH.into());
                    prop_assert_eq!(&label, &g.label);
                }
                // Unlabelled segments come last, once.
                if g.label == NO_TRUTH {
                    prop_assert_eq!(k, groups.len() - 1);
                }
            }
            prop_assert_eq!(next, truths.len());
        }

        #[test]
        fn stats_lie_within_the_rows(rows in prop::collection::vec(arb_row(), 0..60)) {
            let s = sweep_stats(&rows);
            for (method, st) in &s {
                let mine: Vec<f64> = rows
                    .iter()
                    .filter(|r| &r.method == method)
                    .map(|r| r.accuracy)
                    .collect();
                prop_assert_eq!(st.runs, mine.len());
                prop_assert!(mine.iter().all(|a| *a <= st.best));
                prop_assert!(st.mean <= st.best + 1e-12);
                prop_assert_eq!(st.best_row.accuracy, st.best);
            }
            let by = sweep_stats_by_type(&rows);
            for (method, per) in &by {
                prop_assert_eq!(per.values().map(|st| st.runs).sum::<usize>(), s[method].runs);
            }
        }
    }

    /// The alpha-beta grid against a plain count over the rows, on seeded random sweeps.
    #[test]
    fn alpha_beta_matches_brute_force() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(17);
        let values = [0.012, 0.025, 0.05, 0.1, 0.2, 0.4, 0.8];
        for _ in 0..20 {
            let rows: Vec<SweepRow> = (0..rng.random_range(0..300))
                .map(|_| {
                    let lda = rng.random::<f64>() < 0.8;
                    SweepRow {
                        kind: rng.random_range(1..3),
                        support: 0.2,
                        raster: 3,
                        levels: 13,
                        method: if lda { "lda" } else { "complete" }.into(),
                        alpha: lda.then(|| values[rng.random_range(0..7)]),
                        beta: lda.then(|| values[rng.random_range(0..7)]),
                        accuracy: rng.random::<f64>(),
                        max_document_frequency: None,
                        seed: None,
                        purity: None,
                        intra: None,
                        inter: None,
                        ratio: None,
                        seconds: 0.0,
                    }
                })
                .collect();
            for kind in [1, 2] {
                let g = alpha_beta(&rows, kind);
                for (bi, b) in g.betas.iter().enumerate() {
                    for (ai, a) in g.alphas.iter().enumerate() {
                        let mine: Vec<f64> = rows
                            .iter()
                            .filter(|r| {
                                r.kind == kind
                                    && r.method == "lda"
                                    && r.alpha == Some(*a)
                                    && r.beta == Some(*b)
                            })
                            .map(|r| r.accuracy)
                            .collect();
                        let want = (!mine.is_empty())
                            .then(|| mine.iter().sum::<f64>() / mine.len() as f64);
                        match (g.means[bi][ai], want) {
                            (Some(x), Some(y)) => assert!((x - y).abs() < 1e-12),
                            (x, y) => assert_eq!(x, y),
                        }
                    }
                }
                assert_eq!(
                    g.runs,
                    rows.iter()
                        .filter(|r| r.kind == kind && r.method == "lda")
                        .count()
                );
            }
        }
    }
}
