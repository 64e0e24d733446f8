//! Scene files (`.scan`) and corpus directories into clouds, with the shared sensor geometry of
//! `tiltscan_protocol::scene::geometry`.
//!
//! Every raw value word is split into range and flags with the scene's measuring mode; special
//! codes (no echo, dazzling, ...) are dropped and counted. The pitch of a value: for a
//! step-and-scan capture, the scan's settled pitch; for a continuous sweep, the hinge samples
//! saved with the scan interpolated linearly at the time the value's own mirror turn was
//! measured (merged 0.5° and 0.25° scans hold 2 or 4 turns), clamped to the samples' span, or
//! the scan's assigned pitch when it has fewer than two samples. Each point keeps
//! `[scan sequence, value index]` and the mirror centre it was seen from (one origin per
//! distinct pitch).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use tiltscan_protocol::corpus::{SCENES_DIR, SceneFileName, parse_scene_file_name};
use tiltscan_protocol::scene::{
    HeaderDamage, PitchSample, ScanRecord, Scene, SceneError, SceneOutcome, SceneReader, Strategy,
    Tail, read_scene,
};
use tiltscan_protocol::sick::{Condition, MeasuringMode, Range, StatusByte};

use super::{Format, Import, Location, ReadError};
use crate::cloud::{Cloud, CloudError};

/// A scene as a cloud, with what it held.
#[derive(Debug, Clone)]
pub struct SceneCloud {
    /// The points of every valid value.
    pub cloud: Cloud,
    /// Values that were special codes (no echo, dazzling, ...) or undecodable.
    pub dropped: usize,
    /// The number of scans.
    pub scans: usize,
    /// The smallest and largest pitch used, in radians (calibration offset included), or
    /// `None` without scans.
    pub pitch_range_rad: Option<(f64, f64)>,
    /// Whether the scene file is whole (closed as complete, nothing torn).
    pub complete: bool,
    /// Where and why reading stopped before the end of the file (a torn or damaged record):
    /// the byte offset of the first record not used, and the reason. Everything before it is
    /// intact and used.
    pub stopped: Option<(u64, String)>,
    /// Whether the file holds the footer that closes a scene (a `.partial` file still being
    /// written, or one a crash left, does not).
    pub closed: bool,
    /// Why the capture stopped early, when the scene was closed as interrupted (its footer's
    /// reason: "stopped by request", an emergency stop, a cable pulled, ...).
    pub interrupted: Option<String>,
    /// What the scanner's status bytes reported beyond normal operation (a polluted front
    /// screen, implausible values, a warning or error level: [`StatusByte::conditions`]), each
    /// with the number of scans it was on, in [`Condition`] order. Their points are in the
    /// cloud all the same.
    pub conditions: Vec<(Condition, usize)>,
}

/// Linear interpolation of the hinge samples at `t_ns`, clamped to their span.
fn interpolate(samples: &[PitchSample], t_ns: u64) -> Option<f64> {
    let first = samples.first()?;
    let last = samples.last()?;
    if samples.len() < 2 {
        return None;
    }
    if t_ns <= first.monotonic_ns {
        return Some(first.pitch_rad);
    }
    if t_ns >= last.monotonic_ns {
        return Some(last.pitch_rad);
    }
    let k = samples.partition_point(|s| s.monotonic_ns <= t_ns);
    let (a, b) = (samples[k - 1], samples[k]);
    let span = (b.monotonic_ns - a.monotonic_ns) as f64;
    if span <= 0.0 {
        return Some(a.pitch_rad);
    }
    let f = (t_ns - a.monotonic_ns) as f64 / span;
    Some(a.pitch_rad + f * (b.pitch_rad - a.pitch_rad))
}

/// The hinge samples of `scan` in time order, as [`value_pitch`] interpolates them: sorted once
/// per scan (a scan may hold as many values and samples as a 4 MiB record fits, and sorting
/// per value made that hours of work).
fn sorted_samples(scene: &Scene, scan: &ScanRecord) -> Vec<PitchSample> {
    match scene.header.capture.strategy {
        Strategy::StepAndScan => Vec::new(),
        Strategy::ContinuousSweep => {
            let mut samples = scan.pitch_samples.clone();
            samples.sort_by_key(|s| s.monotonic_ns);
            samples
        }
    }
}

/// The hinge reading for value `index` of `scan`, whose samples [`sorted_samples`] gave.
fn value_pitch(scene: &Scene, scan: &ScanRecord, samples: &[PitchSample], index: u16) -> f64 {
    match scene.header.capture.strategy {
        Strategy::StepAndScan => scan.pitch_rad,
        Strategy::ContinuousSweep => {
            let t = scan.value_time_ns(index, scene.header.scanner.mirror_turn_ns);
            interpolate(samples, t).unwrap_or(scan.pitch_rad)
        }
    }
}

/// Turns a scene into points.
pub fn scene_cloud(scene: &Scene) -> Result<SceneCloud, CloudError> {
    let cal = scene.header.calibration;
    let mode = MeasuringMode::from_code(scene.header.scanner.measuring_mode);
    let mut positions = Vec::new();
    let mut origin_of = Vec::new();
    let mut index = Vec::new();
    let mut origins: Vec<[f64; 3]> = Vec::new();
    let mut origin_ids: HashMap<u64, u32> = HashMap::new();
    let mut dropped = 0;
    let mut pitch_range: Option<(f64, f64)> = None;
    let mut conditions: std::collections::BTreeMap<Condition, usize> = Default::default();
    for scan in &scene.scans {
        for c in StatusByte(scan.status).conditions() {
            *conditions.entry(c).or_default() += 1;
        }
        let metres = scan.units.metres();
        let samples = sorted_samples(scene, scan);
        for (i, &raw) in scan.ranges.iter().enumerate() {
            let Ok(i16) = u16::try_from(i) else {
                dropped += 1;
                continue;
            };
            let distance = match mode.decode_value(raw) {
                Ok(m) => match m.range {
                    Range::Distance(d) => f64::from(d) * metres,
                    _ => {
                        dropped += 1;
                        continue;
                    }
                },
                Err(_) => {
                    dropped += 1;
                    continue;
                }
            };
            let pitch = value_pitch(scene, scan, &samples, i16);
            if !pitch.is_finite() {
                dropped += 1;
                continue;
            }
            let used = pitch + cal.pitch_offset_rad;
            pitch_range = Some(match pitch_range {
                None => (used, used),
                Some((lo, hi)) => (lo.min(used), hi.max(used)),
            });
            let theta = scan.field.angle_rad(i16);
            let p = cal.point(pitch, theta, distance);
            if !p.iter().all(|c| c.is_finite()) {
                dropped += 1;
                continue;
            }
            let next = origins.len();
            let id = *origin_ids.entry(pitch.to_bits()).or_insert_with(|| {
                origins.push(cal.sensor_origin(pitch));
                u32::try_from(next).unwrap_or(u32::MAX)
            });
            positions.push(p);
            origin_of.push(id);
            index.push([scan.sequence, u32::from(i16)]);
        }
    }
    if origins.is_empty() {
        origins.push(cal.sensor_origin(0.0));
    }
    let mut cloud = Cloud::with_origins(positions, origins, origin_of)?;
    cloud.set_scan_beam(index)?;
    Ok(SceneCloud {
        cloud,
        dropped,
        scans: scene.scans.len(),
        pitch_range_rad: pitch_range,
        complete: scene.is_complete(),
        stopped: match &scene.tail {
            Tail::Clean => None,
            Tail::Truncated { offset, reason } => Some((*offset, reason.to_string())),
        },
        closed: scene.footer.is_some(),
        interrupted: scene.footer.as_ref().and_then(|f| match &f.outcome {
            SceneOutcome::Complete => None,
            SceneOutcome::Interrupted { reason } => Some(reason.clone()),
        }),
        conditions: conditions.into_iter().collect(),
    })
}

/// Where a scene file is damaged or cut off. A scene closed as interrupted (a capture stopped
/// early, with a footer saying so) is not damaged: its scans are all there.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// The byte offset of the damage: the first record that could not be used, or the end of
    /// the file when only the footer is missing. Everything before it is intact and used.
    pub offset: u64,
    /// Why reading stopped there.
    pub reason: String,
}

/// Why a file without its footer (and nothing torn) is damage.
pub const NO_FOOTER: &str = "the file ends without the footer that closes a scene (cut off, or a \
                             capture still writing it)";

/// A scene file as read: its cloud, and whether the file is damaged.
#[derive(Debug, Clone)]
pub struct SceneFile {
    /// The scene's points and what it held.
    pub scene: SceneCloud,
    /// Where the file is damaged or cut off: a torn or corrupt record (the
    /// [`SceneCloud::stopped`] one), or a file that ends at a record boundary without a footer.
    /// `None` for a whole file, also when it was closed as interrupted.
    pub damage: Option<Damage>,
    /// CRC-32 of the file's bytes: tells another capture from this one.
    pub checksum: u32,
}

/// The damage of a scene read from a file of `len` bytes.
fn damage(scene: &Scene, len: u64) -> Option<Damage> {
    match &scene.tail {
        Tail::Truncated { offset, reason } => Some(Damage {
            offset: *offset,
            reason: reason.to_string(),
        }),
        // A clean tail ends at the end of the file, after the last intact record.
        Tail::Clean if scene.footer.is_none() => Some(Damage {
            offset: len,
            reason: NO_FOOTER.to_owned(),
        }),
        Tail::Clean => None,
    }
}

/// Reads a `.scan` file. A torn tail is not an error: the intact scans are used and
/// [`SceneCloud::complete`] is false.
pub fn read(path: &Path) -> Result<SceneCloud, ReadError> {
    Ok(read_file(path)?.scene)
}

/// [`read`], also saying where the file is damaged ([`SceneFile::damage`]).
pub fn read_file(path: &Path) -> Result<SceneFile, ReadError> {
    let bytes = super::read_bytes(path)?;
    let scene = read_scene(bytes.as_slice()).map_err(|e| {
        let location = match &e {
            SceneError::BadMagic => Location::Byte(0),
            SceneError::BadHeader { offset, .. } | SceneError::Io { offset, .. } => {
                Location::Byte(*offset)
            }
            _ => Location::Header,
        };
        ReadError::malformed(path, location, e.to_string())
    })?;
    Ok(SceneFile {
        scene: scene_cloud(&scene).map_err(|e| ReadError::cloud(path, e))?,
        damage: damage(&scene, bytes.len() as u64),
        checksum: crc32fast::hash(&bytes),
    })
}

/// A scene read as an [`Import`] (for [`super::read`]).
pub(crate) fn import(path: &Path) -> Result<Import, ReadError> {
    let s = read(path)?;
    Ok(Import {
        cloud: s.cloud,
        format: Format::Scene,
        dropped: s.dropped,
        fields: vec!["range".into(), "pitch".into()],
    })
}

/// The scene files of a corpus directory ([`corpus_scenes`]).
pub fn corpus_scene_files(dir: &Path) -> Result<Vec<PathBuf>, ReadError> {
    Ok(corpus_scenes(dir)?.files)
}

/// The scene files of a corpus folder, as [`corpus_scenes`] finds them.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CorpusScenes {
    /// The scene files, in scene order.
    pub files: Vec<PathBuf>,
    /// Partial files passed over because the closed file of the same scene is there: each as
    /// `(partial, closed)`.
    pub superseded: Vec<(PathBuf, PathBuf)>,
    /// Scene files passed over because they have no intact header, so no scans to use (an
    /// empty `.partial` a full disk or a crash left as its scene started, one cut off inside
    /// its header): [`headerless`]. In scene order.
    pub headerless: Vec<Headerless>,
}

impl CorpusScenes {
    /// One warning line per file passed over: partial files beside the closed file of their
    /// scene ([`passed_over_warning`]), then files without an intact header
    /// ([`Headerless::warning`]).
    pub fn warnings(&self) -> Vec<String> {
        self.superseded
            .iter()
            .map(|(partial, closed)| passed_over_warning(partial, closed))
            .chain(self.headerless.iter().map(Headerless::warning))
            .collect()
    }
}

/// A scene file of a corpus passed over because it has no intact header: without the header
/// (the scanner's geometry and calibration) none of its scans can be used, so it holds nothing
/// to read. All a crash or a full disk can leave as a scene starts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Headerless {
    /// The file.
    pub path: PathBuf,
    /// Where it is damaged or cut off (byte 0 for an empty file).
    pub damage: Damage,
}

impl Headerless {
    /// The warning that the file is passed over: the file, the byte offset and why, in the
    /// words of the damaged-scene warnings.
    pub fn warning(&self) -> String {
        format!(
            "{}: passed over: damaged at byte {}: {}; without an intact header it has no scans \
             to use",
            self.path.display(),
            self.damage.offset,
            self.damage.reason
        )
    }
}

/// Why an empty scene file is passed over.
pub const EMPTY_FILE: &str = "the file is empty (a full disk, or a crash as its scene started)";

/// Why a scene file of only zero bytes is passed over.
pub const ZERO_FILE: &str = "the file holds only zero bytes (its first writes never reached the \
                             disk: a crash as its scene started)";

/// Why a scene file cut off inside its magic bytes is passed over.
pub const TORN_MAGIC: &str = "the file ends inside its magic bytes (torn write)";

/// Whether the scene file at `path` has no intact header, and if so where and why: its start
/// shows damage a crash or a full disk can leave ([`SceneReader::open`], every kind of
/// [`HeaderDamage`]): it is empty, cut off inside its magic bytes, holds only zero bytes (what
/// some file systems leave of a file whose writes a crash lost), or has the magic bytes but no
/// valid header record after them (cut off inside it, a bad checksum or record length: blocks a
/// crash lost). `None` for a file with an intact header, and for one that is no scene file at
/// all (other magic bytes with real content), an unsupported version, a header record that
/// passed its checksum but does not decode or is out of its place (not a crash's doing), or a
/// file that cannot be read: reading the file says what is wrong with those.
///
/// Reads the preamble and the header record only (and, for a file that starts with a zero
/// byte where the magic should be, until a byte that is not zero).
pub fn headerless(path: &Path) -> Option<Damage> {
    let file = std::fs::File::open(path).ok()?;
    let damage = SceneReader::open(std::io::BufReader::new(file))
        .err()?
        .damage?;
    let reason = match damage {
        HeaderDamage::Empty => EMPTY_FILE.to_owned(),
        HeaderDamage::TornMagic => TORN_MAGIC.to_owned(),
        HeaderDamage::Zeros => ZERO_FILE.to_owned(),
        // In the reader's words.
        HeaderDamage::TornVersion
        | HeaderDamage::TornRecord
        | HeaderDamage::BadCrc
        | HeaderDamage::BadLength(_) => format!("no valid header record: {damage}"),
    };
    Some(Damage {
        offset: damage.offset(),
        reason,
    })
}

/// The warning that the partial file `partial` is not read because `closed`, the closed file of
/// the same scene, is.
pub fn passed_over_warning(partial: &Path, closed: &Path) -> String {
    format!(
        "{}: passed over: the closed file of the same scene, {}, is read instead",
        partial.display(),
        closed.display()
    )
}

/// The scene files of a corpus directory: in `DIR/scenes/`, the files named as `tiltscand`
/// names scenes (`NNNNNN.scan`, six digits or more, or `NNNNNN.scan.partial`, one still being
/// written or left by a crash; [`tiltscan_protocol::corpus::parse_scene_file_name`]), in scene
/// order. Other names, such as `._000001.scan` (a macOS resource fork) or `notes.scan`, are not
/// scenes. When a scene has both files, the closed one is read and the partial one passed over
/// (in [`CorpusScenes::superseded`]). A file without an intact header ([`headerless`]: an
/// empty `.partial`, one cut off inside its header) is passed over too (in
/// [`CorpusScenes::headerless`]); a corpus whose every scene file is passed over so is an error
/// naming them ([`ReadError::NoSceneLeft`]), as there is nothing to read.
pub fn corpus_scenes(dir: &Path) -> Result<CorpusScenes, ReadError> {
    let scenes = dir.join(SCENES_DIR);
    if dir.is_dir() && !scenes.exists() {
        return Err(ReadError::NotCorpus {
            path: dir.to_path_buf(),
        });
    }
    let io_err = |source| ReadError::Io {
        path: scenes.clone(),
        source,
    };
    let mut by_scene: std::collections::BTreeMap<u64, (Option<PathBuf>, Option<PathBuf>)> =
        std::collections::BTreeMap::new();
    for entry in std::fs::read_dir(&scenes).map_err(io_err)? {
        let Ok(entry) = entry else { continue };
        let path = entry.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        match parse_scene_file_name(name) {
            Some(SceneFileName::Closed(n)) => by_scene.entry(n).or_default().0 = Some(path),
            Some(SceneFileName::Partial(n)) => by_scene.entry(n).or_default().1 = Some(path),
            None => {}
        }
    }
    let mut found = CorpusScenes::default();
    for (closed, partial) in by_scene.into_values() {
        match (closed, partial) {
            (Some(closed), Some(partial)) => {
                found.files.push(closed.clone());
                found.superseded.push((partial, closed));
            }
            (Some(file), None) | (None, Some(file)) => found.files.push(file),
            (None, None) => {}
        }
    }
    found.pass_over_headerless(&scenes)?;
    Ok(found)
}

/// "`dir`: not a corpus folder", and what to give instead when it holds scene files (the
/// corpus folder of a `scenes/` folder, or where a corpus keeps them): the message of every
/// refusal of a folder as a corpus.
pub fn not_a_corpus(dir: &Path) -> String {
    format!(
        "{}: not a corpus folder (no scenes/ folder in it){}",
        dir.display(),
        corpus_hint(dir)
    )
}

/// What to add to "`dir`: not a corpus folder" when `dir` holds scene files itself (it is a
/// corpus's `scenes/` folder, or a folder of scans): its corpus folder, or how to give its
/// files. Empty otherwise.
fn corpus_hint(dir: &Path) -> String {
    let holds_scenes = std::fs::read_dir(dir).is_ok_and(|entries| {
        entries.flatten().any(|e| {
            e.file_name()
                .to_str()
                .is_some_and(|n| parse_scene_file_name(n).is_some())
        })
    });
    if !holds_scenes {
        return String::new();
    }
    match dir.parent() {
        Some(parent) if dir.file_name().is_some_and(|n| n == SCENES_DIR) => {
            let parent = if parent.as_os_str().is_empty() {
                Path::new(".")
            } else {
                parent
            };
            format!(
                "; it is a corpus's scenes/ folder: give the corpus folder, {}",
                parent.display()
            )
        }
        _ => "; it holds scene files, which a corpus folder holds in its scenes/ folder".to_owned(),
    }
}

impl CorpusScenes {
    /// Moves the files without an intact header ([`headerless`]) from [`CorpusScenes::files`]
    /// to [`CorpusScenes::headerless`], keeping the order. Fails when that leaves no file
    /// while some were passed over ([`ReadError::NoSceneLeft`], naming `dir`, the folder they
    /// are in).
    pub fn pass_over_headerless(&mut self, dir: &Path) -> Result<(), ReadError> {
        for path in std::mem::take(&mut self.files) {
            match headerless(&path) {
                Some(damage) => self.headerless.push(Headerless { path, damage }),
                None => self.files.push(path),
            }
        }
        if self.files.is_empty() && !self.headerless.is_empty() {
            return Err(ReadError::NoSceneLeft {
                path: dir.to_path_buf(),
                passed_over: self
                    .headerless
                    .iter()
                    .map(|h| {
                        format!(
                            "{}: damaged at byte {}: {}",
                            h.path.display(),
                            h.damage.offset,
                            h.damage.reason
                        )
                    })
                    .collect(),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_is_linear_and_clamped() {
        let s = [
            PitchSample {
                monotonic_ns: 100,
                pitch_rad: 0.0,
            },
            PitchSample {
                monotonic_ns: 200,
                pitch_rad: 1.0,
            },
        ];
        assert_eq!(interpolate(&s, 150), Some(0.5));
        assert_eq!(interpolate(&s, 50), Some(0.0));
        assert_eq!(interpolate(&s, 900), Some(1.0));
        assert_eq!(interpolate(&s[..1], 150), None);
    }

    #[test]
    fn only_numbered_scene_files_are_scenes_and_a_closed_one_beats_its_partial() {
        let dir = tempfile::tempdir().unwrap();
        let scenes = dir.path().join(SCENES_DIR);
        std::fs::create_dir_all(&scenes).unwrap();
        for name in [
            "._000001.scan",
            "000002.scan",
            "000002.scan.partial",
            "000003.scan.partial",
            "notes.scan",
            "12.scan",
            "000004.scan.bak",
            "000005.SCAN",
        ] {
            std::fs::write(scenes.join(name), b"x").unwrap();
        }
        let files = corpus_scene_files(dir.path()).unwrap();
        let names: Vec<&str> = files
            .iter()
            .filter_map(|p| p.file_name()?.to_str())
            .collect();
        assert_eq!(names, ["000002.scan", "000003.scan.partial"]);
        let found = corpus_scenes(dir.path()).unwrap();
        assert_eq!(
            found.superseded,
            [(
                scenes.join("000002.scan.partial"),
                scenes.join("000002.scan")
            )]
        );
    }
}
