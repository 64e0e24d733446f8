//! The learning half of tiltscan: scenes to point clouds, segments, spin-image words, and object
//! classes found by latent Dirichlet allocation, with hierarchical clustering as the baseline.
//!
//! Every stage is a plain function over typed data; every algorithm validates its parameters
//! before it works and takes a seeded RNG from the caller. Each module's documentation opens
//! with what it does.

pub mod atomic;
pub mod background;
pub mod classify;
pub mod cloud;
pub mod evaluate;
pub mod hclust;
pub mod io;
pub mod lda;
pub mod ldac;
pub mod lockfile;
pub mod method;
pub mod model;
pub mod normals;
mod pencils;
pub mod pipeline;
pub mod report;
pub mod run;
pub mod segment;
pub mod similarity;
pub mod spin;
pub mod sweep;
pub mod synth;
pub mod vocab;
