//! The LDA model file.
//!
//! Layout (all integers little-endian):
//!
//! | bytes | content |
//! |---|---|
//! | 0–7 | magic `TSLDAMDL` |
//! | 8–11 | format version (u32), [`VERSION`] |
//! | 12–19 | payload length (u64) |
//! | 20–23 | CRC-32 (IEEE) of the payload (u32) |
//! | 24– | payload: postcard encoding of the model, vocabulary reference, feature parameters and training record |
//!
//! Magic and version come first and stay put in every future version, so an old reader names
//! the version it met instead of failing to decode. Every decoded model is checked for
//! consistency (table sizes, totals) before it is returned: a file never yields a model that
//! fold-in could index out of bounds.

use std::collections::BTreeMap;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::lda::{LdaModel, ModelShapeError};
use crate::spin::SpinParams;
use crate::vocab::{VocabError, Vocabulary};

/// The file's first eight bytes.
pub const MAGIC: [u8; 8] = *b"TSLDAMDL";
/// The format version this build reads and writes.
pub const VERSION: u32 = 1;
const HEADER: usize = 24;

/// Which vocabulary the word ids of a model refer to.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct VocabularyRef {
    /// Number of words W.
    pub size: usize,
    /// An identifier of the vocabulary (e.g. a hash of its words), when one is known.
    pub fingerprint: Option<String>,
}

impl std::fmt::Display for VocabularyRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} words", self.size)?;
        match &self.fingerprint {
            Some(fp) => write!(f, ", {fp}"),
            None => write!(f, ", no fingerprint"),
        }
    }
}

/// The name of the vocabulary file `features --out` writes beside `bags.ldac`.
pub const VOCABULARY_FILE: &str = "vocabulary.txt";

/// The name of the model file `run` writes.
pub const MODEL_FILE: &str = "model.tslda";

/// The stop words `run` dropped before building its vocabulary (`[features]
/// max_document_frequency`), beside the model, in the vocabulary file's format: `classify`
/// counts a scan's word among them apart from the words the training never saw.
pub const STOP_WORDS_FILE: &str = "stop_words.txt";

/// What a corpus's word ids mean: its vocabulary and the feature parameters that made it.
#[derive(Debug, Clone, PartialEq)]
pub struct CorpusReference {
    /// The vocabulary, with its fingerprint.
    pub vocabulary: VocabularyRef,
    /// The feature parameters (see [`feature_parameters`]).
    pub features: BTreeMap<String, String>,
}

impl CorpusReference {
    /// Reads the [`VOCABULARY_FILE`] in the directory of the LDA-C file `bags`, if there is
    /// one: `None` when the corpus came without it (made elsewhere), an error when it is there
    /// but unreadable or malformed.
    pub fn beside(bags: &Path) -> Result<Option<Self>, VocabError> {
        let path = bags
            .parent()
            .unwrap_or_else(|| Path::new(""))
            .join(VOCABULARY_FILE);
        if !path.exists() {
            return Ok(None);
        }
        let (vocabulary, params) = Vocabulary::read_file(&path)?;
        Ok(Some(Self {
            vocabulary: VocabularyRef {
                size: vocabulary.len(),
                fingerprint: Some(fingerprint(&vocabulary)),
            },
            features: feature_parameters(&params),
        }))
    }
}

/// The keys of [`feature_parameters`].
pub const SPIN_KEYS: [&str; 5] = ["type", "support", "raster", "levels", "symbols"];

/// The spin-image parameters as the model file records them: `type`, `support`, `raster`,
/// `levels`, `symbols`, formatted as in the vocabulary file's header.
pub fn feature_parameters(params: &SpinParams) -> BTreeMap<String, String> {
    [
        ("type", params.kind().number().to_string()),
        ("support", params.support().to_string()),
        ("raster", params.raster().to_string()),
        ("levels", params.levels().to_string()),
        ("symbols", params.symbols().to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// A fingerprint of a vocabulary's words in id order: `fnv1a64:` and 16 hex digits of the
/// 64-bit FNV-1a hash of the word length and every word's symbols (little-endian u16). Two
/// vocabularies with the same words under different ids get different fingerprints.
pub fn fingerprint(vocabulary: &Vocabulary) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    eat(&(vocabulary.word_len() as u64).to_le_bytes());
    for id in 0..vocabulary.len() {
        for &s in vocabulary.word(id as u32).unwrap_or_default() {
            eat(&s.to_le_bytes());
        }
    }
    format!("fnv1a64:{h:016x}")
}

/// How the model was trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingRecord {
    /// Gibbs sweeps.
    pub iterations: usize,
    /// Burn-in sweeps.
    pub burn_in: usize,
    /// Sample lag.
    pub sample_lag: usize,
    /// Document chunks.
    pub chunks: usize,
    /// The seed.
    pub seed: u64,
    /// Training documents.
    pub documents: usize,
    /// Training tokens.
    pub tokens: u64,
    /// Final collapsed log-likelihood per token.
    pub log_likelihood_per_token: f64,
}

/// Everything a model file holds.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelFile {
    /// The trained counts and priors.
    pub model: LdaModel,
    /// The vocabulary the word ids refer to; its size equals the model's.
    pub vocabulary: VocabularyRef,
    /// The parameters of the features that produced the words (spin type, support, raster,
    /// levels, ...), as name → value; empty when the corpus came from elsewhere.
    pub features: BTreeMap<String, String>,
    /// How the model was trained.
    pub training: TrainingRecord,
}

/// The serialised form: the model's parts are re-validated on the way in.
#[derive(Serialize, Deserialize)]
struct Payload {
    topics: usize,
    vocabulary_size: usize,
    alpha: f64,
    beta: f64,
    word_topic: Vec<u32>,
    topic_totals: Vec<u32>,
    vocabulary: VocabularyRef,
    features: BTreeMap<String, String>,
    training: TrainingRecord,
}

/// An error reading or writing a model file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ModelFileError {
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// A folder was given for the model file.
    #[error(
        "{}: is a folder; give the model file{}",
        path.display(),
        match model {
            Some(m) => format!(", {}", m.display()),
            None => format!(" (`run` writes RUN/{MODEL_FILE})"),
        }
    )]
    Folder {
        /// The folder.
        path: PathBuf,
        /// The [`MODEL_FILE`] in it, when there is one.
        model: Option<PathBuf>,
    },
    /// The file does not start with the model magic.
    #[error("{}: not a tiltscan LDA model file (no `TSLDAMDL` magic)", path.display())]
    NotAModel {
        /// The file.
        path: PathBuf,
    },
    /// The file is of a format version this build does not read.
    #[error(
        "{}: model format version {found}, this build reads version {supported}",
        path.display()
    )]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// The version in the file.
        found: u32,
        /// The version this build reads.
        supported: u32,
    },
    /// The file is shorter or longer than its header says.
    #[error("{}: truncated or padded: {expected} bytes expected, {found} found", path.display())]
    Length {
        /// The file.
        path: PathBuf,
        /// Header plus payload length from the header.
        expected: u64,
        /// The file's length.
        found: u64,
    },
    /// The payload's checksum does not match.
    #[error(
        "{}: corrupt payload (CRC-32 {computed:08x}, header says {stored:08x})",
        path.display()
    )]
    Checksum {
        /// The file.
        path: PathBuf,
        /// The CRC in the header.
        stored: u32,
        /// The CRC of the payload read.
        computed: u32,
    },
    /// The model could not be encoded.
    #[error("{}: cannot encode the model: {message}", path.display())]
    Encode {
        /// The file.
        path: PathBuf,
        /// The encoder's message.
        message: String,
    },
    /// The payload does not decode.
    #[error("{}: undecodable payload: {message}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        message: String,
    },
    /// The payload decodes to parts that do not fit together.
    #[error("{}: inconsistent model: {source}", path.display())]
    Inconsistent {
        /// The file.
        path: PathBuf,
        /// What does not fit.
        source: ModelShapeError,
    },
    /// The vocabulary reference disagrees with the counts.
    #[error(
        "{}: the vocabulary reference says {referenced} words, the counts have {counted}",
        path.display()
    )]
    VocabularySize {
        /// The file.
        path: PathBuf,
        /// W of the reference.
        referenced: usize,
        /// W of the counts.
        counted: usize,
    },
}

/// Why a corpus does not fit a model.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum MismatchError {
    /// The vocabularies differ.
    #[error("the corpus's vocabulary ({corpus}) is not the model's ({model})")]
    Vocabulary {
        /// The model's.
        model: VocabularyRef,
        /// The corpus's.
        corpus: VocabularyRef,
    },
    /// A feature parameter differs.
    #[error("feature parameter {name}: the model has {model:?}, the corpus {corpus:?}")]
    Feature {
        /// The parameter.
        name: String,
        /// The model's value (None: absent).
        model: Option<String>,
        /// The corpus's value (None: absent).
        corpus: Option<String>,
    },
}

impl ModelFile {
    /// Checks that a corpus with this vocabulary and these feature parameters can be classified
    /// with the model: equal sizes, equal fingerprints when both have one, equal parameters.
    pub fn check_corpus(
        &self,
        vocabulary: &VocabularyRef,
        features: &BTreeMap<String, String>,
    ) -> Result<(), MismatchError> {
        let fingerprints_differ = matches!(
            (&self.vocabulary.fingerprint, &vocabulary.fingerprint),
            (Some(a), Some(b)) if a != b
        );
        if self.vocabulary.size != vocabulary.size || fingerprints_differ {
            return Err(MismatchError::Vocabulary {
                model: self.vocabulary.clone(),
                corpus: vocabulary.clone(),
            });
        }
        let names = self.features.keys().chain(features.keys());
        for name in names {
            let (m, c) = (self.features.get(name), features.get(name));
            // The spin-image parameters must be on both sides; settings before the words
            // (`normals.radius`, ...) are compared where both record them.
            let core = SPIN_KEYS.contains(&name.as_str());
            if m != c && (core || (m.is_some() && c.is_some())) {
                return Err(MismatchError::Feature {
                    name: name.clone(),
                    model: m.cloned(),
                    corpus: c.cloned(),
                });
            }
        }
        Ok(())
    }

    /// Encodes the file's bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, postcard::Error> {
        let payload = Payload {
            topics: self.model.topics(),
            vocabulary_size: self.model.vocabulary(),
            alpha: self.model.alpha(),
            beta: self.model.beta(),
            word_topic: self.model.word_topic().to_vec(),
            topic_totals: self.model.topic_totals().to_vec(),
            vocabulary: self.vocabulary.clone(),
            features: self.features.clone(),
            training: self.training.clone(),
        };
        let body = postcard::to_stdvec(&payload)?;
        let mut out = Vec::with_capacity(HEADER + body.len());
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&(body.len() as u64).to_le_bytes());
        out.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
        out.extend_from_slice(&body);
        Ok(out)
    }

    /// Decodes a file's bytes; `path` names the file in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self, ModelFileError> {
        let path_buf = || path.to_path_buf();
        let magic_len = bytes.len().min(MAGIC.len());
        if bytes[..magic_len] != MAGIC[..magic_len] {
            return Err(ModelFileError::NotAModel { path: path_buf() });
        }
        if bytes.len() < HEADER {
            return Err(ModelFileError::Length {
                path: path_buf(),
                expected: HEADER as u64,
                found: bytes.len() as u64,
            });
        }
        let u32_at = |at: usize| {
            u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
        };
        let version = u32_at(8);
        if version != VERSION {
            return Err(ModelFileError::UnsupportedVersion {
                path: path_buf(),
                found: version,
                supported: VERSION,
            });
        }
        let mut len = [0u8; 8];
        len.copy_from_slice(&bytes[12..20]);
        let len = u64::from_le_bytes(len);
        let found = bytes.len() as u64;
        if Some(found) != len.checked_add(HEADER as u64) {
            return Err(ModelFileError::Length {
                path: path_buf(),
                expected: len.saturating_add(HEADER as u64),
                found,
            });
        }
        let body = &bytes[HEADER..];
        let stored = u32_at(20);
        let computed = crc32fast::hash(body);
        if stored != computed {
            return Err(ModelFileError::Checksum {
                path: path_buf(),
                stored,
                computed,
            });
        }
        let p: Payload = postcard::from_bytes(body).map_err(|e| ModelFileError::Decode {
            path: path_buf(),
            message: e.to_string(),
        })?;
        if p.vocabulary.size != p.vocabulary_size {
            return Err(ModelFileError::VocabularySize {
                path: path_buf(),
                referenced: p.vocabulary.size,
                counted: p.vocabulary_size,
            });
        }
        let model = LdaModel::from_parts(
            p.topics,
            p.vocabulary_size,
            p.alpha,
            p.beta,
            p.word_topic,
            p.topic_totals,
        )
        .map_err(|source| ModelFileError::Inconsistent {
            path: path_buf(),
            source,
        })?;
        Ok(Self {
            model,
            vocabulary: p.vocabulary,
            features: p.features,
            training: p.training,
        })
    }

    /// Writes the file atomically ([`crate::atomic`]: to `<path>.partial`, flushed to disk,
    /// then renamed).
    pub fn save(&self, path: &Path) -> Result<(), ModelFileError> {
        let bytes = self.to_bytes().map_err(|e| ModelFileError::Encode {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        crate::atomic::write(path, &bytes).map_err(|source| ModelFileError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Reads a model file.
    pub fn load(path: &Path) -> Result<Self, ModelFileError> {
        if path.is_dir() {
            let model = path.join(MODEL_FILE);
            return Err(ModelFileError::Folder {
                path: path.to_path_buf(),
                model: model.is_file().then_some(model),
            });
        }
        let bytes = fs::read(path).map_err(|source| ModelFileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes, path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A folder given for the model file says which file to give (it was the raw "Is a
    /// directory (os error 21)").
    #[test]
    fn a_folder_for_the_model_names_the_model_file_in_it() {
        let tmp = tempfile::tempdir().unwrap();
        let e = ModelFile::load(tmp.path()).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "{}: is a folder; give the model file (`run` writes RUN/model.tslda)",
                tmp.path().display()
            )
        );
        fs::write(tmp.path().join(MODEL_FILE), b"").unwrap();
        let e = ModelFile::load(tmp.path()).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "{}: is a folder; give the model file, {}",
                tmp.path().display(),
                tmp.path().join(MODEL_FILE).display()
            )
        );
    }

    fn sample() -> ModelFile {
        let model =
            LdaModel::from_parts(2, 3, 0.1, 0.05, vec![1, 0, 2, 3, 0, 1], vec![3, 4]).unwrap();
        ModelFile {
            model,
            vocabulary: VocabularyRef {
                size: 3,
                fingerprint: Some("abc".into()),
            },
            features: BTreeMap::from([("raster".into(), "3".into())]),
            training: TrainingRecord {
                iterations: 10,
                burn_in: 5,
                sample_lag: 1,
                chunks: 16,
                seed: 9,
                documents: 2,
                tokens: 7,
                log_likelihood_per_token: -1.5,
            },
        }
    }

    #[test]
    fn round_trips() {
        let f = sample();
        let back = ModelFile::from_bytes(&f.to_bytes().unwrap(), Path::new("m")).unwrap();
        assert_eq!(back, f);
    }

    #[test]
    fn names_each_kind_of_damage() {
        let good = sample().to_bytes().unwrap();
        let p = Path::new("m.lda");
        let err = |b: &[u8]| ModelFile::from_bytes(b, p).unwrap_err().to_string();
        assert_eq!(
            err(b"hello world, not a model"),
            "m.lda: not a tiltscan LDA model file (no `TSLDAMDL` magic)"
        );
        assert!(err(&good[..10]).contains("truncated"));
        assert!(err(&good[..good.len() - 1]).contains("truncated"));
        let mut v2 = good.clone();
        v2[8] = 2;
        assert_eq!(
            err(&v2),
            "m.lda: model format version 2, this build reads version 1"
        );
        let mut flipped = good.clone();
        *flipped.last_mut().unwrap() ^= 1;
        assert!(err(&flipped).contains("corrupt payload"));
    }

    #[test]
    fn refuses_a_mismatched_corpus() {
        let f = sample();
        let features = f.features.clone();
        assert!(f.check_corpus(&f.vocabulary, &features).is_ok());
        let other = VocabularyRef {
            size: 3,
            fingerprint: Some("xyz".into()),
        };
        assert!(matches!(
            f.check_corpus(&other, &features),
            Err(MismatchError::Vocabulary { .. })
        ));
        let mut features = features;
        features.insert("raster".into(), "5".into());
        assert_eq!(
            f.check_corpus(&f.vocabulary, &features),
            Err(MismatchError::Feature {
                name: "raster".into(),
                model: Some("3".into()),
                corpus: Some("5".into())
            })
        );
    }

    #[test]
    fn fingerprints_follow_the_words_and_their_ids() {
        // FNV-1a 64 of 2u64 (LE), then 1, 0, 0, 3 as u16 LE, computed independently in Python.
        let mut v = Vocabulary::new(2);
        v.intern(&[1, 0]).unwrap();
        v.intern(&[0, 3]).unwrap();
        assert_eq!(fingerprint(&v), "fnv1a64:071e1e407c37679d");
        let mut swapped = Vocabulary::new(2);
        swapped.intern(&[0, 3]).unwrap();
        swapped.intern(&[1, 0]).unwrap();
        assert_ne!(fingerprint(&swapped), fingerprint(&v));
    }

    proptest::proptest! {
        #[test]
        fn decoding_never_panics(bytes in proptest::collection::vec(0u8..=255, 0..200), cut in 0usize..400) {
            let _ = ModelFile::from_bytes(&bytes, Path::new("x"));
            let good = sample().to_bytes().unwrap();
            let cut = cut.min(good.len());
            let _ = ModelFile::from_bytes(&good[..cut], Path::new("x"));
        }

        #[test]
        fn damaged_payloads_with_valid_checksums_never_panic(at in 0usize..200, byte in 0u8..=255) {
            // Past the checksum, the decoder and the consistency checks must catch everything.
            let mut b = sample().to_bytes().unwrap();
            let at = HEADER + at % (b.len() - HEADER);
            b[at] = byte;
            let crc = crc32fast::hash(&b[HEADER..]).to_le_bytes();
            b[20..24].copy_from_slice(&crc);
            let _ = ModelFile::from_bytes(&b, Path::new("x"));
        }
    }
}
