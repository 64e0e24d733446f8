//! `classify`: labels for unseen scans from a model that `run` trained.
//!
//! The scans go through the same background removal, segmentation and normals as in training;
//! their words are mapped to the training vocabulary (`vocabulary.txt` beside the model, whose
//! fingerprint the model records: a different vocabulary is refused), words the training never
//! saw are dropped and counted, the training's stop words (`stop_words.txt` beside the model,
//! where `run` wrote one) dropped and counted apart, and every segment is folded into the
//! trained word-topic counts.
//! Each segment's class is its most probable topic; each point's label is its token's topic.
//! When the training corpus had ground truth, `run` wrote `topic_classes.tsv` beside the model
//! (each topic's class by the best one-to-one matching on the training segments); the topics
//! are then named by it, and the accuracy on unseen scans uses that fixed naming, not a new
//! matching chosen on the unseen scans themselves.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use crate::evaluate::{self, Score};
use crate::lda::{InferParams, Inference};
use crate::ldac::Document;
use crate::method::{self, MethodError, PrepareParams, Prepared};
use crate::model::{
    self, ModelFile, ModelFileError, STOP_WORDS_FILE, VOCABULARY_FILE, VocabularyRef,
};
use crate::run::{RunError, TOPIC_CLASSES_FILE, feature_record, read_topic_classes};
use crate::spin::{SpinParams, Word};
use crate::vocab::{VocabError, Vocabulary};

/// Why classification could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ClassifyError {
    /// The model file is unreadable or damaged.
    #[error(transparent)]
    Model(#[from] ModelFileError),
    /// The vocabulary beside the model is unreadable.
    #[error(transparent)]
    Vocabulary(#[from] VocabError),
    /// The vocabulary beside the model is not the one the model was trained on.
    #[error("{}: not the vocabulary of this model: {message}", path.display())]
    VocabularyMismatch {
        /// The vocabulary file.
        path: PathBuf,
        /// What differs.
        message: String,
    },
    /// The model's features differ from what these settings would compute.
    #[error("{}: {message}", path.display())]
    Features {
        /// The model file.
        path: PathBuf,
        /// Which parameter differs.
        message: String,
    },
    /// The method failed on the scans.
    #[error(transparent)]
    Method(#[from] MethodError),
    /// A scan is given twice: it would be classified and counted twice.
    #[error(
        "{} is given twice (also as {}): give each scan once",
        second.display(),
        first.display()
    )]
    Repeated {
        /// The scan as first given.
        first: PathBuf,
        /// As given again.
        second: PathBuf,
    },
    /// Fold-in or scoring failed.
    #[error("{0}")]
    Other(String),
}

/// Refuses a scan given twice ([`ClassifyError::Repeated`]): the same file by its canonical
/// path (`a/000001.scan` and `./a/000001.scan` are one), or by the path as given where it has
/// none (a file not there, which reading names).
pub fn check_distinct(files: &[PathBuf]) -> Result<(), ClassifyError> {
    let mut seen: std::collections::HashMap<PathBuf, &PathBuf> = std::collections::HashMap::new();
    for file in files {
        let canonical = file.canonicalize().unwrap_or_else(|_| file.clone());
        if let Some(first) = seen.insert(canonical, file) {
            return Err(ClassifyError::Repeated {
                first: first.clone(),
                second: file.clone(),
            });
        }
    }
    Ok(())
}

impl From<RunError> for ClassifyError {
    fn from(e: RunError) -> Self {
        Self::Other(e.to_string())
    }
}

/// A trained model with its vocabulary and feature parameters.
#[derive(Debug, Clone)]
pub struct Classifier {
    /// The model file.
    pub path: PathBuf,
    /// Its contents.
    pub model: ModelFile,
    /// The training vocabulary.
    pub vocabulary: Vocabulary,
    /// The spin parameters of the training words.
    pub spin: SpinParams,
    /// Each topic's class from the training truth (`topic_classes.tsv`), when there was one.
    pub topic_classes: BTreeMap<usize, String>,
    /// The training's stop words (`stop_words.txt`), when the model's folder has them (a
    /// model of an older `run`, or of `lda --out`, has none).
    pub stop_words: Option<HashSet<Word>>,
}

impl Classifier {
    /// Loads `model` and the `vocabulary.txt` beside it, and checks they belong together.
    pub fn load(model: &Path) -> Result<Self, ClassifyError> {
        let file = ModelFile::load(model)?;
        let vocab_path = model.with_file_name(VOCABULARY_FILE);
        let (vocabulary, spin) = Vocabulary::read_file(&vocab_path)?;
        let reference = VocabularyRef {
            size: vocabulary.len(),
            fingerprint: Some(model::fingerprint(&vocabulary)),
        };
        if let Err(e) = file.check_corpus(&reference, &model::feature_parameters(&spin)) {
            return Err(ClassifyError::VocabularyMismatch {
                path: vocab_path,
                message: e.to_string(),
            });
        }
        let classes_path = model.with_file_name(TOPIC_CLASSES_FILE);
        let topic_classes = if classes_path.exists() {
            read_topic_classes(&classes_path)?
        } else {
            BTreeMap::new()
        };
        let stop_path = model.with_file_name(STOP_WORDS_FILE);
        let stop_words = if stop_path.is_file() {
            let (stop, stop_spin) = Vocabulary::read_file(&stop_path)?;
            if stop_spin != spin {
                return Err(ClassifyError::VocabularyMismatch {
                    path: stop_path,
                    message: format!(
                        "its words' settings are not the vocabulary's ({})",
                        vocab_path.display()
                    ),
                });
            }
            Some(
                (0..stop.len())
                    .filter_map(|id| u32::try_from(id).ok().and_then(|id| stop.word(id)))
                    .map(Word::from)
                    .collect(),
            )
        } else {
            None
        };
        Ok(Self {
            path: model.to_path_buf(),
            model: file,
            vocabulary,
            spin,
            topic_classes,
            stop_words,
        })
    }

    /// The name of a topic: its training class, or `topic N`.
    pub fn topic_name(&self, topic: usize) -> String {
        self.topic_classes
            .get(&topic)
            .cloned()
            .unwrap_or_else(|| format!("topic {topic}"))
    }

    /// Checks that `prepare` computes the normals the model's words were made with.
    pub fn check(&self, prepare: &PrepareParams) -> Result<(), ClassifyError> {
        let ours = feature_record(&self.spin, prepare);
        for (name, value) in &ours {
            if let Some(theirs) = self.model.features.get(name)
                && theirs != value
            {
                return Err(ClassifyError::Features {
                    path: self.path.clone(),
                    message: format!("the model was trained with {name} = {theirs}, not {value}"),
                });
            }
        }
        Ok(())
    }

    /// Classifies the scene files.
    pub fn classify(
        &self,
        files: &[PathBuf],
        prepare: &PrepareParams,
        seed: u64,
    ) -> Result<Classified, ClassifyError> {
        self.check(prepare)?;
        check_distinct(files)?;
        let name = Path::new("unseen scans");
        let prepared = method::prepare_files(name, files, prepare)?;
        let (mut unknown_words, mut stop_words, mut tokens) = (0, 0, 0);
        let mut point_words = Vec::with_capacity(prepared.segments.len());
        let mut documents = Vec::with_capacity(prepared.segments.len());
        for words in method::segment_words(&prepared, &self.spin)? {
            let mut ids = Vec::new();
            tokens += words.len();
            for (i, w) in words {
                match self.vocabulary.get(&w) {
                    Some(id) => ids.push((i, id)),
                    None if self.stop_words.as_ref().is_some_and(|s| s.contains(&w)) => {
                        stop_words += 1;
                    }
                    None => unknown_words += 1,
                }
            }
            documents.push(Document::from_tokens(ids.iter().map(|&(_, id)| id)));
            point_words.push(ids);
        }
        let inference = self
            .model
            .model
            .infer(&documents, &InferParams::default(), seed)
            .map_err(|e| ClassifyError::Other(format!("fold-in: {e}")))?;
        let scored = prepared.scored();
        let topics = inference.doc_topic();
        let classes: Vec<String> = topics.iter().map(|&t| self.topic_name(t)).collect();
        let (score, accuracy) = if scored.is_empty() {
            (None, None)
        } else {
            let truth: Vec<String> = scored
                .iter()
                .filter_map(|&i| prepared.segments[i].truth.clone())
                .collect();
            let pred: Vec<String> = scored
                .iter()
                .map(|&i| format!("topic {}", topics[i]))
                .collect();
            let score =
                evaluate::score(&pred, &truth).map_err(|e| ClassifyError::Other(e.to_string()))?;
            let accuracy = (!self.topic_classes.is_empty()).then(|| {
                let correct = scored
                    .iter()
                    .zip(&truth)
                    .filter(|&(&i, t)| classes[i] == *t)
                    .count();
                correct as f64 / scored.len() as f64
            });
            (Some(score), accuracy)
        };
        // Classes of the scans' truth that no topic stands for: their segments are wrong,
        // whatever the model does.
        let unknown_classes = if self.topic_classes.is_empty() {
            Vec::new()
        } else {
            let known: HashSet<&str> = self.topic_classes.values().map(String::as_str).collect();
            prepared
                .classes()
                .into_iter()
                .filter(|c| !known.contains(c))
                .map(str::to_owned)
                .collect()
        };
        Ok(Classified {
            prepared,
            documents,
            point_words,
            inference,
            classes,
            tokens,
            unknown_words,
            stop_words: self.stop_words.as_ref().map(|_| stop_words),
            unknown_classes,
            score,
            accuracy,
        })
    }
}

/// Labels for a set of unseen scans.
#[derive(Debug, Clone)]
pub struct Classified {
    /// The scans, segmented.
    pub prepared: Prepared,
    /// One document per segment, in the model's word ids.
    pub documents: Vec<Document>,
    /// Per segment, `(index into its members, word id)` of every point with a known word.
    pub point_words: Vec<Vec<(usize, u32)>>,
    /// Fold-in results.
    pub inference: Inference,
    /// The scans' words (tokens): every point of a segment that has a spin image.
    pub tokens: usize,
    /// Words neither in the training vocabulary nor among its stop words, dropped.
    pub unknown_words: usize,
    /// Words among the training's stop words, dropped as in training; `None` when the model
    /// has no stop-word file, its stop words then counted in `unknown_words`.
    pub stop_words: Option<usize>,
    /// The classes of the scans' truth that the training truth named no topic after (sorted):
    /// the model cannot give them, so their segments count as wrong in `accuracy`. Empty
    /// without training truth.
    pub unknown_classes: Vec<String>,
    /// Each segment's class: its topic's training class, or `topic N`.
    pub classes: Vec<String>,
    /// With truth: the score after the best matching of topics to classes on these scans.
    pub score: Option<Score<String>>,
    /// With truth and the training's topic classes: the fraction of segments whose class is
    /// their true class.
    pub accuracy: Option<f64>,
}

impl Classified {
    /// Every point's topic per scene: its token's topic, or its segment's; `None` outside
    /// segments.
    pub fn point_topics(&self) -> Vec<Vec<Option<u16>>> {
        method::point_topics(
            &self.prepared,
            &self.point_words,
            &self.inference.doc_topic(),
            |d| self.inference.assignments(d),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scan_given_twice_is_refused_by_its_file_not_its_spelling() {
        let tmp = tempfile::tempdir().unwrap();
        let a = tmp.path().join("a");
        std::fs::create_dir_all(&a).unwrap();
        let scan = a.join("000001.scan");
        std::fs::write(&scan, b"x").unwrap();
        let other = tmp.path().join("000001.scan");
        std::fs::write(&other, b"x").unwrap();
        // Two files of one name are two scans.
        assert!(check_distinct(&[scan.clone(), other.clone()]).is_ok());
        let again = a.join(".").join("000001.scan");
        let e = check_distinct(&[scan.clone(), other, again.clone()]).unwrap_err();
        assert!(
            matches!(&e, ClassifyError::Repeated { first, second } if *first == scan && *second == again),
            "{e}"
        );
        assert!(e.to_string().contains("is given twice"), "{e}");
    }
}
