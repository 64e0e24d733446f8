//! The vocabulary (spin-image words ↔ dense ids) and the files the model stage reads.
//!
//! Ids are dense and assigned in first-seen order while walking segments in id order and, within
//! a segment, points in cloud order, so the same input always gives the same ids.
//!
//! Files written by [`write_corpus`] into one directory:
//! - `bags.ldac`: one LDA-C line per segment, in segment order (`N id:count ...`, see
//!   [`crate::ldac`]).
//! - `vocabulary.txt`: a header line `# tiltscan vocabulary v1 type=T support=S raster=K
//!   levels=V symbols=Y`, then one line per word in id order: `id<TAB>s0 s1 ... s(k²−1)`.
//! - `words.txt`: a header `# segment point word`, then one line per point that has a word:
//!   its document (segment) number, the point's index in its scene's cloud, word id (tab
//!   separated). [`crate::pipeline`] adds `segments.tsv`, naming each document's scene.

use std::collections::HashMap;
use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::ldac::{self, Document};
use crate::spin::{SpinKind, SpinParams, Word};

/// Errors reading or writing vocabulary files.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VocabError {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// A vocabulary file line is malformed.
    #[error("{}: line {line}: {message}", path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// The 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A word does not have the vocabulary's length.
    #[error("word of {found} symbols in a vocabulary of {expected}-symbol words")]
    WordLength {
        /// The vocabulary's word length.
        expected: usize,
        /// The word's length.
        found: usize,
    },
    /// More distinct words than 32-bit ids.
    #[error("more than 2^32 distinct words")]
    Full,
}

/// Words mapped to dense ids `0..len`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Vocabulary {
    word_len: usize,
    words: Vec<Word>,
    ids: HashMap<Word, u32>,
}

impl Vocabulary {
    /// An empty vocabulary of words of `word_len` symbols.
    pub fn new(word_len: usize) -> Self {
        Self {
            word_len,
            ..Self::default()
        }
    }

    /// A vocabulary of `words` (of `word_len` symbols each), with ids in their order.
    pub fn from_words(word_len: usize, words: &[Word]) -> Result<Self, VocabError> {
        let mut vocabulary = Self::new(word_len);
        for w in words {
            vocabulary.intern(w)?;
        }
        Ok(vocabulary)
    }

    /// The number of distinct words.
    pub fn len(&self) -> usize {
        self.words.len()
    }

    /// Whether no word is known.
    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// The number of symbols per word.
    pub fn word_len(&self) -> usize {
        self.word_len
    }

    /// The id of `word`, if known (for folding in unseen data against a trained vocabulary).
    pub fn get(&self, word: &[u16]) -> Option<u32> {
        self.ids.get(word).copied()
    }

    /// The word with id `id`.
    pub fn word(&self, id: u32) -> Option<&[u16]> {
        self.words.get(id as usize).map(|w| &w[..])
    }

    /// The id of `word`, adding it with the next id if new.
    pub fn intern(&mut self, word: &[u16]) -> Result<u32, VocabError> {
        if word.len() != self.word_len {
            return Err(VocabError::WordLength {
                expected: self.word_len,
                found: word.len(),
            });
        }
        if let Some(&id) = self.ids.get(word) {
            return Ok(id);
        }
        let id = u32::try_from(self.words.len()).map_err(|_| VocabError::Full)?;
        let w: Word = word.into();
        self.words.push(w.clone());
        self.ids.insert(w, id);
        Ok(id)
    }

    /// Writes the vocabulary file (format in the module docs).
    pub fn write<W: Write>(&self, out: W, params: &SpinParams) -> io::Result<()> {
        let mut w = BufWriter::new(out);
        writeln!(
            w,
            "# tiltscan vocabulary v1 type={} support={} raster={} levels={} symbols={}",
            params.kind().number(),
            params.support(),
            params.raster(),
            params.levels(),
            params.symbols()
        )?;
        for (id, word) in self.words.iter().enumerate() {
            write!(w, "{id}\t")?;
            for (k, s) in word.iter().enumerate() {
                if k > 0 {
                    w.write_all(b" ")?;
                }
                write!(w, "{s}")?;
            }
            w.write_all(b"\n")?;
        }
        w.flush()
    }

    /// Reads a vocabulary file and the spin parameters its header names.
    pub fn read_file(path: &Path) -> Result<(Self, SpinParams), VocabError> {
        let file = File::open(path).map_err(|source| VocabError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let bad = |line: usize, message: String| VocabError::Malformed {
            path: path.to_path_buf(),
            line,
            message,
        };
        let mut lines = BufReader::new(file).lines();
        let header = match lines.next() {
            Some(Ok(h)) => h,
            Some(Err(source)) => {
                return Err(VocabError::Io {
                    path: path.to_path_buf(),
                    source,
                });
            }
            None => return Err(bad(1, "empty file, expected the vocabulary header".into())),
        };
        let params = parse_header(&header).map_err(|m| bad(1, m))?;
        let mut vocab = Vocabulary::new(params.raster() * params.raster());
        for (i, line) in lines.enumerate() {
            let n = i + 2;
            let line = line.map_err(|source| VocabError::Io {
                path: path.to_path_buf(),
                source,
            })?;
            let (id, symbols) = line
                .split_once('\t')
                .ok_or_else(|| bad(n, "expected `id<TAB>symbols`".into()))?;
            let id: usize = id
                .trim()
                .parse()
                .map_err(|_| bad(n, format!("bad id `{id}`")))?;
            if id != vocab.len() {
                return Err(bad(
                    n,
                    format!("id {id} out of order, expected {}", vocab.len()),
                ));
            }
            let word: Vec<u16> = symbols
                .split_whitespace()
                .map(|s| {
                    s.parse::<u16>()
                        .ok()
                        .filter(|&v| usize::from(v) < params.symbols())
                })
                .collect::<Option<_>>()
                .ok_or_else(|| {
                    bad(
                        n,
                        format!("symbols must be integers below {}", params.symbols()),
                    )
                })?;
            if vocab.get(&word).is_some() {
                return Err(bad(n, "repeated word".into()));
            }
            vocab.intern(&word).map_err(|e| bad(n, e.to_string()))?;
        }
        Ok((vocab, params))
    }
}

fn parse_header(line: &str) -> Result<SpinParams, String> {
    let rest = line
        .strip_prefix("# tiltscan vocabulary v1")
        .ok_or("expected `# tiltscan vocabulary v1 ...`")?;
    let mut kind = None;
    let (mut support, mut raster, mut levels) = (None, None, None);
    for kv in rest.split_whitespace() {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| format!("expected key=value, got `{kv}`"))?;
        match k {
            "type" => kind = v.parse::<u8>().ok().and_then(SpinKind::from_number),
            "support" => support = v.parse::<f64>().ok(),
            "raster" => raster = v.parse::<usize>().ok(),
            "levels" => levels = v.parse::<usize>().ok(),
            _ => {}
        }
    }
    match (kind, support, raster, levels) {
        (Some(t), Some(s), Some(k), Some(v)) => {
            SpinParams::new(t, s, k, v).map_err(|e| e.to_string())
        }
        _ => Err("header lacks a valid type, support, raster or levels".into()),
    }
}

/// One segment's words: `(point index in the input cloud, word)` in point order.
pub type SegmentWords = Vec<(usize, Word)>;

/// Bags of words: the vocabulary, one document per segment, and each point's word id.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Corpus {
    /// The words seen.
    pub vocabulary: Vocabulary,
    /// One document per segment, in segment order.
    pub documents: Vec<Document>,
    /// `(document, point index in its scene's cloud, word id)` for every point with a word.
    pub point_words: Vec<(u32, usize, u32)>,
}

impl Corpus {
    /// An empty corpus of words of `word_len` symbols.
    pub fn new(word_len: usize) -> Self {
        Self {
            vocabulary: Vocabulary::new(word_len),
            ..Self::default()
        }
    }

    /// Interns one segment's words and adds it as the next document; returns its number.
    pub fn push_document(&mut self, words: &SegmentWords) -> Result<usize, VocabError> {
        let d = self.documents.len();
        let seg = u32::try_from(d).map_err(|_| VocabError::Full)?;
        let mut tokens = Vec::with_capacity(words.len());
        for (point, word) in words {
            let id = self.vocabulary.intern(word)?;
            tokens.push(id);
            self.point_words.push((seg, *point, id));
        }
        self.documents.push(Document::from_tokens(tokens));
        Ok(d)
    }
}

/// Interns every segment's words (segments in order) into a new vocabulary.
pub fn build_corpus(word_len: usize, segments: &[SegmentWords]) -> Result<Corpus, VocabError> {
    let mut corpus = Corpus::new(word_len);
    for words in segments {
        corpus.push_document(words)?;
    }
    Ok(corpus)
}

/// Writes `bags.ldac`, `vocabulary.txt` and `words.txt` into `dir` (created if missing).
pub fn write_corpus(dir: &Path, corpus: &Corpus, params: &SpinParams) -> Result<(), VocabError> {
    let io_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| VocabError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let bags = dir.join("bags.ldac");
    ldac::write(
        File::create(&bags).map_err(io_err(&bags))?,
        &corpus.documents,
    )
    .map_err(io_err(&bags))?;
    let vocab = dir.join("vocabulary.txt");
    corpus
        .vocabulary
        .write(File::create(&vocab).map_err(io_err(&vocab))?, params)
        .map_err(io_err(&vocab))?;
    let words = dir.join("words.txt");
    let write_words = || -> io::Result<()> {
        let mut w = BufWriter::new(File::create(&words)?);
        writeln!(w, "# segment point word")?;
        for (s, p, id) in &corpus.point_words {
            writeln!(w, "{s}\t{p}\t{id}")?;
        }
        w.flush()
    };
    write_words().map_err(io_err(&words))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn w(s: &[u16]) -> Word {
        s.into()
    }

    #[test]
    fn ids_are_first_seen_and_files_round_trip() {
        let segs = vec![
            vec![(4, w(&[1, 2])), (7, w(&[0, 0])), (9, w(&[1, 2]))],
            vec![(1, w(&[0, 0])), (2, w(&[3, 1]))],
        ];
        let c = build_corpus(2, &segs).unwrap();
        assert_eq!(c.vocabulary.len(), 3);
        assert_eq!(c.vocabulary.get(&[1, 2]), Some(0));
        assert_eq!(c.vocabulary.get(&[3, 1]), Some(2));
        assert_eq!(c.documents[0].entries(), &[(0, 2), (1, 1)]);
        assert_eq!(c.documents[1].entries(), &[(1, 1), (2, 1)]);
        assert_eq!(c.point_words[3], (1, 1, 1));
        assert!(matches!(
            build_corpus(3, &segs),
            Err(VocabError::WordLength {
                expected: 3,
                found: 2
            })
        ));

        let dir = std::env::temp_dir().join(format!("tiltscan-vocab-{}", std::process::id()));
        let params = SpinParams::new(SpinKind::Angles, 0.2, 1, 3).unwrap();
        let mut c1 = Vocabulary::new(1);
        c1.intern(&[3]).unwrap();
        c1.intern(&[0]).unwrap();
        let corpus = Corpus {
            vocabulary: c1.clone(),
            documents: vec![Document::from_tokens([0, 1, 1])],
            point_words: vec![(0, 5, 0), (0, 6, 1), (0, 8, 1)],
        };
        write_corpus(&dir, &corpus, &params).unwrap();
        let (back, p) = Vocabulary::read_file(&dir.join("vocabulary.txt")).unwrap();
        assert_eq!((back, p), (c1, params));
        assert_eq!(
            std::fs::read_to_string(dir.join("bags.ldac")).unwrap(),
            "2 0:1 1:2\n"
        );
        assert_eq!(
            std::fs::read_to_string(dir.join("words.txt")).unwrap(),
            "# segment point word\n0\t5\t0\n0\t6\t1\n0\t8\t1\n"
        );
        std::fs::write(
            dir.join("bad.txt"),
            "# tiltscan vocabulary v1 type=2 support=0.2 raster=1 levels=3\n0\t4\n",
        )
        .unwrap();
        let err = Vocabulary::read_file(&dir.join("bad.txt"))
            .unwrap_err()
            .to_string();
        assert!(
            err.ends_with("bad.txt: line 2: symbols must be integers below 4"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
