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

use super::args::plural;

/// Arguments of `classify`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The model file `run` wrote (RUN/model.tslda, with vocabulary.txt, stop_words.txt and
    /// topic_classes.tsv beside it), not its folder.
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
    /// The scans' words, one per segment point with a spin image.
    tokens: usize,
    /// Words neither in the training vocabulary nor among its stop words, dropped.
    unknown_words: usize,
    /// Words among the training's stop words, dropped as in training (`null`: the model has no
    /// stop_words.txt, and they are counted in `unknown_words`).
    stop_words: Option<usize>,
    /// Classes of the scans' truth that the model's training truth has not (none of its topics
    /// is named after them): their segments count as wrong in `accuracy`.
    unknown_classes: Vec<String>,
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
        // The training report's colours: each topic its class's.
        let palette =
            run::class_palette(classifier.model.model.topics(), &classifier.topic_classes);
        let written = run::write_labelled_ply(
            dir,
            &classified.prepared,
            &classified.point_topics(),
            &palette,
        )?;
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
    if !classified.unknown_classes.is_empty() {
        errln!(
            "warning: {}",
            unknown_classes_warning(&classifier, &classified.unknown_classes)
        );
    }
    let output = Output {
        tokens: classified.tokens,
        unknown_words: classified.unknown_words,
        stop_words: classified.stop_words,
        unknown_classes: classified.unknown_classes.clone(),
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
    let mut text = table(&output.segments);
    writeln!(text, "{}", words_line(&output))?;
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
            "accuracy {:.1}% over {} with an object class (topics named by the training truth)",
            100.0 * a,
            plural(output.scored, "segment", "segments")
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

/// The table of segments, each column as wide as its widest cell (a long scan path, a long
/// class name), so that the columns line up whatever the paths.
fn table(segments: &[SegmentLine]) -> String {
    let width = |head: &str, cell: &dyn Fn(&SegmentLine) -> usize| {
        segments.iter().map(cell).max().unwrap_or(0).max(head.len())
    };
    let scene = width("scene", &|s| s.scene.chars().count());
    let class = width("class", &|s| s.class.chars().count());
    let mut text = String::new();
    let _ = writeln!(
        text,
        "{:<scene$} {:>7} {:>7} {:>6}  {:<class$}  truth",
        "scene", "segment", "points", "topic", "class"
    );
    for s in segments {
        let _ = writeln!(
            text,
            "{:<scene$} {:>7} {:>7} {:>6}  {:<class$}  {}",
            s.scene,
            s.segment,
            s.points,
            s.topic,
            s.class,
            s.truth.as_deref().unwrap_or("-")
        );
    }
    text
}

/// `N segments; of their W words, U (u %) not in the training vocabulary and S (s %) stop
/// words were dropped`.
fn words_line(output: &Output) -> String {
    let share = |n: usize| {
        if output.tokens == 0 {
            0.0
        } else {
            100.0 * n as f64 / output.tokens as f64
        }
    };
    let segments = plural(output.segments.len(), "segment", "segments");
    let unknown = output.unknown_words;
    match output.stop_words {
        Some(stop) => format!(
            "{segments}; of their {} words, {unknown} ({:.1} %) not in the training vocabulary \
             and {stop} ({:.1} %) of the training's stop words were dropped",
            output.tokens,
            share(unknown),
            share(stop)
        ),
        None => format!(
            "{segments}; of their {} words, {unknown} ({:.1} %) not in the training vocabulary \
             were dropped (stop words among them: the model has no stop_words.txt beside it)",
            output.tokens,
            share(unknown)
        ),
    }
}

/// The warning for scans whose truth has classes no topic of the model is named after.
fn unknown_classes_warning(classifier: &Classifier, unknown: &[String]) -> String {
    let mut known: Vec<&str> = classifier
        .topic_classes
        .values()
        .map(String::as_str)
        .collect();
    known.sort_unstable();
    known.dedup();
    format!(
        "the scans' truth has {} {} that the model's training truth has not: {} (its topics \
         stand for {}: {}); their segments cannot be classified right and count as wrong in \
         the accuracy",
        unknown.len(),
        if unknown.len() == 1 {
            "class"
        } else {
            "classes"
        },
        unknown.join(", "),
        known.join(", "),
        classifier
            .path
            .with_file_name(run::TOPIC_CLASSES_FILE)
            .display()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(scene: &str, class: &str) -> SegmentLine {
        SegmentLine {
            scene: scene.into(),
            segment: 0,
            points: 1234,
            topic: 1,
            class: class.into(),
            theta: Vec::new(),
            truth: Some("box".into()),
        }
    }

    /// Every row's columns start where the header's do, with a scan path longer than 40
    /// characters (the fixed width the table had) and a long class name.
    #[test]
    fn the_table_lines_up_with_long_paths_and_classes() {
        let long = "/data/rooms/the-second-floor/2026-05-04/scenes/000001.scan";
        let text = table(&[
            line(long, "box"),
            line("a/000002.scan", "swivel_chair_large"),
        ]);
        let lines: Vec<&str> = text.lines().collect();
        let at = |l: &str, what: &str| l.find(what).unwrap() + what.len();
        let segment_end = at(lines[0], "segment");
        let truth_start = lines[0].find("truth").unwrap();
        for l in &lines[1..] {
            assert_eq!(at(l, "      0"), segment_end, "{text}");
            assert_eq!(l.rfind("box").unwrap(), truth_start, "{text}");
        }
    }

    #[test]
    fn the_words_line_gives_shares_of_the_tokens() {
        let mut output = Output {
            segments: vec![line("a", "box")],
            tokens: 2000,
            unknown_words: 50,
            stop_words: Some(500),
            unknown_classes: Vec::new(),
            accuracy: None,
            matched_accuracy: None,
            scored: 0,
            damaged_scenes: Vec::new(),
        };
        assert_eq!(
            words_line(&output),
            "1 segment; of their 2000 words, 50 (2.5 %) not in the training vocabulary and 500 \
             (25.0 %) of the training's stop words were dropped"
        );
        output.stop_words = None;
        assert!(
            words_line(&output)
                .ends_with("(stop words among them: the model has no stop_words.txt beside it)")
        );
    }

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
