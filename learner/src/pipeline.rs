//! The learner's front half over a run's inputs: per scene, crop → background planes →
//! segments → normals and spin-image words per segment; over all scenes, one bag of words per
//! segment.
//!
//! A run reads a corpus directory (its `scenes/*.scan`, partial ones included, in name order)
//! or a single file of any format [`crate::io`] reads ([`input_files`]). Every scene is
//! processed on its own: background planes are fitted per scene (floors and walls differ
//! between captures) and segments never span two scenes. Documents are numbered over all
//! scenes in scene order, then segment order within the scene.
//!
//! Randomness: scene `k` draws its RANSAC samples from [`scene_rng`]`(seed, k)`, an independent
//! stream per scene, so a scene's result does not depend on the scenes before it, and scene 0
//! of a corpus gets what a single-file run with the same seed gets.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use tiltscan_learner::pipeline::{self, CorpusBuilder, FeatureParams};
//! # let params: FeatureParams = todo!();
//! let files = pipeline::input_files("corpus".as_ref())?;
//! let mut builder = CorpusBuilder::new(params);
//! for (k, file) in files.iter().enumerate() {
//!     let cloud = tiltscan_learner::io::read(file)?.cloud;
//!     let scene = builder.add_scene(file, &cloud, &mut pipeline::scene_rng(0, k))?;
//!     println!("{}: {} segments", file.display(), scene.segments.segmentation.segments.len());
//! }
//! builder.finish().write("out".as_ref())?;
//! # Ok(()) }
//! ```
//!
//! `segments.tsv`, written beside the bags by [`CorpusFeatures::write`]: a header line
//! `document scene file segment points words centroid_x centroid_y centroid_z` (tab separated),
//! then one line per document (line `d` of `bags.ldac` is document `d`): the 0-based scene
//! number, the scene's file as the run named it, the segment's index within its scene, its point
//! count, how many of its points have a word, and its centroid in metres.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::background::{Crop, Plane, PlaneParams, remove_planes};
use crate::cloud::{self, Cloud};
use crate::io::{ReadError, scene};
use crate::normals::NormalParams;
use crate::segment::{SegmentError, SegmentParams, Segmentation, euclidean};
use crate::spin::{self, SegmentFeatures, SpinError, SpinParams};
use crate::vocab::{self, Corpus, VocabError};

/// The name of the segment table [`CorpusFeatures::write`] writes.
pub const SEGMENTS_FILE: &str = "segments.tsv";

/// Errors of the pipeline.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// Segmentation failed.
    #[error(transparent)]
    Segment(#[from] SegmentError),
    /// Normals or spin images failed.
    #[error(transparent)]
    Spin(#[from] SpinError),
    /// The vocabulary or its files failed.
    #[error(transparent)]
    Vocab(#[from] VocabError),
    /// The segment table could not be written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// A scene's file name cannot stand in a tab-separated table.
    #[error("{}: a file name with a tab or line break cannot go into {SEGMENTS_FILE}", path.display())]
    FileName {
        /// The file.
        path: PathBuf,
    },
}

/// What one scene is cut into segments with: crop, plane removal, segmentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneParams {
    /// Applied first, by range from each point's sensor origin and by box.
    pub crop: Crop,
    /// The background planes removed from what the crop kept.
    pub planes: PlaneParams,
    /// Segmentation of what the planes left.
    pub segments: SegmentParams,
}

/// One scene cut into segments. Point indices refer to the cloud passed in.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneSegments {
    /// Points the crop kept.
    pub cropped_points: usize,
    /// The planes removed, in order.
    pub planes: Vec<Plane>,
    /// Segments (largest first), oversized and undersized components.
    pub segmentation: Segmentation,
}

/// Crops `cloud`, removes its background planes and segments the rest.
pub fn scene_segments(
    cloud: &Cloud,
    params: &SceneParams,
    rng: &mut impl Rng,
) -> Result<SceneSegments, SegmentError> {
    let kept = params.crop.apply(cloud);
    let cropped = cloud.select(&kept);
    let removal = remove_planes(cropped.positions(), &params.planes, rng);
    let rest = cropped.select(&removal.remaining);
    let local = euclidean(rest.positions(), &params.segments)?;
    let to_cloud =
        |v: &Vec<usize>| -> Vec<usize> { v.iter().map(|&i| kept[removal.remaining[i]]).collect() };
    Ok(SceneSegments {
        cropped_points: kept.len(),
        planes: removal.planes,
        segmentation: Segmentation {
            segments: local.segments.iter().map(to_cloud).collect(),
            oversized: local.oversized.iter().map(to_cloud).collect(),
            undersized_components: local.undersized_components,
            undersized_points: local.undersized_points,
        },
    })
}

/// The RANSAC stream of scene `scene` of a run seeded with `seed`: the seed's stream advanced
/// by `scene` xoshiro jumps of 2^128 draws, so scenes never share random numbers.
pub fn scene_rng(seed: u64, scene: usize) -> Xoshiro256PlusPlus {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    for _ in 0..scene {
        rng.jump();
    }
    rng
}

/// The files a run reads: a directory is a corpus (its scene files in scene order), anything
/// else is one file.
pub fn input_files(path: &Path) -> Result<Vec<PathBuf>, ReadError> {
    Ok(input_scenes(path)?.files)
}

/// [`input_files`], with the partial files of a corpus passed over for the closed files of
/// their scenes, and the scene files without an intact header passed over
/// ([`scene::corpus_scenes`]; [`scene::CorpusScenes::warnings`] says which).
pub fn input_scenes(path: &Path) -> Result<scene::CorpusScenes, ReadError> {
    if path.is_dir() {
        scene::corpus_scenes(path)
    } else {
        Ok(scene::CorpusScenes {
            files: vec![path.to_path_buf()],
            ..Default::default()
        })
    }
}

/// Everything a run's features are computed with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureParams {
    /// How each scene is cut into segments.
    pub scene: SceneParams,
    /// Normal estimation within each segment.
    pub normals: NormalParams,
    /// Spin images within each segment.
    pub spin: SpinParams,
}

/// One document (segment) of the corpus: where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentRow {
    /// The document's line in `bags.ldac` (0-based).
    pub document: usize,
    /// The scene's position among the run's inputs (0-based).
    pub scene: usize,
    /// The scene's file.
    pub file: PathBuf,
    /// The segment's index within its scene.
    pub segment: usize,
    /// Its point count.
    pub points: usize,
    /// How many of its points have a word (a normal and so a spin image).
    pub words: usize,
    /// Its mean position in metres.
    pub centroid: [f64; 3],
}

/// One scene's results, handed back by [`CorpusBuilder::add_scene`] for printing or export.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneOutput {
    /// The scene's segments.
    pub segments: SceneSegments,
    /// Normals and words within each segment.
    pub features: SegmentFeatures,
    /// The document number of the scene's first segment.
    pub first_document: usize,
}

/// Bags of words over all scenes of a run, and where each document came from.
#[derive(Debug, Clone, PartialEq)]
pub struct CorpusFeatures {
    /// Vocabulary, one document per segment, each point's word.
    pub corpus: Corpus,
    /// One row per document, in document order.
    pub segments: Vec<SegmentRow>,
    /// Segment points whose neighbourhood had fewer than 3 points.
    pub too_few_neighbours: usize,
    /// Segment points whose neighbourhood was collinear or coincident.
    pub degenerate: usize,
    /// The spin parameters the words were made with.
    pub spin: SpinParams,
}

/// Builds a corpus scene by scene; only the interned words are kept between scenes.
#[derive(Debug, Clone)]
pub struct CorpusBuilder {
    params: FeatureParams,
    out: CorpusFeatures,
    scenes: usize,
}

impl CorpusBuilder {
    /// An empty corpus with these parameters.
    pub fn new(params: FeatureParams) -> Self {
        let k = params.spin.raster();
        Self {
            params,
            out: CorpusFeatures {
                corpus: Corpus::new(k * k),
                segments: Vec::new(),
                too_few_neighbours: 0,
                degenerate: 0,
                spin: params.spin,
            },
            scenes: 0,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &FeatureParams {
        &self.params
    }

    /// Segments the next scene (`file` names it in the segment table), computes its words and
    /// adds one document per segment.
    pub fn add_scene(
        &mut self,
        file: &Path,
        cloud: &Cloud,
        rng: &mut impl Rng,
    ) -> Result<SceneOutput, PipelineError> {
        if file.to_string_lossy().contains(['\t', '\n', '\r']) {
            return Err(PipelineError::FileName {
                path: file.to_path_buf(),
            });
        }
        let segments = scene_segments(cloud, &self.params.scene, rng)?;
        let features = spin::segment_words(
            cloud,
            &segments.segmentation.segments,
            &self.params.normals,
            &self.params.spin,
        )?;
        let first_document = self.out.corpus.documents.len();
        for (s, (members, words)) in segments
            .segmentation
            .segments
            .iter()
            .zip(&features.words)
            .enumerate()
        {
            let document = self.out.corpus.push_document(words)?;
            let pts: Vec<[f64; 3]> = members.iter().map(|&i| cloud.positions()[i]).collect();
            self.out.segments.push(SegmentRow {
                document,
                scene: self.scenes,
                file: file.to_path_buf(),
                segment: s,
                points: members.len(),
                words: words.len(),
                centroid: cloud::centroid(&pts).unwrap_or([0.0; 3]),
            });
        }
        self.out.too_few_neighbours += features.too_few_neighbours;
        self.out.degenerate += features.degenerate;
        self.scenes += 1;
        Ok(SceneOutput {
            segments,
            features,
            first_document,
        })
    }

    /// The corpus of every scene added.
    pub fn finish(self) -> CorpusFeatures {
        self.out
    }
}

impl CorpusFeatures {
    /// Writes `bags.ldac`, `vocabulary.txt`, `words.txt` (see [`crate::vocab`]) and
    /// `segments.tsv` into `dir`, created if missing.
    pub fn write(&self, dir: &Path) -> Result<(), PipelineError> {
        vocab::write_corpus(dir, &self.corpus, &self.spin)?;
        let path = dir.join(SEGMENTS_FILE);
        let write = || -> io::Result<()> {
            let mut w = BufWriter::new(File::create(&path)?);
            writeln!(
                w,
                "document\tscene\tfile\tsegment\tpoints\twords\tcentroid_x\tcentroid_y\tcentroid_z"
            )?;
            for r in &self.segments {
                let c = r.centroid;
                writeln!(
                    w,
                    "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}",
                    r.document,
                    r.scene,
                    r.file.display(),
                    r.segment,
                    r.points,
                    r.words,
                    c[0],
                    c[1],
                    c[2]
                )?;
            }
            w.flush()
        };
        write().map_err(|source| PipelineError::Io {
            path: path.clone(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_streams_are_distinct_and_reproducible() {
        let mut a = scene_rng(7, 0);
        let mut b = scene_rng(7, 1);
        let mut a2 = scene_rng(7, 0);
        let (x, y, z) = (a.next_u64(), b.next_u64(), a2.next_u64());
        assert_eq!(x, z);
        assert_ne!(x, y);
        assert_eq!(
            Xoshiro256PlusPlus::seed_from_u64(7).next_u64(),
            x,
            "scene 0 is the plain seed"
        );
    }
}
