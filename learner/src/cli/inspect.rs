//! `tiltscan-learn inspect`: what a point-cloud file holds.
//!
//! PATH is a corpus directory (its `scenes/*.scan`, partial files included), one `.scan` file,
//! or a point-cloud file. The JSON keys `scenes`, `scans`, `points`, `pitch_min_deg`,
//! `pitch_max_deg` and `incomplete` (the number of incomplete scenes) describe scenes; for a
//! plain point-cloud file `scenes` and the pitch range are `null` and `incomplete` is 0, and
//! `scans` is the number of scan lines when the file is a range image (3DTK scans), else `null`.
//! `stopped` lists the scene files whose reading stopped at a torn or damaged record (file, byte
//! offset, reason).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use serde::Serialize;
use tiltscan_learner::io::{self, scene};

/// Arguments of `inspect`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A point-cloud file (.pcd, .ply, .xyz/.txt/.pts, 3DTK .3d).
    pub path: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Inspection {
    path: PathBuf,
    format: String,
    scenes: Option<usize>,
    scans: Option<usize>,
    points: usize,
    dropped: usize,
    pitch_min_deg: Option<f64>,
    pitch_max_deg: Option<f64>,
    incomplete: usize,
    /// Scenes whose reading stopped early: file, byte offset of the first unused record, why.
    stopped: Vec<Stopped>,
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
struct Stopped {
    file: PathBuf,
    offset: u64,
    reason: String,
}

/// What the scene files of a corpus (or one `.scan` file) hold, summed.
fn inspect_scenes(path: &Path, files: &[PathBuf]) -> anyhow::Result<Inspection> {
    let mut info = Inspection {
        path: path.to_path_buf(),
        format: "scene".into(),
        scenes: Some(files.len()),
        scans: Some(0),
        points: 0,
        dropped: 0,
        pitch_min_deg: None,
        pitch_max_deg: None,
        incomplete: 0,
        stopped: Vec::new(),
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
        if let Some((offset, reason)) = s.stopped {
            info.stopped.push(Stopped {
                file: f.clone(),
                offset,
                reason,
            });
        }
        info.origins += s.cloud.origins().len();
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
        format: imp.format.to_string(),
        scenes: None,
        scans,
        points: c.len(),
        dropped: imp.dropped,
        pitch_min_deg: None,
        pitch_max_deg: None,
        incomplete: 0,
        stopped: Vec::new(),
        units: "m",
        fields: imp.fields.clone(),
        origins: c.origins().len(),
        bbox_min: bbox.map(|b| b.0),
        bbox_max: bbox.map(|b| b.1),
        normals: c.normals().is_some(),
        colours: c.colours().is_some(),
        segments: c.segments().is_some(),
        labels: c.labels().is_some(),
    })
}

/// Runs `inspect`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let info = if args.path.is_dir() {
        inspect_scenes(&args.path, &scene::corpus_scene_files(&args.path)?)?
    } else if io::Format::from_path(&args.path) == Some(io::Format::Scene) {
        inspect_scenes(&args.path, std::slice::from_ref(&args.path))?
    } else {
        inspect_cloud(&args.path)?
    };
    let mut out = String::new();
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&info)?)?;
        super::segment::emit(&out)?;
        return Ok(ExitCode::SUCCESS);
    }
    writeln!(
        out,
        "{}: {} file, {} points ({} dropped), metres",
        info.path.display(),
        info.format,
        info.points,
        info.dropped
    )?;
    if let Some(n) = info.scenes {
        writeln!(out, "{n} scenes, {} incomplete", info.incomplete)?;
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
    if let Some(s) = info.scans {
        writeln!(out, "{s} scans (scan lines)")?;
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
    writeln!(out, "sensor origins: {}", info.origins)?;
    super::segment::emit(&out)?;
    Ok(ExitCode::SUCCESS)
}
