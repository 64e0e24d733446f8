//! Integration tests of the learner's models: LDA training and fold-in, the model file, the
//! hierarchical baseline, scoring, and the commands that expose them.

// The helpers below are test code too; clippy only exempts `#[test]` functions themselves.

use crate::learn;
use std::path::{Path, PathBuf};

use rand_xoshiro::Xoshiro256PlusPlus;
use rand_xoshiro::rand_core::SeedableRng;
use tiltscan_learner::evaluate::{self, Label};
use tiltscan_learner::hclust::{self, Linkage};
use tiltscan_learner::lda::{self, InferParams, LdaError, LdaParams, ln_gamma};
use tiltscan_learner::ldac::{self, Document};
use tiltscan_learner::model::{CorpusReference, ModelFile, ModelFileError};
use tiltscan_learner::spin::{SpinKind, SpinParams};
use tiltscan_learner::synth::{self, SynthCorpus, SynthParams};
use tiltscan_learner::vocab::Vocabulary;

fn corpus(documents: usize, topics: usize, length: usize, seed: u64) -> SynthCorpus {
    let p = SynthParams {
        documents,
        vocabulary: 400,
        topics,
        alpha: 0.05,
        beta: 0.05,
        length,
        compact: false,
    };
    synth::generate(&p, &mut Xoshiro256PlusPlus::seed_from_u64(seed)).unwrap()
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
}

/// 16 chunks, so that small test corpora exercise the parallel sampler.
fn params(topics: usize) -> LdaParams {
    LdaParams {
        chunks: Some(16),
        iterations: 60,
        burn_in: 30,
        sample_lag: 5,
        trace_every: 10,
        ..LdaParams::new(topics)
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tiltscan-models-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn bit_identical_on_one_and_two_threads_and_across_runs() {
    let c = corpus(40, 4, 150, 1);
    let p = params(4);
    let one = pool(1).install(|| lda::train(&c.docs, &p, 42)).unwrap();
    let two = pool(2).install(|| lda::train(&c.docs, &p, 42)).unwrap();
    let again = pool(2).install(|| lda::train(&c.docs, &p, 42)).unwrap();
    for other in [&two, &again] {
        assert_eq!(one.all_assignments(), other.all_assignments());
        assert_eq!(one.model(), other.model());
        // Bit-identical floats, not merely close ones.
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(one.phi()), bits(other.phi()));
        assert_eq!(bits(one.theta()), bits(other.theta()));
        assert_eq!(one.trace(), other.trace());
    }
    let other_seed = pool(2).install(|| lda::train(&c.docs, &p, 43)).unwrap();
    assert_ne!(one.all_assignments(), other_seed.all_assignments());
}

#[test]
fn the_first_sweep_runs_as_one_chunk_and_later_sweeps_in_chunks() {
    let c = corpus(40, 4, 150, 2);
    let run = |chunks: usize, iterations: usize| {
        let p = LdaParams {
            chunks: Some(chunks),
            iterations,
            burn_in: 0,
            sample_lag: 1,
            trace_every: 1,
            ..LdaParams::new(4)
        };
        pool(2).install(|| lda::train(&c.docs, &p, 5)).unwrap()
    };
    assert_eq!(lda::WARMUP_SWEEPS, 1);
    // After the warm-up sweep, 16 chunks are where 1 chunk is...
    assert_eq!(run(16, 1).all_assignments(), run(1, 1).all_assignments());
    // ...and after the next they are not: that sweep ran in chunks.
    assert_ne!(run(16, 2).all_assignments(), run(1, 2).all_assignments());
}

#[test]
fn several_chains_keep_the_most_likely_one() {
    let c = corpus(30, 3, 120, 3);
    let one = params(3);
    let lls: Vec<f64> = (0..4)
        .map(|k| {
            lda::train(&c.docs, &one, lda::chain_seed(7, k))
                .unwrap()
                .log_likelihood_per_token()
        })
        .collect();
    // Chain 0 is the run's own seed: one chain is the single-chain run.
    assert_eq!(lda::chain_seed(7, 0), 7);
    let four = LdaParams {
        chains: 4,
        ..one.clone()
    };
    let best = pool(2).install(|| lda::train(&c.docs, &four, 7)).unwrap();
    // The chains are reduced as they finish; the pick must not depend on the order.
    let serial = pool(1).install(|| lda::train(&c.docs, &four, 7)).unwrap();
    assert_eq!(best.all_assignments(), serial.all_assignments());
    let max = lls.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(best.log_likelihood_per_token(), max);
    let k = lls.iter().position(|&l| l == max).unwrap();
    let alone = lda::train(&c.docs, &one, lda::chain_seed(7, k)).unwrap();
    assert_eq!(best.all_assignments(), alone.all_assignments());
    // The chains differ, or the selection would be a no-op.
    assert!(lls.iter().any(|&l| l != lls[0]), "{lls:?}");
    let zero = LdaParams { chains: 0, ..one };
    assert_eq!(
        lda::train(&c.docs, &zero, 7).unwrap_err(),
        LdaError::ZeroParameter("chains")
    );
}

#[test]
fn fold_in_is_deterministic_across_threads() {
    let c = corpus(30, 3, 120, 2);
    let fit = lda::train(&c.docs, &params(3), 5).unwrap();
    let ip = InferParams::default();
    let a = pool(1)
        .install(|| fit.model().infer(&c.docs, &ip, 9))
        .unwrap();
    let b = pool(2)
        .install(|| fit.model().infer(&c.docs, &ip, 9))
        .unwrap();
    assert_eq!(a, b);
}

#[test]
fn recovers_the_dominant_topics_of_synthetic_corpora() {
    for (topics, seed) in [(3, 10), (6, 11)] {
        let c = corpus(120, topics, 300, seed);
        // Automatic chunks: one for a corpus this small, i.e. exact Gibbs.
        let p = LdaParams {
            chunks: None,
            ..params(topics)
        };
        let fit = lda::train(&c.docs, &p, seed).unwrap();
        assert_eq!(fit.chunks(), 1);
        let s = evaluate::score(&fit.doc_topic(), &c.dominant).unwrap();
        assert!(
            s.percent_correct >= 95.0,
            "T = {topics}: {}",
            s.percent_correct
        );
        // Folding the same documents in gives the same answer almost everywhere.
        let inf = fit
            .model()
            .infer(&c.docs, &InferParams::default(), 1)
            .unwrap();
        let agree = evaluate::score(&inf.doc_topic(), &fit.doc_topic()).unwrap();
        assert!(
            agree.percent_correct >= 95.0,
            "fold-in: {}",
            agree.percent_correct
        );
        // The log-likelihood climbs from the random start.
        let trace = fit.trace();
        assert!(
            trace.last().unwrap().log_likelihood_per_token
                > trace[0].log_likelihood_per_token + 0.1
        );
    }
}

#[test]
fn estimates_are_distributions_and_counts_match_assignments() {
    let c = corpus(25, 5, 80, 3);
    let fit = lda::train(&c.docs, &params(5), 1).unwrap();
    let m = fit.model();
    for j in 0..5 {
        assert!((fit.phi_row(j).iter().sum::<f64>() - 1.0).abs() < 1e-9);
    }
    for d in 0..25 {
        assert!((fit.theta_row(d).iter().sum::<f64>() - 1.0).abs() < 1e-9);
    }
    // Recount n_wj from the per-token topics.
    let mut counts = vec![0u32; m.vocabulary() * 5];
    for d in 0..25 {
        let words: Vec<u32> = fit.token_topics(d).map(|(w, _)| w).collect();
        assert_eq!(Document::from_tokens(words), c.docs[d]);
        for (w, z) in fit.token_topics(d) {
            counts[w as usize * 5 + usize::from(z)] += 1;
        }
    }
    assert_eq!(counts, m.word_topic());
    assert_eq!(
        m.topic_totals().iter().map(|&n| u64::from(n)).sum::<u64>(),
        fit.tokens()
    );
}

/// log p(w, z) by the formula, for the brute-force posterior.
fn log_joint(docs: &[Vec<u32>], z: &[Vec<usize>], v: usize, t: usize, a: f64, b: f64) -> f64 {
    let mut nwk = vec![0.0; v * t];
    let mut nk = vec![0.0; t];
    let mut ll = 0.0;
    for (words, topics) in docs.iter().zip(z) {
        let mut nd = vec![0.0; t];
        for (&w, &k) in words.iter().zip(topics) {
            nwk[w as usize * t + k] += 1.0;
            nk[k] += 1.0;
            nd[k] += 1.0;
        }
        ll += ln_gamma(t as f64 * a) - ln_gamma(words.len() as f64 + t as f64 * a);
        for n in nd {
            ll += ln_gamma(n + a) - ln_gamma(a);
        }
    }
    for k in 0..t {
        ll += ln_gamma(v as f64 * b) - ln_gamma(nk[k] + v as f64 * b);
        for w in 0..v {
            ll += ln_gamma(nwk[w * t + k] + b) - ln_gamma(b);
        }
    }
    ll
}

#[test]
fn exact_gibbs_samples_the_brute_force_posterior() {
    // Two documents, four tokens, two topics: 16 states, whose posterior p(z | w) we enumerate.
    // Many short chains from different seeds (chunks = 1: exact Gibbs) must visit the states in
    // those proportions.
    let words = [vec![0u32, 0], vec![0, 1]];
    let docs: Vec<Document> = words
        .iter()
        .map(|w| Document::from_tokens(w.clone()))
        .collect();
    let (v, t, a, b) = (2, 2, 0.3, 0.2);
    let mut posterior = [0.0; 16];
    for (s, p) in posterior.iter_mut().enumerate() {
        let z = vec![vec![s & 1, (s >> 1) & 1], vec![(s >> 2) & 1, (s >> 3) & 1]];
        *p = log_joint(&words, &z, v, t, a, b).exp();
    }
    let total: f64 = posterior.iter().sum();
    posterior.iter_mut().for_each(|p| *p /= total);

    let p = LdaParams {
        alpha: a,
        beta: b,
        iterations: 8,
        burn_in: 7,
        sample_lag: 1,
        chunks: Some(1),
        trace_every: 100,
        ..LdaParams::new(2)
    };
    let runs = 6000;
    let mut freq = [0.0; 16];
    for seed in 0..runs {
        let fit = lda::train(&docs, &p, seed).unwrap();
        let z = fit.all_assignments();
        let s = usize::from(z[0])
            | usize::from(z[1]) << 1
            | usize::from(z[2]) << 2
            | usize::from(z[3]) << 3;
        freq[s] += 1.0 / runs as f64;
    }
    for s in 0..16 {
        let sd = (posterior[s] * (1.0 - posterior[s]) / runs as f64).sqrt();
        assert!(
            (freq[s] - posterior[s]).abs() < 4.0 * sd + 1e-3,
            "state {s}: {} vs {}",
            freq[s],
            posterior[s]
        );
    }
}

#[test]
fn the_traced_likelihood_is_the_collapsed_joint() {
    let c = corpus(5, 3, 30, 4);
    let fit = lda::train(&c.docs, &params(3), 2).unwrap();
    let words: Vec<Vec<u32>> = (0..5)
        .map(|d| fit.token_topics(d).map(|(w, _)| w).collect())
        .collect();
    let z: Vec<Vec<usize>> = (0..5)
        .map(|d| fit.token_topics(d).map(|(_, k)| usize::from(k)).collect())
        .collect();
    let v = fit.model().vocabulary();
    let expected = log_joint(&words, &z, v, 3, 0.05, 0.05) / fit.tokens() as f64;
    assert!((fit.log_likelihood_per_token() - expected).abs() < 1e-9);
}

#[test]
fn automatic_chunks_are_powers_of_two() {
    assert_eq!(lda::auto_chunks(0), 1);
    assert_eq!(lda::auto_chunks(100_000), 1);
    assert_eq!(lda::auto_chunks(3 * 65_536), 2);
    assert_eq!(lda::auto_chunks(2_000_000), 16);
    assert_eq!(lda::auto_chunks(usize::MAX), 16);
}

#[test]
fn parameters_are_checked_first() {
    let docs = [Document::from_tokens([0, 1])];
    let bad = |f: fn(&mut LdaParams)| {
        let mut p = LdaParams::new(2);
        f(&mut p);
        lda::train(&docs, &p, 0).unwrap_err()
    };
    assert_eq!(bad(|p| p.topics = 0), LdaError::Topics(0));
    assert!(matches!(
        bad(|p| p.alpha = 0.0),
        LdaError::Prior { name: "alpha", .. }
    ));
    assert!(matches!(
        bad(|p| p.beta = f64::NAN),
        LdaError::Prior { name: "beta", .. }
    ));
    assert!(matches!(
        bad(|p| p.burn_in = p.iterations),
        LdaError::BurnIn { .. }
    ));
    assert_eq!(
        bad(|p| p.chunks = Some(0)),
        LdaError::ZeroParameter("chunks")
    );
    assert_eq!(
        bad(|p| p.vocabulary = Some(1)),
        LdaError::WordOutOfVocabulary {
            document: 0,
            word: 1,
            vocabulary: 1
        }
    );
    assert_eq!(
        lda::train(&[Document::default()], &LdaParams::new(2), 0).unwrap_err(),
        LdaError::EmptyCorpus
    );
    let fit = lda::train(&docs, &params(2), 0).unwrap();
    let unseen = [Document::from_tokens([7])];
    assert!(matches!(
        fit.model().infer(&unseen, &InferParams::default(), 0),
        Err(LdaError::WordOutOfVocabulary { word: 7, .. })
    ));
}

#[test]
fn model_file_round_trips_and_refuses_other_versions() {
    let c = corpus(10, 2, 50, 5);
    let fit = lda::train(&c.docs, &params(2), 0).unwrap();
    let dir = scratch("model");
    let path = dir.join("m.lda");
    let file = ModelFile {
        model: fit.model().clone(),
        vocabulary: tiltscan_learner::model::VocabularyRef {
            size: fit.model().vocabulary(),
            fingerprint: Some("0123abcd".into()),
        },
        features: [("spin".to_string(), "2".to_string())].into(),
        training: tiltscan_learner::model::TrainingRecord {
            iterations: 60,
            burn_in: 30,
            sample_lag: 5,
            chunks: 16,
            seed: 0,
            documents: 10,
            tokens: fit.tokens(),
            log_likelihood_per_token: fit.log_likelihood_per_token(),
        },
    };
    file.save(&path).unwrap();
    assert_eq!(ModelFile::load(&path).unwrap(), file);
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[8..12].copy_from_slice(&7u32.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let err = ModelFile::load(&path).unwrap_err();
    assert!(matches!(
        err,
        ModelFileError::UnsupportedVersion {
            found: 7,
            supported: 1,
            ..
        }
    ));
    assert!(err.to_string().contains("m.lda"), "{err}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn hclust_separates_well_separated_topics() {
    let c = corpus(40, 3, 300, 6);
    for linkage in [Linkage::Single, Linkage::Average, Linkage::Complete] {
        let labels = hclust::cluster(&c.docs, linkage, 3).unwrap();
        assert_eq!(labels.len(), 40);
        assert!(labels.iter().all(|&l| l < 3));
    }
    let avg = hclust::cluster(&c.docs, Linkage::Average, 3).unwrap();
    let s = evaluate::score(&avg, &c.dominant).unwrap();
    assert!(s.percent_correct >= 90.0, "{}", s.percent_correct);
}

// --- the commands ---

fn write_corpus(dir: &Path, c: &SynthCorpus) -> PathBuf {
    let path = dir.join("corpus.ldac");
    ldac::write(std::fs::File::create(&path).unwrap(), &c.docs).unwrap();
    path
}

#[test]
fn cli_lda_infer_score_and_hclust() {
    let dir = scratch("cli");
    let c = corpus(30, 3, 200, 7);
    let input = write_corpus(&dir, &c);
    let input = input.to_str().unwrap();
    let model = dir.join("m.lda");
    let pred = dir.join("pred.txt");
    let out = learn(&[
        "lda",
        "--input",
        input,
        "--topics",
        "3",
        "--iterations",
        "60",
        "--threads",
        "2",
        "--seed",
        "3",
        "--json",
        "--out",
        model.to_str().unwrap(),
        "--labels",
        pred.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["tokens_per_second"].as_f64().unwrap() > 0.0);
    assert!(v["log_likelihood_per_token"].as_f64().unwrap() < 0.0);
    let doc_topic: Vec<usize> = serde_json::from_value(v["doc_topic"].clone()).unwrap();
    assert_eq!(doc_topic.len(), 30);

    // The same run on one thread prints the same topics.
    let one = learn(&[
        "lda",
        "--input",
        input,
        "--topics",
        "3",
        "--iterations",
        "60",
        "--threads",
        "1",
        "--seed",
        "3",
        "--json",
    ]);
    let v1: serde_json::Value = serde_json::from_slice(&one.stdout).unwrap();
    assert_eq!(v1["doc_topic"], v["doc_topic"]);
    // The throughput counts every chain's sampling: tokens × iterations × chains / seconds
    // (it ignored the chains, and --chains 4 looked three times slower than one chain).
    let chains = learn(&[
        "lda",
        "--input",
        input,
        "--topics",
        "3",
        "--iterations",
        "60",
        "--chains",
        "3",
        "--json",
    ]);
    let v3: serde_json::Value = serde_json::from_slice(&chains.stdout).unwrap();
    assert_eq!(v3["chains"], 3);
    let f = |k: &str| v3[k].as_f64().unwrap();
    let expected = f("tokens") * 60.0 * 3.0 / f("seconds");
    assert!(
        (f("tokens_per_second") - expected).abs() <= 1e-9 * expected,
        "{v3}"
    );
    assert_eq!(
        v1["log_likelihood_per_token"],
        v["log_likelihood_per_token"]
    );

    let truth = dir.join("truth.csv");
    let rows: String = c
        .dominant
        .iter()
        .enumerate()
        .map(|(d, t)| format!("{d},topic{t}\n"))
        .collect();
    std::fs::write(&truth, format!("doc,label\n{rows}")).unwrap();
    let out = learn(&[
        "score",
        "--pred",
        pred.to_str().unwrap(),
        "--truth",
        truth.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(s["percent_correct"].as_f64().unwrap() >= 90.0, "{s}");
    assert!(s["adjusted_rand_index"].as_f64().is_some());

    let out = learn(&[
        "infer",
        "--model",
        model.to_str().unwrap(),
        "--input",
        input,
        "--json",
        "--tokens",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let inf: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(inf["doc_topic"].as_array().unwrap().len(), 30);
    assert_eq!(
        inf["token_topics"][0].as_array().unwrap().len() as u64,
        c.docs[0].tokens()
    );

    let out = learn(&[
        "hclust",
        "--input",
        input,
        "--linkage",
        "complete",
        "--clusters",
        "3",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let h: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(h["labels"].as_array().unwrap().len(), 30);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn cli_names_bad_input() {
    let dir = scratch("bad");
    let bad = dir.join("bad.ldac");
    std::fs::write(&bad, "2 0:1 1:1\n1 4:x\n").unwrap();
    let out = learn(&["lda", "--input", bad.to_str().unwrap(), "--topics", "2"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.ldac:2:") && err.contains("4:x"), "{err}");

    let fake = dir.join("v9.lda");
    let mut bytes = b"TSLDAMDL".to_vec();
    bytes.extend_from_slice(&9u32.to_le_bytes());
    bytes.extend_from_slice(&[0; 12]);
    std::fs::write(&fake, bytes).unwrap();
    let good = dir.join("good.ldac");
    std::fs::write(&good, "1 0:3\n").unwrap();
    let out = learn(&[
        "infer",
        "--model",
        fake.to_str().unwrap(),
        "--input",
        good.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("v9.lda") && err.contains("version 9"), "{err}");

    let out = learn(&[
        "lda",
        "--input",
        good.to_str().unwrap(),
        "--topics",
        "2",
        "--alpha=-1",
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("alpha must be a positive"));

    let labels = dir.join("l.txt");
    std::fs::write(&labels, "a\nb\n").unwrap();
    let three = dir.join("three.txt");
    std::fs::write(&three, "a\nb\nc\n").unwrap();
    let out = learn(&[
        "score",
        "--pred",
        labels.to_str().unwrap(),
        "--truth",
        three.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("2 predicted labels but 3 true labels"));
    std::fs::remove_dir_all(dir).unwrap();
}

/// Writes a vocabulary.txt of `size` four-symbol words (raster 2) into `dir`, the word of id i
/// being the digits of `order(i)` in base `symbols`, as `features --out` would.
fn write_vocabulary(dir: &Path, size: usize, support: f64, order: impl Fn(usize) -> usize) {
    let params = SpinParams::new(SpinKind::Angles, support, 2, 5).unwrap();
    let symbols = params.symbols();
    assert!(symbols.pow(4) >= size);
    let mut v = Vocabulary::new(4);
    for i in 0..size {
        let n = order(i);
        let word: Vec<u16> = (0..4u32)
            .map(|d| (n / symbols.pow(d) % symbols) as u16)
            .collect();
        v.intern(&word).unwrap();
    }
    let file = std::fs::File::create(dir.join("vocabulary.txt")).unwrap();
    v.write(file, &params).unwrap();
}

#[test]
fn the_model_records_its_vocabulary_and_infer_refuses_another() {
    let c = corpus(20, 2, 100, 8);
    let (same, reordered, other_support) = (scratch("voc-a"), scratch("voc-b"), scratch("voc-c"));
    for d in [&same, &reordered, &other_support] {
        write_corpus(d, &c);
    }
    write_vocabulary(&same, 400, 0.2, |i| i);
    // The same words under other ids, and the same words from other spin images.
    write_vocabulary(&reordered, 400, 0.2, |i| 399 - i);
    write_vocabulary(&other_support, 400, 0.3, |i| i);
    let bags = same.join("corpus.ldac");
    let model = same.join("m.lda");
    let (bags_s, model_s) = (bags.to_str().unwrap(), model.to_str().unwrap());
    let out = learn(&[
        "lda",
        "--input",
        bags_s,
        "--topics",
        "2",
        "--iterations",
        "20",
        "--out",
        model_s,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let file = ModelFile::load(&model).unwrap();
    let reference = CorpusReference::beside(&bags).unwrap().unwrap();
    assert_eq!(file.vocabulary, reference.vocabulary);
    assert_eq!(file.model.vocabulary(), 400);
    assert!(
        file.vocabulary
            .fingerprint
            .as_deref()
            .unwrap()
            .starts_with("fnv1a64:")
    );
    assert_eq!(file.features["type"], "2");
    assert_eq!(file.features["support"], "0.2");
    assert_eq!(file.features["raster"], "2");
    assert_eq!(file.features["levels"], "5");

    let infer = |dir: &Path| {
        let input = dir.join("corpus.ldac");
        let out = learn(&[
            "infer",
            "--model",
            model_s,
            "--input",
            input.to_str().unwrap(),
            "--iterations",
            "10",
        ]);
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (ok, err) = infer(&same);
    assert!(ok, "{err}");
    let (ok, err) = infer(&reordered);
    assert!(!ok);
    assert!(
        err.contains("does not fit the model") && err.contains("vocabulary"),
        "{err}"
    );
    let (ok, err) = infer(&other_support);
    assert!(!ok);
    assert!(err.contains("feature parameter support"), "{err}");

    let out = learn(&[
        "lda",
        "--input",
        bags_s,
        "--topics",
        "2",
        "--vocabulary",
        "500",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("disagrees with the 400 words"));
    for d in [same, reordered, other_support] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn labels_of_both_kinds_score_together() {
    let pred: Vec<Label> = [0usize, 0, 1, 1].into_iter().map(Label::from).collect();
    let truth = evaluate::parse_labels("doc,label\n0,box\n1,box\n2,ball\n3,ball\n", Path::new("t"))
        .unwrap();
    assert_eq!(
        evaluate::score(&pred, &truth).unwrap().percent_correct,
        100.0
    );
}

/// `score --truth RUN/segments.csv` takes the `truth` column by its name (it said the header
/// "has no comma"), leaving out and counting the documents with an empty truth (segments
/// mostly background), and `--pred` the same file's `lda_topic`; a header with spaces is read.
#[test]
fn score_reads_runs_segments_csv_by_its_columns() {
    let dir = scratch("score-csv");
    let segments = dir.join("segments.csv");
    std::fs::write(
        &segments,
        "doc,scene,segment,points,truth,purity,lda_topic\n\
         0,000000.scan,0,300,box,0.990,1\n\
         1,000000.scan,1,200,,,0\n\
         2,000001.scan,0,250,ball,1.000,0\n\
         3,000001.scan,1,240,box,0.970,0\n",
    )
    .unwrap();
    let pred = dir.join("pred.csv");
    std::fs::write(&pred, "doc, label\n0, 7\n1, 7\n2, 8\n3, 7\n").unwrap();
    let score = |pred: &Path| {
        let out = learn(&[
            "score",
            "--pred",
            pred.to_str().unwrap(),
            "--truth",
            segments.to_str().unwrap(),
            "--json",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let s = score(&pred);
    assert_eq!(s["unlabelled"], 1, "{s}");
    assert_eq!(s["total"], 3, "{s}");
    assert_eq!(s["correct"], 3, "{s}");
    // The run's own prediction: topic 1 is box, topic 0 ball and box.
    let s = score(&segments);
    assert_eq!(
        (s["total"].clone(), s["correct"].clone()),
        (3.into(), 2.into()),
        "{s}"
    );
    std::fs::remove_dir_all(dir).unwrap();
}
