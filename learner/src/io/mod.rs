//! Point-cloud files: PCD, PLY, XYZ text, the 3DTK "uos" scan format and tiltscan scene files
//! in; PLY and PCD out.
//!
//! Every reader reads the whole file into memory first (point clouds the learner handles are
//! tens of megabytes at most), so a truncated or corrupted file is reported with the line or
//! byte where it went wrong and never yields a partial cloud.

use std::fmt;
use std::path::{Path, PathBuf};

use crate::cloud::{Cloud, CloudError};

pub mod pcd;
pub mod ply;
pub mod scene;
pub mod uos;
pub mod xyz;

/// Where in a file a problem was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Location {
    /// A 1-based line number (text formats and headers).
    Line(usize),
    /// A 0-based byte offset (binary payloads).
    Byte(u64),
    /// The header, without a more precise position.
    Header,
    /// The end of the file.
    End,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Line(l) => write!(f, "line {l}"),
            Location::Byte(b) => write!(f, "byte {b}"),
            Location::Header => f.write_str("header"),
            Location::End => f.write_str("end of file"),
        }
    }
}

/// Errors reading a point-cloud file; each names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReadError {
    /// The file could not be read at all.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file's contents are malformed or truncated.
    #[error("{}: {location}: {message}", path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Where it went wrong.
        location: Location,
        /// What is wrong.
        message: String,
    },
    /// The file's values do not form a valid cloud (e.g. a NaN normal).
    #[error("{}: {source}", path.display())]
    Cloud {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: CloudError,
    },
    /// Every scene file of a corpus folder was passed over, as none has an intact header
    /// ([`scene::headerless`]): there is no scene to read.
    #[error(
        "{}: no scene to read: no scene file in it has an intact header, so each was passed \
         over: {}",
        path.display(),
        passed_over.join("; ")
    )]
    NoSceneLeft {
        /// The corpus's `scenes/` folder.
        path: PathBuf,
        /// Each file passed over, where and why (`FILE: damaged at byte N: REASON`).
        passed_over: Vec<String>,
    },
    /// The path is a folder where a file was expected (a `classify` of `scenes/` rather
    /// than of `scenes/*.scan`).
    #[error("{}: a folder, not a file: give the files in it (e.g. {}/*.scan)", path.display(), path.display())]
    Folder {
        /// The folder.
        path: PathBuf,
    },
    /// The folder read as a corpus has no `scenes/` folder in it.
    #[error("{}", scene::not_a_corpus(path))]
    NotCorpus {
        /// The folder.
        path: PathBuf,
    },
    /// The extension names no format this crate reads.
    #[error("{}: unknown point-cloud format (expected .pcd, .ply, .xyz, .txt, .pts, .3d or .scan)", path.display())]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
}

impl ReadError {
    pub(crate) fn malformed(path: &Path, location: Location, message: impl Into<String>) -> Self {
        ReadError::Malformed {
            path: path.to_path_buf(),
            location,
            message: message.into(),
        }
    }

    pub(crate) fn cloud(path: &Path, source: CloudError) -> Self {
        ReadError::Cloud {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Errors writing a point-cloud file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WriteError {
    /// Creating or writing the file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The encoder refused the data.
    #[error("{}: {message}", path.display())]
    Encode {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// The file formats this module knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Format {
    /// PCL's PCD (ascii, binary, binary_compressed).
    Pcd,
    /// Stanford PLY (ascii, binary little or big endian).
    Ply,
    /// Whitespace- or comma-separated `x y z` text.
    Xyz,
    /// 3DTK "uos" scans (centimetres, left-handed, implicit range image).
    Uos,
    /// tiltscan scene files (`.scan`, `.scan.partial`).
    Scene,
}

impl Format {
    /// The format named by a path's extension.
    pub fn from_path(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "pcd" => Some(Format::Pcd),
            "ply" => Some(Format::Ply),
            "xyz" | "txt" | "pts" | "csv" => Some(Format::Xyz),
            "3d" => Some(Format::Uos),
            "scan" | "partial" => Some(Format::Scene),
            _ => None,
        }
    }
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Format::Pcd => "pcd",
            Format::Ply => "ply",
            Format::Xyz => "xyz",
            Format::Uos => "uos",
            Format::Scene => "scene",
        })
    }
}

/// A cloud read from a file, with what the reader left out.
#[derive(Debug, Clone)]
pub struct Import {
    /// The points.
    pub cloud: Cloud,
    /// The format it was read as.
    pub format: Format,
    /// Points the file held but the reader dropped (NaN positions in PCD/PLY, invalid ranges in
    /// 3DTK scans).
    pub dropped: usize,
    /// Per-point field names found in the file, in file order.
    pub fields: Vec<String>,
}

/// Reads a point-cloud file, choosing the format by its extension.
pub fn read(path: &Path) -> Result<Import, ReadError> {
    match Format::from_path(path) {
        Some(Format::Pcd) => pcd::read(path),
        Some(Format::Ply) => ply::read(path),
        Some(Format::Xyz) => xyz::read(path),
        Some(Format::Uos) => uos::read(path, uos::KURT3D_READINGS_PER_LINE),
        Some(Format::Scene) => scene::import(path),
        None => Err(ReadError::UnknownFormat {
            path: path.to_path_buf(),
        }),
    }
}

pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>, ReadError> {
    std::fs::read(path).map_err(|source| {
        if source.kind() == std::io::ErrorKind::IsADirectory {
            ReadError::Folder {
                path: path.to_path_buf(),
            }
        } else {
            ReadError::Io {
                path: path.to_path_buf(),
                source,
            }
        }
    })
}

/// The colour a point is exported with: its own colour if it has one, else a colour per segment
/// (golden-angle hues, so neighbouring ids differ), else grey for background.
pub fn display_colour(cloud: &Cloud, i: usize) -> [u8; 3] {
    if let Some(c) = cloud.colours() {
        return c[i];
    }
    match cloud.segments().and_then(|s| s[i]) {
        Some(id) => segment_colour(id),
        None => [160, 160, 160],
    }
}

/// A distinct, saturated colour for segment `id`.
pub fn segment_colour(id: u32) -> [u8; 3] {
    let hue = (f64::from(id) * 137.507_764).rem_euclid(360.0) / 60.0;
    let x = 1.0 - ((hue % 2.0) - 1.0).abs();
    let (r, g, b) = match hue as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    let to8 = |v: f64| (40.0 + v * 215.0).round() as u8;
    [to8(r), to8(g), to8(b)]
}

/// A segment or label id as the signed integer the export formats hold (`-1` for none).
pub(crate) fn id_or_minus_one(id: Option<u32>) -> i32 {
    id.and_then(|v| i32::try_from(v).ok()).unwrap_or(-1)
}
