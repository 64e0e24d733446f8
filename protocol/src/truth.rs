//! Ground truth of a simulated capture: `truth/NNNNNN.json` beside `scenes/NNNNNN.scan`.
//!
//! The simulator knows what every beam hit; it writes, per scene, the objects of the world
//! (name, class, whether it is background such as the floor or a wall) and, per scan of the
//! scene file, the object each value measured. The learner reads it to label segments with
//! the class most of their points belong to, and to score itself.
//!
//! The file is JSON so that other tools can read it; scans are matched to the scene file by
//! their `sequence`.

use std::path::Path;

use serde::{Deserialize, Serialize};

/// The `format` value of a truth file.
pub const TRUTH_FORMAT: &str = "tiltscan-truth";
/// The truth file version this crate writes and reads.
pub const TRUTH_VERSION: u32 = 1;
/// Classes the simulator gives to the room rather than to objects.
pub const BACKGROUND_CLASSES: [&str; 2] = ["floor", "wall"];

/// The truth file of scene `n`.
pub fn truth_file_name(n: u64) -> String {
    format!("{n:06}.json")
}

/// The ground truth of one scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneTruth {
    /// Always [`TRUTH_FORMAT`].
    pub format: String,
    /// [`TRUTH_VERSION`] when written by this crate.
    pub version: u32,
    /// The world's name.
    pub world: String,
    /// The world file it was loaded from, if any.
    pub world_file: Option<String>,
    /// The seed the world was instantiated with.
    pub seed: u64,
    /// Every object of the world; a value's object is an index into this list.
    pub objects: Vec<TruthObject>,
    /// The scans of the scene file, in file order.
    pub scans: Vec<ScanLabels>,
}

/// One object of the world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthObject {
    /// Instance name, unique in the world.
    pub name: String,
    /// Class label (`box`, `human`, ... or `floor`, `wall`).
    pub class: String,
    /// True for the room (floor, walls): what background removal should take away.
    pub background: bool,
}

/// What each value of one scan measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanLabels {
    /// The scan's `sequence` in the scene file.
    pub sequence: u32,
    /// Per value, the index of the object hit, `None` for no echo.
    pub objects: Vec<Option<u32>>,
}

/// Why a truth file could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TruthError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Not JSON of the expected shape.
    #[error("{path}: line {line}, column {column}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What was wrong.
        message: String,
    },
    /// Another format or a version this crate does not read.
    #[error(
        "{path}: format {format:?} version {version}, expected {TRUTH_FORMAT:?} version {TRUTH_VERSION}"
    )]
    Version {
        /// The file.
        path: String,
        /// Its `format`.
        format: String,
        /// Its `version`.
        version: u32,
    },
    /// A value names an object the file does not list.
    #[error("{path}: scan {sequence}, value {value}: object {object} of {objects}")]
    UnknownObject {
        /// The file.
        path: String,
        /// The scan's sequence.
        sequence: u32,
        /// The value's index.
        value: usize,
        /// The object index given.
        object: u32,
        /// How many objects the file lists.
        objects: usize,
    },
}

impl SceneTruth {
    /// A truth with no scans yet.
    pub fn new(
        world: String,
        world_file: Option<String>,
        seed: u64,
        objects: Vec<TruthObject>,
    ) -> Self {
        Self {
            format: TRUTH_FORMAT.to_owned(),
            version: TRUTH_VERSION,
            world,
            world_file,
            seed,
            objects,
            scans: Vec::new(),
        }
    }

    /// The labels of the scan with this sequence.
    pub fn scan(&self, sequence: u32) -> Option<&ScanLabels> {
        // Scans are written in sequence order, so the index is usually the sequence itself.
        match self.scans.get(sequence as usize) {
            Some(s) if s.sequence == sequence => Some(s),
            _ => self.scans.iter().find(|s| s.sequence == sequence),
        }
    }

    /// Parses and checks a truth file's text.
    pub fn from_json(text: &str, path: &Path) -> Result<Self, TruthError> {
        let shown = path.display().to_string();
        let truth: SceneTruth = serde_json::from_str(text).map_err(|e| TruthError::Parse {
            path: shown.clone(),
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        })?;
        if truth.format != TRUTH_FORMAT || truth.version != TRUTH_VERSION {
            return Err(TruthError::Version {
                path: shown,
                format: truth.format,
                version: truth.version,
            });
        }
        for scan in &truth.scans {
            for (value, object) in scan.objects.iter().enumerate() {
                if let Some(o) = *object
                    && o as usize >= truth.objects.len()
                {
                    return Err(TruthError::UnknownObject {
                        path: shown,
                        sequence: scan.sequence,
                        value,
                        object: o,
                        objects: truth.objects.len(),
                    });
                }
            }
        }
        Ok(truth)
    }

    /// Reads and checks a truth file.
    pub fn read(path: &Path) -> Result<Self, TruthError> {
        let text = std::fs::read_to_string(path).map_err(|source| TruthError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_json(&text, path)
    }

    /// Writes the file (compact JSON; a scene's labels are large).
    pub fn write(&self, path: &Path) -> Result<(), TruthError> {
        let io = |source| TruthError::Io {
            path: path.display().to_string(),
            source,
        };
        let text = serde_json::to_string(self).map_err(|e| io(std::io::Error::other(e)))?;
        std::fs::write(path, text).map_err(io)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> SceneTruth {
        let mut t = SceneTruth::new(
            "w".into(),
            Some("w.toml".into()),
            3,
            vec![
                TruthObject {
                    name: "floor".into(),
                    class: "floor".into(),
                    background: true,
                },
                TruthObject {
                    name: "box-1".into(),
                    class: "box".into(),
                    background: false,
                },
            ],
        );
        t.scans.push(ScanLabels {
            sequence: 0,
            objects: vec![None, Some(0), Some(1)],
        });
        t.scans.push(ScanLabels {
            sequence: 2,
            objects: vec![Some(1)],
        });
        t
    }

    #[test]
    fn round_trips_and_finds_scans() {
        let t = sample();
        let text = serde_json::to_string(&t).unwrap();
        let back = SceneTruth::from_json(&text, Path::new("t.json")).unwrap();
        assert_eq!(back, t);
        assert_eq!(back.scan(2).unwrap().objects, vec![Some(1)]);
        assert!(back.scan(1).is_none());
        assert_eq!(truth_file_name(7), "000007.json");
    }

    #[test]
    fn refuses_unknown_objects_versions_and_bad_json() {
        let mut t = sample();
        t.scans[1].objects[0] = Some(5);
        let text = serde_json::to_string(&t).unwrap();
        let e = SceneTruth::from_json(&text, Path::new("t.json")).unwrap_err();
        assert_eq!(e.to_string(), "t.json: scan 2, value 0: object 5 of 2");

        let mut t = sample();
        t.version = 9;
        let text = serde_json::to_string(&t).unwrap();
        let e = SceneTruth::from_json(&text, Path::new("t.json")).unwrap_err();
        assert!(e.to_string().contains("version 9"), "{e}");

        let e = SceneTruth::from_json("{\"format\":\n 3}", Path::new("t.json")).unwrap_err();
        assert!(e.to_string().starts_with("t.json: line 2, column"), "{e}");
    }
}
