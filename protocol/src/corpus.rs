//! The layout of a corpus directory, and its `corpus.toml`.
//!
//! ```text
//! CORPUS/
//!   corpus.toml            what captured it: scanner, hinge, capture settings, calibration
//!   scenes/000000.scan     one file per scene (see [`crate::scene`])
//!   scenes/000001.scan.partial   the scene being written (or left by a crash)
//!   corpus.lock            locked by the one process writing the corpus (its pid inside)
//!   truth/                 ground truth of simulated captures (optional)
//!   labels.csv             hand labels (optional)
//! ```
//!
//! Only names and bytes live here; the daemon's store does the file-system work.

use serde::{Deserialize, Serialize};

use crate::scene::{Calibration, CaptureSettings, HingeInfo, ScannerInfo};

/// The corpus description file.
pub const CORPUS_FILE: &str = "corpus.toml";
/// The lock file of the process writing the corpus (an advisory `flock`; the file may stay
/// after the writer is gone, the lock does not).
pub const LOCK_FILE: &str = "corpus.lock";
/// The folder of scene files.
pub const SCENES_DIR: &str = "scenes";
/// The folder of ground truth written by the simulator.
pub const TRUTH_DIR: &str = "truth";
/// The optional hand-label file.
pub const LABELS_FILE: &str = "labels.csv";
/// The extension of a closed scene file.
pub const SCENE_EXT: &str = "scan";
/// The suffix of a scene file still being written.
pub const PARTIAL_SUFFIX: &str = ".partial";
/// The `format` value of a `corpus.toml`.
pub const CORPUS_FORMAT: &str = "tiltscan-corpus";
/// The corpus description version this crate writes.
pub const CORPUS_VERSION: u32 = 1;

/// The name of closed scene `n`: six digits or more, so names sort in capture order.
pub fn scene_file_name(n: u64) -> String {
    format!("{n:06}.{SCENE_EXT}")
}

/// The name of scene `n` while it is being written.
pub fn partial_file_name(n: u64) -> String {
    format!("{}{PARTIAL_SUFFIX}", scene_file_name(n))
}

/// A file name found in `scenes/`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SceneFileName {
    /// A closed scene file.
    Closed(u64),
    /// A scene file being written, or left behind by a crash.
    Partial(u64),
}

impl SceneFileName {
    /// The scene number.
    pub fn number(self) -> u64 {
        match self {
            Self::Closed(n) | Self::Partial(n) => n,
        }
    }
}

/// Recognises `NNNNNN.scan` and `NNNNNN.scan.partial`; anything else is `None`.
pub fn parse_scene_file_name(name: &str) -> Option<SceneFileName> {
    let (stem, partial) = match name.strip_suffix(PARTIAL_SUFFIX) {
        Some(stem) => (stem, true),
        None => (name, false),
    };
    let digits = stem.strip_suffix(SCENE_EXT)?.strip_suffix('.')?;
    if digits.len() < 6 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let n = digits.parse().ok()?;
    Some(if partial {
        SceneFileName::Partial(n)
    } else {
        SceneFileName::Closed(n)
    })
}

/// The contents of `corpus.toml`: the setup the corpus was captured with.
///
/// Every scene header repeats what applies to it, so a scene file stays self-describing when
/// copied out of its corpus; this file is for people and tools looking at the whole folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CorpusInfo {
    /// Always [`CORPUS_FORMAT`].
    pub format: String,
    /// The description version, [`CORPUS_VERSION`].
    pub version: u32,
    /// The program that created the corpus.
    pub created_by: String,
    /// Free text, e.g. where and what was captured.
    #[serde(default)]
    pub description: String,
    /// A short name for the corpus, for the titles of reports (`corpus_two`); empty, or absent
    /// in descriptions written before it was recorded, for none: readers then name the corpus
    /// by its folder.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub name: String,
    /// The scanner, as configured.
    pub scanner: ScannerInfo,
    /// The hinge.
    pub hinge: HingeInfo,
    /// The capture settings.
    pub capture: CaptureSettings,
    /// The rig geometry.
    pub calibration: Calibration,
}

/// An error reading a `corpus.toml`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CorpusInfoError {
    /// The text is not valid TOML for a corpus description.
    #[error("{0}")]
    Toml(#[from] toml::de::Error),
    /// It is not a corpus description.
    #[error("`format` is {0:?}, not {CORPUS_FORMAT:?}")]
    Format(String),
    /// It is a newer description version.
    #[error("corpus description version {0} is newer than this reader ({CORPUS_VERSION})")]
    Version(u32),
}

impl CorpusInfo {
    /// A description for a new corpus.
    pub fn new(
        created_by: impl Into<String>,
        scanner: ScannerInfo,
        hinge: HingeInfo,
        capture: CaptureSettings,
        calibration: Calibration,
    ) -> Self {
        Self {
            format: CORPUS_FORMAT.into(),
            version: CORPUS_VERSION,
            created_by: created_by.into(),
            description: String::new(),
            name: String::new(),
            scanner,
            hinge,
            capture,
            calibration,
        }
    }

    /// The TOML text of the description.
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        toml::to_string_pretty(self)
    }

    /// Parses and checks a description.
    pub fn from_toml(text: &str) -> Result<Self, CorpusInfoError> {
        let info: Self = toml::from_str(text)?;
        if info.format != CORPUS_FORMAT {
            return Err(CorpusInfoError::Format(info.format));
        }
        if info.version > CORPUS_VERSION {
            return Err(CorpusInfoError::Version(info.version));
        }
        Ok(info)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{RangeUnit, ScanField, Strategy};

    #[test]
    fn scene_names_round_trip_and_sort() {
        assert_eq!(scene_file_name(42), "000042.scan");
        assert_eq!(partial_file_name(7), "000007.scan.partial");
        assert_eq!(
            parse_scene_file_name("000042.scan"),
            Some(SceneFileName::Closed(42))
        );
        assert_eq!(
            parse_scene_file_name("1234567.scan.partial"),
            Some(SceneFileName::Partial(1_234_567))
        );
        for bad in [
            "42.scan",
            "000042.scan.tmp",
            "00004x.scan",
            "000042.ply",
            ".scan",
        ] {
            assert_eq!(parse_scene_file_name(bad), None, "{bad}");
        }
    }

    #[test]
    fn corpus_info_round_trips_through_toml() {
        let info = CorpusInfo::new(
            "tiltscand 0.1.0",
            ScannerInfo {
                type_string: "LMS291;S05".into(),
                field: ScanField::variant(100, 25).expect("variant exists"),
                units: RangeUnit::Centimetre,
                measuring_mode: 0,
                baud: 500_000,
                interlaced: false,
                mirror_turn_ns: 13_320_000,
            },
            HingeInfo {
                module_id: 11,
                description: String::new(),
                min_rad: -1.0,
                max_rad: 1.0,
            },
            CaptureSettings {
                strategy: Strategy::StepAndScan,
                pitch_from_rad: -0.5,
                pitch_to_rad: 0.5,
                pitch_step_rad: 0.005,
            },
            Calibration::default(),
        );
        let text = info.to_toml().expect("serialises");
        assert!(text.contains("format = \"tiltscan-corpus\""), "{text}");
        assert_eq!(CorpusInfo::from_toml(&text).expect("parses"), info);
        let other = text.replace("tiltscan-corpus", "something-else");
        assert!(matches!(
            CorpusInfo::from_toml(&other),
            Err(CorpusInfoError::Format(_))
        ));
        // No name: none written, and a description without one (as before it was recorded)
        // reads with an empty name. A name round-trips.
        assert!(!text.contains("name ="), "{text}");
        let mut named = info.clone();
        named.name = "corpus_two".into();
        let named_text = named.to_toml().expect("serialises");
        assert!(named_text.contains("name = \"corpus_two\""), "{named_text}");
        assert_eq!(CorpusInfo::from_toml(&named_text).expect("parses"), named);
        let newer = text.replace("version = 1", "version = 9");
        assert!(matches!(
            CorpusInfo::from_toml(&newer),
            Err(CorpusInfoError::Version(9))
        ));
    }
}
