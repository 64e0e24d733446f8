//! `tiltscan-learn segment`: per scene of a corpus (or one file), background planes removed,
//! then segments, printed or as JSON.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use serde::Serialize;
use tiltscan_learner::background::{Crop, PlaneParams};
use tiltscan_learner::cloud::{self, Cloud};
use tiltscan_learner::io::{self, pcd::PcdEncoding, ply::PlyEncoding};
use tiltscan_learner::pipeline::{self, SceneParams, SceneSegments};
use tiltscan_learner::run;
use tiltscan_learner::segment::SegmentParams;
use tiltscan_protocol::errln;

use super::args::plural;

/// Background and segmentation options, shared with `features`.
#[derive(clap::Args, Debug, Clone)]
pub struct SegmentOptions {
    /// Number of largest planes (floor, walls, table) to remove by RANSAC.
    #[arg(long, default_value_t = 2)]
    pub planes: usize,
    /// RANSAC inlier distance in metres.
    #[arg(long, default_value_t = 0.02)]
    pub plane_threshold: f64,
    /// RANSAC samples per plane.
    #[arg(long, default_value_t = 100)]
    pub plane_iterations: usize,
    /// Refit-and-reselect rounds after RANSAC (PCL does 1).
    #[arg(long, default_value_t = 1)]
    pub plane_refinements: usize,
    /// Minimum gap between segments in metres (points closer join).
    #[arg(long, default_value_t = 0.02)]
    pub gap: f64,
    /// Smallest segment kept.
    #[arg(long, default_value_t = 100)]
    pub min_points: usize,
    /// Largest segment kept; larger ones are reported as oversized.
    #[arg(long, default_value_t = 25_000)]
    pub max_points: usize,
    /// Keep only points at least this far from their sensor origin (metres).
    #[arg(long)]
    pub min_range: Option<f64>,
    /// Keep only points at most this far from their sensor origin (metres).
    #[arg(long)]
    pub max_range: Option<f64>,
    /// Keep only points in the box `xmin,ymin,zmin,xmax,ymax,zmax` (metres): six numbers
    /// separated by commas, e.g. `--crop-box -1,-1,-2,1,1,-1` (or `--crop-box=-1,...`).
    #[arg(
        long,
        value_name = "XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX",
        value_parser = super::args::crop_box,
        allow_hyphen_values = true
    )]
    pub crop_box: Option<super::args::CropBox>,
    /// RANSAC seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl SegmentOptions {
    /// The validated per-scene parameters.
    pub fn scene_params(&self) -> anyhow::Result<SceneParams> {
        let mut crop = Crop::none();
        if self.min_range.is_some() || self.max_range.is_some() {
            let min = self.min_range.unwrap_or(0.0);
            crop = match self.max_range {
                Some(max) => crop.with_range(min, max)?,
                // No --max-range: the limit is not the user's to be shown.
                None => crop.with_range(min, f64::MAX).map_err(|_| {
                    anyhow::anyhow!("--min-range {min}: give a distance of 0 m or more")
                })?,
            };
        }
        if let Some(b) = &self.crop_box {
            crop = crop.with_box(b.min, b.max).context("--crop-box")?;
        }
        Ok(SceneParams {
            crop,
            planes: PlaneParams::new(self.planes, self.plane_threshold, self.plane_iterations)?
                .with_refinements(self.plane_refinements),
            segments: SegmentParams::new(self.gap, self.min_points, self.max_points)?,
        })
    }
}

/// Arguments of `segment`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A corpus directory (its scenes/*.scan; a scene file without an intact header, such as
    /// an empty .partial, is passed over with a warning), a .scan file or a point-cloud file
    /// (.pcd, .ply, .xyz/.txt/.pts, 3DTK .3d).
    pub path: PathBuf,
    #[command(flatten)]
    pub options: SegmentOptions,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Write the cloud with segment ids and colours (.ply binary, or .pcd binary; its folder
    /// created if missing); for a corpus, a directory that gets one PLY per scene. Checked
    /// before any work: another file name, or a file where the folder goes, is refused at once.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write ASCII instead of binary with --out.
    #[arg(long)]
    pub ascii: bool,
}

/// A removed plane, as reported.
#[derive(Serialize, Debug)]
pub struct PlaneReport {
    /// The scene it was removed from (0-based, in input order).
    pub scene: usize,
    /// Points removed with the plane.
    pub inliers: usize,
    /// Unit normal.
    pub normal: [f64; 3],
    /// Offset d of `normal · x + d = 0`.
    pub offset: f64,
}

/// A segment, as reported.
#[derive(Serialize, Debug)]
pub struct SegmentReport {
    /// The scene it belongs to (0-based, in input order).
    pub scene: usize,
    /// Segment id within its scene (oversized components get none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub id: Option<usize>,
    /// Number of points.
    pub points: usize,
    /// Mean position.
    pub centroid: [f64; 3],
    /// Bounding-box minimum.
    pub bbox_min: [f64; 3],
    /// Bounding-box maximum.
    pub bbox_max: [f64; 3],
}

/// One scene's totals, as reported.
#[derive(Serialize, Debug)]
pub struct SceneReport {
    /// The file read.
    pub file: PathBuf,
    /// Points read.
    pub input_points: usize,
    /// Points left after the crop.
    pub cropped_points: usize,
    /// Segments kept.
    pub segments: usize,
    /// Components below `--min-points` (count).
    pub undersized_components: usize,
    /// Points in those components.
    pub undersized_points: usize,
}

/// Everything `segment` reports: planes and segments of all scenes, each naming its scene.
#[derive(Serialize, Debug, Default)]
pub struct Report {
    /// The scenes, in input order (one for a single file).
    pub scenes: Vec<SceneReport>,
    /// The planes removed, scene by scene, in order.
    pub planes: Vec<PlaneReport>,
    /// Segments, scene by scene, largest first within a scene.
    pub segments: Vec<SegmentReport>,
    /// Components above `--max-points`.
    pub oversized: Vec<SegmentReport>,
}

fn describe(cloud: &Cloud, indices: &[usize], scene: usize, id: Option<usize>) -> SegmentReport {
    let pts: Vec<[f64; 3]> = indices.iter().map(|&i| cloud.positions()[i]).collect();
    let (lo, hi) = cloud::bounding_box(&pts).unwrap_or(([0.0; 3], [0.0; 3]));
    SegmentReport {
        scene,
        id,
        points: indices.len(),
        centroid: cloud::centroid(&pts).unwrap_or([0.0; 3]),
        bbox_min: lo,
        bbox_max: hi,
    }
}

impl Report {
    /// Adds scene number `scene`, read from `file`.
    pub fn add_scene(&mut self, file: &Path, cloud: &Cloud, seg: &SceneSegments) {
        let scene = self.scenes.len();
        let s = &seg.segmentation;
        self.scenes.push(SceneReport {
            file: file.to_path_buf(),
            input_points: cloud.len(),
            cropped_points: seg.cropped_points,
            segments: s.segments.len(),
            undersized_components: s.undersized_components,
            undersized_points: s.undersized_points,
        });
        self.planes.extend(seg.planes.iter().map(|p| PlaneReport {
            scene,
            inliers: p.inliers,
            normal: p.normal,
            offset: p.offset,
        }));
        self.segments.extend(
            s.segments
                .iter()
                .enumerate()
                .map(|(id, m)| describe(cloud, m, scene, Some(id))),
        );
        self.oversized
            .extend(s.oversized.iter().map(|m| describe(cloud, m, scene, None)));
    }
}

/// Where `--out` (or `--cloud-out`) puts scene `file`'s cloud: `out` itself for a single
/// input, else `out/<file name up to its first dot>.ply`.
pub fn export_path(out: &Path, file: &Path, corpus: bool) -> PathBuf {
    if !corpus {
        return out.to_path_buf();
    }
    let name = file.file_name().and_then(|n| n.to_str()).unwrap_or("scene");
    let stem = name.split('.').next().unwrap_or(name);
    out.join(format!("{stem}.ply"))
}

/// Whether `path` is read as a corpus of several scenes (a directory).
pub fn is_corpus(path: &Path) -> bool {
    path.is_dir()
}

/// Checks, before any work, where `flag` (`--out`, `--cloud-out`) puts the labelled clouds:
/// for a corpus a folder that can be written (or created), for one input a `.ply` or `.pcd`
/// file name, not a folder, in a folder that can be written (or created). So a mistyped path
/// fails at once, not after the computing; nothing is created here.
pub fn check_export(flag: &str, path: &Path, corpus: bool) -> anyhow::Result<()> {
    if corpus {
        if path.is_file() {
            anyhow::bail!(
                "{flag} {}: is a file; for a corpus {flag} is the folder that gets one PLY per \
                 scene",
                path.display()
            );
        }
        return run::check_writable(path).context(flag.to_owned());
    }
    if path.is_dir() {
        anyhow::bail!(
            "{flag} {}: is a folder; for one input give the file to write, ending in .ply or .pcd",
            path.display()
        );
    }
    if !matches!(
        io::Format::from_path(path),
        Some(io::Format::Ply | io::Format::Pcd)
    ) {
        anyhow::bail!(
            "{flag} {}: give a file name ending in .ply or .pcd",
            path.display()
        );
    }
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => {
            run::check_writable(dir).with_context(|| format!("{flag} {}", path.display()))
        }
        _ => Ok(()),
    }
}

/// Writes `cloud` to `path` as PLY or PCD by extension, creating the folder it goes in.
pub fn export(path: &Path, cloud: &Cloud, ascii: bool) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    match io::Format::from_path(path) {
        Some(io::Format::Ply) => io::ply::write(
            path,
            cloud,
            if ascii {
                PlyEncoding::Ascii
            } else {
                PlyEncoding::BinaryLittleEndian
            },
        )?,
        Some(io::Format::Pcd) => io::pcd::write(
            path,
            cloud,
            if ascii {
                PcdEncoding::Ascii
            } else {
                PcdEncoding::Binary
            },
        )?,
        _ => anyhow::bail!("{}: export needs a .ply or .pcd file name", path.display()),
    }
    Ok(())
}

fn fmt3(v: [f64; 3]) -> String {
    format!("({:.3}, {:.3}, {:.3})", v[0], v[1], v[2])
}

fn print_segment(out: &mut String, s: &SegmentReport) -> std::fmt::Result {
    let id = s.id.map_or_else(|| "-".to_string(), |i| i.to_string());
    writeln!(
        out,
        "  {id:>4} {:>8}  centroid {}  box {} .. {}",
        s.points,
        fmt3(s.centroid),
        fmt3(s.bbox_min),
        fmt3(s.bbox_max)
    )
}

/// Runs `segment`.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let params = args.options.scene_params()?;
    let corpus = is_corpus(&args.path);
    if let Some(out) = &args.out {
        check_export("--out", out, corpus)?;
    }
    let found = pipeline::input_scenes(&args.path)?;
    for warning in found.warnings() {
        errln!("warning: {warning}");
    }
    let files = found.files;
    if let (true, Some(dir)) = (corpus, &args.out) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut report = Report::default();
    for (k, file) in files.iter().enumerate() {
        let mut cloud = io::read(file)?.cloud;
        let seg = pipeline::scene_segments(
            &cloud,
            &params,
            &mut pipeline::scene_rng(args.options.seed, k),
        )
        .with_context(|| format!("segmenting {}", file.display()))?;
        report.add_scene(file, &cloud, &seg);
        if let Some(out) = &args.out {
            let path = export_path(out, file, corpus);
            cloud.set_segments(seg.segmentation.segment_of(cloud.len()))?;
            export(&path, &cloud, args.ascii)
                .with_context(|| format!("exporting {}", path.display()))?;
        }
    }
    let mut out = String::new();
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)?;
        tiltscan_protocol::stdout::emit(&out)?;
        return Ok(ExitCode::SUCCESS);
    }
    if files.is_empty() {
        writeln!(out, "{}: no scene files", args.path.display())?;
    }
    for (k, s) in report.scenes.iter().enumerate() {
        writeln!(
            out,
            "{}: {}, {} after crop",
            s.file.display(),
            plural(s.input_points, "point", "points"),
            s.cropped_points
        )?;
        for (i, p) in report.planes.iter().filter(|p| p.scene == k).enumerate() {
            writeln!(
                out,
                "plane {i}: {} inliers, normal {}",
                p.inliers,
                fmt3(p.normal)
            )?;
        }
        writeln!(
            out,
            "{} (id, points, centroid, bounding box):",
            plural(s.segments, "segment", "segments")
        )?;
        for seg in report.segments.iter().filter(|g| g.scene == k) {
            print_segment(&mut out, seg)?;
        }
        let over: Vec<_> = report.oversized.iter().filter(|g| g.scene == k).collect();
        if !over.is_empty() {
            writeln!(
                out,
                "{} above --max-points:",
                plural(over.len(), "component", "components")
            )?;
            for seg in over {
                print_segment(&mut out, seg)?;
            }
        }
        writeln!(
            out,
            "{} below --min-points ({}) dropped",
            plural(s.undersized_components, "component", "components"),
            plural(s.undersized_points, "point", "points")
        )?;
    }
    tiltscan_protocol::stdout::emit(&out)?;
    Ok(ExitCode::SUCCESS)
}
