//! `report.html`: one page, the SVGs inlined, a little CSS, no scripts, no external files.

use std::fmt::Write as _;

use super::Inputs;
use super::data::{DamagedScene, RunData, Summary, SweepRow, SweepStats};
use super::figures::Figure;
use super::stats;
use super::svg::escape;

const STYLE: &str = "body{font-family:'DejaVu Sans',sans-serif;margin:2em auto;max-width:1200px;\
color:#111;padding:0 1em}h1{font-size:1.5em}h2{font-size:1.2em;margin-top:2em;\
border-bottom:1px solid #ccc}table{border-collapse:collapse;margin:0.5em 0}\
td,th{border:1px solid #ccc;padding:0.2em 0.6em;text-align:right}th{background:#f2f2f2}\
td.l,th.l{text-align:left}figure{margin:1em 0}figcaption{font-size:0.9em;color:#333;\
max-width:900px}.scenes{display:flex;flex-wrap:wrap;gap:0.5em}.scenes figure{margin:0}\
.scenes figcaption{max-width:380px}svg{max-width:100%;height:auto}.note{color:#555}";

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "—".to_string(), |v| format!("{:.1} %", v * 100.0))
}

fn value(v: Option<f64>) -> String {
    v.map_or_else(|| "—".to_string(), |v| format!("{v:.3}"))
}

/// A figure with its caption and the names of its files (`cloud`: it has a `.ply` too).
fn figure(out: &mut String, f: &Figure, cloud: bool) {
    let ply = if cloud {
        format!(", {}.ply", escape(&f.name))
    } else {
        String::new()
    };
    let _ = write!(
        out,
        "<figure id=\"{name}\">\n{svg}<figcaption>{caption} <span class=\"note\">({name}.svg, \
         {name}.png{ply})</span></figcaption>\n</figure>\n",
        name = escape(&f.name),
        svg = f.svg.finish(),
        caption = escape(&f.caption)
    );
}

fn headline(out: &mut String, s: &Summary, run: &RunData) {
    let st = &run.settings;
    out.push_str("<h2>Headline numbers</h2>\n<table>\n");
    let rows: Vec<(String, String)> = vec![
        ("corpus".into(), escape(&s.corpus)),
        ("segments".into(), run.segments.len().to_string()),
        ("classes asked for".into(), run.classes.to_string()),
        ("spin-image type".into(), st.kind.to_string()),
        ("support distance".into(), format!("{} m", st.support)),
        ("raster".into(), format!("{0}×{0}", st.raster)),
        ("discretisation levels".into(), st.levels.to_string()),
        ("LDA α, β".into(), format!("{}, {}", st.alpha, st.beta)),
        ("topics T".into(), st.topics.to_string()),
        ("Gibbs iterations".into(), st.iterations.to_string()),
        (
            "Gibbs chains (most likely kept)".into(),
            st.chains.to_string(),
        ),
        ("seed".into(), st.seed.to_string()),
        ("LDA accuracy".into(), pct(s.lda_accuracy)),
    ];
    let mut rows = rows;
    // The three linkages in the thesis's order, then any other.
    let mut linkages: Vec<(&String, &Option<f64>)> = s.hclust_accuracy.iter().collect();
    linkages.sort_by_key(|(l, _)| {
        (
            ["single", "average", "complete"]
                .iter()
                .position(|k| k == l)
                .unwrap_or(usize::MAX),
            l.as_str(),
        )
    });
    for (l, a) in linkages {
        rows.push((format!("{} linkage accuracy", escape(l)), pct(*a)));
    }
    rows.push(("intra-class similarity".into(), value(s.intra)));
    rows.push(("inter-class similarity".into(), value(s.inter)));
    rows.push(("ratio inter / intra".into(), value(s.ratio)));
    for (k, v) in rows {
        let _ = writeln!(out, "<tr><th class=\"l\">{k}</th><td>{v}</td></tr>");
    }
    out.push_str("</table>\n");
    if s.lda_accuracy.is_none() {
        out.push_str(
            "<p class=\"note\">The corpus has no ground truth: no accuracy and no class \
             similarity.</p>\n",
        );
    }
}

/// The scene files that were damaged or cut off, if any: the numbers above rest on their
/// intact scans only.
fn damaged(out: &mut String, scenes: &[DamagedScene]) {
    if scenes.is_empty() {
        return;
    }
    let _ = writeln!(
        out,
        "<p class=\"note\">{} scene file{} damaged or cut off; only the intact scans before \
         the damage were used:</p>\n<ul class=\"note\">",
        scenes.len(),
        if scenes.len() == 1 { " was" } else { "s were" }
    );
    for d in scenes {
        let _ = writeln!(
            out,
            "<li>{}: at byte {}, {} intact scan{} used ({})</li>",
            escape(&d.scene),
            d.offset,
            d.scans,
            if d.scans == 1 { "" } else { "s" },
            escape(&d.reason)
        );
    }
    out.push_str("</ul>\n");
}

fn confusion(out: &mut String, run: &RunData) {
    let (labels, table) = stats::confusion(run);
    out.push_str("<h2>LDA topics against true classes</h2>\n");
    if labels.is_empty() {
        out.push_str("<p class=\"note\">No segment has a true class.</p>\n");
        return;
    }
    let topics = table.first().map_or(0, Vec::len);
    out.push_str("<table>\n<tr><th class=\"l\">class \\ topic</th>");
    for t in 0..topics {
        let _ = write!(out, "<th>{t}</th>");
    }
    out.push_str("<th>segments</th></tr>\n");
    for (label, row) in labels.iter().zip(&table) {
        let _ = write!(out, "<tr><th class=\"l\">{}</th>", escape(label));
        let most = row.iter().copied().max().unwrap_or(0);
        for &c in row {
            if c > 0 && c == most {
                let _ = write!(out, "<td><b>{c}</b></td>");
            } else {
                let _ = write!(out, "<td>{c}</td>");
            }
        }
        let _ = writeln!(out, "<td>{}</td></tr>", row.iter().sum::<usize>());
    }
    out.push_str("</table>\n");
}

/// How many of the grid's runs the sweep has done: "N of M runs" (of a shard's M, for a shard),
/// and a warning when it is unfinished.
fn sweep_progress(out: &mut String, inputs: &Inputs, rows: &[SweepRow]) {
    let n = rows.len();
    let Some(grid) = inputs.grid else {
        let _ = writeln!(
            out,
            "<p>{} (the folder has no sweep/sweep.json, so the size of the grid is not \
             known).</p>",
            super::figures::runs(n)
        );
        return;
    };
    let m = grid.runs;
    let of = match grid.shard {
        Some(shard) => format!("{n} of the {} of shard {shard}", super::figures::runs(m)),
        None => format!("{n} of {}", super::figures::runs(m)),
    };
    if n < m {
        let _ = writeln!(
            out,
            "<p><b>Unfinished sweep: {of}.</b> The table and the figures below cover only the \
             runs done; <code>tiltscan-learn sweep</code> on the same folder resumes it.</p>"
        );
    } else {
        let _ = writeln!(out, "<p>{of}: the sweep is complete.</p>");
    }
}

fn sweep_table(out: &mut String, s: &Summary, rows: &[SweepRow]) {
    let (Some(stats), Some(by_type)) = (&s.sweep, &s.sweep_by_type) else {
        return;
    };
    out.push_str("<p>Accuracy per method, over the whole sweep and per spin-image type:</p>\n");
    out.push_str(
        "<table>\n<tr><th class=\"l\">method</th><th>type</th><th>runs</th><th>mean</th>\
         <th>best</th><th class=\"l\">best parameters</th></tr>\n",
    );
    let kinds = stats::kinds(rows);
    for method in stats::methods(rows) {
        let all = stats.get(&method).map(|st| ("all".to_string(), st));
        let per = kinds.iter().filter_map(|k| {
            by_type
                .get(&method)
                .and_then(|m| m.get(k))
                .map(|st| (k.to_string(), st))
        });
        for (kind, st) in all.into_iter().chain(per) {
            stats_row(out, &method, &kind, st);
        }
    }
    out.push_str("</table>\n");
}

/// The feature settings shown in [`settings_table`].
const SETTINGS_SHOWN: usize = 10;

/// The best feature settings by LDA's mean over their priors, and the thesis's choice of
/// settings (§5.3.2) made on this sweep.
fn settings_table(out: &mut String, s: &Summary, rows: &[SweepRow]) {
    let (Some(by), Some(sel)) = (&s.sweep_lda_settings, &s.sweep_lda_selected) else {
        return;
    };
    let stop_words = by.iter().any(|a| a.max_document_frequency.is_some());
    let shown = by.len().min(SETTINGS_SHOWN);
    let _ = writeln!(
        out,
        "<p>LDA per feature setting, each averaged over its runs (its priors α and β{}): {}</p>",
        if rows.iter().any(|r| r.seed.is_some()) {
            ", and its seeds"
        } else {
            ""
        },
        if shown < by.len() {
            format!("the best {shown} of {} settings.", by.len())
        } else if by.len() == 1 {
            "its 1 setting.".to_owned()
        } else {
            format!("all {} settings.", by.len())
        }
    );
    out.push_str(
        "<table>\n<tr><th>rank</th><th>type</th><th>support</th><th>raster</th>\
         <th>levels</th>",
    );
    if stop_words {
        out.push_str("<th>stop words</th>");
    }
    out.push_str("<th>runs</th><th>mean</th><th>best</th></tr>\n");
    for (i, a) in by.iter().take(shown).enumerate() {
        let _ = write!(
            out,
            "<tr><td>{}</td><td>{}</td><td>{} m</td><td>{}×{}</td><td>{}</td>",
            i + 1,
            a.kind,
            a.support,
            a.raster,
            a.raster,
            a.levels
        );
        if stop_words {
            let _ = write!(
                out,
                "<td>{}</td>",
                a.max_document_frequency
                    .map_or_else(|| "—".to_string(), |m| format!("in &gt; {m}"))
            );
        }
        let _ = writeln!(
            out,
            "<td>{}</td><td>{}</td><td>{}</td></tr>",
            a.runs,
            pct(Some(a.mean)),
            pct(Some(a.best))
        );
    }
    out.push_str("</table>\n");
    let cut = format!("{:.0} %", sel.cut * 100.0);
    match (sel.mean, sel.best) {
        (Some(mean), Some(best)) => {
            let _ = writeln!(
                out,
                "<p>The thesis keeps the feature settings whose mean is {cut} or more (§5.3.2): \
                 here {} of {}. Their {} average <b>{}</b> (best {}; {} at 90 % or more).\
                 </p>",
                sel.settings,
                sel.of,
                super::figures::runs(sel.runs),
                pct(Some(mean)),
                pct(Some(best)),
                super::figures::runs(sel.runs_at_90)
            );
        }
        _ => {
            let _ = writeln!(
                out,
                "<p>The thesis keeps the feature settings whose mean is {cut} or more (§5.3.2): \
                 none of the {} here reaches it.</p>",
                super::figures::count(sel.of, "setting", "settings")
            );
        }
    }
}

fn stats_row(out: &mut String, method: &str, kind: &str, st: &SweepStats) {
    let b = &st.best_row;
    let mut params = format!(
        "type {}, s {} m, raster {}, {} levels",
        b.kind, b.support, b.raster, b.levels
    );
    if let (Some(a), Some(be)) = (b.alpha, b.beta) {
        let _ = write!(params, ", α {a}, β {be}");
    }
    if let Some(m) = b.max_document_frequency {
        let _ = write!(params, ", stop words in > {m} of the segments");
    }
    if let Some(seed) = b.seed {
        let _ = write!(params, ", seed {seed}");
    }
    let _ = writeln!(
        out,
        "<tr><th class=\"l\">{}</th><td>{kind}</td><td>{}</td><td>{}</td><td>{}</td>\
             <td class=\"l\">{}</td></tr>",
        escape(method),
        st.runs,
        pct(Some(st.mean)),
        pct(Some(st.best)),
        escape(&params)
    );
}

/// The whole page.
pub fn page(
    inputs: &Inputs,
    summary: &Summary,
    main: &[Figure],
    sweep: Option<&[Figure]>,
    scenes: &[Figure],
) -> String {
    let mut out = String::new();
    let title = format!("tiltscan report — {}", escape(&inputs.corpus));
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>{title}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<h1>{title}</h1>\n"
    );
    match &inputs.run {
        Some(run) => {
            headline(&mut out, summary, run);
            damaged(&mut out, &run.damaged_scenes);
            confusion(&mut out, run);
            out.push_str("<h2>Similarity and topics</h2>\n");
            for f in main {
                figure(&mut out, f, false);
            }
            if run.class_pairs.is_none() && run.class_similarity.is_some() {
                out.push_str(
                    "<p class=\"note\">No figure of the class × class similarity: this \
                     run.json was written before it recorded the classes' means \
                     (<code>class_pairs</code>); <code>tiltscan-learn run</code> again writes \
                     them.</p>\n",
                );
            }
        }
        None => {
            let shard = inputs.grid.and_then(|g| g.shard);
            let _ = writeln!(
                out,
                "<p class=\"note\">This folder holds {} of a sweep and no run.json: of a \
                 sharded sweep only shard 1/N writes the default run. So this report is of \
                 the sweep's results alone, without the headline numbers, the confusion of \
                 topics and classes, and the similarity, topic and scene figures of a run; \
                 shard 1's folder has them, and so has the whole sweep once every shard is \
                 done (<code>tiltscan-learn sweep merge --out DIR SHARD_DIRS...</code>).</p>",
                shard.map_or_else(|| "a shard".to_string(), |s| format!("shard {s}"))
            );
        }
    }
    out.push_str("<h2>Parameter sweep</h2>\n");
    match (sweep, inputs.sweep.as_deref()) {
        (Some(figs), Some(rows)) => {
            sweep_progress(&mut out, inputs, rows);
            sweep_table(&mut out, summary, rows);
            settings_table(&mut out, summary, rows);
            for f in figs {
                figure(&mut out, f, false);
            }
            let names: Vec<&str> = figs.iter().map(|f| f.name.as_str()).collect();
            for (name, what) in [
                (
                    "class_similarity",
                    "intra/inter-class similarity (no row has intra, inter and ratio)",
                ),
                ("accuracy_histograms", "accuracy histograms (no rows)"),
                (
                    "alpha_beta",
                    "accuracy against α and β (no LDA row with α and β)",
                ),
            ] {
                if !names.contains(&name) {
                    let _ = writeln!(out, "<p class=\"note\">No figure of {what}.</p>");
                }
            }
        }
        _ => {
            let _ = writeln!(
                out,
                "<p class=\"note\">No sweep: the run folder has no sweep/results.jsonl, so \
                 there are no figures of class similarity per parameter set, accuracy \
                 histograms or accuracy against α and β. <code>tiltscan-learn sweep</code> \
                 writes it.</p>"
            );
        }
    }
    // Without a run there are no scenes, as said above.
    if inputs.run.is_some() {
        out.push_str("<h2>Scenes by topic</h2>\n");
        if scenes.is_empty() {
            out.push_str("<p class=\"note\">The run has no scene points.</p>\n");
        } else {
            out.push_str(
                "<p>Each scene is also a labelled point cloud, scene_NAME.ply (binary PLY with \
                 <code>label</code> = topic, -1 for background, and these colours), which \
                 CloudCompare, MeshLab and Open3D open.</p>\n",
            );
            out.push_str("<div class=\"scenes\">\n");
            for f in scenes {
                figure(&mut out, f, true);
            }
            out.push_str("</div>\n");
        }
    }
    let read = match (inputs.run.is_some(), inputs.sweep.is_some()) {
        (true, true) => "the run folder's run.json and sweep/results.jsonl",
        (true, false) => "the run folder's run.json",
        (false, _) => "the shard folder's sweep/results.jsonl",
    };
    let _ = write!(
        out,
        "<p class=\"note\">Read from {read}. Every figure is also a file of its own beside \
         this page: NAME.svg and NAME.png; the numbers are in summary.json.</p>\n</body>\n\
         </html>\n"
    );
    out
}
