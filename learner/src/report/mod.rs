//! Reports: the figures and tables of a run (and of a sweep, when there is one), as a
//! self-contained `report.html` with SVG figures, PNG copies and a `summary.json`.
//!
//! Three steps, each usable alone: [`load`] reads and checks
//! `DIR/run.json` and, when present, `DIR/sweep/results.jsonl` (of the folder of shard 2..N of
//! a sweep, which has no `run.json`, the sweep alone);
//! [`render`] draws everything in memory;
//! [`Rendered::save`] writes it.
//! [`write()`] does all three. The same input gives the same bytes: maps
//! are ordered, floats are grouped by their bits, and the PNGs are rasterised from the SVGs
//! with an embedded font (no system fonts), so SVG and PNG show the same thing.

use std::collections::BTreeMap;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;
use resvg::{tiny_skia, usvg};

/// The data contract between `run`/`sweep` and the report (serde types).
pub mod data;
/// The report's figures, each an SVG drawing.
pub mod figures;
/// The HTML page.
mod html;
/// The numbers behind the figures: class order, confusion, sweep aggregates.
pub mod stats;
/// A small SVG writer, colour maps and axis ticks.
pub mod svg;

use data::{RunData, Summary, SweepRow};
use figures::Figure;

/// DejaVu Sans (Bitstream Vera licence, see `learner/assets/fonts/LICENSE`).
const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// PNG copies are rendered at twice the SVG's size, for sharp text.
pub const PNG_SCALE: u32 = 2;

/// Errors of reading a run or a sweep and writing a report.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: io::Error,
    },
    /// The folder holds shard I/N (I > 1) of a sweep, no `run.json` (of a sharded sweep only
    /// shard 1/N writes the default run, [`crate::sweep::writes_default_run`]) and no results
    /// yet: nothing to report. (With results, the report is of the sweep alone.)
    #[error(
        "{}: no run.json and no sweep/results.jsonl: this folder holds shard {shard} of a \
         sweep that has no results yet, and of a sharded sweep only shard 1/{} writes the \
         default run; report it once the shard has results, shard 1/{}'s folder, or the whole \
         sweep once every shard is done (tiltscan-learn sweep merge --out DIR SHARD_DIRS..., \
         which writes DIR/report)",
        dir.display(),
        shard.count,
        shard.count
    )]
    ShardWithoutRun {
        /// The folder.
        dir: PathBuf,
        /// Its shard.
        shard: crate::sweep::Shard,
    },
    /// `run.json` is not valid JSON of a [`RunData`].
    #[error("{path} is not a run: {source}")]
    RunJson {
        /// The file.
        path: PathBuf,
        /// The cause, with line and column.
        source: serde_json::Error,
    },
    /// `run.json` parses but its parts disagree.
    #[error("{path}: {field}: {problem}")]
    RunInvalid {
        /// The file.
        path: PathBuf,
        /// The field, e.g. `segments[3].theta`.
        field: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A line of `results.jsonl` is not a [`SweepRow`].
    #[error("{path} line {line}: {problem}")]
    SweepLine {
        /// The file.
        path: PathBuf,
        /// The line number, from 1.
        line: usize,
        /// What is wrong with it.
        problem: String,
    },
    /// `sweep/sweep.json` (what the sweep is: its grid) is not a sweep's.
    #[error("{path}: {problem}")]
    SweepSpec {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// A file or folder could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: io::Error,
    },
    /// The summary could not be encoded as JSON.
    #[error("cannot encode summary.json: {0}")]
    Summary(serde_json::Error),
    /// A scene's labelled point cloud could not be built or encoded.
    #[error("cannot write the point cloud of scene {scene}: {problem}")]
    Cloud {
        /// The scene's name.
        scene: String,
        /// What went wrong.
        problem: String,
    },
    /// A figure could not be rasterised (a bug in the figure, not in the input).
    #[error("cannot rasterise figure {name}: {problem}")]
    Raster {
        /// The figure's name.
        name: String,
        /// What went wrong.
        problem: String,
    },
}

/// A run and, when there is one, its sweep, read from a run folder; or of the folder of shard
/// 2..N of a sweep, which has no run, the sweep alone.
#[derive(Debug, Clone)]
pub struct Inputs {
    /// The run; `None` in the folder of shard 2..N of a sweep (only shard 1/N writes the
    /// default run), whose report is of the sweep alone.
    pub run: Option<RunData>,
    /// Where the run came from (or would have).
    pub run_path: PathBuf,
    /// The corpus's name: the run's ([`RunData::corpus`]), or without a run that of the corpus
    /// `sweep/sweep.json` names ([`crate::method::corpus_name`] of its path).
    pub corpus: String,
    /// The segments (documents): the run's, or without a run the sweep's (`sweep/sweep.json`).
    pub segments: usize,
    /// The classes asked for: the run's, or without a run the sweep's.
    pub classes: usize,
    /// The sweep's rows, in grid order ([`crate::sweep::sort_rows`]); `None` when the file is
    /// absent.
    pub sweep: Option<Vec<SweepRow>>,
    /// Where the sweep was (or would have been).
    pub sweep_path: PathBuf,
    /// The size of the sweep's grid, from `sweep/sweep.json`; `None` without a sweep or without
    /// that file.
    pub grid: Option<SweepGrid>,
    /// The 1-based line of a last line of `results.jsonl` cut off (a sweep stopped while
    /// writing it, by a kill or a full disk), left out as `sweep` leaves it out when resumed.
    pub dropped_line: Option<usize>,
}

/// How many runs a sweep has in all, so that a report of an unfinished one can say "N of M".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SweepGrid {
    /// The result rows of the whole grid, or of the shard the folder holds.
    pub runs: usize,
    /// That shard; `None` for a whole sweep.
    pub shard: Option<crate::sweep::Shard>,
}

/// Reads `dir/run.json` and, when it exists, `dir/sweep/results.jsonl` (with
/// `dir/sweep/sweep.json`, when there is one, for the size of its grid), and checks that the
/// run's parts agree (matrix size, distributions, point/topic lengths) and that every sweep row
/// is a run of the grid.
///
/// A folder of shard 2..N of a sweep has no `run.json` (only shard 1 writes the default run):
/// its inputs are the sweep alone (`run` is `None`), and without results either
/// [`ReportError::ShardWithoutRun`] says so, and where the run is.
pub fn load(dir: &Path) -> Result<Inputs, ReportError> {
    let run_path = dir.join("run.json");
    // The run, or of the folder of shard 2..N (no run.json) the shard and its sweep.json.
    enum Source {
        Run(Box<RunData>),
        Shard(crate::sweep::Shard, Box<crate::sweep::SweepSpec>),
    }
    let source = match std::fs::read_to_string(&run_path) {
        Ok(text) => {
            let run: RunData =
                serde_json::from_str(&text).map_err(|source| ReportError::RunJson {
                    path: run_path.clone(),
                    source,
                })?;
            check_run(&run, &run_path)?;
            Source::Run(Box::new(run))
        }
        Err(source) => match shard_without_run(dir) {
            Some((shard, spec)) if source.kind() == io::ErrorKind::NotFound => {
                Source::Shard(shard, Box::new(spec))
            }
            _ => {
                return Err(ReportError::Read {
                    path: run_path,
                    source,
                });
            }
        },
    };
    let sweep_dir = dir.join(crate::sweep::SWEEP_DIR);
    let sweep_path = sweep_dir.join(crate::sweep::RESULTS_FILE);
    let Some(text) = read_if_there(&sweep_path)? else {
        return match source {
            Source::Shard(shard, _) => Err(ReportError::ShardWithoutRun {
                dir: dir.to_path_buf(),
                shard,
            }),
            Source::Run(run) => Ok(Inputs {
                corpus: run.corpus.clone(),
                segments: run.segments.len(),
                classes: run.classes,
                run: Some(*run),
                run_path,
                sweep: None,
                sweep_path,
                grid: None,
                dropped_line: None,
            }),
        };
    };
    let spec_path = sweep_dir.join(crate::sweep::SPEC_FILE);
    let spec = match read_if_there(&spec_path)? {
        Some(spec) => Some(
            serde_json::from_str::<crate::sweep::SweepSpec>(&spec).map_err(|e| {
                ReportError::SweepSpec {
                    path: spec_path.clone(),
                    problem: format!("not the record of a sweep: {e}"),
                }
            })?,
        ),
        None => None,
    };
    let keys = spec.as_ref().map(crate::sweep::SweepSpec::run_keys);
    let (mut sweep, dropped_line) = parse_rows(&text, &sweep_path, keys.as_ref())?;
    // In grid order, as a merge writes them: a sweep appends its rows in the order its
    // parallel runs end, and the statistics (sums, ties between equally good settings) would
    // otherwise depend on that order, and a merged sweep's report differ from the unsharded
    // one's.
    crate::sweep::sort_rows(&mut sweep);
    let (run, corpus, segments, classes) = match source {
        Source::Run(run) => {
            let (corpus, segments, classes) = (run.corpus.clone(), run.segments.len(), run.classes);
            (Some(*run), corpus, segments, classes)
        }
        Source::Shard(_, spec) => (
            None,
            crate::method::corpus_name(Path::new(&spec.corpus)),
            spec.segments,
            spec.classes,
        ),
    };
    Ok(Inputs {
        run,
        run_path,
        corpus,
        segments,
        classes,
        sweep: Some(sweep),
        sweep_path,
        grid: spec.map(|s| SweepGrid {
            runs: s.runs(),
            shard: s.shard,
        }),
        dropped_line,
    })
}

/// The shard `dir` holds when it is one of 2..N of a sweep (by its `sweep/sweep.json`), which
/// writes no default run, and its `sweep.json`; `None` otherwise, or
/// when that file is missing or unreadable (the report then says that `run.json` is missing).
fn shard_without_run(dir: &Path) -> Option<(crate::sweep::Shard, crate::sweep::SweepSpec)> {
    let spec_path = dir
        .join(crate::sweep::SWEEP_DIR)
        .join(crate::sweep::SPEC_FILE);
    let text = std::fs::read_to_string(spec_path).ok()?;
    let spec: crate::sweep::SweepSpec = serde_json::from_str(&text).ok()?;
    spec.shard
        .filter(|s| !crate::sweep::writes_default_run(Some(*s)))
        .map(|s| (s, spec))
}

/// The text of `path`; `None` when there is no such file.
fn read_if_there(path: &Path) -> Result<Option<String>, ReportError> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(Some(text)),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
        Err(source) => Err(ReportError::Read {
            path: path.to_path_buf(),
            source,
        }),
    }
}

fn check_run(run: &RunData, path: &Path) -> Result<(), ReportError> {
    let bad = |field: String, problem: String| ReportError::RunInvalid {
        path: path.to_path_buf(),
        field,
        problem,
    };
    let n = run.segments.len();
    if run.similarity.len() != n {
        return Err(bad(
            "similarity".into(),
            format!("{} rows for {n} segments", run.similarity.len()),
        ));
    }
    for (i, row) in run.similarity.iter().enumerate() {
        if row.len() != n {
            return Err(bad(
                format!("similarity[{i}]"),
                format!("{} values for {n} segments", row.len()),
            ));
        }
        if let Some(v) = row.iter().find(|v| !(0.0..=1.0 + 1e-9).contains(*v)) {
            return Err(bad(
                format!("similarity[{i}]"),
                format!("{v} is not an intersection in 0..1"),
            ));
        }
    }
    if let Some(c) = &run.class_pairs {
        let k = c.classes.len();
        if c.pairs.len() != k {
            return Err(bad(
                "class_pairs.pairs".into(),
                format!("{} rows for {k} classes", c.pairs.len()),
            ));
        }
        for (i, row) in c.pairs.iter().enumerate() {
            if row.len() != k {
                return Err(bad(
                    format!("class_pairs.pairs[{i}]"),
                    format!("{} values for {k} classes", row.len()),
                ));
            }
            if let Some(v) = row
                .iter()
                .flatten()
                .find(|v| !(0.0..=1.0 + 1e-9).contains(*v))
            {
                return Err(bad(
                    format!("class_pairs.pairs[{i}]"),
                    format!("{v} is not an intersection in 0..1"),
                ));
            }
        }
    }
    for (i, s) in run.segments.iter().enumerate() {
        if s.theta.len() != run.settings.topics {
            return Err(bad(
                format!("segments[{i}].theta"),
                format!(
                    "{} shares for {} topics",
                    s.theta.len(),
                    run.settings.topics
                ),
            ));
        }
        if s.lda >= run.settings.topics {
            return Err(bad(
                format!("segments[{i}].lda"),
                format!("topic {} of {} topics", s.lda, run.settings.topics),
            ));
        }
        if let Some(v) = s.theta.iter().find(|v| !(**v >= 0.0 && v.is_finite())) {
            return Err(bad(
                format!("segments[{i}].theta"),
                format!("{v} is not a probability"),
            ));
        }
    }
    for (i, sc) in run.scenes.iter().enumerate() {
        if sc.points.len() != sc.topic.len() {
            return Err(bad(
                format!("scenes[{i}].topic"),
                format!("{} topics for {} points", sc.topic.len(), sc.points.len()),
            ));
        }
        if let Some(t) = sc
            .topic
            .iter()
            .flatten()
            .find(|t| usize::from(**t) >= run.settings.topics)
        {
            return Err(bad(
                format!("scenes[{i}].topic"),
                format!("topic {t} of {} topics", run.settings.topics),
            ));
        }
        if let Some(k) = sc
            .points
            .iter()
            .position(|p| p.iter().any(|c| !c.is_finite()))
        {
            return Err(bad(
                format!("scenes[{i}].points[{k}]"),
                "a coordinate is not finite".into(),
            ));
        }
    }
    Ok(())
}

/// The run a sweep row is of, for messages: its feature setting and method.
pub(crate) fn describe_run(row: &SweepRow) -> String {
    let mut s = format!(
        "type {}, support {}, raster {}, levels {}",
        row.kind, row.support, row.raster, row.levels
    );
    if let Some(m) = row.max_document_frequency {
        s.push_str(&format!(", max df {m}"));
    }
    s.push_str(&format!(", {}", row.method));
    if let Some(a) = row.alpha {
        s.push_str(&format!(" alpha {a}"));
    }
    if let Some(b) = row.beta {
        s.push_str(&format!(" beta {b}"));
    }
    if let Some(seed) = row.seed {
        s.push_str(&format!(" seed {seed}"));
    }
    s
}

/// The message on `row`, a second row of a results file for the run of the row on line
/// `first` (1-based), up to what is to be done about it; shared by `report` and `sweep merge`.
pub(crate) fn second_row(first: usize, row: &SweepRow) -> String {
    format!(
        "a second row for the run of line {first} ({})",
        describe_run(row)
    )
}

/// Parses the sweep's JSON lines. Lines of only whitespace carry nothing and are passed over;
/// every other line must be a [`SweepRow`] with an accuracy in 0..1 and a method `tiltscan-learn
/// sweep` runs: "lda" with alpha and beta, or a linkage ("single", "average", "complete")
/// without them. Two rows of one run (the same feature setting, method, priors and seed) are
/// refused rather than both counted. A last line cut off (no line break, not a row: a sweep
/// stopped while writing it) is left out.
pub fn parse_sweep(text: &str, path: &Path) -> Result<Vec<SweepRow>, ReportError> {
    parse_rows(text, path, None).map(|(rows, _)| rows)
}

/// [`parse_sweep`], and with the run identities of the sweep's grid, each row must be one of
/// them.
/// The rows of a results file's `text`, checked, and the line of a last line cut off
/// (without its line break, and not a row), which is left out: read as a resumed sweep reads
/// it ([`crate::sweep::numbered_rows`]).
fn parse_rows(
    text: &str,
    path: &Path,
    grid: Option<&std::collections::HashSet<crate::sweep::RowKey>>,
) -> Result<(Vec<SweepRow>, Option<usize>), ReportError> {
    let bad = |line: usize, problem: String| ReportError::SweepLine {
        path: path.to_path_buf(),
        line,
        problem,
    };
    let numbered = crate::sweep::numbered_rows(text).map_err(|(line, e)| bad(line, e))?;
    let mut check = RowCheck::new(grid);
    let mut rows = Vec::with_capacity(numbered.rows.len());
    for (line, row) in numbered.rows {
        check
            .row(line, &row)
            .map_err(|problem| bad(line, problem))?;
        rows.push(row);
    }
    Ok((rows, numbered.torn))
}

/// The check of the rows of a results file, line by line, that `report` makes and a resumed
/// `sweep` makes before any work: each row is one `tiltscan-learn sweep` writes (an accuracy
/// in 0..1; "lda" with alpha and beta, or a linkage without them), a run of the sweep's grid
/// when that is known, and not a second row for a run of an earlier line.
pub(crate) struct RowCheck<'a> {
    grid: Option<&'a std::collections::HashSet<crate::sweep::RowKey>>,
    seen: std::collections::HashMap<crate::sweep::RowKey, usize>,
}

impl<'a> RowCheck<'a> {
    /// A check against the run identities of `grid` (any run without it).
    pub(crate) fn new(grid: Option<&'a std::collections::HashSet<crate::sweep::RowKey>>) -> Self {
        Self {
            grid,
            seen: std::collections::HashMap::new(),
        }
    }

    /// Checks `row`, on 1-based line `line`; what is wrong with it.
    pub(crate) fn row(&mut self, line: usize, row: &SweepRow) -> Result<(), String> {
        if !(0.0..=1.0).contains(&row.accuracy) {
            return Err(format!(
                "accuracy {} is not a fraction in 0..1",
                row.accuracy
            ));
        }
        let linkage = crate::method::LINKAGES
            .iter()
            .any(|(name, _)| *name == row.method);
        if row.method == "lda" {
            if row.alpha.is_none() || row.beta.is_none() {
                return Err("an lda row needs its alpha and beta".into());
            }
        } else if linkage {
            if row.alpha.is_some() || row.beta.is_some() || row.seed.is_some() {
                return Err(format!(
                    "a {} linkage row has no alpha, beta or seed",
                    row.method
                ));
            }
        } else {
            return Err(format!(
                "unknown method {:?} (a sweep writes lda, single, average or complete)",
                row.method
            ));
        }
        let key = crate::sweep::key(row);
        if self.grid.is_some_and(|g| !g.contains(&key)) {
            return Err(format!(
                "a run the sweep's grid (in {}) does not have: {}",
                crate::sweep::SPEC_FILE,
                describe_run(row)
            ));
        }
        if let Some(first) = self.seen.insert(key, line) {
            return Err(format!(
                "{}; a run is counted once, so remove one of them",
                second_row(first, row)
            ));
        }
        Ok(())
    }
}

/// The headline numbers of a run (and its sweep); of a sweep alone (no run), the run's are
/// `None` (and `hclust_accuracy` empty).
pub fn summary(inputs: &Inputs) -> Summary {
    let run = inputs.run.as_ref();
    let by_setting = inputs.sweep.as_deref().map(stats::lda_by_setting);
    let mut hclust: BTreeMap<String, Option<f64>> = BTreeMap::new();
    if let Some(run) = run {
        for l in ["single", "average", "complete"] {
            hclust.insert(l.to_string(), None);
        }
        for s in &run.segments {
            for l in s.hclust.keys() {
                hclust.entry(l.clone()).or_insert(None);
            }
        }
        if let Some(acc) = &run.accuracy {
            for (l, a) in &acc.hclust {
                hclust.insert(l.clone(), Some(*a));
            }
        }
    }
    let accuracy = run.and_then(|r| r.accuracy.as_ref());
    let class_similarity = run.and_then(|r| r.class_similarity);
    Summary {
        corpus: inputs.corpus.clone(),
        segments: inputs.segments,
        classes: inputs.classes,
        lda_accuracy: accuracy.map(|a| a.lda),
        hclust_accuracy: hclust,
        scores: accuracy.map(|a| a.scores.clone()).unwrap_or_default(),
        intra: class_similarity.map(|c| c.intra),
        inter: class_similarity.map(|c| c.inter),
        ratio: class_similarity.map(|c| c.ratio),
        class_ratios: run
            .and_then(|r| r.class_pairs.as_ref())
            .map(|c| {
                (0..c.classes.len())
                    .filter_map(|a| Some((c.classes[a].clone(), c.class_ratio(a)?.1)))
                    .collect()
            })
            .unwrap_or_default(),
        settings: run.map(|r| r.settings.clone()),
        sweep_runs: inputs.sweep.as_ref().map(Vec::len),
        sweep_grid_runs: inputs.sweep.as_ref().and(inputs.grid).map(|g| g.runs),
        sweep: inputs.sweep.as_deref().map(stats::sweep_stats),
        sweep_by_type: inputs.sweep.as_deref().map(stats::sweep_stats_by_type),
        sweep_lda_selected: inputs
            .sweep
            .as_deref()
            .zip(by_setting.as_deref())
            .and_then(|(rows, by)| stats::select_settings(rows, by, stats::THESIS_SETTING_CUT)),
        sweep_lda_settings: by_setting,
        files: Vec::new(),
    }
}

/// A figure drawn and rasterised.
#[derive(Debug, Clone)]
pub struct RenderedFigure {
    /// The file stem.
    pub name: String,
    /// The caption.
    pub caption: String,
    /// The SVG document.
    pub svg: String,
    /// The PNG copy.
    pub png: Vec<u8>,
    /// The PNG's size in pixels (width, height).
    pub png_size: (u32, u32),
}

/// A whole report in memory.
#[derive(Debug, Clone)]
pub struct Rendered {
    /// Whether it is of a run (and its sweep); `false` for the sweep alone of a shard 2..N.
    pub has_run: bool,
    /// `report.html`.
    pub html: String,
    /// `summary.json`.
    pub summary_json: String,
    /// Every figure, in the order the HTML shows them.
    pub figures: Vec<RenderedFigure>,
    /// Each scene's points as binary PLY (`NAME.ply`, named like its figure), with `label` the
    /// topic (-1 for background) and the figure's colours.
    pub clouds: Vec<(String, Vec<u8>)>,
    /// The number of sweep rows drawn; `None` when there was no sweep.
    pub sweep_rows: Option<usize>,
    /// The runs of the sweep's whole grid (or shard); `None` without a sweep or its
    /// `sweep.json`.
    pub sweep_grid_runs: Option<usize>,
    /// The results file and line of a cut-off last line left out ([`Inputs::dropped_line`]).
    pub dropped_line: Option<(PathBuf, usize)>,
    /// The shard the folder holds; `None` for a whole sweep, or without one.
    pub sweep_shard: Option<crate::sweep::Shard>,
}

/// A scene's points as a labelled, coloured binary PLY, each topic in its colour in the
/// figures ([`figures::topic_colour`]: `palette` is [`stats::TopicClasses::palette`]).
fn scene_ply(scene: &data::ScenePoints, palette: &[usize]) -> Result<Vec<u8>, ReportError> {
    let fail = |problem: String| ReportError::Cloud {
        scene: scene.scene.clone(),
        problem,
    };
    let positions = scene.points.iter().map(|p| p.map(f64::from)).collect();
    let mut cloud =
        crate::cloud::Cloud::new(positions, [0.0; 3]).map_err(|e| fail(e.to_string()))?;
    cloud
        .set_labels(scene.topic.iter().map(|t| t.map(u32::from)).collect())
        .map_err(|e| fail(e.to_string()))?;
    cloud
        .set_colours(
            scene
                .topic
                .iter()
                .map(|t| {
                    t.map_or(svg::BACKGROUND_RGB, |t| {
                        let t = usize::from(t);
                        svg::category_rgb(palette.get(t).copied().unwrap_or(t))
                    })
                })
                .collect(),
        )
        .map_err(|e| fail(e.to_string()))?;
    let mut bytes = Vec::new();
    crate::io::ply::write_to(
        &mut bytes,
        &cloud,
        crate::io::ply::PlyEncoding::BinaryLittleEndian,
    )
    .map_err(|e| fail(e.to_string()))?;
    Ok(bytes)
}

/// The sweep's figures (2, 3, 3b, 4, 4b), in order; each one only when the sweep has data for
/// it. Of an unfinished sweep (fewer rows than the grid's `grid_runs`), each caption says how
/// far it got.
fn sweep_figures(rows: &[SweepRow], grid_runs: Option<usize>) -> Vec<Figure> {
    let mut figures: Vec<Figure> = [
        figures::class_similarity(rows),
        figures::accuracy_histograms(rows, grid_runs),
        figures::accuracy_by_setting(rows),
        figures::alpha_beta(rows),
        figures::alpha_beta_selected(rows, stats::THESIS_SETTING_CUT),
    ]
    .into_iter()
    .flatten()
    .collect();
    if let Some(m) = grid_runs.filter(|m| rows.len() < *m) {
        for f in &mut figures {
            f.caption.push_str(&format!(
                " Unfinished sweep: {} of {m} runs, so this shows only those.",
                rows.len()
            ));
        }
    }
    figures
}

/// Draws every figure, rasterises it and builds the HTML page and the summary.
pub fn render(inputs: &Inputs) -> Result<Rendered, ReportError> {
    let run = inputs.run.as_ref();
    let main: Vec<Figure> = run
        .map(|run| {
            std::iter::once(figures::similarity(run))
                .chain(figures::class_pairs(run))
                .chain([figures::topics(run)])
                .collect()
        })
        .unwrap_or_default();
    let mut summary = summary(inputs);
    let sweep = inputs
        .sweep
        .as_deref()
        .map(|rows| sweep_figures(rows, summary.sweep_grid_runs));
    let mut taken = Vec::new();
    let no_scenes: &[data::ScenePoints] = &[];
    let run_scenes = run.map_or(no_scenes, |r| r.scenes.as_slice());
    let scenes: Vec<Figure> = run
        .map(|run| {
            run.scenes
                .iter()
                .map(|sc| figures::scene(run, sc, figures::scene_name(&sc.scene, &mut taken)))
                .collect()
        })
        .unwrap_or_default();
    let mut fontdb = usvg::fontdb::Database::new();
    fontdb.load_font_data(FONT.to_vec());
    let options = usvg::Options {
        font_family: svg::FONT_FAMILY.into(),
        fontdb: Arc::new(fontdb),
        ..usvg::Options::default()
    };
    let all: Vec<&Figure> = main
        .iter()
        .chain(sweep.iter().flatten())
        .chain(scenes.iter())
        .collect();
    // In the order `Rendered::save` writes them.
    summary.files = all
        .iter()
        .flat_map(|f| [format!("{}.svg", f.name), format!("{}.png", f.name)])
        .chain(scenes.iter().map(|f| format!("{}.ply", f.name)))
        .collect();
    let summary_json = serde_json::to_string_pretty(&summary).map_err(ReportError::Summary)? + "\n";
    let rendered: Vec<RenderedFigure> = all
        .par_iter()
        .map(|f| rasterise(f, &options))
        .collect::<Result<_, _>>()?;
    let palette = run
        .map(|r| stats::topic_classes(r).palette)
        .unwrap_or_default();
    let clouds = run_scenes
        .par_iter()
        .zip(scenes.par_iter())
        .map(|(sc, fig)| Ok((fig.name.clone(), scene_ply(sc, &palette)?)))
        .collect::<Result<_, ReportError>>()?;
    let html = html::page(inputs, &summary, &main, sweep.as_deref(), &scenes);
    Ok(Rendered {
        has_run: run.is_some(),
        html,
        summary_json,
        figures: rendered,
        clouds,
        sweep_rows: inputs.sweep.as_ref().map(Vec::len),
        sweep_grid_runs: summary.sweep_grid_runs,
        dropped_line: inputs.dropped_line.map(|l| (inputs.sweep_path.clone(), l)),
        sweep_shard: inputs.grid.and_then(|g| g.shard),
    })
}

fn rasterise(figure: &Figure, options: &usvg::Options<'_>) -> Result<RenderedFigure, ReportError> {
    let svg = figure.svg.finish();
    let fail = |problem: String| ReportError::Raster {
        name: figure.name.clone(),
        problem,
    };
    let tree = usvg::Tree::from_str(&svg, options).map_err(|e| fail(e.to_string()))?;
    let (w, h) = (
        figure.svg.width() * PNG_SCALE,
        figure.svg.height() * PNG_SCALE,
    );
    let mut pixmap =
        tiny_skia::Pixmap::new(w, h).ok_or_else(|| fail(format!("no {w}×{h} canvas")))?;
    let scale = PNG_SCALE as f32;
    resvg::render(
        &tree,
        tiny_skia::Transform::from_scale(scale, scale),
        &mut pixmap.as_mut(),
    );
    let png = pixmap.encode_png().map_err(|e| fail(e.to_string()))?;
    Ok(RenderedFigure {
        name: figure.name.clone(),
        caption: figure.caption.clone(),
        svg,
        png,
        png_size: (w, h),
    })
}

/// What a report wrote, and where.
#[derive(Debug, Clone)]
pub struct Written {
    /// Whether it is of a run (and its sweep); `false` for the sweep alone of a shard 2..N,
    /// which has no `run.json`.
    pub has_run: bool,
    /// The report folder.
    pub dir: PathBuf,
    /// `report.html`.
    pub html: PathBuf,
    /// `summary.json`.
    pub summary: PathBuf,
    /// Every figure's `NAME.svg` and `NAME.png`.
    pub figures: Vec<(PathBuf, PathBuf)>,
    /// Each scene's labelled point cloud, `scene_NAME.ply`.
    pub clouds: Vec<PathBuf>,
    /// The number of sweep rows read; `None` when there was no sweep.
    pub sweep_rows: Option<usize>,
    /// The runs of the sweep's whole grid (or shard), from `sweep/sweep.json`; more than
    /// `sweep_rows` while the sweep is unfinished. `None` without a sweep or that file.
    pub sweep_grid_runs: Option<usize>,
    /// The files of an earlier report in the folder that this one does not write again
    /// (figures of scenes no longer in the run, of a sweep no longer there), removed.
    pub removed: Vec<PathBuf>,
    /// The results file and 1-based line of a cut-off last line left out
    /// ([`Inputs::dropped_line`]).
    pub dropped_line: Option<(PathBuf, usize)>,
    /// The shard the folder holds; `None` for a whole sweep, or without one.
    pub sweep_shard: Option<crate::sweep::Shard>,
}

/// The files an earlier report recorded in `out/summary.json` ([`Summary::files`]); none when
/// there is no such file or it is not a summary.
fn recorded_files(out: &Path) -> Result<Vec<String>, ReportError> {
    #[derive(serde::Deserialize)]
    struct Recorded {
        #[serde(default)]
        files: Vec<String>,
    }
    let path = out.join("summary.json");
    Ok(read_if_there(&path)?
        .and_then(|text| serde_json::from_str::<Recorded>(&text).ok())
        .map(|r| r.files)
        .unwrap_or_default())
}

/// Whether `name` is a name the report gives its figure and point-cloud files: a plain file
/// name, `STEM.svg`, `.png` or `.ply`, the stem of letters, digits, `_` and `-` only (what
/// [`figures::scene_name`] and the fixed figure names use). Nothing else is ever removed, even
/// when an edited `summary.json` names it: not `report.html`, not a path out of the folder.
fn is_report_file(name: &str) -> bool {
    let Some((stem, ext)) = name.rsplit_once('.') else {
        return false;
    };
    !stem.is_empty()
        && stem
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        && matches!(ext, "svg" | "png" | "ply")
}

impl Rendered {
    /// Every file name this report writes beside `report.html` (as in [`Summary::files`]).
    fn file_names(&self) -> std::collections::HashSet<String> {
        self.figures
            .iter()
            .flat_map(|f| [format!("{}.svg", f.name), format!("{}.png", f.name)])
            .chain(self.clouds.iter().map(|(name, _)| format!("{name}.ply")))
            .collect()
    }

    /// Writes the report into `out` (created if needed). The figure and point-cloud files an
    /// earlier report there wrote (as its `summary.json` records them) and this one does not
    /// write again are removed first, so that no figure of a scene no longer in the run stays
    /// beside the new ones; nothing else is removed.
    pub fn save(&self, out: &Path) -> Result<Written, ReportError> {
        let ours = self.file_names();
        let mut removed = Vec::new();
        for name in recorded_files(out)? {
            if ours.contains(&name) || !is_report_file(&name) {
                continue;
            }
            let path = out.join(&name);
            match std::fs::symlink_metadata(&path) {
                Ok(meta) if !meta.is_dir() => {}
                Ok(_) => continue,
                Err(e) if e.kind() == io::ErrorKind::NotFound => continue,
                Err(source) => return Err(ReportError::Write { path, source }),
            }
            match std::fs::remove_file(&path) {
                Ok(()) => removed.push(path),
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                Err(source) => return Err(ReportError::Write { path, source }),
            }
        }
        let write = |path: PathBuf, bytes: &[u8]| -> Result<PathBuf, ReportError> {
            std::fs::write(&path, bytes).map_err(|source| ReportError::Write {
                path: path.clone(),
                source,
            })?;
            Ok(path)
        };
        std::fs::create_dir_all(out).map_err(|source| ReportError::Write {
            path: out.to_path_buf(),
            source,
        })?;
        let mut figures = Vec::with_capacity(self.figures.len());
        for f in &self.figures {
            let svg = write(out.join(format!("{}.svg", f.name)), f.svg.as_bytes())?;
            let png = write(out.join(format!("{}.png", f.name)), &f.png)?;
            figures.push((svg, png));
        }
        let mut clouds = Vec::with_capacity(self.clouds.len());
        for (name, bytes) in &self.clouds {
            clouds.push(write(out.join(format!("{name}.ply")), bytes)?);
        }
        let summary = write(out.join("summary.json"), self.summary_json.as_bytes())?;
        let html = write(out.join("report.html"), self.html.as_bytes())?;
        Ok(Written {
            has_run: self.has_run,
            dir: out.to_path_buf(),
            html,
            summary,
            figures,
            clouds,
            sweep_rows: self.sweep_rows,
            sweep_grid_runs: self.sweep_grid_runs,
            dropped_line: self.dropped_line.clone(),
            sweep_shard: self.sweep_shard,
            removed,
        })
    }
}

/// Reads the run in `dir_in` (and its sweep), renders the report and writes it into `out`.
pub fn write(dir_in: &Path, out: &Path) -> Result<Written, ReportError> {
    render(&load(dir_in)?)?.save(out)
}
