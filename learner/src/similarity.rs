//! Histogram intersection between segments, and the thesis's intra/inter-class summary (§4.4,
//! §5.2).
//!
//! Each document's word histogram is normalised to sum to 1; the intersection of two is the sum
//! over words of the smaller value (1 for identical distributions, 0 for disjoint ones).
//!
//! With a class per document: the intra-class similarity of a class is the mean intersection
//! over its pairs of distinct documents (self-pairs, always 1, are left out; a class of one
//! document has none and is `None`), and the intra-class value is the mean over the classes
//! that have one. The inter-class similarity of two classes is the mean over all cross pairs;
//! the inter-class value is that of the most similar pair of classes. The ratio is inter / intra
//! (lower is better separated).

use crate::ldac::Document;

/// Errors of the similarity computations.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum SimilarityError {
    /// A document has no words, so its histogram cannot be normalised.
    #[error("document {0} is empty")]
    EmptyDocument(usize),
    /// The classes do not match the documents.
    #[error("{classes} classes for {documents} documents")]
    LengthMismatch {
        /// The number of documents.
        documents: usize,
        /// The number of class entries.
        classes: usize,
    },
    /// Fewer than two classes: inter-class similarity is undefined.
    #[error("need at least two classes, got {0}")]
    TooFewClasses(usize),
}

/// Σ_w min(p_w, q_w): the histogram intersection of two documents' normalised word
/// histograms (both non-empty). One definition for the similarity matrix and the baseline's
/// distance.
pub fn histogram_intersection(a: &Document, b: &Document) -> f64 {
    let (ta, tb) = (a.tokens() as f64, b.tokens() as f64);
    let (ea, eb) = (a.entries(), b.entries());
    let (mut i, mut j, mut sum) = (0, 0, 0.0);
    // Both are sorted by word id: merge.
    while i < ea.len() && j < eb.len() {
        match ea[i].0.cmp(&eb[j].0) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                sum += (f64::from(ea[i].1) / ta).min(f64::from(eb[j].1) / tb);
                i += 1;
                j += 1;
            }
        }
    }
    sum
}

/// A symmetric n × n matrix of intersections, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    n: usize,
    values: Vec<f64>,
}

impl Matrix {
    /// The number of documents.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether there are no documents.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The intersection of documents `i` and `j`.
    ///
    /// # Panics
    /// If `i` or `j` is out of range.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        assert!(
            i < self.n && j < self.n,
            "index ({i}, {j}) outside {0}×{0}",
            self.n
        );
        self.values[i * self.n + j]
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.values[i * self.n..(i + 1) * self.n]
    }
}

/// The histogram-intersection matrix of the documents.
pub fn intersection_matrix(docs: &[Document]) -> Result<Matrix, SimilarityError> {
    if let Some(i) = docs.iter().position(|d| d.tokens() == 0) {
        return Err(SimilarityError::EmptyDocument(i));
    }
    let n = docs.len();
    let mut values = vec![0.0; n * n];
    for i in 0..n {
        values[i * n + i] = histogram_intersection(&docs[i], &docs[i]);
        for j in i + 1..n {
            let v = histogram_intersection(&docs[i], &docs[j]);
            values[i * n + j] = v;
            values[j * n + i] = v;
        }
    }
    Ok(Matrix { n, values })
}

/// The intra- and inter-class summary of a similarity matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassSimilarity {
    /// The distinct classes, ascending.
    pub classes: Vec<u32>,
    /// Per class (same order), the mean intersection over its pairs of distinct documents.
    pub intra_per_class: Vec<Option<f64>>,
    /// Per pair of classes (same order, symmetric), the mean intersection over the pairs of a
    /// document of one and a document of the other: the thesis's class × class figures
    /// (5.9–5.13). The diagonal is [`ClassSimilarity::intra_per_class`].
    pub pairs: Vec<Vec<Option<f64>>>,
    /// The mean of the defined per-class intra values (`None` if no class has two documents).
    pub intra: Option<f64>,
    /// The most similar pair of classes and their mean cross intersection.
    pub inter: (u32, u32, f64),
    /// `inter / intra`.
    pub ratio: Option<f64>,
}

impl ClassSimilarity {
    /// The ratio of class `a` (an index into [`ClassSimilarity::classes`]), as the thesis reads
    /// its figures: the mean intersection of its documents with those of the most similar other
    /// class over that of its documents with each other. Above 1, its documents are more like
    /// another class's than like each other. `None` for a class of one document (no intra
    /// value) or whose documents share no word.
    pub fn class_ratio(&self, a: usize) -> Option<(u32, f64)> {
        let intra = self.pairs.get(a)?.get(a).copied().flatten()?;
        let (b, inter) = self.pairs[a]
            .iter()
            .enumerate()
            .filter(|&(b, _)| b != a)
            .filter_map(|(b, v)| v.map(|v| (b, v)))
            .max_by(|x, y| x.1.total_cmp(&y.1))?;
        (intra > 0.0).then(|| (self.classes[b], inter / intra))
    }
}

/// Summarises `matrix` given the class of every document.
pub fn class_similarity(
    matrix: &Matrix,
    classes: &[u32],
) -> Result<ClassSimilarity, SimilarityError> {
    if classes.len() != matrix.len() {
        return Err(SimilarityError::LengthMismatch {
            documents: matrix.len(),
            classes: classes.len(),
        });
    }
    let mut distinct: Vec<u32> = classes.to_vec();
    distinct.sort_unstable();
    distinct.dedup();
    if distinct.len() < 2 {
        return Err(SimilarityError::TooFewClasses(distinct.len()));
    }
    let members: Vec<Vec<usize>> = distinct
        .iter()
        .map(|&c| (0..classes.len()).filter(|&i| classes[i] == c).collect())
        .collect();
    let intra_per_class: Vec<Option<f64>> = members
        .iter()
        .map(|m| {
            let mut sum = 0.0;
            let mut pairs = 0usize;
            for (a, &i) in m.iter().enumerate() {
                for &j in &m[a + 1..] {
                    sum += matrix.get(i, j);
                    pairs += 1;
                }
            }
            (pairs > 0).then(|| sum / pairs as f64)
        })
        .collect();
    let defined: Vec<f64> = intra_per_class.iter().flatten().copied().collect();
    let intra = (!defined.is_empty()).then(|| defined.iter().sum::<f64>() / defined.len() as f64);
    let mut inter = (distinct[0], distinct[1], f64::NEG_INFINITY);
    let mut pairs: Vec<Vec<Option<f64>>> = intra_per_class
        .iter()
        .enumerate()
        .map(|(a, &intra)| {
            let mut row = vec![None; distinct.len()];
            row[a] = intra;
            row
        })
        .collect();
    for a in 0..distinct.len() {
        for b in a + 1..distinct.len() {
            let mut sum = 0.0;
            for &i in &members[a] {
                for &j in &members[b] {
                    sum += matrix.get(i, j);
                }
            }
            let mean = sum / (members[a].len() * members[b].len()) as f64;
            pairs[a][b] = Some(mean);
            pairs[b][a] = Some(mean);
            if mean > inter.2 {
                inter = (distinct[a], distinct[b], mean);
            }
        }
    }
    let ratio = intra.filter(|&v| v > 0.0).map(|v| inter.2 / v);
    Ok(ClassSimilarity {
        classes: distinct,
        intra_per_class,
        pairs,
        intra,
        inter,
        ratio,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_intersections_and_class_summary() {
        let docs = [
            Document::from_counts([(0, 2), (1, 2)]), // (.5, .5, 0)
            Document::from_counts([(0, 1), (1, 3)]), // (.25, .75, 0)
            Document::from_counts([(2, 5)]),         // (0, 0, 1)
            Document::from_counts([(1, 1), (2, 1)]), // (0, .5, .5)
        ];
        let m = intersection_matrix(&docs).unwrap();
        assert_eq!(m.get(0, 0), 1.0);
        assert_eq!(m.get(0, 1), 0.75);
        assert_eq!(m.get(1, 0), 0.75);
        assert_eq!(m.get(0, 2), 0.0);
        assert_eq!(m.get(2, 3), 0.5);
        assert_eq!(m.get(1, 3), 0.5);
        let s = class_similarity(&m, &[7, 7, 9, 9]).unwrap();
        assert_eq!(s.classes, vec![7, 9]);
        assert_eq!(s.intra_per_class, vec![Some(0.75), Some(0.5)]);
        assert_eq!(s.intra, Some(0.625));
        // cross pairs: (0,2)=0, (0,3)=.5, (1,2)=0, (1,3)=.5 → 0.25.
        assert_eq!(s.inter, (7, 9, 0.25));
        assert_eq!(s.ratio, Some(0.4));
        assert_eq!(
            s.pairs,
            vec![vec![Some(0.75), Some(0.25)], vec![Some(0.25), Some(0.5)]]
        );
        // Per class: 0.25 / 0.75 and 0.25 / 0.5, each against the other class.
        assert_eq!(s.class_ratio(0), Some((9, 0.25 / 0.75)));
        assert_eq!(s.class_ratio(1), Some((7, 0.5)));
        // A class of one document has no intra value, so no ratio; its pairs are there.
        let three =
            intersection_matrix(&[docs[0].clone(), docs[1].clone(), docs[2].clone()]).unwrap();
        let s = class_similarity(&three, &[7, 7, 9]).unwrap();
        assert_eq!(s.pairs[1], vec![Some(0.0), None]);
        assert_eq!(s.class_ratio(1), None);
        assert_eq!(s.class_ratio(0), Some((9, 0.0)));
        assert_eq!(
            intersection_matrix(&[Document::default()]),
            Err(SimilarityError::EmptyDocument(0))
        );
        assert_eq!(
            class_similarity(&m, &[1, 1, 1, 1]),
            Err(SimilarityError::TooFewClasses(1))
        );
    }
}
