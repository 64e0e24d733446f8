//! Every segment point's position, normal and spin-image word at the thesis defaults, as TSV
//! (a diagnostic aid, not part of the tool: which parts of which objects make which words).
//!
//! ```text
//! cargo run --release -p tiltscan-learner --example point_words -- CORPUS > points.tsv
//! ```
//!
//! Columns: `doc scene truth x y z nx ny nz word`; `doc` numbers the segments as `run` does,
//! `word` is the raster's symbols (bin order, `-` for a point without a normal). Stop words are
//! not removed here.

use std::io::{BufWriter, Write};
use std::path::PathBuf;

use anyhow::{Context, Result};
use tiltscan_learner::method;
use tiltscan_learner::run::RunConfig;
use tiltscan_learner::spin;

fn main() -> Result<()> {
    let corpus = PathBuf::from(
        std::env::args()
            .nth(1)
            .context("usage: point_words CORPUS")?,
    );
    let config = RunConfig::thesis(1)?;
    let prepared = method::prepare(&corpus, &config.prepare)?;
    let mut out = BufWriter::new(std::io::stdout().lock());
    writeln!(out, "doc\tscene\ttruth\tx\ty\tz\tnx\tny\tnz\tword")?;
    for (d, seg) in prepared.segments.iter().enumerate() {
        let words = spin::words(&seg.positions, &seg.normals, &config.spin)?;
        for ((p, n), w) in seg.positions.iter().zip(&seg.normals).zip(&words) {
            let n = n.unwrap_or([0.0; 3]);
            let word = w.as_ref().map_or_else(
                || "-".to_owned(),
                |w| {
                    w.iter()
                        .map(|s| s.to_string())
                        .collect::<Vec<_>>()
                        .join(" ")
                },
            );
            writeln!(
                out,
                "{d}\t{}\t{}\t{:.4}\t{:.4}\t{:.4}\t{:.3}\t{:.3}\t{:.3}\t{word}",
                prepared.scenes[seg.scene].name,
                seg.truth.as_deref().unwrap_or("-"),
                p[0],
                p[1],
                p[2],
                n[0],
                n[1],
                n[2]
            )?;
        }
    }
    Ok(())
}
