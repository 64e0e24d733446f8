//! `tiltscan-learn inspect`: what a corpus, scene file or point-cloud file holds.
//!
//! PATH is a corpus folder (its `scenes/*.scan`, partial files included), a folder of scene
//! files (a corpus's `scenes/` itself), one `.scan` file, or a point-cloud file. The JSON key
//! `kind` says which it read: `corpus`, `scene folder`, `scene file` or `point-cloud file`. The
//! keys `scenes`, `scans`, `points`, `pitch_min_deg`, `pitch_max_deg` and `incomplete` (the
//! number of incomplete scenes) describe scenes; for a plain point-cloud file `scenes` and the
//! pitch range are `null` and `incomplete` is 0, and `scans` is the number of scan lines when
//! the file is a range image (3DTK scans), else `null`. `no_scans` lists the scene files that
//! hold no scan (a capture stopped before its first one), which add no points and no sensor
//! origin. `stopped` lists the scene files whose reading stopped at a torn or damaged record
//! (file, byte offset, reason). `interrupted` lists the scenes the daemon closed as interrupted
//! (file, and the reason its footer gives: stopped by request, an emergency stop, a cable
//! pulled, ...): their scans are whole, the capture stopped early. `not_closed` lists the scene
//! files without the footer that closes a scene (a `.partial` whose capture is still running or
//! stopped by a crash). `passed_over` lists the scene files of a corpus passed over because they
//! have no intact header, so no scans to use (an empty `.partial` a full disk or a crash left as
//! its scene started; file, byte offset, reason): they are not among `scenes`. `flagged` lists the scene files with scans whose status byte
//! the scanner set beyond normal operation (file, its scans, and per condition such as `front
//! screen polluted` the scans it was on): their points are read all the same.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::bail;
use serde::Serialize;
use tiltscan_learner::io::{self, scene};
use tiltscan_protocol::corpus::SCENES_DIR;
use tiltscan_protocol::errln;

use super::args::plural;

/// Arguments of `inspect`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A corpus folder (its scenes/*.scan, partial scenes included; scene files without an
    /// intact header, such as an empty .partial, are passed over with a warning), a folder of
    /// .scan files, one scene file (.scan, .scan.partial), or a point-cloud file (.pcd, .ply,
    /// .xyz/.txt/.pts, 3DTK .3d). Scenes closed as interrupted are named with their footer's
    /// reason.
    pub path: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// What PATH is.
#[derive(Serialize, Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// A corpus folder: `scenes/` in it.
    #[serde(rename = "corpus")]
    Corpus,
    /// A folder of scene files without `scenes/` (e.g. a corpus's `scenes/` itself).
    #[serde(rename = "scene folder")]
    SceneFolder,
    /// One `.scan` file.
    #[serde(rename = "scene file")]
    SceneFile,
    /// Any other point-cloud file.
    #[serde(rename = "point-cloud file")]
    Cloud,
}

#[derive(Serialize)]
struct Inspection {
    path: PathBuf,
    kind: Kind,
    format: String,
    scenes: Option<usize>,
    scans: Option<usize>,
    points: usize,
    dropped: usize,
    pitch_min_deg: Option<f64>,
    pitch_max_deg: Option<f64>,
    incomplete: usize,
    /// Scene files that hold no scan.
    no_scans: Vec<PathBuf>,
    /// Scenes whose reading stopped early: file, byte offset of the first unused record, why.
    stopped: Vec<Stopped>,
    /// Scenes closed as interrupted: file, the footer's reason.
    interrupted: Vec<Interrupted>,
    /// Scene files without the footer that closes a scene.
    not_closed: Vec<PathBuf>,
    /// Scene files of a corpus passed over without an intact header: file, byte offset, why.
    passed_over: Vec<Stopped>,
    /// Scenes with scans the scanner flagged in their status byte.
    flagged: Vec<Flagged>,
    units: &'static str,
    fields: Vec<String>,
    origins: usize,
    bbox_min: Option<[f64; 3]>,
    bbox_max: Option<[f64; 3]>,
    normals: bool,
    colours: bool,
    segments: bool,
    labels: bool,
}

#[derive(Serialize)]
struct Flagged {
    file: PathBuf,
    scans: usize,
    conditions: Vec<FlaggedCondition>,
}

#[derive(Serialize)]
struct FlaggedCondition {
    condition: String,
    scans: usize,
}

#[derive(Serialize)]
struct Interrupted {
    file: PathBuf,
    reason: String,
}

#[derive(Serialize)]
struct Stopped {
    file: PathBuf,
    offset: u64,
    reason: String,
}

/// What the scene files of a corpus (or a folder, or one `.scan` file) hold, summed.
fn inspect_scenes(path: &Path, kind: Kind, files: &[PathBuf]) -> anyhow::Result<Inspection> {
    let mut info = Inspection {
        path: path.to_path_buf(),
        kind,
        format: "scene".into(),
        scenes: Some(files.len()),
        scans: Some(0),
        points: 0,
        dropped: 0,
        pitch_min_deg: None,
        pitch_max_deg: None,
        incomplete: 0,
        no_scans: Vec::new(),
        stopped: Vec::new(),
        interrupted: Vec::new(),
        not_closed: Vec::new(),
        passed_over: Vec::new(),
        flagged: Vec::new(),
        units: "m",
        fields: vec!["range".into(), "pitch".into()],
        origins: 0,
        bbox_min: None,
        bbox_max: None,
        normals: false,
        colours: false,
        segments: false,
        labels: false,
    };
    for f in files {
        let s = scene::read(f)?;
        info.scans = info.scans.map(|n| n + s.scans);
        info.points += s.cloud.len();
        info.dropped += s.dropped;
        info.incomplete += usize::from(!s.complete);
        if s.scans == 0 {
            info.no_scans.push(f.clone());
        }
        if let Some(reason) = &s.interrupted {
            info.interrupted.push(Interrupted {
                file: f.clone(),
                reason: reason.clone(),
            });
        }
        if !s.closed {
            info.not_closed.push(f.clone());
        }
        if !s.conditions.is_empty() {
            info.flagged.push(Flagged {
                file: f.clone(),
                scans: s.scans,
                conditions: s
                    .conditions
                    .iter()
                    .map(|(c, n)| FlaggedCondition {
                        condition: c.to_string(),
                        scans: *n,
                    })
                    .collect(),
            });
        }
        if let Some((offset, reason)) = s.stopped {
            info.stopped.push(Stopped {
                file: f.clone(),
                offset,
                reason,
            });
        }
        // A scene without points has no origin it was seen from (the reader gives its cloud a
        // placeholder one).
        if !s.cloud.is_empty() {
            info.origins += s.cloud.origins().len();
        }
        if let Some((lo, hi)) = s.pitch_range_rad {
            let (lo, hi) = (lo.to_degrees(), hi.to_degrees());
            info.pitch_min_deg = Some(info.pitch_min_deg.map_or(lo, |v| v.min(lo)));
            info.pitch_max_deg = Some(info.pitch_max_deg.map_or(hi, |v| v.max(hi)));
        }
        if let Some((lo, hi)) = s.cloud.bounding_box() {
            let merge = |a: Option<[f64; 3]>, b: [f64; 3], f: fn(f64, f64) -> f64| {
                Some(a.map_or(b, |a| [f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2])]))
            };
            info.bbox_min = merge(info.bbox_min, lo, f64::min);
            info.bbox_max = merge(info.bbox_max, hi, f64::max);
        }
    }
    Ok(info)
}

/// [`inspect_scenes`] of the files found in a folder, with the files passed over without an
/// intact header.
fn inspect_found(
    path: &Path,
    kind: Kind,
    found: scene::CorpusScenes,
) -> anyhow::Result<Inspection> {
    let mut info = inspect_scenes(path, kind, &found.files)?;
    info.passed_over = found
        .headerless
        .into_iter()
        .map(|h| Stopped {
            file: h.path,
            offset: h.damage.offset,
            reason: h.damage.reason,
        })
        .collect();
    Ok(info)
}

/// What a point-cloud file holds.
fn inspect_cloud(path: &Path) -> anyhow::Result<Inspection> {
    let imp = io::read(path)?;
    let c = &imp.cloud;
    let scans = c.scan_beam().map(|sb| {
        let mut lines: Vec<u32> = sb.iter().map(|i| i[0]).collect();
        lines.sort_unstable();
        lines.dedup();
        lines.len()
    });
    let bbox = c.bounding_box();
    Ok(Inspection {
        path: path.to_path_buf(),
        kind: Kind::Cloud,
        format: imp.format.to_string(),
        scenes: None,
        scans,
        points: c.len(),
        dropped: imp.dropped,
        pitch_min_deg: None,
        pitch_max_deg: None,
        incomplete: 0,
        no_scans: Vec::new(),
        stopped: Vec::new(),
        interrupted: Vec::new(),
        not_closed: Vec::new(),
        passed_over: Vec::new(),
        flagged: Vec::new(),
        units: "m",
        fields: imp.fields.clone(),
        origins: if c.is_empty() { 0 } else { c.origins().len() },
        bbox_min: bbox.map(|b| b.0),
        bbox_max: bbox.map(|b| b.1),
        normals: c.normals().is_some(),
        colours: c.colours().is_some(),
        segments: c.segments().is_some(),
        labels: c.labels().is_some(),
    })
}

/// The `.scan` (and `.scan.partial`) files directly in `dir`, in name order.
fn scene_files_in(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            p.is_file() && (name.ends_with(".scan") || name.ends_with(".scan.partial"))
        })
        .collect();
    files.sort();
    Ok(files)
}

/// Reads PATH as what it is: a corpus folder, a folder of scene files, a scene file or a
/// point-cloud file.
fn inspect(path: &Path) -> anyhow::Result<Inspection> {
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            bail!("{}: no such file or folder", path.display())
        }
        Err(e) => bail!("{}: {e}", path.display()),
    };
    if meta.is_dir() {
        if path.join(SCENES_DIR).is_dir() {
            let found = scene::corpus_scenes(path)?;
            for warning in found.warnings() {
                errln!("warning: {warning}");
            }
            return inspect_found(path, Kind::Corpus, found);
        }
        let files = scene_files_in(path)?;
        if files.is_empty() {
            bail!(
                "{}: a folder, but not a corpus (no {SCENES_DIR}/ folder in it) and no .scan \
                 files in it; give a corpus folder, a scene file or a point-cloud file",
                path.display()
            );
        }
        // A corpus's scenes/ read as a folder passes over what reading its corpus does.
        let mut found = scene::CorpusScenes {
            files,
            ..Default::default()
        };
        found.pass_over_headerless(path)?;
        for warning in found.warnings() {
            errln!("warning: {warning}");
        }
        return inspect_found(path, Kind::SceneFolder, found);
    }
    if io::Format::from_path(path) == Some(io::Format::Scene) {
        inspect_scenes(
            path,
            Kind::SceneFile,
            std::slice::from_ref(&path.to_path_buf()),
        )
    } else {
        inspect_cloud(path)
    }
}

/// The text `inspect` prints.
fn text(info: &Inspection) -> anyhow::Result<String> {
    let mut out = String::new();
    let path = info.path.display();
    let scenes = info.scenes.unwrap_or(0);
    let incomplete = |n: usize| match n {
        0 if scenes == 1 => "complete".to_owned(),
        0 => "all complete".to_owned(),
        n => format!("{n} incomplete"),
    };
    match info.kind {
        Kind::Corpus | Kind::SceneFolder => {
            let what = if info.kind == Kind::Corpus {
                format!(
                    "corpus folder, {} in {SCENES_DIR}/",
                    plural(scenes, "scene", "scenes")
                )
            } else {
                format!(
                    "folder of scene files (not a corpus: no {SCENES_DIR}/ in it), {}",
                    plural(scenes, "scene", "scenes")
                )
            };
            if scenes == 0 {
                writeln!(out, "{path}: {what}: nothing to inspect")?;
                return Ok(out);
            }
            let passed_over = match info.passed_over.len() {
                0 => String::new(),
                n => format!(
                    "; {} passed over without an intact header, see the {}",
                    plural(n, "file", "files"),
                    if n == 1 { "warning" } else { "warnings" }
                ),
            };
            writeln!(
                out,
                "{path}: {what} ({}{passed_over})",
                incomplete(info.incomplete)
            )?;
            for i in &info.interrupted {
                writeln!(out, "{}: interrupted: {}", i.file.display(), i.reason)?;
            }
            for f in &info.not_closed {
                writeln!(
                    out,
                    "{}: not closed (its capture stopped early or is still running)",
                    f.display()
                )?;
            }
        }
        Kind::SceneFile => match (info.interrupted.first(), info.not_closed.is_empty()) {
            (Some(i), _) => writeln!(out, "{path}: scene file, interrupted: {}", i.reason)?,
            (None, false) => writeln!(
                out,
                "{path}: scene file, incomplete (not closed: its capture stopped early or is \
                 still running)"
            )?,
            (None, true) if info.incomplete > 0 => writeln!(
                out,
                "{path}: scene file, incomplete (closed as complete, but damaged)"
            )?,
            (None, true) => writeln!(out, "{path}: scene file, complete")?,
        },
        Kind::Cloud => writeln!(
            out,
            "{path}: {} file, {} ({} dropped), metres",
            info.format,
            plural(info.points, "point", "points"),
            info.dropped
        )?,
    }
    for s in &info.stopped {
        writeln!(
            out,
            "{}: intact up to byte {}, then {}",
            s.file.display(),
            s.offset,
            s.reason
        )?;
    }
    for f in &info.flagged {
        let what: Vec<String> = f
            .conditions
            .iter()
            .map(|c| format!("{} in {} of {} scans", c.condition, c.scans, f.scans))
            .collect();
        writeln!(
            out,
            "{}: the scanner reported {}",
            f.file.display(),
            what.join(", ")
        )?;
    }
    if info.kind != Kind::Cloud {
        let scans = info.scans.unwrap_or(0);
        if scans == 0 {
            writeln!(out, "no scans, so no points")?;
        } else {
            writeln!(
                out,
                "{} (scan lines), {} ({} values dropped: no echo, dazzled or undecodable), metres",
                plural(scans, "scan", "scans"),
                plural(info.points, "point", "points"),
                info.dropped
            )?;
        }
        if !info.no_scans.is_empty() && (scans > 0 || info.no_scans.len() > 1) {
            let names: Vec<String> = info
                .no_scans
                .iter()
                .map(|p| p.display().to_string())
                .collect();
            writeln!(
                out,
                "{} without a scan: {}",
                plural(info.no_scans.len(), "scene", "scenes"),
                names.join(", ")
            )?;
        }
    } else if let Some(s) = info.scans {
        writeln!(out, "{} (scan lines)", plural(s, "scan", "scans"))?;
    }
    if let (Some(lo), Some(hi)) = (info.pitch_min_deg, info.pitch_max_deg) {
        writeln!(out, "pitch {lo:.2}° .. {hi:.2}°")?;
    }
    writeln!(out, "fields: {}", info.fields.join(" "))?;
    if let (Some(lo), Some(hi)) = (info.bbox_min, info.bbox_max) {
        writeln!(
            out,
            "bounding box: ({:.3}, {:.3}, {:.3}) .. ({:.3}, {:.3}, {:.3})",
            lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]
        )?;
    }
    if info.points > 0 {
        writeln!(out, "sensor origins: {}", info.origins)?;
    }
    Ok(out)
}

/// Runs `inspect`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let info = inspect(&args.path)?;
    let out = if args.json {
        format!("{}\n", serde_json::to_string_pretty(&info)?)
    } else {
        text(&info)?
    };
    tiltscan_protocol::stdout::emit(&out)?;
    Ok(ExitCode::SUCCESS)
}
