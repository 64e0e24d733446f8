//! Accuracy over several LDA seeds for a few settings of `run` on one corpus (a measuring aid,
//! not part of the tool).
//!
//! ```text
//! cargo run --release -p tiltscan-learner --example acc_sweep -- CORPUS CLASSES SEEDS 'TOML' ['TOML' ...]
//! ```
//!
//! Each `TOML` is a `run --config` text applied over the thesis defaults, e.g.
//! `'[features]\nsupport = 0.1'` (`\n` may be written literally). The corpus is prepared once
//! per distinct background/segment/normal setting. Prints, per setting, the mean and range of
//! LDA's accuracy over seeds 1..=SEEDS and the three linkages' accuracy.

use std::collections::HashMap;
use std::path::PathBuf;

use anyhow::{Context, Result};
use tiltscan_learner::method;
use tiltscan_learner::run::{RunConfig, RunConfigFile};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [corpus, classes, seeds, settings @ ..] = args.as_slice() else {
        anyhow::bail!("usage: acc_sweep CORPUS CLASSES SEEDS 'TOML'...");
    };
    let corpus = PathBuf::from(corpus);
    let classes: usize = classes.parse()?;
    let seeds: u64 = seeds.parse()?;
    let verbose = std::env::var_os("ACC_VERBOSE").is_some();
    let mut prepared_cache: HashMap<String, method::Prepared> = HashMap::new();
    for text in settings {
        let text = text.replace("\\n", "\n");
        let file: RunConfigFile = toml::from_str(&text).context("setting")?;
        let mut config = RunConfig::thesis(classes)?;
        config.apply(&file)?;
        let key = format!("{:?}", config.prepare);
        if !prepared_cache.contains_key(&key) {
            let p = method::prepare(&corpus, &config.prepare)?;
            prepared_cache.insert(key.clone(), p);
        }
        let prepared = &prepared_cache[&key];
        let bags = method::bags(prepared, &config.spin, config.max_document_frequency)?;
        let mut lda = Vec::new();
        let mut linkages: Vec<(String, f64)> = Vec::new();
        for seed in 1..=seeds {
            let ev = method::evaluate(prepared, &bags, &config.lda, classes, seed == 1, seed)?;
            let s = ev.lda_score.context("no truth")?;
            lda.push(s.percent_correct);
            if verbose {
                eprintln!(
                    "seed {seed}: {:.1}%  log-likelihood/token {:.4}",
                    s.percent_correct,
                    ev.lda.log_likelihood_per_token()
                );
                for (c, row) in s.clusters.iter().zip(&s.confusion) {
                    eprintln!("  {c:>9} {row:?}  {:?}", s.classes);
                }
            }
            if seed == 1 {
                linkages = ev
                    .hclust_scores
                    .iter()
                    .map(|(k, v)| (k.clone(), v.percent_correct))
                    .collect();
            }
        }
        let mean = lda.iter().sum::<f64>() / lda.len() as f64;
        let min = lda.iter().copied().fold(f64::INFINITY, f64::min);
        let max = lda.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let sim = method::class_similarity(prepared, &bags.documents)?;
        let ratio = sim
            .and_then(|s| s.ratio)
            .map_or_else(|| "-".into(), |r| format!("{r:.3}"));
        println!(
            "{:<60} segs {:>3} bg {} words {:>5} | LDA mean {mean:5.1} [{min:5.1}, {max:5.1}] | {} | ratio {ratio}",
            text.replace('\n', " "),
            prepared.segments.len(),
            prepared.background_segments,
            bags.vocabulary.len(),
            linkages
                .iter()
                .map(|(k, v)| format!("{k} {v:5.1}"))
                .collect::<Vec<_>>()
                .join(" "),
        );
    }
    Ok(())
}
