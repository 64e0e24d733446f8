//! tiltscan-learn's LDA against tomotopy, side by side on the same synthetic corpora.
//!
//! `cargo bench -p tiltscan-learner --bench lda [-- --iterations N --topics 5,50 --repeats R --seeds S]`
//!
//! For each T it draws a corpus from the LDA generative process (D = 1,000 documents of
//! 1,800–2,200 tokens, W = 5,000 before dropping never-drawn words, alpha = beta = 0.05), writes
//! it as LDA-C, then trains on it in separate processes — `tiltscan-learn lda` with 1 and 2
//! threads (automatic chunks: 16) and `benches/tomotopy_compare.py` with 1 and 2 workers — all
//! with the same alpha, beta, T and iterations, the four runs taking turns, `R` rounds (3 by
//! default). Each process reports its training time, CPU time and peak resident set; the bench
//! scores each run's dominant topics against the generator's truth (Hungarian-matched) and prints
//! a Markdown table of the medians over the rounds, with the load average around each T. With
//! `--seeds S` it then trains both tools (1 thread) with seeds 1 to S and prints each seed's
//! recovery and LL/token and their means: one seed's recovery differs between runs of a tool by
//! a document or two, so comparing tools on one seed says little.
//! Needs `python3` with `tomotopy` installed.

#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::{Path, PathBuf};
use std::process::Command;

use rand_xoshiro::Xoshiro256PlusPlus;
use rand_xoshiro::rand_core::SeedableRng;
use serde_json::Value;
use tiltscan_learner::{evaluate, ldac, synth};

#[derive(Clone)]
struct Run {
    tool: String,
    threads: usize,
    chunks: String,
    seconds: f64,
    cpu_seconds: f64,
    tokens_per_second: f64,
    peak_rss: f64,
    recovery: f64,
    ll: f64,
}

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

fn main() {
    // cargo passes `--bench`; only the options below are read.
    let args: Vec<String> = std::env::args().collect();
    let iterations: usize = arg(&args, "--iterations").map_or(100, |v| v.parse().unwrap());
    let topic_list: Vec<usize> = arg(&args, "--topics")
        .unwrap_or_else(|| "5,50".into())
        .split(',')
        .map(|t| t.parse().unwrap())
        .collect();
    let repeats: usize = arg(&args, "--repeats").map_or(3, |v| v.parse().unwrap());
    let seeds: u64 = arg(&args, "--seeds").map_or(0, |v| v.parse().unwrap());
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("lda-bench");
    std::fs::create_dir_all(&dir).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/tomotopy_compare.py");
    let learn = env!("CARGO_BIN_EXE_tiltscan-learn");

    println!(
        "iterations per run: {iterations}; {repeats} rounds; corpora and outputs in {}",
        dir.display()
    );
    let mut table = Vec::new();
    for &topics in &topic_list {
        let p = synth::SynthParams {
            documents: 1000,
            vocabulary: 5000,
            topics,
            alpha: 0.05,
            beta: 0.05,
            length: 2000,
            compact: true,
        };
        let corpus =
            synth::generate(&p, &mut Xoshiro256PlusPlus::seed_from_u64(topics as u64)).unwrap();
        let input = dir.join(format!("synth-t{topics}.ldac"));
        ldac::write(std::fs::File::create(&input).unwrap(), &corpus.docs).unwrap();
        let tokens: u64 = corpus.docs.iter().map(ldac::Document::tokens).sum();
        println!(
            "T = {topics}: {} documents, {tokens} tokens, W = {} words used",
            corpus.docs.len(),
            corpus.vocabulary
        );
        let common = |threads: usize| {
            vec![
                "--input".to_string(),
                input.display().to_string(),
                "--topics".into(),
                topics.to_string(),
                "--alpha".into(),
                "0.05".into(),
                "--beta".into(),
                "0.05".into(),
                "--iterations".into(),
                iterations.to_string(),
                "--threads".into(),
                threads.to_string(),
            ]
        };
        let ours_seeded = |threads: usize, seed: u64| {
            let mut a = vec!["lda".to_string()];
            a.extend(common(threads));
            a.extend(["--seed".to_string(), seed.to_string()]);
            a.extend(["--json", "--trace-every"].map(String::from));
            a.push(iterations.to_string());
            let v = run_json(Command::new(learn).args(&a));
            Run {
                tool: "tiltscan-learn".into(),
                threads,
                chunks: v["chunks"].to_string(),
                seconds: v["seconds"].as_f64().unwrap(),
                cpu_seconds: v["cpu_seconds"].as_f64().unwrap_or(f64::NAN),
                tokens_per_second: v["tokens_per_second"].as_f64().unwrap(),
                peak_rss: v["peak_rss_bytes"].as_f64().unwrap_or(f64::NAN),
                recovery: recovery(&v, &corpus.dominant),
                ll: v["log_likelihood_per_token"].as_f64().unwrap(),
            }
        };
        let ours = |threads: usize| ours_seeded(threads, 1);
        let theirs_seeded = |threads: usize, seed: u64| {
            let v = run_json(
                Command::new("python3")
                    .arg(&script)
                    .args(common(threads))
                    .args(["--seed".to_string(), seed.to_string()]),
            );
            Run {
                tool: v["tool"].as_str().unwrap().to_string(),
                threads,
                chunks: "-".into(),
                seconds: v["seconds"].as_f64().unwrap(),
                cpu_seconds: v["cpu_seconds"].as_f64().unwrap(),
                tokens_per_second: v["tokens_per_second"].as_f64().unwrap(),
                peak_rss: v["peak_rss_bytes"].as_f64().unwrap(),
                recovery: recovery(&v, &corpus.dominant),
                ll: v["log_likelihood_per_token"].as_f64().unwrap(),
            }
        };
        let theirs = |threads: usize| theirs_seeded(threads, 1);
        let load_before = loadavg();
        let mut rounds: Vec<[Run; 4]> = Vec::new();
        for _ in 0..repeats {
            rounds.push([ours(1), ours(2), theirs(1), theirs(2)]);
        }
        println!(
            "T = {topics}: load average before {load_before}, after {}",
            loadavg()
        );
        let runs: Vec<Run> = (0..4)
            .map(|i| median_run(rounds.iter().map(|r| r[i].clone()).collect()))
            .collect();
        let work = tokens as f64 * iterations as f64;
        let per_cpu = |r: &Run| work / r.cpu_seconds;
        for r in &runs {
            table.push(format!(
                "| {} | {topics} | {} | {} | {:.2} | {:.2} | {:.2} | {:.1} | {:.1} | {:.4} |",
                r.tool,
                r.threads,
                r.chunks,
                r.seconds,
                r.tokens_per_second / 1e6,
                work / r.cpu_seconds / 1e6,
                r.peak_rss / 1048576.0,
                r.recovery,
                r.ll
            ));
        }
        let [ours1, ours2, theirs1, theirs2] = [&runs[0], &runs[1], &runs[2], &runs[3]];
        println!(
            "T = {topics} (medians): speed vs tomotopy per CPU-second, 1 thread {:.2}x, 2 threads \
             {:.2}x; wall, 1 thread {:.2}x, 2 threads {:.2}x; 2-thread wall speed-up ours \
             {:.2}x, tomotopy {:.2}x; peak memory {:.2}x tomotopy's; LL/token differs by \
             {:+.2} % (1 thread)",
            per_cpu(ours1) / per_cpu(theirs1),
            per_cpu(ours2) / per_cpu(theirs2),
            ours1.tokens_per_second / theirs1.tokens_per_second,
            ours2.tokens_per_second / theirs2.tokens_per_second,
            ours2.tokens_per_second / ours1.tokens_per_second,
            theirs2.tokens_per_second / theirs1.tokens_per_second,
            ours1.peak_rss / theirs1.peak_rss,
            100.0 * (ours1.ll - theirs1.ll) / theirs1.ll.abs(),
        );
        if seeds > 0 {
            let mut sums = [0.0f64; 4];
            for seed in 1..=seeds {
                let (a, b) = (ours_seeded(1, seed), theirs_seeded(1, seed));
                println!(
                    "T = {topics}, seed {seed}: recovery ours {:.1} %, tomotopy {:.1} %; LL/token \
                     ours {:.4}, tomotopy {:.4}",
                    a.recovery, b.recovery, a.ll, b.ll
                );
                for (s, x) in sums.iter_mut().zip([a.recovery, b.recovery, a.ll, b.ll]) {
                    *s += x / seeds as f64;
                }
            }
            println!(
                "T = {topics}, seeds 1-{seeds} (means): recovery ours {:.2} %, tomotopy {:.2} %; \
                 LL/token ours {:.4}, tomotopy {:.4} ({:+.2} %)",
                sums[0],
                sums[1],
                sums[2],
                sums[3],
                100.0 * (sums[2] - sums[3]) / sums[3].abs()
            );
        }
    }
    println!();
    println!(
        "| tool | T | threads | chunks | train s | M tokens/s | M tokens/CPU-s | peak RSS MiB | recovery % | LL/token |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for row in table {
        println!("{row}");
    }
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .unwrap_or_default()
        .split_whitespace()
        .take(3)
        .collect::<Vec<_>>()
        .join(" ")
}

/// The median of each measure over the rounds of one configuration (upper median for an even
/// count).
fn median_run(rounds: Vec<Run>) -> Run {
    let median = |f: fn(&Run) -> f64| {
        let mut v: Vec<f64> = rounds.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Run {
        seconds: median(|r| r.seconds),
        cpu_seconds: median(|r| r.cpu_seconds),
        tokens_per_second: median(|r| r.tokens_per_second),
        peak_rss: median(|r| r.peak_rss),
        recovery: median(|r| r.recovery),
        ll: median(|r| r.ll),
        ..rounds[0].clone()
    }
}

fn run_json(cmd: &mut Command) -> Value {
    let out = cmd.output().expect("cannot start the process");
    assert!(
        out.status.success(),
        "{:?} failed: {}",
        cmd,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Percent of documents whose most probable topic is their true dominant topic, after the best
/// one-to-one matching of topics.
fn recovery(v: &Value, truth: &[usize]) -> f64 {
    let pred: Vec<usize> = serde_json::from_value(v["doc_topic"].clone()).unwrap();
    evaluate::score(&pred, truth).unwrap().percent_correct
}
