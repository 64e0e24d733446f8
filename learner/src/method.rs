//! The whole method over a corpus, in the two halves a parameter sweep needs.
//!
//! [`prepare`] does everything that does not depend on the spin-image parameters, once: read
//! every scene (and its truth, when the simulator wrote one), remove the background planes
//! scene by scene, segment, and estimate the normals of every segment's points from that
//! segment alone. [`bags`] then turns the prepared segments into bags of words for one
//! spin-image setting (one document per segment, segments in scene order), and [`evaluate()`]
//! trains LDA and the hierarchical baseline on them and scores both against the truth.
//!
//! A segment's true class is the class of the object most of its points hit; segments whose
//! majority is the room (floor, walls: what background removal should have taken) are kept as
//! documents — an unsupervised learner cannot tell them apart — but left out of the scores and
//! counted in [`Prepared::background_segments`].

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;
use tiltscan_protocol::corpus::TRUTH_DIR;
use tiltscan_protocol::truth::{SceneTruth, TruthError};

use crate::background::{BackgroundError, Crop, Plane, PlaneParams, remove_planes};
use crate::cloud::{Cloud, centroid};
use crate::evaluate::{self, Score, ScoreError};
use crate::hclust::{self, HclustError, Linkage};
use crate::io::ReadError;
use crate::io::scene::{Damage, Headerless, corpus_scenes, read_file as read_scene_file};
use crate::lda::{self, LdaError, LdaFit, LdaParams};
use crate::ldac::Document;
use crate::normals::{self, NormalError, NormalParams};
use crate::report::data::DamagedScene;
use crate::segment::{SegmentError, SegmentParams, euclidean};
use crate::similarity::{self, ClassSimilarity, SimilarityError};
use crate::spin::{self, SpinError, SpinParams};
use crate::vocab::{self, VocabError, Vocabulary};

/// Everything the method can fail on, naming the file where there is one.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MethodError {
    /// A scene file could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// A truth file could not be read.
    #[error(transparent)]
    Truth(#[from] TruthError),
    /// The corpus has no scene files.
    #[error("{}: no scene files in scenes/", .0.display())]
    Empty(PathBuf),
    /// The corpus folder is not there.
    #[error("{}: no such file or folder", .0.display())]
    NoCorpus(PathBuf),
    /// The path is not a corpus folder (a folder with `scenes/` in it).
    #[error("{}", crate::io::scene::not_a_corpus(.0))]
    NotCorpus(PathBuf),
    /// A scene's truth does not fit its scene file.
    #[error("{}: {reason}", path.display())]
    TruthMismatch {
        /// The truth file.
        path: PathBuf,
        /// What does not fit.
        reason: String,
    },
    /// Background removal failed.
    #[error("{}: background: {source}", path.display())]
    Background {
        /// The scene file.
        path: PathBuf,
        /// Why.
        source: BackgroundError,
    },
    /// Segmentation failed.
    #[error("{}: segmentation: {source}", path.display())]
    Segment {
        /// The scene file.
        path: PathBuf,
        /// Why.
        source: SegmentError,
    },
    /// Normal estimation failed.
    #[error("{}: normals: {source}", path.display())]
    Normals {
        /// The scene file.
        path: PathBuf,
        /// Why.
        source: NormalError,
    },
    /// No segment survived segmentation.
    #[error("no segments in the corpus: check the background and segmentation settings")]
    NoSegments,
    /// More classes were asked for than there are segments to put in them.
    #[error(
        "--classes {classes}: the corpus has only {segments} segments, and every class needs at \
         least one; give --classes {segments} or fewer"
    )]
    TooManyClasses {
        /// The classes asked for (K).
        classes: usize,
        /// The segments of the corpus.
        segments: usize,
    },
    /// Fewer than two classes: every segment would get the one class, with nothing learned.
    #[error(
        "--classes {0}: give at least 2 (with one class every segment gets it, and there is \
         nothing to tell apart)"
    )]
    TooFewClasses(usize),
    /// Spin images failed.
    #[error("spin images: {0}")]
    Spin(#[from] SpinError),
    /// The vocabulary failed.
    #[error("vocabulary: {0}")]
    Vocab(#[from] VocabError),
    /// LDA failed.
    #[error("LDA: {0}")]
    Lda(#[from] LdaError),
    /// Hierarchical clustering failed.
    #[error("hierarchical clustering: {0}")]
    Hclust(#[from] HclustError),
    /// Scoring failed.
    #[error("scoring: {0}")]
    Score(#[from] ScoreError),
    /// The similarity summary failed.
    #[error("similarity: {0}")]
    Similarity(#[from] SimilarityError),
}

/// The vertical segmentation gap of [`PrepareParams::for_rooms`], metres.
pub const DEFAULT_VERTICAL_GAP: f64 = 0.3;

/// What [`prepare`] needs: background, segmentation and normals.
#[derive(Debug, Clone, PartialEq)]
pub struct PrepareParams {
    /// Planes removed per scene (floor and walls).
    pub planes: PlaneParams,
    /// Points kept before plane removal.
    pub crop: Crop,
    /// Euclidean segmentation; its gap is the horizontal one.
    pub segment: SegmentParams,
    /// The gap that separates segments vertically (metres, at least the horizontal gap).
    /// Points join when they are within an ellipsoid of the horizontal gap across and this
    /// tall: from a sensor above seat height, a chair's seat hides the top of its own column or
    /// legs, which leaves a vertical hole between the seat and the base that a round
    /// neighbourhood small enough to keep neighbouring objects apart cannot bridge.
    pub vertical_gap: f64,
    /// Normal estimation within each segment.
    pub normals: NormalParams,
    /// Seeds RANSAC; scene `i` uses `seed + i`, so scenes do not depend on each other.
    pub seed: u64,
}

impl PrepareParams {
    /// Settings for rooms like the thesis's (and the simulated corpora): up to four planes
    /// (floor, back wall, side walls) at 3 cm with 1000 RANSAC samples and at least 2000
    /// inliers (a far box's face has fewer), only horizontal planes and walls on the room's
    /// axes within 10° ([`PlaneParams::with_room_axes`]: a box face near the sensor can hold
    /// more points than a far wall, and would otherwise be removed instead of the wall), points 0.3–8 m from the sensor, segments separated by
    /// 8 cm (the scan spacing at 5 m is about 3 cm) of 150 to 60,000 points, normals over
    /// 0.15 m.
    pub fn for_rooms() -> Result<Self, MethodError> {
        let bg = |source| MethodError::Background {
            path: PathBuf::new(),
            source,
        };
        Ok(Self {
            planes: PlaneParams::new(4, 0.03, 1000)
                .map_err(bg)?
                .with_min_inliers(2000)
                .with_room_axes(10.0)
                .map_err(bg)?,
            crop: Crop::none().with_range(0.3, 8.0).map_err(bg)?,
            segment: SegmentParams::new(0.08, 150, 60_000).map_err(|source| {
                MethodError::Segment {
                    path: PathBuf::new(),
                    source,
                }
            })?,
            vertical_gap: DEFAULT_VERTICAL_GAP,
            normals: NormalParams::default(),
            seed: 0,
        })
    }
}

/// One scene after background removal and segmentation.
#[derive(Debug, Clone)]
pub struct PreparedScene {
    /// The scene file.
    pub path: PathBuf,
    /// Its file name (`000012.scan`).
    pub name: String,
    /// Every point of the scene.
    pub cloud: Cloud,
    /// Whether the scene file was whole.
    pub complete: bool,
    /// The intact scans read from it.
    pub scans: usize,
    /// Where the file is damaged or cut off (its intact scans before that are used); `None`
    /// for a whole file, also one closed as interrupted.
    pub damage: Option<Damage>,
    /// CRC-32 of the scene file's bytes.
    pub checksum: u32,
    /// The planes removed.
    pub planes: Vec<Plane>,
    /// Segments larger than the maximum, reported rather than used (their sizes).
    pub oversized: Vec<usize>,
    /// Per point, the index of the truth object it hit (with truth).
    pub point_objects: Option<Vec<Option<u32>>>,
    /// The scene's truth, if the corpus has one.
    pub truth: Option<SceneTruth>,
}

impl PreparedScene {
    /// Its damage as the outputs record it, named by its file name; `None` for a whole file.
    pub fn damaged_scene(&self) -> Option<DamagedScene> {
        self.damage.as_ref().map(|d| DamagedScene {
            scene: self.name.clone(),
            offset: d.offset,
            scans: self.scans,
            reason: d.reason.clone(),
        })
    }
}

/// One segment: a document.
#[derive(Debug, Clone)]
pub struct PreparedSegment {
    /// Index into [`Prepared::scenes`].
    pub scene: usize,
    /// Its index among its scene's segments (largest first).
    pub index: usize,
    /// Its points, as indices into the scene's cloud.
    pub members: Vec<usize>,
    /// Their positions.
    pub positions: Vec<[f64; 3]>,
    /// Their normals, estimated within the segment.
    pub normals: Vec<Option<[f64; 3]>>,
    /// Mean position.
    pub centroid: [f64; 3],
    /// The class of the object most of its points hit (with truth).
    pub truth: Option<String>,
    /// Whether that object is background (floor, wall).
    pub background: bool,
    /// The fraction of its points that hit that object.
    pub purity: Option<f64>,
}

/// A corpus prepared for features.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The corpus directory.
    pub corpus: PathBuf,
    /// The scenes, in file order.
    pub scenes: Vec<PreparedScene>,
    /// The segments, scene by scene.
    pub segments: Vec<PreparedSegment>,
    /// Segments whose majority truth is background.
    pub background_segments: usize,
    /// Segment points without a normal (fewer than 3 neighbours or degenerate).
    pub without_normal: usize,
    /// Partial scene files passed over because the closed file of their scene is there, as
    /// `(partial, closed)` ([`crate::io::scene::CorpusScenes::superseded`]).
    pub superseded: Vec<(PathBuf, PathBuf)>,
    /// Scene files passed over because they have no intact header, so no scans to use (an
    /// empty `.partial` a crash left as its scene started;
    /// [`crate::io::scene::CorpusScenes::headerless`]). They are damaged scenes too:
    /// [`Prepared::damaged_scenes`] records them, with no scans used.
    pub headerless: Vec<Headerless>,
}

impl Prepared {
    /// Whether every segment has a true class.
    pub fn has_truth(&self) -> bool {
        !self.segments.is_empty() && self.segments.iter().all(|s| s.truth.is_some())
    }

    /// The indices of the segments that are scored: with an object class as truth.
    pub fn scored(&self) -> Vec<usize> {
        self.segments
            .iter()
            .enumerate()
            .filter(|(_, s)| s.truth.is_some() && !s.background)
            .map(|(i, _)| i)
            .collect()
    }

    /// What tells this corpus from another: the number of scenes and a CRC-32 over every
    /// scene's file name and the CRC-32 of its bytes, in order (`12 scenes, crc 0123abcd`). Not
    /// the folder's path, so a corpus copied or mounted elsewhere is the same corpus.
    pub fn fingerprint(&self) -> String {
        let mut hasher = crc32fast::Hasher::new();
        for s in &self.scenes {
            hasher.update(s.name.as_bytes());
            hasher.update(&[0]);
            hasher.update(&s.checksum.to_le_bytes());
        }
        format!(
            "{} scenes, crc {:08x}",
            self.scenes.len(),
            hasher.finalize()
        )
    }

    /// The damaged or cut-off scene files, named by their file names ([`PreparedScene::name`]),
    /// in scene order: those read up to the damage and those passed over without an intact
    /// header ([`Prepared::headerless`], with 0 scans used).
    pub fn damaged_scenes(&self) -> Vec<DamagedScene> {
        let mut damaged: Vec<DamagedScene> = self
            .scenes
            .iter()
            .filter_map(PreparedScene::damaged_scene)
            .chain(self.headerless.iter().map(|h| {
                DamagedScene {
                    scene: h
                        .path
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_else(|| h.path.display().to_string()),
                    offset: h.damage.offset,
                    scans: 0,
                    reason: h.damage.reason.clone(),
                }
            }))
            .collect();
        // Scene file names have the same number of digits (six, until a millionth scene), so
        // they sort in scene order; a stable sort keeps the read order otherwise.
        damaged.sort_by(|a, b| {
            let number = |name: &str| {
                name.split('.')
                    .next()
                    .and_then(|n| n.parse::<u64>().ok())
                    .unwrap_or(u64::MAX)
            };
            number(&a.scene).cmp(&number(&b.scene))
        });
        damaged
    }

    /// One warning per damaged or cut-off scene file: the file, the byte offset of the damage,
    /// why, and the scans before it, which are used.
    pub fn damage_warnings(&self) -> Vec<String> {
        self.scenes
            .iter()
            .filter_map(|s| {
                s.damage.as_ref().map(|d| {
                    format!(
                        "{}: damaged at byte {}: {}; its {} intact scans before it are used",
                        s.path.display(),
                        d.offset,
                        d.reason,
                        s.scans
                    )
                })
            })
            .collect()
    }

    /// Every warning about the corpus, one line each: the damaged or cut-off scene files
    /// ([`Prepared::damage_warnings`]), the partial files passed over for the closed file of
    /// their scene, the scene files passed over without an intact header
    /// ([`Headerless::warning`]), and, where some scenes have truth, the scenes without a truth
    /// file, whose segments are not scored.
    pub fn warnings(&self) -> Vec<String> {
        let mut lines = self.damage_warnings();
        for (partial, closed) in &self.superseded {
            lines.push(crate::io::scene::passed_over_warning(partial, closed));
        }
        lines.extend(self.headerless.iter().map(Headerless::warning));
        if let Some(line) = self.truth_warning() {
            lines.push(line);
        }
        lines
    }

    /// When some scenes have truth and others do not: the scenes without, and how many
    /// segments that leaves unscored.
    fn truth_warning(&self) -> Option<String> {
        if self.scenes.iter().all(|s| s.truth.is_none()) {
            return None;
        }
        let without: Vec<usize> = (0..self.scenes.len())
            .filter(|&i| self.scenes[i].truth.is_none())
            .collect();
        if without.is_empty() {
            return None;
        }
        let segments = self
            .segments
            .iter()
            .filter(|s| without.contains(&s.scene))
            .count();
        const NAMED: usize = 10;
        let mut names: Vec<String> = without
            .iter()
            .take(NAMED)
            .map(|&i| self.scenes[i].path.display().to_string())
            .collect();
        if without.len() > NAMED {
            names.push(format!("and {} more", without.len() - NAMED));
        }
        let scenes = if without.len() == 1 {
            "scene"
        } else {
            "scenes"
        };
        let these = if segments == 1 { "segment" } else { "segments" };
        Some(format!(
            "{} {scenes} without a truth file ({TRUTH_DIR}/NNNNNN.json), while the others have \
             one: {segments} {these} not scored: {}",
            without.len(),
            names.join(", ")
        ))
    }

    /// Why nothing is scored, when [`Prepared::scored`] is empty: no truth at all, or every
    /// segment with truth mostly background (floor, walls).
    pub fn unscored_reason(&self) -> String {
        let with_truth = self.segments.iter().filter(|s| s.truth.is_some()).count();
        if with_truth == 0 {
            "no ground truth in the corpus (truth/)".to_owned()
        } else {
            format!(
                "all {with_truth} segments with ground truth are mostly background (floor, \
                 walls): no segment of an object to score; check the [background] settings"
            )
        }
    }

    /// The distinct true classes of the scored segments, sorted.
    pub fn classes(&self) -> Vec<&str> {
        let mut names: Vec<&str> = self
            .scored()
            .iter()
            .filter_map(|&i| self.segments[i].truth.as_deref())
            .collect();
        names.sort_unstable();
        names.dedup();
        names
    }
}

/// Per point of a scene cloud, the truth object it hit.
fn point_objects(
    cloud: &Cloud,
    truth: &SceneTruth,
    path: &Path,
) -> Result<Vec<Option<u32>>, MethodError> {
    let index = cloud
        .scan_beam()
        .ok_or_else(|| MethodError::TruthMismatch {
            path: path.to_path_buf(),
            reason: "the scene cloud has no scan/beam indices".into(),
        })?;
    index
        .iter()
        .map(|&[sequence, beam]| {
            let scan = truth
                .scan(sequence)
                .ok_or_else(|| MethodError::TruthMismatch {
                    path: path.to_path_buf(),
                    reason: format!("no labels for scan {sequence}"),
                })?;
            scan.objects
                .get(beam as usize)
                .copied()
                .ok_or_else(|| MethodError::TruthMismatch {
                    path: path.to_path_buf(),
                    reason: format!(
                        "scan {sequence} has {} labels, the scene file has value {beam}",
                        scan.objects.len()
                    ),
                })
        })
        .collect()
}

/// The truth file of a scene file `CORPUS/scenes/NNNNNN.scan`: `CORPUS/truth/NNNNNN.json`.
pub fn truth_path(scene: &Path) -> Option<PathBuf> {
    let name = scene.file_name()?.to_str()?;
    let stem = name.split('.').next()?;
    Some(
        scene
            .parent()?
            .parent()?
            .join(TRUTH_DIR)
            .join(format!("{stem}.json")),
    )
}

/// A scene and its segments (each its points, as indices into the scene's cloud).
type SceneSegments = (PreparedScene, Vec<Vec<usize>>);

/// Reads one scene and its truth, removes the background and segments it.
fn prepare_scene(
    path: &Path,
    params: &PrepareParams,
    seed: u64,
) -> Result<SceneSegments, MethodError> {
    let (path, file) = read_listed_scene(path)?;
    let path = path.as_path();
    let scene = file.scene;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let (truth, point_objects) = match truth_path(path).filter(|p| p.is_file()) {
        Some(tp) => {
            let t = SceneTruth::read(&tp)?;
            let objects = point_objects(&scene.cloud, &t, &tp)?;
            (Some(t), Some(objects))
        }
        None => (None, None),
    };

    let kept = params.crop.apply(&scene.cloud);
    let kept_positions: Vec<[f64; 3]> = kept.iter().map(|&i| scene.cloud.positions()[i]).collect();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let removal = remove_planes(&kept_positions, &params.planes, &mut rng);
    let remaining: Vec<usize> = removal.remaining.iter().map(|&i| kept[i]).collect();
    // Squeezing z by gap / vertical_gap turns the round neighbourhood into the ellipsoid.
    let squeeze = params.segment.gap() / params.vertical_gap.max(params.segment.gap());
    let remaining_positions: Vec<[f64; 3]> = remaining
        .iter()
        .map(|&i| {
            let p = scene.cloud.positions()[i];
            [p[0], p[1], p[2] * squeeze]
        })
        .collect();
    let segmentation = euclidean(&remaining_positions, &params.segment).map_err(|source| {
        MethodError::Segment {
            path: path.to_path_buf(),
            source,
        }
    })?;
    let to_scene = |seg: &Vec<usize>| seg.iter().map(|&i| remaining[i]).collect::<Vec<_>>();
    let segments: Vec<Vec<usize>> = segmentation.segments.iter().map(to_scene).collect();
    Ok((
        PreparedScene {
            path: path.to_path_buf(),
            name,
            cloud: scene.cloud,
            complete: scene.complete,
            scans: scene.scans,
            damage: file.damage,
            checksum: file.checksum,
            planes: removal.planes,
            oversized: segmentation.oversized.iter().map(Vec::len).collect(),
            point_objects,
            truth,
        },
        segments,
    ))
}

/// Reads a scene file a corpus listing found. A `.partial` the daemon closed since (renamed to
/// its `.scan`, between the listing and this read) is read under its new name: a corpus can be
/// read while a capture writes into it. Returns the path read.
fn read_listed_scene(path: &Path) -> Result<(PathBuf, crate::io::scene::SceneFile), ReadError> {
    let read = read_scene_file(path);
    if let Err(ReadError::Io { source, .. }) = &read
        && source.kind() == std::io::ErrorKind::NotFound
        && let Some(closed) = path
            .to_str()
            .and_then(|p| p.strip_suffix(".partial"))
            .map(PathBuf::from)
            .filter(|c| c.is_file())
    {
        let file = read_scene_file(&closed)?;
        return Ok((closed, file));
    }
    read.map(|f| (path.to_path_buf(), f))
}

/// The majority truth object of a segment: `(class, background, purity)`.
fn segment_truth(scene: &PreparedScene, members: &[usize]) -> Option<(String, bool, f64)> {
    let (objects, truth) = (scene.point_objects.as_ref()?, scene.truth.as_ref()?);
    let mut counts: BTreeMap<u32, usize> = BTreeMap::new();
    for &i in members {
        if let Some(Some(o)) = objects.get(i) {
            *counts.entry(*o).or_default() += 1;
        }
    }
    // Ties go to the lower object id, so the label is deterministic.
    let (&object, &count) = counts
        .iter()
        .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))?;
    let o = truth.objects.get(object as usize)?;
    Some((
        o.class.clone(),
        o.background,
        count as f64 / members.len() as f64,
    ))
}

/// Reads every scene of `corpus`, removes its background, segments it and estimates the
/// normals of every segment. Scenes are processed in parallel; the result does not depend on
/// the number of threads.
///
/// The scene files are [`corpus_scenes`]'s (a partial file beside the closed one of its scene
/// is passed over, in [`Prepared::superseded`]; so is one without an intact header, in
/// [`Prepared::headerless`]). A scene file or truth file that cannot be used is an error naming
/// the first such file in scene order, and so is a corpus whose every scene file is passed
/// over ([`ReadError::NoSceneLeft`]).
pub fn prepare(corpus: &Path, params: &PrepareParams) -> Result<Prepared, MethodError> {
    match std::fs::metadata(corpus) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(MethodError::NoCorpus(corpus.to_path_buf()));
        }
        Ok(m) if !m.is_dir() || !corpus.join(tiltscan_protocol::corpus::SCENES_DIR).is_dir() => {
            return Err(MethodError::NotCorpus(corpus.to_path_buf()));
        }
        _ => {}
    }
    let found = corpus_scenes(corpus)?;
    if found.files.is_empty() {
        return Err(MethodError::Empty(corpus.to_path_buf()));
    }
    let mut prepared = prepare_files(corpus, &found.files, params)?;
    prepared.superseded = found.superseded;
    prepared.headerless = found.headerless;
    Ok(prepared)
}

/// The name of the corpus in `dir`, for the titles of its reports: the `name` its
/// `corpus.toml` records (`tiltscan-demo` records what it captured, as its folder is always
/// `corpus`), else the folder's own name. A `corpus.toml` that cannot be read or has no name
/// gives the folder's name: a corpus is learned from without that file, and the name is only
/// a title.
pub fn corpus_name(dir: &Path) -> String {
    #[derive(serde::Deserialize)]
    struct Named {
        #[serde(default)]
        name: String,
    }
    let recorded = std::fs::read_to_string(dir.join(tiltscan_protocol::corpus::CORPUS_FILE))
        .ok()
        .and_then(|text| toml::from_str::<Named>(&text).ok())
        .map(|n| n.name.trim().to_owned())
        .filter(|n| !n.is_empty());
    recorded.unwrap_or_else(|| {
        dir.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| dir.display().to_string())
    })
}

/// [`prepare`] for a list of scene files (each file's truth is looked up beside it, in
/// `../truth/`); `corpus` only names the set.
pub fn prepare_files(
    corpus: &Path,
    files: &[PathBuf],
    params: &PrepareParams,
) -> Result<Prepared, MethodError> {
    // Every result is kept, then the first error in scene order taken: collecting into a
    // `Result` would give whichever error a worker thread met first.
    let per_scene: Vec<Result<SceneSegments, MethodError>> = files
        .par_iter()
        .enumerate()
        .map(|(i, path)| prepare_scene(path, params, params.seed.wrapping_add(i as u64)))
        .collect();
    let per_scene = per_scene.into_iter().collect::<Result<Vec<_>, _>>()?;

    let mut scenes = Vec::with_capacity(per_scene.len());
    let mut jobs = Vec::new();
    for (s, (scene, segments)) in per_scene.into_iter().enumerate() {
        for (index, members) in segments.into_iter().enumerate() {
            jobs.push((s, index, members));
        }
        scenes.push(scene);
    }
    let segments: Vec<(PreparedSegment, usize)> = jobs
        .into_par_iter()
        .map(|(s, index, members)| {
            let scene = &scenes[s];
            let sub = scene.cloud.select(&members);
            let n = normals::estimate(&sub, &params.normals).map_err(|source| {
                MethodError::Normals {
                    path: scene.path.clone(),
                    source,
                }
            })?;
            let positions = sub.positions().to_vec();
            let truth = segment_truth(scene, &members);
            Ok((
                PreparedSegment {
                    scene: s,
                    index,
                    centroid: centroid(&positions).unwrap_or_default(),
                    members,
                    positions,
                    normals: n.normals,
                    truth: truth.as_ref().map(|t| t.0.clone()),
                    background: truth.as_ref().is_some_and(|t| t.1),
                    purity: truth.map(|t| t.2),
                },
                n.too_few + n.degenerate,
            ))
        })
        .collect::<Vec<Result<_, MethodError>>>()
        .into_iter()
        .collect::<Result<_, MethodError>>()?;
    if segments.is_empty() {
        return Err(MethodError::NoSegments);
    }
    let without_normal = segments.iter().map(|s| s.1).sum();
    let segments: Vec<PreparedSegment> = segments.into_iter().map(|s| s.0).collect();
    let background_segments = segments.iter().filter(|s| s.background).count();
    Ok(Prepared {
        corpus: corpus.to_path_buf(),
        scenes,
        segments,
        background_segments,
        without_normal,
        superseded: Vec::new(),
        headerless: Vec::new(),
    })
}

/// Checks that `classes` (K: LDA topics by default, and the baseline's clusters) is at least 2
/// ([`check_class_count`]) and at most the number of segments, before any training.
pub fn check_classes(prepared: &Prepared, classes: usize) -> Result<(), MethodError> {
    check_class_count(classes)?;
    let segments = prepared.segments.len();
    if classes > segments {
        return Err(MethodError::TooManyClasses { classes, segments });
    }
    Ok(())
}

/// Refuses fewer than two classes ([`MethodError::TooFewClasses`]), before the corpus is read.
pub fn check_class_count(classes: usize) -> Result<(), MethodError> {
    if classes < 2 {
        return Err(MethodError::TooFewClasses(classes));
    }
    Ok(())
}

/// A warning when LDA is to fit more topics than there are segments (`[lda] topics` above
/// the segment count; allowed, since a topic is a distribution over words, but each segment
/// is labelled with one topic, so at least the surplus labels no segment).
#[must_use]
pub fn topics_warning(prepared: &Prepared, topics: usize) -> Option<String> {
    let segments = prepared.segments.len();
    (topics > segments).then(|| {
        format!(
            "[lda] topics = {topics} is more than the {segments} segments: at least {} \
             topics will label no segment",
            topics - segments
        )
    })
}

/// Bags of words for one spin-image setting.
#[derive(Debug, Clone)]
pub struct Bags {
    /// The words seen, in order of first appearance.
    pub vocabulary: Vocabulary,
    /// One document per prepared segment, in the same order.
    pub documents: Vec<Document>,
    /// Per segment, `(index into the segment's members, word id)` of every point with a word.
    pub point_words: Vec<Vec<(usize, u32)>>,
    /// The stop words dropped (found in more than `max_document_frequency` of the segments),
    /// sorted; none without a threshold. `run` writes them beside the model, so that
    /// `classify` tells them from words the training never saw.
    pub stop_words: Vec<spin::Word>,
}

/// The words of every prepared segment for `spin` (segments in parallel).
///
/// With `max_document_frequency` = `Some(f)`, words found in more than the fraction `f` of
/// the segments are dropped as stop words before the vocabulary is built: in scenes of
/// man-made objects the word of a flat patch (every bin at angle 0, or every bin equally full)
/// is in nearly every segment and tells them apart no more than "the" tells texts apart (thesis
/// §1.2 on stop words). A segment made only of stop words keeps them.
pub fn bags(
    prepared: &Prepared,
    spin: &SpinParams,
    max_document_frequency: Option<f64>,
) -> Result<Bags, MethodError> {
    let mut words = segment_words(prepared, spin)?;
    let stop_words = match max_document_frequency {
        Some(f) => drop_stop_words(&mut words, f),
        None => Vec::new(),
    };
    let corpus = vocab::build_corpus(spin.raster() * spin.raster(), &words)?;
    let mut point_words = vec![Vec::new(); prepared.segments.len()];
    for (segment, point, id) in corpus.point_words {
        if let Some(list) = point_words.get_mut(segment as usize) {
            list.push((point, id));
        }
    }
    Ok(Bags {
        vocabulary: corpus.vocabulary,
        documents: corpus.documents,
        point_words,
        stop_words,
    })
}

/// The spin-image words of every prepared segment (segments in parallel, in order): per
/// segment, `(index into its members, word)` of every point that has one.
pub fn segment_words(
    prepared: &Prepared,
    spin: &SpinParams,
) -> Result<Vec<Vec<(usize, spin::Word)>>, MethodError> {
    let words = prepared
        .segments
        .par_iter()
        .map(|s| {
            let w = spin::words(&s.positions, &s.normals, spin)?;
            Ok(w.into_iter()
                .enumerate()
                .filter_map(|(i, w)| w.map(|w| (i, w)))
                .collect())
        })
        .collect::<Result<_, SpinError>>()?;
    Ok(words)
}

/// Every point's topic per scene: its token's sampled topic (`assignments(d)` follows the
/// tokens of document `d`, which are its `point_words` in order), or its segment's topic
/// `doc_topic[d]` where the point has no word; `None` outside segments.
pub fn point_topics<'a>(
    prepared: &Prepared,
    point_words: &[Vec<(usize, u32)>],
    doc_topic: &[usize],
    assignments: impl Fn(usize) -> &'a [u16],
) -> Vec<Vec<Option<u16>>> {
    let mut topics: Vec<Vec<Option<u16>>> = prepared
        .scenes
        .iter()
        .map(|s| vec![None; s.cloud.len()])
        .collect();
    for (d, segment) in prepared.segments.iter().enumerate() {
        let labels = &mut topics[segment.scene];
        let fallback = u16::try_from(doc_topic[d]).ok();
        for &i in &segment.members {
            labels[i] = fallback;
        }
        for (&(member, _), &topic) in point_words[d].iter().zip(assignments(d)) {
            labels[segment.members[member]] = Some(topic);
        }
    }
    topics
}

/// Drops the words found in more than the fraction `f` of the segments; returns them, sorted.
fn drop_stop_words(words: &mut [Vec<(usize, spin::Word)>], f: f64) -> Vec<spin::Word> {
    let mut segments_with: HashMap<&spin::Word, usize> = HashMap::new();
    for segment in words.iter() {
        let mut seen: Vec<&spin::Word> = segment.iter().map(|(_, w)| w).collect();
        seen.sort_unstable();
        seen.dedup();
        for w in seen {
            *segments_with.entry(w).or_default() += 1;
        }
    }
    let limit = f * words.len() as f64;
    let stop: HashSet<spin::Word> = segments_with
        .into_iter()
        .filter(|&(_, n)| n as f64 > limit)
        .map(|(w, _)| w.clone())
        .collect();
    for segment in words.iter_mut() {
        // A segment of nothing but stop words (a box seen face-on) keeps them: without any
        // word it would have no histogram to compare and no topic.
        if segment.iter().any(|(_, w)| !stop.contains(w)) {
            segment.retain(|(_, w)| !stop.contains(w));
        }
    }
    let mut stop: Vec<spin::Word> = stop.into_iter().collect();
    stop.sort_unstable();
    stop
}

/// The three linkages of the baseline, by name.
pub const LINKAGES: [(&str, Linkage); 3] = [
    ("single", Linkage::Single),
    ("average", Linkage::Average),
    ("complete", Linkage::Complete),
];

/// LDA and the baseline on one set of bags, scored when there is truth.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// The LDA fit.
    pub lda: LdaFit,
    /// Per linkage name, each document's cluster.
    pub hclust: BTreeMap<String, Vec<usize>>,
    /// LDA's score over the scored segments.
    pub lda_score: Option<Score<String>>,
    /// Each linkage's score over the scored segments.
    pub hclust_scores: BTreeMap<String, Score<String>>,
}

/// Trains LDA (seeded) and, when `linkages` is true, clusters hierarchically into `clusters`,
/// then scores both against the prepared truth.
pub fn evaluate(
    prepared: &Prepared,
    bags: &Bags,
    lda_params: &LdaParams,
    clusters: usize,
    linkages: bool,
    seed: u64,
) -> Result<Evaluation, MethodError> {
    let fit = lda::train(&bags.documents, lda_params, seed)?;
    let mut hclust_labels = BTreeMap::new();
    if linkages {
        let k = clusters.min(bags.documents.len());
        for (name, linkage) in LINKAGES {
            hclust_labels.insert(
                name.to_owned(),
                hclust::cluster(&bags.documents, linkage, k)?,
            );
        }
    }
    let lda_score = score_labels(prepared, &fit.doc_topic())?;
    let mut hclust_scores = BTreeMap::new();
    for (name, labels) in &hclust_labels {
        if let Some(s) = score_labels(prepared, labels)? {
            hclust_scores.insert(name.clone(), s);
        }
    }
    Ok(Evaluation {
        lda: fit,
        hclust: hclust_labels,
        lda_score,
        hclust_scores,
    })
}

/// Scores one label per segment (a topic or a cluster) against the truth of the scored
/// segments (`topic N` against class names, best one-to-one matching); `None` without truth.
pub fn score_labels(
    prepared: &Prepared,
    labels: &[usize],
) -> Result<Option<Score<String>>, MethodError> {
    let scored = prepared.scored();
    if scored.is_empty() {
        return Ok(None);
    }
    let truth: Vec<String> = scored
        .iter()
        .filter_map(|&i| prepared.segments[i].truth.clone())
        .collect();
    let pred: Vec<String> = scored
        .iter()
        .map(|&i| format!("topic {}", labels[i]))
        .collect();
    Ok(Some(evaluate::score(&pred, &truth)?))
}

/// The intra- and inter-class histogram intersection of the scored segments.
pub fn class_similarity(
    prepared: &Prepared,
    documents: &[Document],
) -> Result<Option<ClassSimilarity>, MethodError> {
    let scored = prepared.scored();
    if scored.len() < 2 {
        return Ok(None);
    }
    let docs: Vec<Document> = scored.iter().map(|&i| documents[i].clone()).collect();
    let names = prepared.classes();
    let classes: Vec<u32> = scored
        .iter()
        .map(|&i| {
            let t = prepared.segments[i].truth.as_deref().unwrap_or_default();
            names.iter().position(|n| *n == t).unwrap_or_default() as u32
        })
        .collect();
    if names.len() < 2 {
        return Ok(None);
    }
    let matrix = similarity::intersection_matrix(&docs)?;
    Ok(Some(similarity::class_similarity(&matrix, &classes)?))
}

/// A prepared corpus of one scene and six segments, three balls and three boxes (their
/// points with exact normals), for sweeping without a capture.
#[cfg(test)]
#[allow(clippy::unwrap_used)]
pub(crate) fn toy_prepared() -> Prepared {
    let mut segments = Vec::new();
    let mut all = Vec::new();
    for s in 0..6usize {
        let centre = [2.0 + s as f64, 0.0, 0.3];
        let ball = s % 2 == 0;
        let (mut positions, mut normals) = (Vec::new(), Vec::new());
        for i in 0..12 {
            for j in 0..12 {
                let (u, v) = (i as f64 / 11.0, j as f64 / 11.0);
                let (p, n) = if ball {
                    let (theta, phi) = (u * std::f64::consts::PI, v * std::f64::consts::TAU);
                    let n = [
                        theta.sin() * phi.cos(),
                        theta.sin() * phi.sin(),
                        theta.cos(),
                    ];
                    (std::array::from_fn(|k| centre[k] + 0.15 * n[k]), n)
                } else {
                    // Two faces of a box, meeting at an edge.
                    let (face, w) = if j < 6 {
                        (0, v * 2.0)
                    } else {
                        (1, (v - 0.5) * 2.0)
                    };
                    let n = if face == 0 {
                        [-1.0, 0.0, 0.0]
                    } else {
                        [0.0, -1.0, 0.0]
                    };
                    let p = if face == 0 {
                        [centre[0] - 0.15, centre[1] - 0.15 + 0.3 * w, 0.3 * u]
                    } else {
                        [centre[0] - 0.15 + 0.3 * w, centre[1] - 0.15, 0.3 * u]
                    };
                    (p, n)
                };
                positions.push(p);
                normals.push(Some(n));
            }
        }
        let start = all.len();
        all.extend(positions.iter().copied());
        segments.push(PreparedSegment {
            scene: 0,
            index: s,
            members: (start..all.len()).collect(),
            centroid: centre,
            positions,
            normals,
            truth: Some(if ball { "ball" } else { "box" }.into()),
            background: false,
            purity: Some(1.0),
        });
    }
    Prepared {
        corpus: PathBuf::from("toy"),
        scenes: vec![PreparedScene {
            path: PathBuf::from("toy/scenes/000000.scan"),
            name: "000000.scan".into(),
            cloud: Cloud::new(all, [0.0; 3]).unwrap(),
            complete: true,
            scans: 1,
            damage: None,
            checksum: 1,
            planes: Vec::new(),
            oversized: Vec::new(),
            point_objects: None,
            truth: None,
        }],
        segments,
        background_segments: 0,
        without_normal: 0,
        superseded: Vec::new(),
        headerless: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A corpus is named by the `name` of its `corpus.toml` (the demo's folder is always
    /// `corpus`, and every report of it was titled so), else by its folder: without the file,
    /// with a description of no name (written before it was recorded), with a blank one, and
    /// with one that does not parse.
    #[test]
    fn a_corpus_is_named_by_its_description_else_by_its_folder() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("corpus");
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(corpus_name(&dir), "corpus");
        let file = dir.join(tiltscan_protocol::corpus::CORPUS_FILE);
        let old = "format = \"tiltscan-corpus\"\nversion = 1\ncreated_by = \"x\"\n";
        for (text, want) in [
            (old.to_owned(), "corpus"),
            (format!("{old}name = \"  \"\n"), "corpus"),
            (format!("{old}name = \"corpus_two\"\n"), "corpus_two"),
            ("name = [".to_owned(), "corpus"),
        ] {
            std::fs::write(&file, &text).unwrap();
            assert_eq!(corpus_name(&dir), want, "{text}");
        }
    }

    /// A `.partial` the listing found and the daemon has since closed is read as its `.scan`;
    /// a file gone without a closed one is an error naming the file listed.
    #[test]
    fn a_partial_closed_after_the_listing_is_read_under_its_new_name() {
        let tmp = tempfile::tempdir().unwrap();
        let golden =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/scenes/golden-v1.scan");
        let closed = tmp.path().join("000001.scan");
        std::fs::copy(&golden, &closed).unwrap();
        let listed = tmp.path().join("000001.scan.partial");
        let (read, file) = read_listed_scene(&listed).unwrap();
        assert_eq!(read, closed);
        assert_eq!(
            file.checksum,
            crc32fast::hash(&std::fs::read(&golden).unwrap())
        );
        let gone = tmp.path().join("000002.scan.partial");
        let e = read_listed_scene(&gone).unwrap_err().to_string();
        assert!(e.starts_with(&gone.display().to_string()), "{e}");
    }

    #[test]
    fn more_topics_than_segments_is_warned_about() {
        let prepared = toy_prepared();
        assert_eq!(topics_warning(&prepared, 6), None);
        assert_eq!(
            topics_warning(&prepared, 8).as_deref(),
            Some(
                "[lda] topics = 8 is more than the 6 segments: at least 2 topics will label no segment"
            )
        );
    }

    fn some_truth() -> SceneTruth {
        SceneTruth {
            format: tiltscan_protocol::truth::TRUTH_FORMAT.into(),
            version: tiltscan_protocol::truth::TRUTH_VERSION,
            world: "toy".into(),
            world_file: None,
            seed: 0,
            objects: Vec::new(),
            scans: Vec::new(),
        }
    }

    #[test]
    fn scenes_without_truth_beside_scenes_with_and_superseded_partials_are_warned_about() {
        let mut p = toy_prepared();
        assert!(p.warnings().is_empty(), "no truth at all is no warning");
        let mut second = p.scenes[0].clone();
        second.path = PathBuf::from("toy/scenes/000001.scan");
        second.name = "000001.scan".into();
        p.scenes[0].truth = Some(some_truth());
        p.scenes.push(second);
        for s in &mut p.segments[3..] {
            s.scene = 1;
            s.truth = None;
        }
        p.superseded.push((
            PathBuf::from("toy/scenes/000002.scan.partial"),
            PathBuf::from("toy/scenes/000002.scan"),
        ));
        assert_eq!(
            p.warnings(),
            [
                "toy/scenes/000002.scan.partial: passed over: the closed file of the same scene, \
                 toy/scenes/000002.scan, is read instead",
                "1 scene without a truth file (truth/NNNNNN.json), while the others have one: 3 \
                 segments not scored: toy/scenes/000001.scan"
            ]
        );
    }

    #[test]
    fn nothing_scored_says_whether_there_is_no_truth_or_only_background() {
        let mut p = toy_prepared();
        for s in &mut p.segments {
            s.background = true;
        }
        assert!(p.scored().is_empty());
        assert_eq!(
            p.unscored_reason(),
            "all 6 segments with ground truth are mostly background (floor, walls): no segment \
             of an object to score; check the [background] settings"
        );
        for s in &mut p.segments {
            s.truth = None;
        }
        assert_eq!(
            p.unscored_reason(),
            "no ground truth in the corpus (truth/)"
        );
    }
}
