//! `tiltscan-learn classify`: labels for unseen scans from a trained model.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use serde::Serialize;
use tiltscan_learner::classify::Classifier;
use tiltscan_learner::report::data::DamagedScene;
use tiltscan_learner::run::{self, RunConfig, RunConfigFile};
use tiltscan_protocol::{errln, out, outln};

/// Arguments of `classify`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The model `run` wrote (RUN/model.tslda, with vocabulary.txt beside it).
    #[arg(long)]
    pub model: PathBuf,
    /// Scene files (.scan) to classify; a scene's truth is read from ../truth/ when present. A
    /// damaged or cut-off file is classified up to the damage, with a warning (in --json, in
    /// damaged_scenes).
    #[arg(required = true)]
    pub scans: Vec<PathBuf>,
    /// Settings over the training's: scans are prepared with the background, segmentation and
    /// normals settings the model records (those `run` trained it with); a --config file
    /// changes some of them (`[background]`, `[segment]`). The words' settings cannot change:
    /// a `[features]` or `[lda]` section (a `run` config reused) is ignored with a warning
    /// naming the file, and a `[normals] radius` other than the model's is refused.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Write each scan's points with their labels as PLY into this folder, one file per scan
    /// named by its file name (`000001.scan` → `000001.ply`); scans of one file name from
    /// several folders get `-2`, `-3`, ... in the order given (`000001-2.ply`), each said on
    /// stderr. A scan given twice is refused.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Fold-in seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct SegmentLine {
    scene: String,
    segment: usize,
    points: usize,
    topic: usize,
    class: String,
    theta: Vec<f64>,
    truth: Option<String>,
}

#[derive(Serialize)]
struct Output {
    segments: Vec<SegmentLine>,
    unknown_words: usize,
    /// With the training's topic classes: fraction of scored segments classified correctly.
    accuracy: Option<f64>,
    /// Fraction correct after the best matching of topics to classes on these scans.
    matched_accuracy: Option<f64>,
    scored: usize,
    /// The scene files that were damaged or cut off (only their intact scans were classified),
    /// named by their paths.
    damaged_scenes: Vec<DamagedScene>,
}

/// The sections of a `classify --config` file that classify does not use, one warning each,
/// naming the file: `[features]` (the words are made with the model's settings) and `[lda]`
/// (the scans are folded into the model's topics).
fn ignored_sections(
    config: &std::path::Path,
    model: &std::path::Path,
    file: &RunConfigFile,
) -> Vec<String> {
    let mut lines = Vec::new();
    if file.features.is_some() {
        lines.push(format!(
            "{}: [features] is ignored: classify makes the words with the settings the model \
             records ({}: spin-image type, support, raster, levels, stop words)",
            config.display(),
            model.display()
        ));
    }
    if file.lda.is_some() {
        lines.push(format!(
            "{}: [lda] is ignored: classify folds the scans into the model's topics ({}; the \
             fold-in is seeded by --seed)",
            config.display(),
            model.display()
        ));
    }
    lines
}

/// Runs `classify`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    if let Some(dir) = &args.out {
        run::check_writable(dir)?;
    }
    let classifier = Classifier::load(&args.model)?;
    // Only background, segmentation and normals come from the settings; the words follow the
    // model's vocabulary. They default to the training's, as the model records them; a
    // --config goes over those.
    let mut config = RunConfig::thesis(classifier.model.model.topics())?;
    config
        .apply(&RunConfigFile::from_record(
            &args.model,
            &classifier.model.features,
        )?)
        .with_context(|| format!("{}: the training's settings", args.model.display()))?;
    if let Some(path) = &args.config {
        let file = RunConfigFile::read(path)?;
        // Every value is checked, used or not: a value out of range is a mistake wherever it
        // stands, and the same file may be given to `run` next.
        config
            .clone()
            .apply(&file)
            .with_context(|| path.display().to_string())?;
        for warning in ignored_sections(path, &args.model, &file) {
            errln!("warning: {warning}");
        }
        let used = RunConfigFile {
            features: None,
            lda: None,
            ..file
        };
        config
            .apply(&used)
            .with_context(|| path.display().to_string())?;
    }
    let classified = classifier
        .classify(&args.scans, &config.prepare, args.seed)
        .context("classify")?;
    for warning in classified.prepared.warnings() {
        errln!("warning: {warning}");
    }
    // Named by their paths: unseen scans may come from several folders.
    let damaged_scenes: Vec<DamagedScene> = classified
        .prepared
        .scenes
        .iter()
        .filter_map(|s| {
            s.damaged_scene().map(|d| DamagedScene {
                scene: s.path.display().to_string(),
                ..d
            })
        })
        .collect();
    let topics = classified.inference.doc_topic();
    let segments: Vec<SegmentLine> = classified
        .prepared
        .segments
        .iter()
        .enumerate()
        .map(|(d, s)| SegmentLine {
            scene: classified.prepared.scenes[s.scene]
                .path
                .display()
                .to_string(),
            segment: s.index,
            points: s.members.len(),
            topic: topics[d],
            class: classified.classes[d].clone(),
            theta: classified.inference.theta_row(d).to_vec(),
            truth: s.truth.clone(),
        })
        .collect();
    if let Some(dir) = &args.out {
        let written =
            run::write_labelled_ply(dir, &classified.prepared, &classified.point_topics())?;
        errln!(
            "wrote {} labelled PLY {} to {}",
            written.len(),
            if written.len() == 1 { "file" } else { "files" },
            dir.display()
        );
        // Scans of one file name from several folders: say which file is which.
        for (scene, path) in classified.prepared.scenes.iter().zip(&written) {
            let name = path.file_name().map(|n| n.to_string_lossy());
            let stem = std::path::Path::new(&scene.name).with_extension("ply");
            if name.as_deref() != stem.to_str() {
                errln!(
                    "{}: written as {} (an earlier scan has its file name)",
                    scene.path.display(),
                    path.display()
                );
            }
        }
    }
    let output = Output {
        unknown_words: classified.unknown_words,
        accuracy: classified.accuracy,
        matched_accuracy: classified.score.as_ref().map(|s| s.percent_correct / 100.0),
        scored: classified.prepared.scored().len(),
        segments,
        damaged_scenes,
    };
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&output)?);
        return Ok(ExitCode::SUCCESS);
    }
    let mut text = String::new();
    writeln!(
        text,
        "{:<40} {:>7} {:>7} {:>6}  {:<14} truth",
        "scene", "segment", "points", "topic", "class"
    )?;
    for s in &output.segments {
        writeln!(
            text,
            "{:<40} {:>7} {:>7} {:>6}  {:<14} {}",
            s.scene,
            s.segment,
            s.points,
            s.topic,
            s.class,
            s.truth.as_deref().unwrap_or("-")
        )?;
    }
    writeln!(
        text,
        "{} segments; {} words not in the training vocabulary were dropped",
        output.segments.len(),
        output.unknown_words
    )?;
    match output.damaged_scenes.len() {
        0 => {}
        1 => writeln!(
            text,
            "1 scene file was damaged or cut off (see the warning): only its intact scans were \
             classified"
        )?,
        n => writeln!(
            text,
            "{n} scene files were damaged or cut off (see the warnings): only their intact scans \
             were classified"
        )?,
    }
    if let Some(a) = output.accuracy {
        writeln!(
            text,
            "accuracy {:.1}% over {} segments with an object class (topics named by the training truth)",
            100.0 * a,
            output.scored
        )?;
    }
    if let Some(a) = output.matched_accuracy {
        writeln!(
            text,
            "accuracy {:.1}% after the best matching of topics to classes on these scans",
            100.0 * a
        )?;
    }
    out!("{text}");
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_configs_features_and_lda_sections_are_named_as_ignored() {
        let file: RunConfigFile =
            toml::from_str("[segment]\ngap = 0.1\n[features]\nsupport = 0.3\n[lda]\nalpha = 1.0")
                .unwrap();
        let lines = ignored_sections(
            std::path::Path::new("room.toml"),
            std::path::Path::new("run/model.tslda"),
            &file,
        );
        assert_eq!(lines.len(), 2, "{lines:?}");
        assert!(
            lines[0].starts_with("room.toml: [features] is ignored: "),
            "{lines:?}"
        );
        assert!(
            lines[1].starts_with("room.toml: [lda] is ignored: "),
            "{lines:?}"
        );
        let file: RunConfigFile = toml::from_str("[segment]\ngap = 0.1").unwrap();
        assert!(
            ignored_sections(std::path::Path::new("a"), std::path::Path::new("b"), &file)
                .is_empty()
        );
    }
}
