//! Bags of words in the LDA-C format of Blei's `lda-c` (also read by GibbsLDA++ converters,
//! tomotopy's and gensim's loaders): one document per line, `N id:count id:count ...`, where `N`
//! is the number of distinct word ids on the line.
//!
//! Documents are positional — line k is document k — so the reader never skips a line: an empty
//! document is written `0`, and a blank line is an error rather than a silently shifted index.

use std::fmt;
use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

/// One document: distinct word ids with their counts, sorted by id, every count positive.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Document {
    entries: Vec<(u32, u32)>,
}

impl Document {
    /// Builds a document from `(word, count)` pairs in any order; repeated words are summed and
    /// zero counts dropped.
    ///
    /// # Panics
    /// If a word's summed count exceeds `u32::MAX`.
    pub fn from_counts(pairs: impl IntoIterator<Item = (u32, u32)>) -> Self {
        let mut entries: Vec<(u32, u32)> = pairs.into_iter().filter(|&(_, c)| c > 0).collect();
        entries.sort_unstable_by_key(|&(w, _)| w);
        let mut merged: Vec<(u32, u32)> = Vec::with_capacity(entries.len());
        for (w, c) in entries {
            match merged.last_mut() {
                Some((lw, lc)) if *lw == w => {
                    *lc = lc.checked_add(c).unwrap_or_else(|| {
                        panic!("count of word {w} overflows u32");
                    });
                }
                _ => merged.push((w, c)),
            }
        }
        Self { entries: merged }
    }

    /// Builds a document from a sequence of word tokens (one entry per occurrence).
    pub fn from_tokens(tokens: impl IntoIterator<Item = u32>) -> Self {
        Self::from_counts(tokens.into_iter().map(|w| (w, 1)))
    }

    /// The `(word, count)` pairs, sorted by word id, counts positive.
    pub fn entries(&self) -> &[(u32, u32)] {
        &self.entries
    }

    /// The number of distinct words.
    pub fn distinct_words(&self) -> usize {
        self.entries.len()
    }

    /// The number of tokens (the sum of the counts).
    pub fn tokens(&self) -> u64 {
        self.entries.iter().map(|&(_, c)| u64::from(c)).sum()
    }

    /// The largest word id plus one, or 0 for an empty document.
    pub fn vocabulary_bound(&self) -> usize {
        self.entries.last().map_or(0, |&(w, _)| w as usize + 1)
    }
}

impl fmt::Display for Document {
    /// Formats the document as one LDA-C line, without the line break.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.entries.len())?;
        for (w, c) in &self.entries {
            write!(f, " {w}:{c}")?;
        }
        Ok(())
    }
}

/// What is wrong with one LDA-C line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LineError {
    /// The line is empty or only white space.
    #[error("blank line (an empty document is written `0`)")]
    Blank,
    /// The line is not UTF-8 text (a binary or damaged file).
    #[error("not UTF-8 text")]
    NotText,
    /// The leading distinct-word count is not a number.
    #[error("the leading word count {0:?} is not a non-negative integer")]
    BadCount(String),
    /// A term is not of the form `id:count`.
    #[error("term {term} at column {column}: {found:?} is not `id:count`")]
    BadTerm {
        /// 1-based index of the term after the leading count.
        term: usize,
        /// 1-based character column where the term starts.
        column: usize,
        /// The text found.
        found: String,
    },
    /// A term's count is zero.
    #[error("term {term} at column {column}: word {word} has count 0")]
    ZeroCount {
        /// 1-based index of the term.
        term: usize,
        /// 1-based character column where the term starts.
        column: usize,
        /// The word id.
        word: u32,
    },
    /// A word id appears twice on the line.
    #[error("term {term} at column {column}: word {word} appears twice")]
    DuplicateWord {
        /// 1-based index of the term.
        term: usize,
        /// 1-based character column where the term starts.
        column: usize,
        /// The repeated word id.
        word: u32,
    },
    /// The leading count disagrees with the number of terms.
    #[error("the line says {declared} distinct words but holds {found}")]
    CountMismatch {
        /// The leading count.
        declared: usize,
        /// The number of terms on the line.
        found: usize,
    },
}

/// An error reading an LDA-C file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LdacError {
    /// The file could not be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file (or the name given for a stream).
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// A line is malformed.
    #[error("{}:{line}: {error}", path.display())]
    Line {
        /// The file (or the name given for a stream).
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        error: LineError,
    },
}

/// Parses one LDA-C line (without its line break).
pub fn parse_line(line: &str) -> Result<Document, LineError> {
    let mut fields = whitespace_fields(line);
    let Some((_, head)) = fields.next() else {
        return Err(LineError::Blank);
    };
    let declared: usize = head
        .parse()
        .map_err(|_| LineError::BadCount(head.to_string()))?;
    // Columns are only counted on the error path: long documents must parse in linear time.
    let column = |start: usize| line[..start].chars().count() + 1;
    let mut entries = Vec::with_capacity(declared.min(1 << 16));
    for (k, (start, text)) in fields.enumerate() {
        let term = k + 1;
        let bad = || LineError::BadTerm {
            term,
            column: column(start),
            found: text.to_string(),
        };
        let (w, c) = text.split_once(':').ok_or_else(bad)?;
        let word: u32 = w.parse().map_err(|_| bad())?;
        let count: u32 = c.parse().map_err(|_| bad())?;
        if count == 0 {
            return Err(LineError::ZeroCount {
                term,
                column: column(start),
                word,
            });
        }
        entries.push((word, count, term, start));
    }
    if entries.len() != declared {
        return Err(LineError::CountMismatch {
            declared,
            found: entries.len(),
        });
    }
    entries.sort_unstable_by_key(|&(w, _, t, _)| (w, t));
    if let Some(pair) = entries.windows(2).find(|p| p[0].0 == p[1].0) {
        let (word, _, term, start) = pair[1];
        return Err(LineError::DuplicateWord {
            term,
            column: column(start),
            word,
        });
    }
    Ok(Document {
        entries: entries.into_iter().map(|(w, c, _, _)| (w, c)).collect(),
    })
}

/// The white-space separated fields of `line` with their byte offsets.
fn whitespace_fields(line: &str) -> impl Iterator<Item = (usize, &str)> {
    line.split(char::is_whitespace)
        .filter(|f| !f.is_empty())
        // The fields are sub-slices of `line`, so their offsets follow from the pointers.
        .map(move |f| (f.as_ptr() as usize - line.as_ptr() as usize, f))
}

/// Reads every document of an LDA-C stream; `name` labels errors (usually the file's path).
pub fn read<R: BufRead>(reader: R, name: &Path) -> Result<Vec<Document>, LdacError> {
    let mut docs = Vec::new();
    for (k, line) in reader.lines().enumerate() {
        let line = line.map_err(|source| match source.kind() {
            // `lines` reports a line that is not UTF-8 as invalid data: say which line.
            io::ErrorKind::InvalidData => LdacError::Line {
                path: name.to_path_buf(),
                line: k + 1,
                error: LineError::NotText,
            },
            _ => LdacError::Io {
                path: name.to_path_buf(),
                source,
            },
        })?;
        let doc = parse_line(&line).map_err(|error| LdacError::Line {
            path: name.to_path_buf(),
            line: k + 1,
            error,
        })?;
        docs.push(doc);
    }
    Ok(docs)
}

/// Reads every document of an LDA-C file.
pub fn read_file(path: &Path) -> Result<Vec<Document>, LdacError> {
    let file = File::open(path).map_err(|source| LdacError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    read(BufReader::new(file), path)
}

/// Writes documents as LDA-C lines.
pub fn write<W: Write>(writer: W, docs: &[Document]) -> io::Result<()> {
    let mut w = BufWriter::new(writer);
    for doc in docs {
        writeln!(w, "{doc}")?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_formats_a_line() {
        let doc = parse_line("3 7:2 1:5  4:1").unwrap();
        assert_eq!(doc.entries(), &[(1, 5), (4, 1), (7, 2)]);
        assert_eq!(doc.tokens(), 8);
        assert_eq!(doc.vocabulary_bound(), 8);
        assert_eq!(doc.to_string(), "3 1:5 4:1 7:2");
        assert_eq!(parse_line("0").unwrap(), Document::default());
        assert_eq!(
            parse_line("\t2 0:1 9:3 ").unwrap().entries(),
            &[(0, 1), (9, 3)]
        );
    }

    #[test]
    fn names_what_is_wrong() {
        assert_eq!(parse_line("   "), Err(LineError::Blank));
        assert_eq!(parse_line("x 1:2"), Err(LineError::BadCount("x".into())));
        assert_eq!(
            parse_line("2 1:2 3-4"),
            Err(LineError::BadTerm {
                term: 2,
                column: 7,
                found: "3-4".into()
            })
        );
        assert_eq!(
            parse_line("1 5:0"),
            Err(LineError::ZeroCount {
                term: 1,
                column: 3,
                word: 5
            })
        );
        assert_eq!(
            parse_line("2 5:1 5:2"),
            Err(LineError::DuplicateWord {
                term: 2,
                column: 7,
                word: 5
            })
        );
        assert_eq!(
            parse_line("3 5:1 6:2"),
            Err(LineError::CountMismatch {
                declared: 3,
                found: 2
            })
        );
        assert!(matches!(
            parse_line("1 4294967296:1"),
            Err(LineError::BadTerm { .. })
        ));
    }

    #[test]
    fn reader_reports_file_and_line() {
        let text = "2 0:1 1:1\n0\n1 3\n";
        let err = read(text.as_bytes(), Path::new("bags.ldac")).unwrap_err();
        assert_eq!(
            err.to_string(),
            "bags.ldac:3: term 1 at column 3: \"3\" is not `id:count`"
        );
    }

    #[test]
    fn from_counts_merges_and_sorts() {
        let doc = Document::from_counts([(3, 1), (1, 0), (3, 2), (0, 4)]);
        assert_eq!(doc.entries(), &[(0, 4), (3, 3)]);
        assert_eq!(
            Document::from_tokens([2, 2, 1]).entries(),
            &[(1, 1), (2, 2)]
        );
    }

    proptest::proptest! {
        #[test]
        fn write_then_read_is_identity(
            docs in proptest::collection::vec(
                proptest::collection::vec((0u32..50, 1u32..9), 0..12), 0..20)
        ) {
            let docs: Vec<Document> = docs.into_iter().map(Document::from_counts).collect();
            let mut buf = Vec::new();
            write(&mut buf, &docs).unwrap();
            let back = read(buf.as_slice(), Path::new("mem")).unwrap();
            proptest::prop_assert_eq!(back, docs);
        }

        #[test]
        fn never_panics(line in ".{0,64}") {
            let _ = parse_line(&line);
        }
    }
}
