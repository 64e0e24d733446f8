//! Scoring a clustering against ground truth: percent correctly classified after the best
//! one-to-one matching of clusters to classes (Hungarian method), purity (each cluster taken as
//! its most frequent class, so two clusters may stand for one class), the adjusted Rand index,
//! the normalised mutual information and the confusion matrix.
//!
//! The one-to-one figure is the headline everywhere (`run`, the demo, `sweep`): it cannot be
//! raised by splitting a class over several clusters. Purity is never below it, and equals it
//! whenever the clusters' majority classes are all different.
//!
//! # Label files
//! Two forms, told apart by the first line:
//! - one label per line: line k labels document k − 1 (0-based documents, like LDA-C lines);
//! - CSV, whose first line (it has a comma) is a header naming the columns, e.g. `doc,label`,
//!   then one row per document with a 0-based document index in the `doc` column, in any
//!   order, each document 0..n exactly once. Column names are compared without case and
//!   without the spaces around them (`doc, label`); the label is the `label` column, or for
//!   true labels the `truth` column and for predicted ones `lda_topic`, so the `segments.csv`
//!   that `run` writes (`doc,scene,segment,points,truth,purity,lda_topic`) is read as either
//!   ([`TRUE_COLUMNS`], [`PREDICTED_COLUMNS`]). An empty cell is a document without a label:
//!   in `run`'s `truth` column, a segment that is mostly background.
//!
//! A label is any non-empty text without commas; labels that parse as integers compare as
//! numbers (so clusters `2` and `10` sort numerically), others as text.

use std::fmt;
use std::fs;
use std::path::{Path, PathBuf};

use serde::Serialize;

/// A cluster or class label.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(untagged)]
pub enum Label {
    /// A label that parses as an integer.
    Int(i64),
    /// Any other label.
    Text(String),
}

impl Label {
    /// Reads a label from trimmed text.
    pub fn parse(text: &str) -> Self {
        text.parse()
            .map_or_else(|_| Self::Text(text.to_string()), Self::Int)
    }
}

impl From<usize> for Label {
    fn from(v: usize) -> Self {
        i64::try_from(v).map_or_else(|_| Self::Text(v.to_string()), Self::Int)
    }
}

impl fmt::Display for Label {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Int(v) => write!(f, "{v}"),
            Self::Text(s) => f.write_str(s),
        }
    }
}

/// An error reading a label file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LabelFileError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A line is malformed.
    #[error("{}:{line}: {message}", path.display())]
    Line {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A document's label cell is empty where every document needs one.
    #[error("{}: document {doc} has an empty label", path.display())]
    Unlabelled {
        /// The file.
        path: PathBuf,
        /// The document.
        doc: usize,
    },
    /// A document has no row in a `doc,label` file.
    #[error("{}: document {doc} has no label ({documents} rows must label documents 0..{documents})", path.display())]
    Missing {
        /// The file.
        path: PathBuf,
        /// The first document without a row.
        doc: usize,
        /// The number of rows.
        documents: usize,
    },
}

/// The columns a CSV file of true labels may hold them in, the first present taken.
pub const TRUE_COLUMNS: &[&str] = &["label", "truth"];
/// The columns a CSV file of predicted labels may hold them in, the first present taken.
pub const PREDICTED_COLUMNS: &[&str] = &["label", "lda_topic"];

/// Reads a label file (see the module documentation), every document labelled, a CSV file's
/// labels in its `label` column.
pub fn read_labels(path: &Path) -> Result<Vec<Label>, LabelFileError> {
    let text = read_text(path)?;
    parse_labels(&text, path)
}

/// Reads a label file whose CSV form holds the labels in the first of `columns` its header
/// has ([`TRUE_COLUMNS`], [`PREDICTED_COLUMNS`]); `None` for a document whose cell is empty.
pub fn read_label_column(
    path: &Path,
    columns: &[&str],
) -> Result<Vec<Option<Label>>, LabelFileError> {
    let text = read_text(path)?;
    parse_label_column(&text, path, columns)
}

fn read_text(path: &Path) -> Result<String, LabelFileError> {
    fs::read_to_string(path).map_err(|source| LabelFileError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes labels one per line (the first form above).
pub fn write_labels(path: &Path, labels: &[Label]) -> Result<(), LabelFileError> {
    let mut text = String::with_capacity(labels.len() * 3);
    for l in labels {
        text.push_str(&l.to_string());
        text.push('\n');
    }
    fs::write(path, text).map_err(|source| LabelFileError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Parses the text of a label file; `path` names it in errors. Every document must have a
/// label; a CSV file's are in its `label` column.
pub fn parse_labels(text: &str, path: &Path) -> Result<Vec<Label>, LabelFileError> {
    parse_label_column(text, path, &["label"])?
        .into_iter()
        .enumerate()
        .map(|(doc, l)| {
            l.ok_or_else(|| LabelFileError::Unlabelled {
                path: path.to_path_buf(),
                doc,
            })
        })
        .collect()
}

/// Parses the text of a label file whose CSV form holds the labels in the first of `columns`
/// its header has; `None` for a CSV row whose label cell is empty.
pub fn parse_label_column(
    text: &str,
    path: &Path,
    columns: &[&str],
) -> Result<Vec<Option<Label>>, LabelFileError> {
    let bad = |line: usize, message: String| LabelFileError::Line {
        path: path.to_path_buf(),
        line,
        message,
    };
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim()));
    let csv = text.lines().next().is_some_and(|l| l.contains(','));
    if !csv {
        return lines
            .map(|(n, l)| {
                if l.is_empty() {
                    Err(bad(n, "blank line (every document needs a label)".into()))
                } else if l.contains(',') {
                    Err(bad(
                        n,
                        format!(
                            "{l:?} has a comma, but the first line has none, so this is a file \
                             of one label per line, and labels have no comma (a CSV label file \
                             starts with a header line naming its columns, such as `doc,label`)"
                        ),
                    ))
                } else {
                    Ok(Some(Label::parse(l)))
                }
            })
            .collect();
    }
    let Some((_, header)) = lines.next() else {
        return Ok(Vec::new());
    };
    let names: Vec<String> = header
        .split(',')
        .map(|c| c.trim().to_ascii_lowercase())
        .collect();
    let find = |name: &str| names.iter().position(|c| c == name);
    let (Some(doc_at), Some(label_at)) = (find("doc"), columns.iter().find_map(|c| find(c))) else {
        let wanted = match columns {
            [one] => format!("`{one}`"),
            _ => format!(
                "one of {}",
                columns
                    .iter()
                    .map(|c| format!("`{c}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        return Err(bad(
            1,
            format!(
                "the header has the columns {}; a CSV label file needs `doc` (the 0-based \
                 document) and {wanted} (the label)",
                header
                    .split(',')
                    .map(|c| format!("`{}`", c.trim()))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        ));
    };
    let mut rows: Vec<(usize, usize, Option<Label>)> = Vec::new();
    for (n, l) in lines {
        if l.is_empty() {
            continue;
        }
        let fields: Vec<&str> = l.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            return Err(bad(
                n,
                format!(
                    "{l:?} has {} fields, the header {} (labels have no comma)",
                    fields.len(),
                    names.len()
                ),
            ));
        }
        let (doc, label) = (fields[doc_at], fields[label_at]);
        let doc: usize = doc
            .parse()
            .map_err(|_| bad(n, format!("document {doc:?} is not a 0-based index")))?;
        rows.push((doc, n, (!label.is_empty()).then(|| Label::parse(label))));
    }
    rows.sort_by_key(|&(doc, n, _)| (doc, n));
    if let Some(w) = rows.windows(2).find(|w| w[0].0 == w[1].0) {
        return Err(bad(
            w[1].1,
            format!("document {} is labelled twice", w[1].0),
        ));
    }
    let documents = rows.len();
    if let Some(doc) = rows.iter().enumerate().position(|(k, r)| r.0 != k) {
        return Err(LabelFileError::Missing {
            path: path.to_path_buf(),
            doc,
            documents,
        });
    }
    Ok(rows.into_iter().map(|(_, _, l)| l).collect())
}

/// An error of scoring.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ScoreError {
    /// The two labelings have different lengths.
    #[error("{predicted} predicted labels but {truth} true labels")]
    Lengths {
        /// Predicted labels.
        predicted: usize,
        /// True labels.
        truth: usize,
    },
    /// There is nothing to score.
    #[error("no documents to score")]
    Empty,
}

/// The scores of one clustering.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Score<L> {
    /// The distinct predicted labels, sorted: the rows of `confusion`.
    pub clusters: Vec<L>,
    /// The distinct true labels, sorted: the columns of `confusion`.
    pub classes: Vec<L>,
    /// `confusion[i][j]`: documents in cluster i whose class is j.
    pub confusion: Vec<Vec<u64>>,
    /// The class each cluster is matched to; `None` for clusters left over when there are more
    /// clusters than classes (their documents count as wrong).
    pub matching: Vec<(L, Option<L>)>,
    /// Documents in a cluster matched to their own class.
    pub correct: u64,
    /// Documents.
    pub total: u64,
    /// `100 · correct / total`.
    pub percent_correct: f64,
    /// Percent of documents in their cluster's most frequent class (each cluster taken alone,
    /// so two clusters may stand for the same class): never below `percent_correct`.
    pub purity: f64,
    /// Adjusted Rand index (Hubert & Arabie 1985).
    pub adjusted_rand_index: f64,
    /// Mutual information over the arithmetic mean of the two entropies (sklearn's default).
    pub normalized_mutual_information: f64,
}

/// Scores `predicted` against `truth`.
pub fn score<L: Ord + Clone>(predicted: &[L], truth: &[L]) -> Result<Score<L>, ScoreError> {
    if predicted.len() != truth.len() {
        return Err(ScoreError::Lengths {
            predicted: predicted.len(),
            truth: truth.len(),
        });
    }
    if predicted.is_empty() {
        return Err(ScoreError::Empty);
    }
    let distinct = |v: &[L]| {
        let mut d = v.to_vec();
        d.sort();
        d.dedup();
        d
    };
    let (clusters, classes) = (distinct(predicted), distinct(truth));
    let mut confusion = vec![vec![0u64; classes.len()]; clusters.len()];
    for (p, t) in predicted.iter().zip(truth) {
        // Both labels are in their sorted distinct lists by construction.
        let i = clusters.binary_search(p).unwrap_or(0);
        let j = classes.binary_search(t).unwrap_or(0);
        confusion[i][j] += 1;
    }
    let assigned = best_matching(&confusion);
    let correct = assigned
        .iter()
        .enumerate()
        .filter_map(|(i, m)| m.map(|j| confusion[i][j]))
        .sum();
    let total = predicted.len() as u64;
    let majority: u64 = confusion
        .iter()
        .map(|row| row.iter().copied().max().unwrap_or(0))
        .sum();
    Ok(Score {
        matching: clusters
            .iter()
            .zip(&assigned)
            .map(|(c, m)| (c.clone(), m.map(|j| classes[j].clone())))
            .collect(),
        adjusted_rand_index: adjusted_rand_index(&confusion),
        normalized_mutual_information: normalized_mutual_information(&confusion),
        clusters,
        classes,
        confusion,
        correct,
        total,
        percent_correct: 100.0 * correct as f64 / total as f64,
        purity: 100.0 * majority as f64 / total as f64,
    })
}

/// The one-to-one matching of rows to columns with the largest total count (Hungarian
/// method, O(n³) with potentials, on the matrix padded square with zeros). Entry i is row i's
/// column, or `None` when the row was matched to padding (more rows than columns).
pub fn best_matching(counts: &[Vec<u64>]) -> Vec<Option<usize>> {
    let rows = counts.len();
    let cols = counts.first().map_or(0, Vec::len);
    let n = rows.max(cols);
    let max = counts.iter().flatten().copied().max().unwrap_or(0);
    let cost = |i: usize, j: usize| -> i128 {
        let c = if i < rows && j < cols {
            counts[i][j]
        } else {
            0
        };
        i128::from(max) - i128::from(c)
    };
    let assignment = hungarian_min(n, cost);
    (0..rows)
        .map(|i| Some(assignment[i]).filter(|&j| j < cols))
        .collect()
}

/// The assignment of rows to columns of the n×n `cost` with the least total: entry i is row
/// i's column.
fn hungarian_min(n: usize, cost: impl Fn(usize, usize) -> i128) -> Vec<usize> {
    // 1-based arrays with index 0 as the virtual start, after the e-maxx formulation.
    let inf = i128::MAX / 4;
    let (mut u, mut v) = (vec![0i128; n + 1], vec![0i128; n + 1]);
    let (mut p, mut way) = (vec![0usize; n + 1], vec![0usize; n + 1]);
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0;
        let mut minv = vec![inf; n + 1];
        let mut used = vec![false; n + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let (mut delta, mut j1) = (inf, 0);
            for j in 1..=n {
                if !used[j] {
                    let cur = cost(i0 - 1, j - 1) - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=n {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut row_to_col = vec![0; n];
    for j in 1..=n {
        if p[j] != 0 {
            row_to_col[p[j] - 1] = j - 1;
        }
    }
    row_to_col
}

fn choose2(x: u64) -> f64 {
    let x = x as f64;
    x * (x - 1.0) / 2.0
}

fn marginals(table: &[Vec<u64>]) -> (Vec<u64>, Vec<u64>, u64) {
    let cols = table.first().map_or(0, Vec::len);
    let rows: Vec<u64> = table.iter().map(|r| r.iter().sum()).collect();
    let colsum: Vec<u64> = (0..cols)
        .map(|j| table.iter().map(|r| r[j]).sum())
        .collect();
    let n = rows.iter().sum();
    (rows, colsum, n)
}

/// The adjusted Rand index of a contingency table: (index − expected)/(max − expected) over
/// pairs, with 1 when both partitions are trivial in the same way (max = expected).
pub fn adjusted_rand_index(table: &[Vec<u64>]) -> f64 {
    let (a, b, n) = marginals(table);
    let index: f64 = table.iter().flatten().map(|&x| choose2(x)).sum();
    let sa: f64 = a.iter().map(|&x| choose2(x)).sum();
    let sb: f64 = b.iter().map(|&x| choose2(x)).sum();
    let expected = sa * sb / choose2(n).max(f64::MIN_POSITIVE);
    let max = 0.5 * (sa + sb);
    if max == expected {
        1.0
    } else {
        (index - expected) / (max - expected)
    }
}

/// Normalised mutual information, MI / ((H(U) + H(V))/2), natural logarithms; 1 when both
/// partitions have a single block, 0 when only one has.
pub fn normalized_mutual_information(table: &[Vec<u64>]) -> f64 {
    let (a, b, n) = marginals(table);
    let n = n as f64;
    let entropy = |m: &[u64]| -> f64 {
        m.iter()
            .filter(|&&x| x > 0)
            .map(|&x| {
                let p = x as f64 / n;
                -p * p.ln()
            })
            .sum()
    };
    let (hu, hv) = (entropy(&a), entropy(&b));
    if hu == 0.0 && hv == 0.0 {
        return 1.0;
    }
    let mut mi = 0.0;
    for (i, row) in table.iter().enumerate() {
        for (j, &x) in row.iter().enumerate() {
            if x > 0 {
                let x = x as f64;
                mi += x / n * (n * x / (a[i] as f64 * b[j] as f64)).ln();
            }
        }
    }
    (mi / (0.5 * (hu + hv))).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hungarian_by_hand() {
        // Greedy would take the 9 and then 1 + 0; the best is 8 + 7 + 6 = 21.
        let m = vec![vec![9, 8, 0], vec![7, 1, 0], vec![0, 0, 6]];
        assert_eq!(best_matching(&m), vec![Some(1), Some(0), Some(2)]);
        // More clusters than classes: one cluster stays unmatched.
        let m = vec![vec![5, 0], vec![4, 1], vec![0, 3]];
        assert_eq!(best_matching(&m), vec![Some(0), None, Some(1)]);
        // More classes than clusters.
        let m = vec![vec![1, 2, 9]];
        assert_eq!(best_matching(&m), vec![Some(2)]);
    }

    #[test]
    fn scores_by_hand() {
        // truth  a a a b b c;  pred 0 0 1 1 1 1.
        // Contingency (rows 0,1; cols a,b,c): [[2,0,0],[1,2,1]].
        // Matching: 0→a (2), 1→b (2): 4/6 correct.
        // ARI: index = C(2,2)+C(2,2) = 2; rows C(2,2)+C(4,2) = 7; cols C(3,2)+C(2,2) = 4;
        //   expected = 7·4/15 = 1.8667; max = 5.5; ARI = 0.1333/3.6333 = 0.036697
        //   (sklearn.metrics.adjusted_rand_score gives 0.0366972...).
        // NMI: H(U) = −(1/3 ln 1/3 + 2/3 ln 2/3) = 0.636514; H(V) = −(1/2 ln 1/2 + 1/3 ln 1/3 +
        //   1/6 ln 1/6) = 1.011404; MI = 1/3 ln(6·2/(2·3)) + 1/6 ln(6·1/(4·3)) + 1/3 ln(6·2/(4·2))
        //   + 1/6 ln(6·1/(4·1)) = 0.318257; NMI = 0.318257/0.823959 = 0.386254.
        let truth: Vec<&str> = "a a a b b c".split(' ').collect();
        let pred = [0, 0, 1, 1, 1, 1];
        let pred: Vec<String> = pred.iter().map(|p: &i32| p.to_string()).collect();
        let truth: Vec<String> = truth.iter().map(|t| t.to_string()).collect();
        let s = score(&pred, &truth).unwrap();
        assert_eq!(s.confusion, vec![vec![2, 0, 0], vec![1, 2, 1]]);
        assert_eq!((s.correct, s.total), (4, 6));
        assert!((s.percent_correct - 66.666_666_666_666_7).abs() < 1e-9);
        // The majority classes (a, b) differ, so purity is the same.
        assert!((s.purity - s.percent_correct).abs() < 1e-9);
        assert!((s.adjusted_rand_index - 0.036_697_247_706_422_02).abs() < 1e-12);
        assert!((s.normalized_mutual_information - 0.386_254).abs() < 1e-5);
        assert_eq!(
            s.matching,
            vec![
                ("0".into(), Some("a".into())),
                ("1".into(), Some("b".into()))
            ]
        );
    }

    #[test]
    fn purity_lets_two_clusters_stand_for_one_class() {
        // truth a a a a b b; pred 0 0 1 1 1 2: clusters 0 and 1 are both mostly a.
        // One-to-one: at most 2 + 1 = 3 of 6. Purity: 2 + 2 + 1 = 5 of 6.
        let s = score(
            &['0', '0', '1', '1', '1', '2'],
            &['a', 'a', 'a', 'a', 'b', 'b'],
        )
        .unwrap();
        assert_eq!(s.correct, 3);
        assert!((s.percent_correct - 50.0).abs() < 1e-9);
        assert!((s.purity - 500.0 / 6.0).abs() < 1e-9);
    }

    #[test]
    fn degenerate_partitions() {
        let same = score(&[1, 1, 1], &[2, 2, 2]).unwrap();
        assert_eq!(same.adjusted_rand_index, 1.0);
        assert_eq!(same.normalized_mutual_information, 1.0);
        let renamed = score(&[5, 5, 7, 7], &[1, 1, 0, 0]).unwrap();
        assert_eq!(renamed.percent_correct, 100.0);
        assert!((renamed.adjusted_rand_index - 1.0).abs() < 1e-12);
        assert!((renamed.normalized_mutual_information - 1.0).abs() < 1e-12);
        let one_cluster = score(&[0, 0, 0, 0], &[1, 1, 0, 0]).unwrap();
        assert_eq!(one_cluster.normalized_mutual_information, 0.0);
        assert_eq!(one_cluster.adjusted_rand_index, 0.0);
        assert_eq!(score::<u8>(&[], &[]), Err(ScoreError::Empty));
        assert!(matches!(
            score(&[1], &[1, 2]),
            Err(ScoreError::Lengths { .. })
        ));
    }

    #[test]
    fn label_files() {
        let p = Path::new("l.txt");
        assert_eq!(
            parse_labels("2\n10\nchair\n", p).unwrap(),
            vec![Label::Int(2), Label::Int(10), Label::Text("chair".into())]
        );
        assert!(Label::Int(2) < Label::Int(10));
        assert_eq!(
            parse_labels("doc,label\n1,box\n0,ball\n", p).unwrap(),
            vec![Label::Text("ball".into()), Label::Text("box".into())]
        );
        let err = |t: &str| parse_labels(t, p).unwrap_err().to_string();
        assert_eq!(
            err("a\n\nb\n"),
            "l.txt:2: blank line (every document needs a label)"
        );
        assert!(err("doc,label\n0,a\n0,b\n").starts_with("l.txt:3: document 0 is labelled twice"));
        assert!(err("doc,label\n1,a\n").contains("document 0 has no label"));
        assert!(err("doc,label\nx,a\n").starts_with("l.txt:2: document \"x\""));
        assert!(err("0,a\n").starts_with("l.txt:1:"));
        assert_eq!(
            err("doc,label\n0,\n"),
            "l.txt: document 0 has an empty label"
        );
    }

    /// `run`'s segments.csv is read by its columns' names (`truth` for the truth, `lda_topic`
    /// for the prediction), with its empty truth cells as unlabelled documents; a header with
    /// spaces is read; a header without the columns needed says which it has and which are
    /// needed.
    #[test]
    fn csv_label_files_are_read_by_their_columns_names() {
        let p = Path::new("segments.csv");
        let run = "doc,scene,segment,points,truth,purity,lda_topic\n\
                   1,000000.scan,1,200,,,0\n\
                   0,000000.scan,0,300,box,0.990,1\n";
        assert_eq!(
            parse_label_column(run, p, TRUE_COLUMNS).unwrap(),
            vec![Some(Label::Text("box".into())), None]
        );
        assert_eq!(
            parse_label_column(run, p, PREDICTED_COLUMNS).unwrap(),
            vec![Some(Label::Int(1)), Some(Label::Int(0))]
        );
        assert_eq!(
            parse_labels("doc, label\n0, box\n1 , ball\n", p).unwrap(),
            vec![Label::Text("box".into()), Label::Text("ball".into())]
        );
        let e = parse_label_column("doc,class\n0,box\n", p, TRUE_COLUMNS)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "segments.csv:1: the header has the columns `doc`, `class`; a CSV label file needs \
             `doc` (the 0-based document) and one of `label`, `truth` (the label)"
        );
        let e = parse_labels(run, p).unwrap_err().to_string();
        assert!(
            e.ends_with("needs `doc` (the 0-based document) and `label` (the label)"),
            "{e}"
        );
        let e = parse_labels("a\nb,c\n", p).unwrap_err().to_string();
        assert!(
            e.starts_with("segments.csv:2: \"b,c\" has a comma, but the first line"),
            "{e}"
        );
    }

    /// The best total by trying every injection of rows into columns.
    fn brute_force(m: &[Vec<u64>]) -> u64 {
        fn go(m: &[Vec<u64>], i: usize, used: &mut Vec<bool>) -> u64 {
            if i == m.len() {
                return 0;
            }
            let mut best = go(m, i + 1, used); // row i unmatched
            for j in 0..used.len() {
                if !used[j] {
                    used[j] = true;
                    best = best.max(m[i][j] + go(m, i + 1, used));
                    used[j] = false;
                }
            }
            best
        }
        go(m, 0, &mut vec![false; m[0].len()])
    }

    proptest::proptest! {
        #[test]
        fn hungarian_matches_brute_force(
            rows in 1usize..6, cols in 1usize..6,
            cells in proptest::collection::vec(0u64..20, 36)
        ) {
            let m: Vec<Vec<u64>> = (0..rows).map(|i| cells[i * 6..i * 6 + cols].to_vec()).collect();
            let a = best_matching(&m);
            let mut seen = vec![false; cols];
            let mut total = 0;
            for (i, j) in a.iter().enumerate() {
                if let Some(j) = *j {
                    proptest::prop_assert!(!seen[j]);
                    seen[j] = true;
                    total += m[i][j];
                }
            }
            proptest::prop_assert_eq!(a.iter().flatten().count(), rows.min(cols));
            proptest::prop_assert_eq!(total, brute_force(&m));
        }

        #[test]
        fn scores_are_invariant_under_renaming(labels in proptest::collection::vec((0u8..4, 0u8..4), 1..40)) {
            let (p, t): (Vec<u8>, Vec<u8>) = labels.into_iter().unzip();
            let a = score(&p, &t).unwrap();
            let renamed: Vec<u8> = p.iter().map(|x| 10 - x).collect();
            let b = score(&renamed, &t).unwrap();
            proptest::prop_assert_eq!(a.correct, b.correct);
            proptest::prop_assert!((a.adjusted_rand_index - b.adjusted_rand_index).abs() < 1e-12);
            proptest::prop_assert!((a.normalized_mutual_information - b.normalized_mutual_information).abs() < 1e-12);
            proptest::prop_assert!(a.adjusted_rand_index <= 1.0 + 1e-12);
            proptest::prop_assert!((0.0..=1.0 + 1e-12).contains(&a.normalized_mutual_information));
        }
    }
}
