//! The learning half of tiltscan: scenes to point clouds, segments, spin-image words, and object
//! classes found by latent Dirichlet allocation, with hierarchical clustering as the baseline.
//!
//! Every stage is a plain function over typed data; every algorithm validates its parameters
//! before it works and takes a seeded RNG from the caller.

/// Background removal: RANSAC planes and range/box crops.
pub mod background;
/// `classify`: labels for unseen scans by fold-in against a trained model.
pub mod classify;
/// The point cloud type (struct of arrays) and small geometric helpers.
pub mod cloud;
/// Scoring against ground truth: Hungarian-matched accuracy, ARI, NMI, confusion matrix.
pub mod evaluate;
/// Agglomerative clustering on 1 − histogram intersection, the baseline.
pub mod hclust;
/// Point-cloud file import (PCD, PLY, XYZ, 3DTK uos, tiltscan scenes) and export (PLY, PCD).
pub mod io;
/// Latent Dirichlet allocation by collapsed Gibbs sampling, with fold-in.
pub mod lda;
/// Bags of words in the LDA-C text format.
pub mod ldac;
/// The whole method over a corpus: prepare (background, segments, normals) once, then bags
/// of words, LDA, the baseline and scores per feature setting.
pub mod method;
/// The LDA model file: magic, version, checksummed postcard payload.
pub mod model;
/// Surface normals by PCA over a radius, oriented toward the sensor.
pub mod normals;
/// Radius search over points sorted into pencils, for large neighbourhoods.
mod pencils;
/// Per scene: crop, planes, segments, words; over a run: one bag of words per segment.
pub mod pipeline;
/// Reports: similarity matrices, sweep statistics, topic plots and scene images (HTML, SVG, PNG).
pub mod report;
/// `run`: the whole method on one corpus, written to a folder with its model and report.
pub mod run;
/// Euclidean single-linkage segmentation with a minimum gap.
pub mod segment;
/// Histogram-intersection similarity between segments and its class summary.
pub mod similarity;
/// Spin images type 1 and type 2, discretised to words.
pub mod spin;
/// `sweep`: the thesis's parameter grid over a corpus, resumable and sharded.
pub mod sweep;
/// Synthetic corpora drawn from the LDA generative process.
pub mod synth;
/// The word vocabulary and the bags-of-words files.
pub mod vocab;
