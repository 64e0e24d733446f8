//! `tiltscan-learn features`: per scene, segments → normals → spin-image words; one bag of words
//! per segment over all scenes on disk, with the table of where each came from.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use serde::Serialize;
use tiltscan_learner::io;
use tiltscan_learner::normals::NormalParams;
use tiltscan_learner::pipeline::{self, CorpusBuilder, FeatureParams};
use tiltscan_learner::spin::{SpinKind, SpinParams};

use super::args::plural;
use super::segment::{SegmentOptions, check_export, export, export_path, is_corpus};
use tiltscan_protocol::errln;
use tiltscan_protocol::stdout::emit;

/// Arguments of `features`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A corpus directory (its scenes/*.scan; a scene file without an intact header, such as
    /// an empty .partial, is passed over with a warning), a .scan file or a point-cloud file
    /// (.pcd, .ply, .xyz/.txt/.pts, 3DTK .3d).
    pub path: PathBuf,
    #[command(flatten)]
    pub segment: SegmentOptions,
    /// Spin-image type: 1 (Johnson, point counts) or 2 (mean normal angles).
    #[arg(long = "type", value_parser = clap::value_parser!(u8).range(1..=2))]
    pub kind: u8,
    /// Support distance s in metres.
    #[arg(long)]
    pub support: f64,
    /// Raster resolution k (k × k bins).
    #[arg(long)]
    pub raster: usize,
    /// Discretisation levels v.
    #[arg(long)]
    pub levels: usize,
    /// Normal-estimation radius in metres.
    #[arg(long, default_value_t = tiltscan_learner::normals::DEFAULT_RADIUS)]
    pub normal_radius: f64,
    /// Output directory for bags.ldac, vocabulary.txt, words.txt and segments.tsv (created if
    /// missing). Checked, with --cloud-out, before any work: a file there is refused at once.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the cloud with normals and segment ids (.ply or .pcd, its folder created if
    /// missing, e.g. inside --out); for a corpus, a directory that gets one PLY per scene.
    #[arg(long)]
    pub cloud_out: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Summary {
    scenes: usize,
    segments: usize,
    segment_points: usize,
    words: usize,
    vocabulary: usize,
    no_normal_too_few_neighbours: usize,
    no_normal_degenerate: usize,
    out: PathBuf,
}

/// Runs `features`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    // Parameters first, so a typo fails before minutes of work.
    let kind = SpinKind::from_number(args.kind).context("--type must be 1 or 2")?;
    let params = FeatureParams {
        scene: args.segment.scene_params()?,
        normals: NormalParams::new(args.normal_radius)?,
        spin: SpinParams::new(kind, args.support, args.raster, args.levels)?,
    };
    let corpus = is_corpus(&args.path);
    // Where the results go, before minutes of work: a file given as --out, or a --cloud-out
    // that cannot be written, fails now.
    tiltscan_learner::run::check_writable(&args.out).context("--out")?;
    if let Some(cloud_out) = &args.cloud_out {
        check_export("--cloud-out", cloud_out, corpus)?;
    }
    let found = pipeline::input_scenes(&args.path)?;
    for warning in found.warnings() {
        errln!("warning: {warning}");
    }
    let files = found.files;
    if let (true, Some(dir)) = (corpus, &args.cloud_out) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut builder = CorpusBuilder::new(params);
    for (k, file) in files.iter().enumerate() {
        let mut cloud = io::read(file)?.cloud;
        let scene = builder
            .add_scene(file, &cloud, &mut pipeline::scene_rng(args.segment.seed, k))
            .with_context(|| format!("features of {}", file.display()))?;
        if let Some(out) = &args.cloud_out {
            let path = export_path(out, file, corpus);
            cloud.set_segments(scene.segments.segmentation.segment_of(cloud.len()))?;
            cloud.set_normals(scene.features.normals)?;
            export(&path, &cloud, false)
                .with_context(|| format!("exporting {}", path.display()))?;
        }
    }
    let feats = builder.finish();
    feats.write(&args.out)?;
    let summary = Summary {
        scenes: files.len(),
        segments: feats.segments.len(),
        segment_points: feats.segments.iter().map(|r| r.points).sum(),
        words: feats.corpus.point_words.len(),
        vocabulary: feats.corpus.vocabulary.len(),
        no_normal_too_few_neighbours: feats.too_few_neighbours,
        no_normal_degenerate: feats.degenerate,
        out: args.out.clone(),
    };
    let mut out = String::new();
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&summary)?)?;
    } else {
        writeln!(
            out,
            "{}, {}, {}, {} ({} distinct) written to {}",
            plural(summary.scenes, "scene", "scenes"),
            plural(summary.segments, "segment", "segments"),
            plural(summary.segment_points, "point", "points"),
            plural(summary.words, "word", "words"),
            summary.vocabulary,
            summary.out.display()
        )?;
        writeln!(
            out,
            "points without a normal: {} with fewer than 3 neighbours, {} degenerate",
            summary.no_normal_too_few_neighbours, summary.no_normal_degenerate
        )?;
    }
    emit(&out)?;
    Ok(ExitCode::SUCCESS)
}
