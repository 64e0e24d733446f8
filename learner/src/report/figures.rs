//! The report's figures, each drawn as an [`Svg`](crate::report::svg::Svg) from the run and
//! the sweep.

use std::collections::BTreeMap;

use super::data::{RunData, ScenePoints, SettingAccuracy, SweepRow};
use super::stats::{self, Group};
use super::svg::{
    Anchor, Axes, BACKGROUND, Scale, Svg, category, colour_bar, legend, nice_above, nice_top,
    rect_path, tick_label, ticks, viridis, viridis_dark,
};

/// One figure: its file name (without extension), caption and drawing.
#[derive(Debug, Clone)]
pub struct Figure {
    /// The file stem: `NAME.svg` and `NAME.png`.
    pub name: String,
    /// The caption in the HTML.
    pub caption: String,
    /// The drawing.
    pub svg: Svg,
}

/// A rough width of `text` at `size` px in DejaVu Sans, for layout only.
fn text_width(text: &str, size: f64) -> f64 {
    text.chars().count() as f64 * size * 0.6
}

/// A run's figure's heading, centred on its `width`: `title — corpus` and the run's settings
/// ([`settings_line`]) under it.
fn heading(svg: &mut Svg, width: u32, title: &str, run: &RunData) {
    let mid = f64::from(width) / 2.0;
    svg.text_styled(
        mid,
        22.0,
        14.0,
        Anchor::Middle,
        &format!("{title} — {}", run.corpus),
        "#000000",
        true,
        0.0,
    );
    svg.text(mid, 40.0, 11.0, Anchor::Middle, &settings_line(run));
}

fn settings_line(run: &RunData) -> String {
    let s = &run.settings;
    format!(
        "type {}, support {} m, raster {}×{}, {} levels, α {}, β {}, T {}",
        s.kind, s.support, s.raster, s.raster, s.levels, s.alpha, s.beta, s.topics
    )
}

/// Whether every group's label fits horizontally under its span.
fn labels_fit(groups: &[Group], span: impl Fn(&Group) -> (f64, f64)) -> bool {
    groups.iter().all(|g| {
        let (a, b) = span(g);
        text_width(&format!("{} ({})", g.label, g.end - g.start), 11.0) < b - a
    })
}

/// Class names under a run of groups: horizontal when all fit, all slanted otherwise.
fn group_labels(svg: &mut Svg, groups: &[Group], span: impl Fn(&Group) -> (f64, f64), y: f64) {
    let flat = labels_fit(groups, &span);
    for g in groups {
        let (a, b) = span(g);
        let label = format!("{} ({})", g.label, g.end - g.start);
        if flat {
            svg.text((a + b) / 2.0, y + 12.0, 11.0, Anchor::Middle, &label);
        } else {
            svg.text_styled(
                (a + b) / 2.0 + 4.0,
                y + 8.0,
                11.0,
                Anchor::End,
                &label,
                "#000000",
                false,
                -35.0,
            );
        }
    }
}

/// Figure 1 (thesis 5.8/5.10): the segments × segments histogram intersection, segments in
/// class order, class boundaries as white lines, viridis over 0..1 with its colour bar.
pub fn similarity(run: &RunData) -> Figure {
    let (order, groups, grouping) = stats::segment_order(run);
    let n = order.len().max(1);
    let cell = (640.0 / n as f64).clamp(3.0, 24.0);
    let size = cell * order.len() as f64;
    let longest = groups
        .iter()
        .map(|g| text_width(&format!("{} ({})", g.label, g.end - g.start), 11.0))
        .fold(0.0, f64::max);
    let (left, top) = ((longest + 16.0).clamp(60.0, 200.0), 56.0);
    let span = |g: &Group| (left + g.start as f64 * cell, left + g.end as f64 * cell);
    // Slanted class names need more room below the matrix.
    let below = if labels_fit(&groups, span) {
        40.0
    } else {
        (longest * 0.6 + 30.0).min(140.0)
    };
    let width = (left + size + 110.0).ceil() as u32;
    let height = (top + size + below + 16.0).ceil() as u32;
    let mut svg = Svg::new(width, height);
    heading(&mut svg, width, "Document similarity", run);
    // One path per colour step keeps the file small: cells of equal colour share a path.
    const LEVELS: usize = 64;
    let mut paths: BTreeMap<usize, String> = BTreeMap::new();
    for (r, &i) in order.iter().enumerate() {
        for (c, &j) in order.iter().enumerate() {
            let v = run
                .similarity
                .get(i)
                .and_then(|row| row.get(j))
                .copied()
                .unwrap_or(0.0);
            let level = ((v.clamp(0.0, 1.0) * LEVELS as f64).floor() as usize).min(LEVELS - 1);
            let d = paths.entry(level).or_default();
            d.push_str(&rect_path(
                left + c as f64 * cell,
                top + r as f64 * cell,
                left + (c + 1) as f64 * cell,
                top + (r + 1) as f64 * cell,
            ));
        }
    }
    for (level, d) in &paths {
        svg.path(d, &viridis((*level as f64 + 0.5) / LEVELS as f64));
    }
    for g in groups.iter().skip(1) {
        let p = g.start as f64 * cell;
        svg.line(left + p, top, left + p, top + size, "#ffffff", 1.5);
        svg.line(left, top + p, left + size, top + p, "#ffffff", 1.5);
    }
    svg.frame(left, top, size, size, "#333333");
    for g in &groups {
        let mid = (g.start + g.end) as f64 / 2.0 * cell;
        svg.text(
            left - 6.0,
            top + mid + 4.0,
            11.0,
            Anchor::End,
            &format!("{} ({})", g.label, g.end - g.start),
        );
    }
    group_labels(&mut svg, &groups, span, top + size + 4.0);
    svg.text(
        left + size / 2.0,
        top + size + below,
        12.0,
        Anchor::Middle,
        match grouping {
            stats::Grouping::ByClass => "segments, by true class, then scene",
            stats::Grouping::ByTopic => "segments, by LDA topic (no ground truth), then scene",
        },
    );
    colour_bar(
        &mut svg,
        left + size + 20.0,
        top,
        16.0,
        size.min(300.0),
        0.0,
        1.0,
        "histogram intersection",
    );
    Figure {
        name: "similarity".into(),
        caption: match grouping {
            stats::Grouping::ByClass => format!(
                "Histogram intersection between every pair of segments, ordered by true class \
                 (white lines: class boundaries). Bright blocks on the diagonal and dark blocks \
                 off it mean the features separate the classes (thesis figures 5.8 and 5.10). \
                 {}.",
                settings_line(run)
            ),
            stats::Grouping::ByTopic => format!(
                "Histogram intersection between every pair of segments, ordered by their LDA \
                 topic, as the corpus has no ground truth (white lines: topic boundaries). \
                 Bright blocks on the diagonal mean the segments LDA put together are alike in \
                 their words (thesis figures 5.8 and 5.10). {}.",
                settings_line(run)
            ),
        },
        svg,
    }
}

/// The colour of a ratio of 1 or more in [`class_pairs`], as in the thesis's figures.
pub const RATIO_ABOVE_ONE: &str = "#ff00ff";

/// Figure 1b (thesis 5.9, 5.11–5.13): the mean histogram intersection of the true classes,
/// three panels on one 0..1 colour scale: each class's intra-class similarity, the
/// inter-class similarity of each pair, and each row class's ratio against each column class
/// (their inter over the row class's intra), a ratio of 1 or more in magenta. Each cell is
/// labelled with its value; grey where undefined. `None` without ground truth, with fewer
/// than two classes, or for a run written before the means were recorded.
pub fn class_pairs(run: &RunData) -> Option<Figure> {
    let pairs = run.class_pairs.as_ref()?;
    let k = pairs.classes.len();
    if k < 2 || !run.segments.iter().any(|s| s.truth.is_some()) {
        return None;
    }
    let at = |a: usize, b: usize| pairs.pairs.get(a).and_then(|r| r.get(b)).copied().flatten();
    let widest = pairs
        .classes
        .iter()
        .map(|c| text_width(c, 11.0))
        .fold(0.0, f64::max);
    let (cw, ch) = ((widest + 12.0).clamp(56.0, 96.0), 30.0);
    let ph = ch * k as f64;
    // Column names slant when wider than a cell.
    let flat = widest + 6.0 <= cw;
    let names_h = if flat { 20.0 } else { widest * 0.6 + 22.0 };
    // Panels: title, what is better, columns (`None`: the one intra column) and each cell.
    type Cell<'a> = Box<dyn Fn(usize, usize) -> Option<f64> + 'a>;
    let panels: [(&str, &str, Option<usize>, Cell<'_>); 3] = [
        (
            "intra-class",
            "higher is better",
            None,
            Box::new(|a, _| at(a, a)),
        ),
        (
            "inter-class",
            "lower is better",
            Some(k),
            Box::new(|a, b| if a == b { None } else { at(a, b) }),
        ),
        (
            "ratio inter / intra of the row class",
            "lower is better; ≥ 1 magenta",
            Some(k),
            Box::new(|a, b| pairs.ratio(a, b)),
        ),
    ];
    let left = widest.max(text_width("row class", 12.0)) + 20.0;
    let (top, gap) = (96.0, 28.0);
    // Each panel's slot is as wide as its map or its titles, the map centred in it; the row
    // names are left of the first slot.
    let mut x = left;
    let mut maps = Vec::new();
    for (title, sub, cols, _) in &panels {
        let pw = cw * cols.unwrap_or(1) as f64;
        let slot = pw
            .max(text_width(title, 13.0) * 1.1)
            .max(text_width(sub, 11.0));
        let x0 = x + (slot - pw) / 2.0;
        maps.push((x0, pw, x0 + pw / 2.0));
        x += slot + gap;
    }
    let bar_x = x;
    let bar_h = ph.max(120.0);
    let width = (bar_x + 14.0 + 64.0).ceil() as u32;
    let height = (top + (ph + names_h + 30.0).max(bar_h + 40.0) + 8.0).ceil() as u32;
    let mut svg = Svg::new(width, height);
    heading(&mut svg, width, "Class similarity", run);
    for ((title, sub, cols, value), &(x0, pw, mid)) in panels.iter().zip(&maps) {
        svg.text_styled(
            mid,
            top - 26.0,
            13.0,
            Anchor::Middle,
            title,
            "#000000",
            true,
            0.0,
        );
        svg.text(mid, top - 10.0, 11.0, Anchor::Middle, sub);
        for a in 0..k {
            for b in 0..cols.unwrap_or(1) {
                let (cx, cy) = (x0 + b as f64 * cw, top + a as f64 * ch);
                let Some(v) = value(a, b) else {
                    svg.rect(cx, cy, cw, ch, "#eeeeee");
                    continue;
                };
                let (fill, ink) = if v >= 1.0 {
                    (RATIO_ABOVE_ONE.to_owned(), "#000000")
                } else {
                    let t = v.clamp(0.0, 1.0);
                    let ink = if viridis_dark(t) {
                        "#ffffff"
                    } else {
                        "#000000"
                    };
                    (viridis(t), ink)
                };
                svg.rect(cx, cy, cw, ch, &fill);
                svg.text_styled(
                    cx + cw / 2.0,
                    cy + ch / 2.0 + 4.0,
                    11.0,
                    Anchor::Middle,
                    &format!("{v:.2}"),
                    ink,
                    false,
                    0.0,
                );
            }
        }
        svg.frame(x0, top, pw, ph, "#333333");
        if cols.is_some() {
            for (b, name) in pairs.classes.iter().enumerate() {
                let cx = x0 + (b as f64 + 0.5) * cw;
                if flat {
                    svg.text(cx, top + ph + 16.0, 11.0, Anchor::Middle, name);
                } else {
                    svg.text_styled(
                        cx + 4.0,
                        top + ph + 12.0,
                        11.0,
                        Anchor::End,
                        name,
                        "#000000",
                        false,
                        -35.0,
                    );
                }
            }
            svg.text(
                mid,
                top + ph + names_h + 14.0,
                12.0,
                Anchor::Middle,
                "column class",
            );
        }
    }
    let x0 = maps[0].0;
    for (a, name) in pairs.classes.iter().enumerate() {
        svg.text(
            x0 - 6.0,
            top + (a as f64 + 0.5) * ch + 4.0,
            11.0,
            Anchor::End,
            name,
        );
    }
    // Under the row names: the intra column has no column names below it.
    svg.text(x0 - 6.0, top + ph + 16.0, 12.0, Anchor::End, "row class");
    colour_bar(
        &mut svg,
        bar_x,
        top,
        14.0,
        bar_h,
        0.0,
        1.0,
        "intersection · ratio",
    );
    svg.rect(bar_x, top + bar_h + 8.0, 14.0, 14.0, RATIO_ABOVE_ONE);
    svg.frame(bar_x, top + bar_h + 8.0, 14.0, 14.0, "#333333");
    svg.text(bar_x + 20.0, top + bar_h + 19.0, 11.0, Anchor::Start, "≥ 1");
    let worst = (0..k)
        .filter_map(|a| pairs.class_ratio(a).map(|(b, r)| (a, b, r)))
        .max_by(|x, y| x.2.total_cmp(&y.2));
    let worst = worst.map_or_else(String::new, |(a, b, r)| {
        format!(
            " The least separated class is {}: ratio {r:.2} against {}.",
            pairs.classes[a], pairs.classes[b]
        )
    });
    Some(Figure {
        name: "class_pairs".into(),
        caption: format!(
            "Mean histogram intersection of the true classes' segments (thesis figures 5.9 \
             and 5.11–5.13), on one colour scale from 0 to 1. Left: each class's intra-class \
             similarity, the mean over its pairs of distinct segments (higher is better). \
             Centre: the inter-class similarity of each pair of classes, the mean over the \
             pairs of a segment of each (lower is better). Right: the ratio of the row class \
             against each column class, their inter-class similarity over the row class's \
             intra-class similarity (lower is better separated; a row is not symmetric to its \
             column). A ratio of 1 or more, the row class's segments more like the column \
             class's than like each other, is magenta whatever its size; grey cells are \
             undefined (a class of one segment has no intra-class value).{worst} {}.",
            settings_line(run)
        ),
        svg,
    })
}

/// Figure 5 (thesis A.1): each segment's topic distribution as a stacked bar, by class.
pub fn topics(run: &RunData) -> Figure {
    let (order, groups, grouping) = stats::segment_order(run);
    let topics = stats::topic_count(run);
    let n = order.len().max(1);
    let bar = (720.0 / n as f64).clamp(3.0, 28.0);
    let gap = bar.max(6.0);
    let plot_w = bar * order.len() as f64 + gap * groups.len().saturating_sub(1) as f64;
    let (left, top, plot_h): (f64, f64, f64) = (60.0, 50.0, 240.0);
    let classes = stats::topic_classes(run);
    let legend_rows = topics.min(30);
    let entries: Vec<(String, String)> = (0..legend_rows)
        .map(|t| {
            (
                topic_colour(&classes, t).to_string(),
                topic_label(&classes, t),
            )
        })
        .collect();
    let legend_w = entries
        .iter()
        .map(|(_, label)| 16.0 + text_width(label, 11.0))
        .fold(100.0, f64::max);
    let width = (left + plot_w.max(360.0) + 20.0 + legend_w).ceil() as u32;
    let x_of = |pos: usize| -> f64 {
        let group = groups.iter().take_while(|g| g.end <= pos).count();
        left + pos as f64 * bar + group.min(groups.len().saturating_sub(1)) as f64 * gap
    };
    let span = |g: &Group| (x_of(g.start), x_of(g.end.saturating_sub(1)) + bar);
    let longest = groups
        .iter()
        .map(|g| text_width(&format!("{} ({})", g.label, g.end - g.start), 11.0))
        .fold(0.0, f64::max);
    let below = if labels_fit(&groups, span) {
        40.0
    } else {
        (longest * 0.6 + 30.0).min(140.0)
    };
    let height = (top + plot_h.max(legend_rows as f64 * 16.0) + below + 16.0).ceil() as u32;
    let mut svg = Svg::new(width, height);
    let axes = Axes {
        x: left,
        y: top,
        w: plot_w.max(360.0),
        h: plot_h,
        y_range: (0.0, 1.0),
        y_label: "θ (share of the segment's words)".into(),
        x_label: String::new(),
        title: format!("Topic distribution per segment — {}", run.corpus),
    };
    let ys = axes.y_scale();
    // The grid lines go under the bars.
    axes.draw(&mut svg);
    for (pos, &i) in order.iter().enumerate() {
        let x = x_of(pos);
        let mut acc = 0.0;
        for (t, &share) in run.segments[i].theta.iter().enumerate() {
            let share = share.max(0.0);
            let (y0, y1) = (ys.at(acc), ys.at((acc + share).min(1.0)));
            svg.rect(
                x,
                y1,
                (bar - 0.5).max(1.0),
                y0 - y1,
                topic_colour(&classes, t),
            );
            acc = (acc + share).min(1.0);
        }
    }
    group_labels(&mut svg, &groups, span, top + plot_h + 4.0);
    svg.text(
        left + axes.w / 2.0,
        top + plot_h + below,
        12.0,
        Anchor::Middle,
        match grouping {
            stats::Grouping::ByClass => "segments, grouped by true class",
            stats::Grouping::ByTopic => "segments, grouped by LDA topic (no ground truth)",
        },
    );
    legend(&mut svg, left + plot_w.max(360.0) + 16.0, top, &entries);
    Figure {
        name: "topics".into(),
        caption: match grouping {
            stats::Grouping::ByClass => format!(
                "The topic distribution θ of every segment, one stacked bar each, grouped by \
                 true class; each topic in the colour of the class it is matched to, as for \
                 the accuracy, so a class has the same colour in every run and figure (thesis \
                 figure A.1). A class learned well is one colour across its group. {}.",
                settings_line(run)
            ),
            stats::Grouping::ByTopic => format!(
                "The topic distribution θ of every segment, one stacked bar each, grouped by \
                 its most probable topic, as the corpus has no ground truth; one colour per \
                 topic (thesis figure A.1). A tall single colour is a segment LDA is sure of, \
                 a mixed bar one it is not. {}.",
                settings_line(run)
            ),
        },
        svg,
    }
}

/// The cells of a scene image (columns × rows) and their size on screen.
const SCENE_COLS: usize = 200;
const SCENE_ROWS: usize = 130;
/// Metres of surroundings shown around the segments of a scene.
const SCENE_MARGIN: f64 = 0.6;
const SCENE_CELL: f64 = 2.0;

/// The part of the front view (`u = −y`, `v = z`, metres) a scene figure shows: `framed`'s
/// points with `margin` around them, but not below the lowest of `all` (the floor): nothing is
/// drawn there. `(u0, u1, v0, v1)`.
fn scene_view(
    all: &[(usize, [f32; 3])],
    framed: &[(usize, [f32; 3])],
    margin: f64,
) -> (f64, f64, f64, f64) {
    let (u0, u1, v0, v1) = framed.iter().fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |(u0, u1, v0, v1), (_, p)| {
            let (u, v) = (-f64::from(p[1]), f64::from(p[2]));
            (u0.min(u), u1.max(u), v0.min(v), v1.max(v))
        },
    );
    let lowest = all
        .iter()
        .map(|(_, p)| f64::from(p[2]))
        .fold(f64::INFINITY, f64::min);
    (
        u0 - margin,
        u1 + margin,
        (v0 - margin).max(lowest.min(v0)),
        v1 + margin,
    )
}

/// Where a scene's points fall in its image of [`SCENE_ROWS`] × [`SCENE_COLS`] cells.
struct SceneCells {
    /// The view ([`scene_view`]): `u` is −y, `v` is z.
    view: (f64, f64, f64, f64),
    /// Metres per cell.
    m: f64,
    /// Spare cells left of the view and above it.
    pad_u: f64,
    pad_v: f64,
}

impl SceneCells {
    fn new(view: (f64, f64, f64, f64)) -> Self {
        let (u0, u1, v0, v1) = view;
        // Metres per cell: the same on both axes, so shapes keep their proportions.
        let m = ((u1 - u0) / SCENE_COLS as f64)
            .max((v1 - v0) / SCENE_ROWS as f64)
            .max(1e-6);
        // Centred across; spare rows go above, where the walls are: below the segments' lowest
        // point (and the margin) is the floor, which background removal took, and nothing else.
        Self {
            view,
            m,
            pad_u: (SCENE_COLS as f64 - (u1 - u0) / m) / 2.0,
            pad_v: SCENE_ROWS as f64 - (v1 - v0) / m,
        }
    }

    /// The (row, column) of point `p`, `None` outside the image (the view and the spare cells
    /// around it). A point on the image's lower or right edge is in its last row or column:
    /// the view's lowest points (the floor's lowest row, or a segment's lowest point) fell one
    /// past the image, as did its rightmost when the view fills the width.
    fn of(&self, p: &[f32; 3]) -> Option<(usize, usize)> {
        let (u0, _, _, v1) = self.view;
        let (u, v) = (-f64::from(p[1]), f64::from(p[2]));
        let c = (u - u0) / self.m + self.pad_u;
        let r = (v1 - v) / self.m + self.pad_v;
        // The edges within rounding: `x` for the lowest point is `ROWS` give or take an ulp.
        let cell = |x: f64, n: usize| {
            let n = n as f64;
            (x > -1e-9 && x < n + 1e-9).then(|| x.floor().clamp(0.0, n - 1.0) as usize)
        };
        Some((cell(r, SCENE_ROWS)?, cell(c, SCENE_COLS)?))
    }
}

/// Figure 6 (thesis 5.25/5.30): one scene seen from behind the robot (front view: −y to the
/// right, z up), framed on its segments (down to the floor, spare rows above), each point
/// coloured by its topic (named and coloured by the class it is matched to, with truth:
/// [`stats::TopicClasses`]),
/// background grey; the nearest point (smallest x) wins each cell.
pub fn scene(run: &RunData, scene: &ScenePoints, name: String) -> Figure {
    let classes = stats::topic_classes(run);
    let (left, top) = (10.0, 34.0);
    let (plot_w, plot_h) = (
        SCENE_COLS as f64 * SCENE_CELL,
        SCENE_ROWS as f64 * SCENE_CELL,
    );
    let width = (left + plot_w + 150.0) as u32;
    let height = (top + plot_h + 30.0) as u32;
    let mut svg = Svg::new(width, height);
    svg.text_styled(
        left,
        20.0,
        13.0,
        Anchor::Start,
        &scene.scene,
        "#000000",
        true,
        0.0,
    );
    svg.frame(left, top, plot_w, plot_h, "#999999");
    let finite: Vec<(usize, [f32; 3])> = scene
        .points
        .iter()
        .copied()
        .enumerate()
        .filter(|(_, p)| p.iter().all(|c| c.is_finite()))
        .collect();
    // The view frames the segments (with some surroundings); a scene without any shows all.
    let labelled: Vec<(usize, [f32; 3])> = finite
        .iter()
        .copied()
        .filter(|(i, _)| scene.topic.get(*i).copied().flatten().is_some())
        .collect();
    let (framed, margin) = if labelled.is_empty() {
        (&finite, 0.0)
    } else {
        (&labelled, SCENE_MARGIN)
    };
    let bounds = scene_view(&finite, framed, margin);
    let mut used: Vec<Option<u16>> = Vec::new();
    if finite.is_empty() {
        svg.text(
            left + plot_w / 2.0,
            top + plot_h / 2.0,
            12.0,
            Anchor::Middle,
            "no points",
        );
    } else {
        let mut depth = vec![f32::INFINITY; SCENE_COLS * SCENE_ROWS];
        let mut colour: Vec<Option<Option<u16>>> = vec![None; SCENE_COLS * SCENE_ROWS];
        let cell = SceneCells::new(bounds);
        for (i, p) in &finite {
            let Some((r, c)) = cell.of(p) else {
                continue;
            };
            let k = r * SCENE_COLS + c;
            if p[0] < depth[k] {
                depth[k] = p[0];
                colour[k] = Some(scene.topic.get(*i).copied().flatten());
            }
        }
        let mut paths: BTreeMap<Option<u16>, String> = BTreeMap::new();
        for r in 0..SCENE_ROWS {
            let mut c = 0;
            while c < SCENE_COLS {
                let Some(t) = colour[r * SCENE_COLS + c] else {
                    c += 1;
                    continue;
                };
                let start = c;
                while c < SCENE_COLS && colour[r * SCENE_COLS + c] == Some(t) {
                    c += 1;
                }
                paths.entry(t).or_default().push_str(&rect_path(
                    left + start as f64 * SCENE_CELL,
                    top + r as f64 * SCENE_CELL,
                    left + c as f64 * SCENE_CELL,
                    top + (r + 1) as f64 * SCENE_CELL,
                ));
            }
        }
        for (t, d) in &paths {
            let fill = t.map_or(BACKGROUND, |t| topic_colour(&classes, usize::from(t)));
            svg.path(d, fill);
        }
        used = paths.keys().copied().collect();
        // A one-metre scale bar, when a metre fits in the image.
        let metre = SCENE_CELL / cell.m;
        if metre <= plot_w * 0.9 {
            let y = top + plot_h + 14.0;
            svg.line(left, y, left + metre, y, "#333333", 2.0);
            svg.text(left + metre + 6.0, y + 4.0, 11.0, Anchor::Start, "1 m");
        }
    }
    svg.text(
        left + plot_w,
        top + plot_h + 18.0,
        10.0,
        Anchor::End,
        "front view: y (left) – z (up)",
    );
    // Background last in the legend, the topics in order before it.
    used.sort_by_key(|t| (t.is_none(), *t));
    let entries: Vec<(String, String)> = used
        .iter()
        .map(|t| match t {
            Some(t) => (
                topic_colour(&classes, usize::from(*t)).to_string(),
                topic_label(&classes, usize::from(*t)),
            ),
            None => (BACKGROUND.to_string(), "background".to_string()),
        })
        .collect();
    legend(&mut svg, left + plot_w + 12.0, top, &entries);
    let segments = run
        .segments
        .iter()
        .filter(|s| s.scene == scene.scene)
        .count();
    Figure {
        name,
        caption: format!(
            "{}: {}, {}, coloured by their sampled topic (thesis figures 5.25 and 5.30).",
            scene.scene,
            count(scene.points.len(), "point", "points"),
            count(segments, "segment", "segments")
        ),
        svg,
    }
}

/// A topic's name in a legend: `topic 3: chair` for the class it is matched to
/// ([`stats::TopicClasses`]), `topic 5 (unmatched: mostly chair)` for a topic left over when
/// there are more topics than classes, `topic 3` without truth.
fn topic_label(classes: &stats::TopicClasses, topic: usize) -> String {
    let at = |v: &[Option<String>]| v.get(topic).cloned().flatten();
    match (at(&classes.matched), at(&classes.majority)) {
        (Some(class), _) => format!("topic {topic}: {class}"),
        (None, Some(class)) => format!("topic {topic} (unmatched: mostly {class})"),
        (None, None) => format!("topic {topic}"),
    }
}

/// A topic's colour: that of its class where the run has truth, so that a class keeps its
/// colour from run to run ([`stats::TopicClasses::palette`]).
pub fn topic_colour(classes: &stats::TopicClasses, topic: usize) -> &'static str {
    category(classes.palette.get(topic).copied().unwrap_or(topic))
}

/// The file stem of a scene's figure: `scene_` and the scene's name up to its extension, with
/// anything but letters, digits, `-` and `_` replaced; `taken` makes it unique.
pub fn scene_name(scene: &str, taken: &mut Vec<String>) -> String {
    let stem = scene.rsplit_once('.').map_or(scene, |(s, _)| s);
    let clean: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let base = format!("scene_{clean}");
    let mut name = base.clone();
    let mut k = 2;
    while taken.contains(&name) {
        name = format!("{base}_{k}");
        k += 1;
    }
    taken.push(name.clone());
    name
}

/// The font size of the feature settings' tick labels in [`class_similarity`].
const SETTING_LABEL_SIZE: f64 = 9.0;

/// The tick label of each feature setting of [`class_similarity`] (its levels v, and its
/// stop-word threshold when the sweep varied that), or `None` where there is no room for one:
/// where the labels are wider than a setting's `slot` (pixels), only every few settings within
/// a raster group have one, the first of each group among them, and never two that would
/// overlap.
fn setting_labels(sets: &[stats::FeatureSet], slot: f64) -> Vec<Option<String>> {
    let thresholds = stats::distinct(sets.iter().filter_map(|s| s.max_document_frequency));
    let label = |s: &stats::FeatureSet| match s.max_document_frequency {
        Some(m) if thresholds.len() > 1 => format!("{}/{m}", s.levels),
        _ => s.levels.to_string(),
    };
    let labels: Vec<String> = sets.iter().map(label).collect();
    let widest = labels
        .iter()
        .map(|l| text_width(l, SETTING_LABEL_SIZE))
        .fold(0.0, f64::max);
    let every = (((widest + 3.0) / slot.max(1e-9)).ceil() as usize).max(1);
    let group = |a: &stats::FeatureSet, b: &stats::FeatureSet| {
        a.raster == b.raster && a.support.total_cmp(&b.support).is_eq()
    };
    let mut out = vec![None; sets.len()];
    let (mut start, mut last_right) = (0, f64::NEG_INFINITY);
    for i in 0..sets.len() {
        if i > 0 && !group(&sets[i], &sets[i - 1]) {
            start = i;
        }
        let end = (i..sets.len())
            .find(|&j| !group(&sets[j], &sets[i]))
            .unwrap_or(sets.len());
        let half = text_width(&labels[i], SETTING_LABEL_SIZE) / 2.0;
        let centre = (i as f64 + 0.5) * slot;
        // Within a group every `every`-th, but not so near the end that the next group's first
        // label would run into it.
        let wanted = (i - start) % every == 0 && (i == start || i + every <= end);
        if wanted && centre - half > last_right + 2.0 {
            out[i] = Some(labels[i].clone());
            last_right = centre + half;
        }
    }
    out
}

/// Figure 2 (thesis 5.9–5.13): intra-class and inter-class similarity and their ratio for each
/// feature setting of the sweep, one line per feature type and support distance (a line does
/// not run from one support's settings into the next's); under each panel every setting's
/// tick is labelled with its levels v (where there is room), and the raster k and support s
/// groups are named. `None` without such values.
pub fn class_similarity(rows: &[SweepRow]) -> Option<Figure> {
    let (sets, per_kind) = stats::class_separation(rows);
    if per_kind.is_empty() {
        return None;
    }
    let (left, top, panel_h, gap) = (70.0, 40.0, 150.0, 66.0);
    let plot_w = (sets.len() as f64 * 6.0).clamp(480.0, 1000.0);
    let width = (left + plot_w + 120.0) as u32;
    let height = (top + 3.0 * panel_h + 2.0 * gap + 66.0) as u32;
    let labels = setting_labels(&sets, plot_w / sets.len().max(1) as f64);
    let mut svg = Svg::new(width, height);
    let xs = Scale::new(-0.5, sets.len() as f64 - 0.5, left, left + plot_w);
    let ratio_max = per_kind
        .values()
        .flatten()
        .flatten()
        .map(|c| c.ratio)
        .fold(0.0, f64::max);
    let ratio_top = nice_top(ratio_max.max(0.1));
    type Pick = fn(&stats::ClassSeparation) -> f64;
    let panels: [(&str, &str, (f64, f64), Pick); 3] = [
        (
            "intra-class similarity (higher is better)",
            "intra",
            (0.0, 1.0),
            |c| c.intra,
        ),
        (
            "inter-class similarity, most similar pair (lower is better)",
            "inter",
            (0.0, 1.0),
            |c| c.inter,
        ),
        (
            "ratio inter / intra (lower is better)",
            "ratio",
            (0.0, ratio_top),
            |c| c.ratio,
        ),
    ];
    for (k, (title, ylabel, range, pick)) in panels.iter().enumerate() {
        let y = top + k as f64 * (panel_h + gap);
        let axes = Axes {
            x: left,
            y,
            w: plot_w,
            h: panel_h,
            y_range: *range,
            y_label: (*ylabel).into(),
            x_label: String::new(),
            title: (*title).into(),
        };
        axes.draw(&mut svg);
        let ys = axes.y_scale();
        // Each setting's tick, and its levels where there is room.
        for (i, label) in labels.iter().enumerate() {
            let x = xs.at(i as f64);
            svg.line(x, y + panel_h, x, y + panel_h + 3.0, "#333333", 1.0);
            if let Some(label) = label {
                svg.text_styled(
                    x,
                    y + panel_h + 13.0,
                    SETTING_LABEL_SIZE,
                    Anchor::Middle,
                    label,
                    "#333333",
                    false,
                    0.0,
                );
            }
        }
        // Support boundaries: the thesis's main grouping of the feature settings.
        let mut start = 0;
        for i in 1..=sets.len() {
            if i == sets.len() || sets[i].support.total_cmp(&sets[start].support).is_ne() {
                if i < sets.len() {
                    let x = xs.at(i as f64 - 0.5);
                    svg.line(x, y, x, y + panel_h, "#b0b0b0", 1.0);
                }
                svg.text(
                    (xs.at(start as f64 - 0.5) + xs.at(i as f64 - 0.5)) / 2.0,
                    y + panel_h + 28.0,
                    11.0,
                    Anchor::Middle,
                    &format!("s = {} m", sets[start].support),
                );
                start = i;
            }
        }
        // Raster changes inside a support group: faint lines, and the raster named in the
        // top panel where there is room.
        let mut start = 0;
        for i in 1..=sets.len() {
            let changed = i == sets.len()
                || sets[i].raster != sets[start].raster
                || sets[i].support.total_cmp(&sets[start].support).is_ne();
            if !changed {
                continue;
            }
            if i < sets.len() && sets[i].support.total_cmp(&sets[i - 1].support).is_eq() {
                let x = xs.at(i as f64 - 0.5);
                svg.line(x, y, x, y + panel_h, "#e8e8e8", 1.0);
            }
            let (a, b) = (xs.at(start as f64 - 0.5), xs.at(i as f64 - 0.5));
            let label = format!("k={}", sets[start].raster);
            if k == 0 && text_width(&label, 9.0) < b - a - 2.0 {
                svg.text_styled(
                    (a + b) / 2.0,
                    y + 11.0,
                    9.0,
                    Anchor::Middle,
                    &label,
                    "#666666",
                    false,
                    0.0,
                );
            }
            start = i;
        }
        for (kind, values) in &per_kind {
            let colour = category(usize::from(kind.saturating_sub(1)));
            // Lines break where a type has no value for a setting, and between support
            // groups: the last setting of one support and the first of the next are not
            // neighbours on any parameter, and a line between them would say they were.
            let mut run: Vec<(f64, f64)> = Vec::new();
            for (i, v) in values.iter().enumerate() {
                if i > 0 && sets[i].support.total_cmp(&sets[i - 1].support).is_ne() {
                    svg.polyline(&run, colour, 1.5);
                    run.clear();
                }
                match v {
                    Some(c) => run.push((xs.at(i as f64), ys.at(pick(c).clamp(range.0, range.1)))),
                    None => {
                        svg.polyline(&run, colour, 1.5);
                        run.clear();
                    }
                }
            }
            svg.polyline(&run, colour, 1.5);
            if sets.len() <= 120 {
                for (i, v) in values.iter().enumerate() {
                    if let Some(c) = v {
                        svg.circle(
                            xs.at(i as f64),
                            ys.at(pick(c).clamp(range.0, range.1)),
                            2.2,
                            colour,
                        );
                    }
                }
            }
        }
    }
    svg.text(
        left + plot_w / 2.0,
        f64::from(height) - 16.0,
        12.0,
        Anchor::Middle,
        &format!(
            "feature setting ({} in all): levels v{} at the ticks, by raster k and support s",
            sets.len(),
            if stats::distinct(sets.iter().filter_map(|s| s.max_document_frequency)).len() > 1 {
                " / stop-word threshold"
            } else {
                ""
            }
        ),
    );
    let entries: Vec<(String, String)> = per_kind
        .keys()
        .map(|k| {
            (
                category(usize::from(k.saturating_sub(1))).to_string(),
                format!("type {k}"),
            )
        })
        .collect();
    legend(&mut svg, left + plot_w + 16.0, top, &entries);
    Some(Figure {
        name: "class_similarity".into(),
        caption: "Intra-class and inter-class histogram intersection and their ratio for every \
                  feature setting of the sweep, per spin-image type (thesis figures 5.9–5.13); \
                  each line joins the settings of one support distance."
            .into(),
        svg,
    })
}

fn method_title(method: &str) -> String {
    match method {
        "lda" => "LDA".into(),
        m => format!("{m} linkage"),
    }
}

/// "1 run", "N runs".
pub(crate) fn runs(n: usize) -> String {
    count(n, "run", "runs")
}

/// `n` with the singular or plural noun: "1 segment", "3 segments".
pub(crate) fn count(n: usize, one: &str, many: &str) -> String {
    if n == 1 {
        format!("1 {one}")
    } else {
        format!("{n} {many}")
    }
}

/// Figure 3 (thesis 5.14, 5.18, 5.23, 5.26): histograms of accuracy over the sweep, one panel
/// per method (rows) and feature type (columns). `grid_runs`: the runs of the sweep's whole
/// grid, when known; with fewer rows than that (an unfinished sweep) a line at the top says
/// "N of M runs". `None` for an empty sweep.
pub fn accuracy_histograms(rows: &[SweepRow], grid_runs: Option<usize>) -> Option<Figure> {
    let methods = stats::methods(rows);
    let kinds = stats::kinds(rows);
    if methods.is_empty() {
        return None;
    }
    let unfinished = grid_runs.filter(|m| rows.len() < *m);
    let (left, pw, ph, gx, gy) = (70.0, 280.0, 140.0, 80.0, 80.0);
    let top = if unfinished.is_some() { 64.0 } else { 40.0 };
    let width = (left + kinds.len() as f64 * (pw + gx)) as u32;
    let height = (top + methods.len() as f64 * (ph + gy) + 10.0) as u32;
    let mut svg = Svg::new(width, height);
    if let Some(m) = unfinished {
        svg.text_styled(
            left,
            18.0,
            12.0,
            Anchor::Start,
            &format!("unfinished sweep: {} of {m} runs", rows.len()),
            "#b00000",
            true,
            0.0,
        );
    }
    for (mi, method) in methods.iter().enumerate() {
        for (ki, kind) in kinds.iter().enumerate() {
            let mine: Vec<f64> = rows
                .iter()
                .filter(|r| &r.method == method && r.kind == *kind)
                .map(|r| r.accuracy)
                .collect();
            let bins = stats::histogram(mine.iter().copied());
            // Counts of runs: a round tick above the tallest bar, so that it does not run into
            // the frame, and at least 5 on the axis, so that its ticks are whole numbers (a bar
            // of 1 run got an axis to 6 when the headroom was taken above the 5).
            let most = bins.iter().copied().max().unwrap_or(0) as f64;
            let y_top = nice_above(most.max(1.0)).max(5.0);
            let (x, y) = (left + ki as f64 * (pw + gx), top + mi as f64 * (ph + gy));
            let axes = Axes {
                x,
                y,
                w: pw,
                h: ph,
                y_range: (0.0, y_top),
                y_label: "runs".into(),
                x_label: "% of segments correctly classified".into(),
                title: format!(
                    "{} · type {} · {}",
                    method_title(method),
                    kind,
                    runs(mine.len())
                ),
            };
            axes.draw(&mut svg);
            let ys = axes.y_scale();
            let xs = Scale::new(0.0, 100.0, x, x + pw);
            let bw = pw / stats::HISTOGRAM_BINS as f64;
            for (b, &count) in bins.iter().enumerate() {
                if count > 0 {
                    let top_y = ys.at(count as f64);
                    svg.rect(
                        x + b as f64 * bw + 0.5,
                        top_y,
                        bw - 1.0,
                        y + ph - top_y,
                        category(mi),
                    );
                }
            }
            for t in ticks(0.0, 100.0, 5) {
                let px = xs.at(t);
                svg.line(px, y + ph, px, y + ph + 4.0, "#333333", 1.0);
                svg.text(
                    px,
                    y + ph + 16.0,
                    11.0,
                    Anchor::Middle,
                    &tick_label(t, 20.0),
                );
            }
        }
    }
    Some(Figure {
        name: "accuracy_histograms".into(),
        caption: "How many runs of the sweep reached each accuracy, per method and spin-image \
                  type (thesis figures 5.14, 5.18, 5.23 and 5.26); bins of 5 points, the last \
                  one holding the perfect runs."
            .into(),
        svg,
    })
}

/// Figure 4 (thesis 5.29, right): mean LDA accuracy for each (alpha, beta) over all other
/// parameters, one heatmap per feature type on a shared colour scale. `None` without LDA rows.
pub fn alpha_beta(rows: &[SweepRow]) -> Option<Figure> {
    alpha_beta_figure(
        rows,
        "alpha_beta",
        "Mean LDA accuracy (%) for each pair of Dirichlet priors α and β, over all the \
         sweep's feature settings, per spin-image type (thesis figure 5.29)."
            .into(),
    )
}

/// Figure 4b (thesis 5.29, left): [`alpha_beta`] over only the feature settings the thesis
/// would keep, those whose mean LDA accuracy is at least `cut` (§5.3.2). `None` when that
/// keeps every setting of the sweep (the figure would be [`alpha_beta`]'s) or none.
pub fn alpha_beta_selected(rows: &[SweepRow], cut: f64) -> Option<Figure> {
    let by = stats::lda_by_setting(rows);
    let selection = stats::select_settings(rows, &by, cut)?;
    if selection.settings == 0 || selection.settings == selection.of {
        return None;
    }
    alpha_beta_figure(
        &stats::selected_lda_rows(rows, &by, cut),
        "alpha_beta_selected",
        format!(
            "Mean LDA accuracy (%) for each pair of priors α and β as above, over only the {} \
             of {} feature settings whose mean LDA accuracy is {:.0} % or more: the thesis's \
             choice of feature settings (§5.3.2; thesis figure 5.29, left).",
            selection.settings,
            selection.of,
            cut * 100.0
        ),
    )
}

/// The heatmaps of [`alpha_beta`] for `rows`, as the figure `name`.
fn alpha_beta_figure(rows: &[SweepRow], name: &str, caption: String) -> Option<Figure> {
    let kinds: Vec<u8> = stats::kinds(rows)
        .into_iter()
        .filter(|k| {
            rows.iter()
                .any(|r| r.kind == *k && r.method == "lda" && r.alpha.is_some() && r.beta.is_some())
        })
        .collect();
    if kinds.is_empty() {
        return None;
    }
    let grids: Vec<(u8, stats::AlphaBeta)> = kinds
        .iter()
        .map(|&k| (k, stats::alpha_beta(rows, k)))
        .collect();
    let label = |v: &f64| format!("{v}");
    let alphas: Vec<String> = grids[0].1.alphas.iter().map(label).collect();
    let betas: Vec<String> = grids[0].1.betas.iter().map(label).collect();
    let panels: Vec<Panel> = grids
        .into_iter()
        .map(|(kind, g)| Panel {
            title: format!("LDA · type {kind} · {}", runs(g.runs)),
            means: g.means,
        })
        .collect();
    Some(Figure {
        name: name.into(),
        caption,
        svg: heatmaps(&panels, (&alphas, "α"), (&betas, "β")),
    })
}

/// Figure 3b (thesis 5.27/5.28): mean LDA accuracy of each feature setting over its priors
/// (and seeds), one heatmap per feature type: a row for each support and raster (and
/// stop-word threshold, where the sweep varied it), the smallest support on top, and a column
/// for each number of discretisation levels. `None` without LDA rows.
pub fn accuracy_by_setting(rows: &[SweepRow]) -> Option<Figure> {
    let by = stats::lda_by_setting(rows);
    if by.is_empty() {
        return None;
    }
    let levels: Vec<usize> = {
        let mut l: Vec<usize> = by.iter().map(|a| a.levels).collect();
        l.sort_unstable();
        l.dedup();
        l
    };
    // The rows: support, raster and threshold, as FeatureSet orders them (levels fixed).
    let mut lines: Vec<stats::FeatureSet> = by
        .iter()
        .map(|a| stats::FeatureSet {
            levels: 0,
            ..stats::FeatureSet::from(a)
        })
        .collect();
    lines.sort_by(stats::FeatureSet::cmp_key);
    lines.dedup_by(|a, b| a.cmp_key(b).is_eq());
    // Row 0 is drawn at the bottom: the largest support first, so the smallest is on top.
    lines.reverse();
    let thresholds = by.iter().any(|a| a.max_document_frequency.is_some());
    let line_label = |f: &stats::FeatureSet| {
        let l = format!("s {} m · {}×{}", f.support, f.raster, f.raster);
        match f.max_document_frequency {
            Some(m) => format!("{l} · > {m}"),
            None => l,
        }
    };
    let panels: Vec<Panel> = stats::kinds(rows)
        .into_iter()
        .filter_map(|kind| {
            let mine: Vec<&SettingAccuracy> = by.iter().filter(|a| a.kind == kind).collect();
            if mine.is_empty() {
                return None;
            }
            let means = lines
                .iter()
                .map(|line| {
                    levels
                        .iter()
                        .map(|&v| {
                            let want = stats::FeatureSet { levels: v, ..*line };
                            mine.iter()
                                .find(|a| stats::FeatureSet::from(**a).cmp_key(&want).is_eq())
                                .map(|a| a.mean)
                        })
                        .collect()
                })
                .collect();
            Some(Panel {
                title: format!(
                    "LDA · type {kind} · {}",
                    count(mine.len(), "setting", "settings")
                ),
                means,
            })
        })
        .collect();
    Some(Figure {
        name: "accuracy_by_setting".into(),
        caption: format!(
            "Mean LDA accuracy (%) of each feature setting over its priors α and β{}, per \
             spin-image type: support and raster{} by row, discretisation levels by column \
             (thesis figures 5.27 and 5.28). The thesis keeps the settings of {:.0} % or more \
             (§5.3.2).",
            if rows.iter().any(|r| r.seed.is_some()) {
                " and its seeds"
            } else {
                ""
            },
            if thresholds {
                " (and the stop-word threshold: words in more than that fraction of the \
                 segments dropped)"
            } else {
                ""
            },
            stats::THESIS_SETTING_CUT * 100.0
        ),
        svg: heatmaps(
            &panels,
            (
                &levels.iter().map(|v| v.to_string()).collect::<Vec<_>>(),
                "discretisation levels v",
            ),
            (
                &lines.iter().map(line_label).collect::<Vec<_>>(),
                "support · raster",
            ),
        ),
    })
}

/// One heatmap of [`heatmaps`]: its title and `means[row][column]`, row 0 at the bottom.
struct Panel {
    title: String,
    means: Vec<Vec<Option<f64>>>,
}

/// Heatmaps side by side on one colour scale (percent, from the lowest to the highest mean of
/// all panels, with its colour bar; no bar when every cell holds the same value), each cell
/// labelled with its value, empty cells grey. They share their axes:
/// `x` (column labels and the axis name) under each panel, `y` (row labels from the bottom up,
/// and the name) left of the first.
fn heatmaps(panels: &[Panel], x: (&[String], &str), y: (&[String], &str)) -> Svg {
    let ((xs, x_name), (ys, y_name)) = (x, y);
    let all: Vec<f64> = panels
        .iter()
        .flat_map(|p| p.means.iter().flatten().flatten().copied())
        .collect();
    let lo = all.iter().copied().fold(f64::INFINITY, f64::min) * 100.0;
    let hi = all.iter().copied().fold(f64::NEG_INFINITY, f64::max) * 100.0;
    let (lo, hi) = if hi - lo < 1.0 {
        (lo - 0.5, lo + 0.5)
    } else {
        (lo, hi)
    };
    // A panel is as wide as its title (bold, a little wider than `text_width`), so that a sweep
    // of one α, a single column, does not run the titles of two types into each other.
    let widest_title = panels
        .iter()
        .map(|p| text_width(&p.title, 13.0) * 1.1)
        .fold(0.0, f64::max);
    let cw = (52.0f64).max((widest_title + 8.0) / xs.len() as f64);
    let ch = 30.0;
    let widest_y = ys.iter().map(|b| text_width(b, 11.0)).fold(0.0, f64::max);
    let ph = ch * ys.len() as f64;
    // One letter stays upright beside the row labels; a longer axis name is turned to run up
    // the map where the map is as tall as the name, and otherwise (a row or two) written
    // above the row labels, as their heading: turned, it would reach far above and below them.
    let name_w = text_width(y_name, 12.0);
    let y_name_at = if y_name.chars().count() <= 2 {
        YName::Beside
    } else if name_w <= ph {
        YName::Along
    } else {
        YName::Above
    };
    let left = match y_name_at {
        YName::Above => (widest_y + 36.0).max(name_w + 14.0),
        YName::Beside | YName::Along => widest_y + 36.0,
    }
    .max(70.0);
    let (top, gx) = (44.0, 60.0);
    let pw = cw * xs.len() as f64;
    // A colour bar only where the cells differ: of one value (a 1 × 1 map, or every cell
    // alike) a bar would span a made-up interval around it and say nothing the cell's own
    // label does not.
    let one_value = all.iter().all(|v| v.total_cmp(&all[0]).is_eq());
    // The colour bar is at least 120 px tall (its label is about that long): with one row it
    // reaches below the map, and the canvas must too.
    let bar_h = ph.max(120.0);
    let maps_right = left + panels.len() as f64 * (pw + gx) - gx;
    let (width, height) = if one_value {
        (maps_right + 20.0, top + ph + 60.0)
    } else {
        (maps_right + gx + 90.0, top + (ph + 60.0).max(bar_h + 16.0))
    };
    let (width, height) = (width as u32, height as u32);
    let mut svg = Svg::new(width, height);
    for (gi, panel) in panels.iter().enumerate() {
        let x0 = left + gi as f64 * (pw + gx);
        svg.text_styled(
            x0 + pw / 2.0,
            top - 10.0,
            13.0,
            Anchor::Middle,
            &panel.title,
            "#000000",
            true,
            0.0,
        );
        for (bi, row) in panel.means.iter().enumerate() {
            // Rows grow upwards, as on a y axis.
            let y = top + ph - (bi + 1) as f64 * ch;
            for (ai, mean) in row.iter().enumerate() {
                let x = x0 + ai as f64 * cw;
                match mean {
                    Some(m) => {
                        let t = (m * 100.0 - lo) / (hi - lo);
                        svg.rect(x, y, cw, ch, &viridis(t));
                        let ink = if viridis_dark(t) {
                            "#ffffff"
                        } else {
                            "#000000"
                        };
                        svg.text_styled(
                            x + cw / 2.0,
                            y + ch / 2.0 + 4.0,
                            11.0,
                            Anchor::Middle,
                            &format!("{:.1}", m * 100.0),
                            ink,
                            false,
                            0.0,
                        );
                    }
                    None => svg.rect(x, y, cw, ch, "#eeeeee"),
                }
            }
        }
        svg.frame(x0, top, pw, ph, "#333333");
        for (ai, a) in xs.iter().enumerate() {
            svg.text(
                x0 + (ai as f64 + 0.5) * cw,
                top + ph + 16.0,
                11.0,
                Anchor::Middle,
                a,
            );
        }
        svg.text(x0 + pw / 2.0, top + ph + 36.0, 12.0, Anchor::Middle, x_name);
        if gi == 0 {
            for (bi, b) in ys.iter().enumerate() {
                svg.text(
                    x0 - 6.0,
                    top + ph - (bi as f64 + 0.5) * ch + 4.0,
                    11.0,
                    Anchor::End,
                    b,
                );
            }
            let (x, y, anchor, rotate) = match y_name_at {
                YName::Beside => (
                    x0 - widest_y - 18.0,
                    top + ph / 2.0 + 4.0,
                    Anchor::Middle,
                    0.0,
                ),
                YName::Along => (
                    x0 - widest_y - 18.0,
                    top + ph / 2.0 + 4.0,
                    Anchor::Middle,
                    -90.0,
                ),
                YName::Above => (x0 - 6.0, top - 10.0, Anchor::End, 0.0),
            };
            svg.text_styled(x, y, 12.0, anchor, y_name, "#000000", false, rotate);
        }
    }
    if !one_value {
        colour_bar(
            &mut svg,
            maps_right + 20.0,
            top,
            14.0,
            bar_h,
            lo,
            hi,
            "mean accuracy (%)",
        );
    }
    svg
}

/// Where [`heatmaps`] writes the name of its y axis.
#[derive(Clone, Copy)]
enum YName {
    /// Upright, left of the row labels, at the map's middle (a letter).
    Beside,
    /// Turned to run up the map, left of the row labels.
    Along,
    /// Upright above the row labels, ending where they end (a name longer than the map is
    /// tall).
    Above,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::data::{RunSettings, SegmentRow};
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    /// A run of corpus "c" (one class, no scenes) with `topics` topics at the thesis's
    /// settings, of these segments and similarities.
    fn run_data(topics: usize, segments: Vec<SegmentRow>, similarity: Vec<Vec<f64>>) -> RunData {
        RunData {
            corpus: "c".into(),
            classes: 1,
            settings: RunSettings {
                kind: 2,
                support: 0.2,
                raster: 3,
                levels: 13,
                alpha: 0.1,
                beta: 0.1,
                topics,
                iterations: 1,
                seed: 0,
                chains: 1,
                burn_in: None,
                max_document_frequency: None,
            },
            segments,
            similarity,
            class_similarity: None,
            class_pairs: None,
            accuracy: None,
            scenes: vec![],
            damaged_scenes: vec![],
        }
    }

    fn parses(f: &Figure) {
        let text = f.svg.finish();
        if let Err(e) = resvg::usvg::Tree::from_str(&text, &resvg::usvg::Options::default()) {
            panic!("{}: {e}", f.name);
        }
    }

    /// Figures take any data, not only what `load` accepts: seeded random runs and sweeps with
    /// odd values (NaN and huge coordinates, topics past T, empty parts) draw without panicking
    /// and give SVG that parses.
    #[test]
    fn odd_data_draws_and_parses() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        let odd = [f64::NAN, -1.0, 0.0, 0.5, 1.0, 7.0, f64::INFINITY];
        for round in 0..60 {
            let topics = rng.random_range(0..6usize);
            let n = rng.random_range(0..12usize);
            let segments: Vec<SegmentRow> = (0..n)
                .map(|i| SegmentRow {
                    scene: format!("s{}", rng.random_range(0..3)),
                    index: i,
                    points: 1,
                    truth: (rng.random::<f64>() < 0.7)
                        .then(|| ["a", "b & <c>", ""][rng.random_range(0..3)].to_string()),
                    lda: rng.random_range(0..topics + 3),
                    theta: (0..rng.random_range(0..topics + 2))
                        .map(|_| odd[rng.random_range(0..odd.len())])
                        .collect(),
                    hclust: BTreeMap::new(),
                })
                .collect();
            let similarity = (0..rng.random_range(0..n + 2))
                .map(|_| {
                    (0..rng.random_range(0..n + 2))
                        .map(|_| odd[rng.random_range(0..odd.len())])
                        .collect()
                })
                .collect();
            let points = rng.random_range(0..50usize);
            let coords = [f32::NAN, 0.0, 1.0, -3.0, 1e30, f32::MAX];
            let scene = ScenePoints {
                scene: "x.scan".into(),
                points: (0..points)
                    .map(|_| {
                        if round % 3 == 0 {
                            [1.0, 2.0, 3.0]
                        } else {
                            [0; 3].map(|_| coords[rng.random_range(0..coords.len())])
                        }
                    })
                    .collect(),
                topic: (0..rng.random_range(0..points + 2))
                    .map(|_| (rng.random::<f64>() < 0.5).then(|| rng.random_range(0..40u16)))
                    .collect(),
            };
            let run = RunData {
                corpus: "odd <corpus>".into(),
                classes: 2,
                scenes: vec![scene.clone()],
                ..run_data(topics, segments, similarity)
            };
            parses(&similarity_figure(&run));
            parses(&topics_figure(&run));
            parses(&super::scene(&run, &scene, "scene_x".into()));
            let rows: Vec<SweepRow> = (0..rng.random_range(0..30))
                .map(|_| SweepRow {
                    kind: rng.random_range(0..4),
                    support: odd[rng.random_range(0..odd.len())],
                    raster: rng.random_range(0..8),
                    levels: 13,
                    method: ["lda", "single", "x"][rng.random_range(0..3)].into(),
                    alpha: (rng.random::<f64>() < 0.8).then(|| odd[rng.random_range(0..odd.len())]),
                    beta: (rng.random::<f64>() < 0.8).then(|| odd[rng.random_range(0..odd.len())]),
                    accuracy: rng.random::<f64>(),
                    max_document_frequency: None,
                    seed: None,
                    purity: None,
                    intra: (rng.random::<f64>() < 0.8).then(|| odd[rng.random_range(0..odd.len())]),
                    inter: Some(rng.random::<f64>()),
                    ratio: Some(odd[rng.random_range(0..odd.len())]),
                    seconds: 0.0,
                })
                .collect();
            for f in [
                class_similarity(&rows),
                accuracy_histograms(&rows, Some(40)),
                accuracy_by_setting(&rows),
                alpha_beta(&rows),
                alpha_beta_selected(&rows, 0.5),
            ]
            .into_iter()
            .flatten()
            {
                parses(&f);
            }
        }
    }

    use super::{similarity as similarity_figure, topics as topics_figure};

    /// The demo's 82 segments make cells 640/82 = 7.8049 units wide. Drawn with widths rounded
    /// on their own, they left gaps of up to 0.02 px that crisp edges turned into whole white
    /// pixel columns (or rows) wherever a gap fell on a pixel centre: two in the demo's figure.
    /// Drawn from shared edges, a uniform matrix is one colour throughout, for any count.
    #[test]
    fn similarity_cells_of_any_width_leave_no_seams() {
        for n in [41, 57, 82, 97, 113, 131] {
            let segments: Vec<SegmentRow> = (0..n)
                .map(|i| SegmentRow {
                    scene: format!("s{}", i / 2),
                    index: i % 2,
                    points: 100,
                    truth: Some("one".into()),
                    lda: 0,
                    theta: vec![1.0],
                    hclust: BTreeMap::new(),
                })
                .collect();
            let run = run_data(1, segments, vec![vec![0.0; n]; n]);
            let figure = similarity_figure(&run);
            let scale = crate::report::PNG_SCALE;
            let (w, h) = (figure.svg.width() * scale, figure.svg.height() * scale);
            let mut pixmap = resvg::tiny_skia::Pixmap::new(w, h).unwrap();
            resvg::render(
                &laid_out(&figure),
                resvg::tiny_skia::Transform::from_scale(scale as f32, scale as f32),
                &mut pixmap.as_mut(),
            );
            let v = u32::from_str_radix(viridis(0.5 / 64.0).trim_start_matches('#'), 16).unwrap();
            let cell = [(v >> 16) as u8, (v >> 8) as u8, v as u8, 255];
            let px: Vec<[u8; 4]> = pixmap
                .data()
                .chunks_exact(4)
                .map(|p| [p[0], p[1], p[2], p[3]])
                .collect();
            let at = |x: u32, y: u32| px[(y * w + x) as usize];
            // The matrix's pixels are the cell colour's; its box must be all of it. The colour
            // bar beside it (300 units high) may hold that colour too: the box's width comes
            // from a row near the bottom, below the bar, its height from a column in it.
            let rows_with = |x: u32| (0..h).filter(move |&y| at(x, y) == cell);
            let y_bottom = (0..h)
                .filter(|&y| (0..w).any(|x| at(x, y) == cell))
                .max()
                .unwrap();
            let near_bottom: Vec<u32> = (0..w).filter(|&x| at(x, y_bottom - 4) == cell).collect();
            let (x0, x1) = (near_bottom[0], near_bottom[near_bottom.len() - 1]);
            let y0 = rows_with(x0 + 4).min().unwrap();
            let y1 = rows_with(x0 + 4).max().unwrap();
            assert!(
                x1 - x0 >= 1270 && y1 - y0 >= 1270,
                "n {n}: {x0}..{x1} × {y0}..{y1}"
            );
            let seams: Vec<(u32, u32)> = (y0..=y1)
                .flat_map(|y| (x0..=x1).map(move |x| (x, y)))
                .filter(|&(x, y)| at(x, y) == [255; 4])
                .take(5)
                .collect();
            assert_eq!(seams, [], "n {n}: white pixels inside the matrix");
        }
    }

    /// The figure as resvg lays it out, text shaped with the report's embedded font.
    fn laid_out(f: &Figure) -> resvg::usvg::Tree {
        let mut fontdb = resvg::usvg::fontdb::Database::new();
        fontdb.load_font_data(crate::report::FONT.to_vec());
        let options = resvg::usvg::Options {
            font_family: crate::report::svg::FONT_FAMILY.into(),
            fontdb: std::sync::Arc::new(fontdb),
            ..resvg::usvg::Options::default()
        };
        resvg::usvg::Tree::from_str(&f.svg.finish(), &options).unwrap()
    }

    /// Every text of a group, with its box on the canvas.
    fn texts(group: &resvg::usvg::Group, out: &mut Vec<(String, resvg::usvg::Rect)>) {
        for node in group.children() {
            match node {
                resvg::usvg::Node::Group(g) => texts(g, out),
                resvg::usvg::Node::Text(t) => out.push((
                    t.chunks().iter().map(|c| c.text()).collect(),
                    t.abs_bounding_box(),
                )),
                _ => {}
            }
        }
    }

    /// Everything drawn lies on the canvas (nothing cut off), and no two texts overlap.
    fn assert_laid_out(f: &Figure, what: &str) {
        let tree = laid_out(f);
        let size = tree.size();
        let all = tree.root().abs_stroke_bounding_box();
        assert!(
            all.left() >= -0.5
                && all.top() >= -0.5
                && all.right() <= size.width() + 0.5
                && all.bottom() <= size.height() + 0.5,
            "{what}: {} draws {all:?}, past its {size:?} canvas",
            f.name
        );
        let mut boxes = Vec::new();
        texts(tree.root(), &mut boxes);
        for (i, (a, ra)) in boxes.iter().enumerate() {
            for (b, rb) in &boxes[i + 1..] {
                let x = ra.right().min(rb.right()) - ra.left().max(rb.left());
                let y = ra.bottom().min(rb.bottom()) - ra.top().max(rb.top());
                assert!(
                    x <= 0.5 || y <= 0.5,
                    "{what}: {} has {a:?} ({ra:?}) over {b:?} ({rb:?})",
                    f.name
                );
            }
        }
    }

    /// A run of three classes whose class × class means are `pairs` (in the order of
    /// `classes`), a segment of each class.
    fn class_run(classes: &[&str], pairs: Vec<Vec<Option<f64>>>) -> RunData {
        let segments = classes
            .iter()
            .enumerate()
            .map(|(i, c)| SegmentRow {
                scene: "a.scan".into(),
                index: i,
                points: 100,
                truth: Some((*c).into()),
                lda: 0,
                theta: vec![1.0],
                hclust: BTreeMap::new(),
            })
            .collect();
        let n = classes.len();
        RunData {
            class_pairs: Some(crate::report::data::ClassPairs {
                classes: classes.iter().map(|c| (*c).to_owned()).collect(),
                pairs,
            }),
            ..run_data(1, segments, vec![vec![0.5; n]; n])
        }
    }

    /// The swivel chair's segments are more like the humans' than like each other (0.45 over
    /// 0.36): its ratio against the human, and only that one, is at least 1.
    fn swivel_chair_run() -> RunData {
        class_run(
            &["box", "human", "swivel chair"],
            vec![
                vec![Some(0.8), Some(0.1), Some(0.2)],
                vec![Some(0.1), Some(0.6), Some(0.45)],
                vec![Some(0.2), Some(0.45), Some(0.36)],
            ],
        )
    }

    #[test]
    fn run_json_reads_with_and_without_the_class_pairs() {
        let run = swivel_chair_run();
        let text = serde_json::to_string(&run).unwrap();
        assert!(text.contains("\"class_pairs\""));
        let back: RunData = serde_json::from_str(&text).unwrap();
        assert_eq!(back, run);
        // A run written before them: the field is left out, and such a file reads.
        let old = RunData {
            class_pairs: None,
            ..run.clone()
        };
        let text = serde_json::to_string(&old).unwrap();
        assert!(!text.contains("class_pairs"));
        let back: RunData = serde_json::from_str(&text).unwrap();
        assert_eq!(back.class_pairs, None);
        assert_eq!(back, old);
    }

    /// The `(x, y, w, h)` of every rectangle filled with `fill`.
    fn rects_of(svg: &str, fill: &str) -> Vec<[f64; 4]> {
        svg.lines()
            .filter(|l| l.starts_with("<rect") && l.contains(&format!("fill=\"{fill}\"")))
            .map(|l| ["x", "y", "width", "height"].map(|a| attr(l, a).unwrap_or(f64::NAN)))
            .collect()
    }

    /// The texts whose anchor lies inside `r`.
    fn texts_in(svg: &str, r: [f64; 4]) -> Vec<String> {
        svg.lines()
            .filter(|l| l.starts_with("<text"))
            .filter(|l| {
                let (x, y) = (attr(l, "x").unwrap(), attr(l, "y").unwrap());
                x > r[0] && x < r[0] + r[2] && y > r[1] && y < r[1] + r[3]
            })
            .map(|l| {
                let start = l.find('>').unwrap() + 1;
                l[start..l.rfind("</text>").unwrap()].to_owned()
            })
            .collect()
    }

    #[test]
    fn class_pairs_marks_a_ratio_of_one_or_more_magenta_and_nothing_else() {
        let run = swivel_chair_run();
        let figure = class_pairs(&run).unwrap();
        assert_eq!(figure.name, "class_pairs");
        let svg = figure.svg.finish();
        for name in ["box", "human", "swivel chair"] {
            assert!(svg.contains(&format!(">{name}</text>")), "{name}");
        }
        // Every labelled cell holds its value: 0.45 / 0.36 = 1.25 in the magenta one, and no
        // other cell is magenta (0.45 / 0.6 = 0.75, the human against the swivel chair).
        let magenta = rects_of(&svg, RATIO_ABOVE_ONE);
        let labelled: Vec<Vec<String>> = magenta.iter().map(|&r| texts_in(&svg, r)).collect();
        // The legend's swatch has no value in it.
        assert_eq!(labelled, [vec!["1.25".to_owned()], vec![]], "{magenta:?}");
        // It is the swivel chair's row (the third) of the right panel, the human's column.
        let cell = magenta[0];
        let rows: Vec<f64> = svg
            .lines()
            .filter(|l| l.starts_with("<text") && l.contains("text-anchor=\"end\""))
            .filter(|l| l.ends_with(">swivel chair</text>"))
            .filter_map(|l| attr(l, "y"))
            .collect();
        assert!(
            rows.iter().any(|&y| y > cell[1] && y < cell[1] + cell[3]),
            "{rows:?} {cell:?}"
        );
        // Right of it the swivel chair's own (grey) column, left of it the box's.
        assert!(texts_in(&svg, [cell[0] + cell[2], cell[1], cell[2], cell[3]]).is_empty());
        assert_eq!(
            texts_in(&svg, [cell[0] - cell[2], cell[1], cell[2], cell[3]]),
            ["0.56"]
        );
        assert!(
            figure
                .caption
                .contains("swivel chair: ratio 1.25 against human")
        );
        for t in ["0.75", "0.36", "0.45", "0.80", "0.25"] {
            assert!(svg.contains(&format!(">{t}</text>")), "{t}");
        }
        assert_laid_out(&figure, "three classes");
    }

    #[test]
    fn class_pairs_of_long_names_and_of_two_classes_fit_their_canvas() {
        let long = class_run(
            &["a rather long class name", "box"],
            vec![vec![Some(0.5), Some(0.2)], vec![Some(0.2), None]],
        );
        let figure = class_pairs(&long).unwrap();
        assert_laid_out(&figure, "long names");
        // The box, of one segment, has no intra value and no ratio: grey, unlabelled.
        let svg = figure.svg.finish();
        assert_eq!(rects_of(&svg, RATIO_ABOVE_ONE).len(), 1);
        assert!(svg.contains(">0.40</text>"));
    }

    #[test]
    fn no_class_pairs_without_truth_two_classes_or_the_field() {
        let run = swivel_chair_run();
        assert!(
            class_pairs(&RunData {
                class_pairs: None,
                ..run.clone()
            })
            .is_none()
        );
        let mut untrue = run.clone();
        untrue.segments.iter_mut().for_each(|s| s.truth = None);
        assert!(class_pairs(&untrue).is_none());
        let one = class_run(&["box"], vec![vec![Some(0.8)]]);
        assert!(class_pairs(&one).is_none());
    }

    fn lda_rows(kinds: &[u8], alphas: &[f64], betas: &[f64]) -> Vec<SweepRow> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
        let mut rows = Vec::new();
        for &kind in kinds {
            for &alpha in alphas {
                for &beta in betas {
                    rows.push(SweepRow {
                        kind,
                        support: 0.2,
                        raster: 3,
                        levels: 13,
                        method: "lda".into(),
                        alpha: Some(alpha),
                        beta: Some(beta),
                        accuracy: rng.random_range(0.4..1.0),
                        max_document_frequency: None,
                        seed: None,
                        purity: None,
                        intra: None,
                        inter: None,
                        ratio: None,
                        seconds: 1.0,
                    });
                }
            }
        }
        rows
    }

    fn separation_rows(
        supports: &[f64],
        rasters: &[usize],
        levels: &[usize],
        thresholds: &[Option<f64>],
    ) -> Vec<SweepRow> {
        let mut rows = lda_rows(&[1, 2], &[0.025], &[0.05]);
        let template = rows.remove(0);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(4);
        for kind in [1u8, 2] {
            for &support in supports {
                for &raster in rasters {
                    for &levels in levels {
                        for &max_document_frequency in thresholds {
                            let intra = rng.random_range(0.4..0.9);
                            let inter = rng.random_range(0.1..0.4);
                            rows.push(SweepRow {
                                kind,
                                support,
                                raster,
                                levels,
                                max_document_frequency,
                                intra: Some(intra),
                                inter: Some(inter),
                                ratio: Some(inter / intra),
                                ..template.clone()
                            });
                        }
                    }
                }
            }
        }
        rows
    }

    /// Under every panel of the class-similarity figure each setting's tick carries its levels
    /// v, centred on the setting's points.
    #[test]
    fn class_similarity_labels_each_setting_with_its_levels() {
        let figure =
            class_similarity(&separation_rows(&[0.2, 0.3], &[3], &[5, 13, 27], &[None])).unwrap();
        assert_laid_out(&figure, "2 supports × 3 levels");
        let mut boxes = Vec::new();
        texts(laid_out(&figure).root(), &mut boxes);
        // Six settings over a 480-pixel plot from x = 70.
        for (i, levels) in ["5", "13", "27", "5", "13", "27"].iter().enumerate() {
            let x = 70.0 + (i as f64 + 0.5) * 80.0;
            let under = boxes
                .iter()
                .filter(|(t, r)| {
                    t == levels && ((r.left() + r.right()) / 2.0 - x as f32).abs() < 2.0
                })
                .count();
            assert_eq!(under, 3, "setting {i} (levels {levels}): {boxes:?}");
        }
        // A sweep of several stop-word thresholds names them beside the levels.
        let figure = class_similarity(&separation_rows(
            &[0.2],
            &[3],
            &[13],
            &[Some(0.5), Some(1.0)],
        ))
        .unwrap();
        assert_laid_out(&figure, "two thresholds");
        let mut boxes = Vec::new();
        texts(laid_out(&figure).root(), &mut boxes);
        for label in ["13/0.5", "13/1"] {
            assert_eq!(
                boxes.iter().filter(|(t, _)| t == label).count(),
                3,
                "{label}"
            );
        }
    }

    /// The lines of the class-similarity figure break between support groups: two supports of
    /// three settings each give, per panel and type, two lines of three points, not one of six.
    #[test]
    fn class_similarity_lines_break_between_supports() {
        let rows = separation_rows(&[0.2, 0.3], &[3], &[5, 13, 27], &[None]);
        let svg = class_similarity(&rows).unwrap().svg.finish();
        let lines: Vec<usize> = svg
            .lines()
            .filter(|l| l.starts_with("<polyline"))
            .map(|l| {
                let start = l.find("points=\"").unwrap() + 8;
                let end = start + l[start..].find('"').unwrap();
                l[start..end].split(' ').count()
            })
            .collect();
        // Three panels × two types × two supports.
        assert_eq!(lines, vec![3; 12], "{svg}");
        // A type without a value for a setting still breaks there too.
        let mut gap = rows.clone();
        gap.retain(|r| !(r.kind == 1 && r.support == 0.2 && r.levels == 13));
        let svg = class_similarity(&gap).unwrap().svg.finish();
        assert_eq!(
            svg.lines().filter(|l| l.starts_with("<polyline")).count(),
            9
        );
    }

    /// On the thesis's 220 settings per type there is no room for every label: the first of
    /// each raster group is labelled, some within it, and none overlap or leave the canvas.
    #[test]
    fn class_similarity_of_the_thesis_grid_labels_what_fits() {
        let levels = [2, 3, 4, 6, 9, 13, 19, 27, 42, 63, 94];
        let rows = separation_rows(&[0.1, 0.2, 0.3, 0.4, 0.5], &[3, 4, 5, 7], &levels, &[None]);
        let figure = class_similarity(&rows).unwrap();
        assert_laid_out(&figure, "the thesis grid");
        let (sets, _) = stats::class_separation(&rows);
        let labels = setting_labels(&sets, 1000.0 / 220.0);
        for (i, label) in labels.iter().enumerate() {
            if i % levels.len() == 0 {
                assert_eq!(label.as_deref(), Some("2"), "setting {i}");
            }
        }
        let labelled = labels.iter().flatten().count();
        assert!((40..220).contains(&labelled), "{labelled} labels");
    }

    /// The α–β figure of a sweep with one β (or one α, or one of each) is a row (a column, a
    /// cell) of the heat map with everything on the canvas: titles, labels and the colour bar.
    #[test]
    fn alpha_beta_of_a_single_alpha_or_beta_is_drawn_whole() {
        let seven = [0.0125, 0.025, 0.05, 0.1, 0.2, 0.4, 0.8];
        for (what, kinds, alphas, betas) in [
            ("the thesis's 7 × 7", &[1u8, 2][..], &seven[..], &seven[..]),
            ("one beta", &[1, 2], &[0.025, 0.2], &[0.05]),
            ("one alpha", &[1, 2], &[0.025], &seven[..]),
            ("one alpha and one beta", &[1, 2], &[0.025], &[0.05]),
            ("one type, one alpha and beta", &[2], &[0.025], &[0.05]),
            ("one type, one beta", &[2], &seven[..], &[0.05]),
        ] {
            let figure = alpha_beta(&lda_rows(kinds, alphas, betas)).unwrap();
            assert_laid_out(&figure, what);
        }
    }

    /// The box of the one text `label` of a figure, as laid out.
    fn text_box(f: &Figure, label: &str) -> resvg::usvg::Rect {
        let mut boxes = Vec::new();
        texts(laid_out(f).root(), &mut boxes);
        let at: Vec<resvg::usvg::Rect> = boxes
            .iter()
            .filter(|(t, _)| t == label)
            .map(|(_, r)| *r)
            .collect();
        assert_eq!(at.len(), 1, "{label}: {boxes:?}");
        at[0]
    }

    /// With one row (one support and raster) the y axis's name of the figure of LDA per
    /// feature setting is a heading above the row labels, not a turned label reaching far
    /// above and below the one row (which floated, cut by the canvas's top edge); with many
    /// rows it still runs up the map.
    #[test]
    fn accuracy_by_setting_of_one_row_names_its_axis_above_the_row_labels() {
        for levels in [&[13][..], &[9, 13, 19]] {
            let rows = separation_rows(&[0.2], &[3], levels, &[None]);
            let figure = accuracy_by_setting(&rows).unwrap();
            assert_laid_out(&figure, "one row");
            let name = text_box(&figure, "support · raster");
            let row = text_box(&figure, "s 0.2 m · 3×3");
            assert!(name.width() > name.height(), "{levels:?}: turned: {name:?}");
            assert!(
                name.bottom() <= row.top() && name.top() >= 20.0,
                "{levels:?}: the name {name:?} is not just above the row label {row:?}"
            );
            assert!(
                name.right() <= row.right() + 1.0,
                "{levels:?}: {name:?} past the row labels' {row:?}"
            );
            assert!(figure.svg.finish().contains(&format!(
                "type 2 · {}<",
                count(levels.len(), "setting", "settings")
            )));
        }
        let rows = separation_rows(&[0.1, 0.2, 0.3, 0.4, 0.5], &[3, 4], &[13], &[None]);
        let name = text_box(&accuracy_by_setting(&rows).unwrap(), "support · raster");
        assert!(name.height() > name.width(), "ten rows: {name:?}");
    }

    /// A heat map whose cells all hold one value (a 1 × 1 α–β map, one feature setting) has
    /// no colour bar, which would span an interval made up around that value; cells of
    /// different values keep theirs.
    #[test]
    fn heatmaps_of_one_value_have_no_colour_bar() {
        let bar = |f: &Figure| f.svg.finish().contains("mean accuracy (%)");
        let one = lda_rows(&[2], &[0.025], &[0.05]);
        for figure in [
            alpha_beta(&one).unwrap(),
            accuracy_by_setting(&one).unwrap(),
        ] {
            assert_laid_out(&figure, "1 × 1");
            assert!(!bar(&figure), "{}: a colour bar of one value", figure.name);
            assert!(
                figure
                    .svg
                    .finish()
                    .contains(&format!(">{:.1}<", one[0].accuracy * 100.0))
            );
        }
        let seven = [0.0125, 0.025, 0.05, 0.1, 0.2, 0.4, 0.8];
        let mut alike = lda_rows(&[1, 2], &seven, &seven);
        for r in &mut alike {
            r.accuracy = 0.9;
        }
        let figure = alpha_beta(&alike).unwrap();
        assert_laid_out(&figure, "every cell 90 %");
        assert!(!bar(&figure), "a colour bar of one value");
        // Two types of one cell each, of different values: a scale from one to the other.
        let two = lda_rows(&[1, 2], &[0.025], &[0.05]);
        assert_ne!(two[0].accuracy, two[1].accuracy);
        let figure = alpha_beta(&two).unwrap();
        assert_laid_out(&figure, "two types, 1 × 1 each");
        assert!(bar(&figure));
    }

    /// The figure of LDA per feature setting on the thesis's grid: 20 rows (support × raster)
    /// of 11 levels per type, every label on the canvas and none over another, the smallest
    /// support on top; a setting the sweep lacks is a grey cell.
    #[test]
    fn accuracy_by_setting_draws_the_thesis_grid_with_the_smallest_support_on_top() {
        let levels = [2, 3, 4, 6, 9, 13, 19, 27, 42, 63, 94];
        let mut rows = separation_rows(&[0.1, 0.2, 0.3, 0.4, 0.5], &[3, 4, 5, 7], &levels, &[None]);
        let figure = accuracy_by_setting(&rows).unwrap();
        assert_laid_out(&figure, "the thesis grid");
        let svg = figure.svg.finish();
        assert!(svg.contains("type 1 · 220 settings") && svg.contains("type 2 · 220 settings"));
        assert!(!svg.contains("#eeeeee"), "a grey cell in a whole grid");
        let mut boxes = Vec::new();
        texts(laid_out(&figure).root(), &mut boxes);
        let y_of = |label: &str| {
            let at: Vec<f32> = boxes
                .iter()
                .filter(|(t, _)| t == label)
                .map(|(_, r)| r.top())
                .collect();
            assert_eq!(at.len(), 1, "{label}: {at:?}");
            at[0]
        };
        assert!(y_of("s 0.1 m · 3×3") < y_of("s 0.1 m · 7×7"));
        assert!(y_of("s 0.1 m · 7×7") < y_of("s 0.5 m · 3×3"));
        rows.retain(|r| !(r.kind == 1 && r.support == 0.3 && r.raster == 5 && r.levels == 9));
        let svg = accuracy_by_setting(&rows).unwrap().svg.finish();
        assert!(svg.contains("type 1 · 219 settings"));
        assert!(
            svg.contains("#eeeeee"),
            "no grey cell for the missing setting"
        );
        assert!(accuracy_by_setting(&rows[..0]).is_none());
    }

    #[test]
    fn accuracy_by_setting_has_a_row_per_stop_word_threshold() {
        let rows = separation_rows(&[0.1, 0.2], &[3], &[9, 13], &[Some(0.5), Some(1.0)]);
        let figure = accuracy_by_setting(&rows).unwrap();
        assert_laid_out(&figure, "two thresholds");
        let svg = figure.svg.finish();
        for label in ["s 0.1 m · 3×3 · &gt; 0.5", "s 0.2 m · 3×3 · &gt; 1"] {
            assert!(svg.contains(label), "{label}");
        }
        assert!(figure.caption.contains("stop-word threshold"));
    }

    /// The α–β figure over the settings the thesis keeps is drawn only when the cut keeps
    /// some of them but not all (otherwise it is the other α–β figure, or empty).
    #[test]
    fn alpha_beta_over_the_kept_settings_only_when_the_cut_chooses() {
        let seven = [0.0125, 0.025, 0.05, 0.1, 0.2, 0.4, 0.8];
        let mut rows = lda_rows(&[1, 2], &seven, &seven);
        for r in &mut rows {
            r.accuracy = if r.kind == 2 { 0.9 } else { 0.5 };
        }
        let figure = alpha_beta_selected(&rows, 0.7).unwrap();
        assert_laid_out(&figure, "type 2 kept");
        assert!(
            figure.caption.contains("the 1 of 2 feature settings"),
            "{}",
            figure.caption
        );
        let svg = figure.svg.finish();
        assert!(svg.contains("type 2 · 49 runs") && !svg.contains("type 1"));
        assert!(alpha_beta_selected(&rows, 0.4).is_none(), "all kept");
        assert!(alpha_beta_selected(&rows, 0.95).is_none(), "none kept");
    }

    /// The value of attribute `name` of an SVG element's line (`<rect x="1" .../>`).
    fn attr(line: &str, name: &str) -> Option<f64> {
        let start = line.find(&format!(" {name}=\""))? + name.len() + 3;
        let end = start + line[start..].find('"')?;
        line[start..end].parse().ok()
    }

    /// The tallest bar of a histogram stays inside its panel's frame, with a round tick of
    /// room above it: a bin of 6 runs (or 10, 20) reached the axis's top value, and the bar
    /// touched the frame.
    #[test]
    fn the_tallest_histogram_bar_stays_below_the_frame() {
        for n in [1, 5, 6, 7, 10, 20, 24] {
            let alphas: Vec<f64> = (0..n).map(|i| 0.01 * (i + 1) as f64).collect();
            let mut rows = lda_rows(&[2], &alphas, &[0.05]);
            for r in &mut rows {
                r.accuracy = 0.8;
            }
            let svg = accuracy_histograms(&rows, None).unwrap().svg.finish();
            let frame_top = svg
                .lines()
                .filter(|l| l.starts_with("<rect") && l.contains(r#"fill="none""#))
                .filter_map(|l| attr(l, "y"))
                .fold(f64::INFINITY, f64::min);
            let bars: Vec<f64> = svg
                .lines()
                .filter(|l| {
                    l.starts_with("<rect") && l.contains(&format!("fill=\"{}\"", category(0)))
                })
                .filter_map(|l| attr(l, "y"))
                .collect();
            assert_eq!(bars.len(), 1, "{n} runs in one bin: {svg}");
            assert!(
                bars[0] > frame_top + 10.0,
                "{n} runs: the bar's top {} against the frame's {frame_top}",
                bars[0]
            );
        }
    }

    #[test]
    fn histograms_of_a_few_runs_count_in_whole_runs() {
        for n in [1, 2, 3] {
            let rows = lda_rows(&[2], &[0.025, 0.05, 0.1][..n], &[0.05]);
            let svg = accuracy_histograms(&rows, None).unwrap().svg.finish();
            let want = if n == 1 { "· 1 run<" } else { "runs<" };
            assert!(svg.contains(want), "{n}: {svg}");
            assert!(!svg.contains("1 runs"), "{n}");
            for fraction in [">0.5<", ">0.2<", ">0.4<", ">1.5<"] {
                assert!(!svg.contains(fraction), "{n} runs: a tick {fraction}");
            }
            // The axis ends at 5: bars of 1 run have room enough (it went to 6).
            assert!(
                svg.contains(">5<") && !svg.contains(">6<"),
                "{n} runs: {svg}"
            );
        }
    }

    /// The colour of the legend entry `label` of a drawing: its square just before it.
    fn legend_colour(svg: &str, label: &str) -> String {
        let lines: Vec<&str> = svg.lines().collect();
        let at: Vec<usize> = (1..lines.len())
            .filter(|&i| {
                lines[i].starts_with("<text") && lines[i].ends_with(&format!(">{label}</text>"))
            })
            .collect();
        assert_eq!(at.len(), 1, "{label}: {svg}");
        let square = lines[at[0] - 1];
        let start = square.find("fill=\"").unwrap() + 6;
        square[start..start + 7].to_string()
    }

    /// A run of three classes whose segments LDA gave the topics `topic_of` (ball, box, cup),
    /// `extra` more ball segments in topic `extra_topic`, and one scene of a point per topic.
    fn permuted_run(topic_of: [usize; 3], extra: (usize, usize), topics: usize) -> RunData {
        let mut segments = Vec::new();
        for (class, &topic) in ["ball", "box", "cup"].iter().zip(&topic_of) {
            for _ in 0..4 {
                segments.push(SegmentRow {
                    scene: "a.scan".into(),
                    index: segments.len(),
                    points: 1,
                    truth: Some((*class).into()),
                    lda: topic,
                    theta: (0..topics)
                        .map(|t| f64::from(u8::from(t == topic)))
                        .collect(),
                    hclust: BTreeMap::new(),
                });
            }
        }
        for _ in 0..extra.0 {
            segments.push(SegmentRow {
                lda: extra.1,
                theta: (0..topics)
                    .map(|t| f64::from(u8::from(t == extra.1)))
                    .collect(),
                index: segments.len(),
                ..segments[0].clone()
            });
        }
        let n = segments.len();
        RunData {
            scenes: vec![ScenePoints {
                scene: "a.scan".into(),
                // The floor below them: points at the lowest height fall off the image.
                points: (0..topics)
                    .map(|t| [1.0, t as f32, 0.5])
                    .chain([[1.0, 0.0, 0.0]])
                    .collect(),
                topic: (0..topics).map(|t| Some(t as u16)).chain([None]).collect(),
            }],
            ..run_data(topics, segments, vec![vec![0.5; n]; n])
        }
    }

    /// A topic has the colour of the class it is matched to, in the topic figure and the scene
    /// figures alike, so that a class keeps its colour when another run gives it another topic
    /// (they followed the topic's index, and changed from run to run).
    #[test]
    fn a_topic_has_its_class_colour_whichever_topic_it_is() {
        let first = permuted_run([0, 1, 2], (0, 0), 3);
        let second = permuted_run([2, 0, 1], (0, 0), 3);
        let colours = |run: &RunData| {
            let topics = topics_figure(run).svg.finish();
            let scene = scene(run, &run.scenes[0], "scene_a".into()).svg.finish();
            let mut by_class = BTreeMap::new();
            for t in 0..3 {
                let class = run
                    .segments
                    .iter()
                    .find(|s| s.lda == t)
                    .unwrap()
                    .truth
                    .clone()
                    .unwrap();
                let label = format!("topic {t}: {class}");
                let colour = legend_colour(&topics, &label);
                assert_eq!(colour, legend_colour(&scene, &label), "{label}");
                // The scene's point of topic t is drawn in it.
                assert!(
                    scene.contains(&format!(r#"fill="{colour}" shape-rendering"#)),
                    "{label}"
                );
                by_class.insert(class, colour);
            }
            by_class
        };
        let (a, b) = (colours(&first), colours(&second));
        assert_eq!(a, b);
        assert_eq!(a["ball"], category(0));
        assert_eq!(a["cup"], category(2));
    }

    /// With more topics than classes the one left over (here topic 0, which holds a few balls
    /// but whose colour by index would be the first class's) has a colour no class has, and is
    /// named as left over; without truth the topics keep their index colours.
    #[test]
    fn a_topic_matched_to_no_class_has_a_colour_of_its_own() {
        let run = permuted_run([1, 2, 3], (2, 0), 4);
        let svg = topics_figure(&run).svg.finish();
        let spare = legend_colour(&svg, "topic 0 (unmatched: mostly ball)");
        let classes: Vec<String> = ["topic 1: ball", "topic 2: box", "topic 3: cup"]
            .iter()
            .map(|l| legend_colour(&svg, l))
            .collect();
        assert_eq!(classes, [category(0), category(1), category(2)]);
        assert!(!classes.contains(&spare), "{spare} is a class's colour");
        let mut blind = run.clone();
        for s in &mut blind.segments {
            s.truth = None;
        }
        let svg = topics_figure(&blind).svg.finish();
        for t in 0..4 {
            assert_eq!(legend_colour(&svg, &format!("topic {t}")), category(t));
        }
    }

    #[test]
    fn scene_captions_count_in_words() {
        let segment = |scene: &str, index| SegmentRow {
            scene: scene.into(),
            index,
            points: 1,
            truth: None,
            lda: 0,
            theta: vec![1.0],
            hclust: BTreeMap::new(),
        };
        let run = run_data(
            1,
            vec![
                segment("a.scan", 0),
                segment("b.scan", 0),
                segment("b.scan", 1),
            ],
            vec![],
        );
        let scene = |name: &str, points: usize| ScenePoints {
            scene: name.into(),
            points: vec![[1.0, 0.0, 0.0]; points],
            topic: vec![Some(0); points],
        };
        let caption =
            |name: &str, points| super::scene(&run, &scene(name, points), "x".into()).caption;
        assert!(caption("a.scan", 1).starts_with("a.scan: 1 point, 1 segment, coloured"));
        assert!(caption("b.scan", 5).starts_with("b.scan: 5 points, 2 segments, coloured"));
    }

    #[test]
    fn a_scene_is_framed_on_its_segments_but_not_below_the_floor() {
        // A floor at z = 0 from y = -5 to 5, a segment from z = 0.1 to 1.0 at y = 0 .. 0.5.
        let floor: Vec<(usize, [f32; 3])> =
            (0..11).map(|i| (i, [2.0, i as f32 - 5.0, 0.0])).collect();
        let object = vec![(11, [2.0, 0.0, 0.1]), (12, [2.0, 0.5, 1.0])];
        let all: Vec<_> = floor.iter().chain(&object).copied().collect();
        let (u0, u1, v0, v1) = scene_view(&all, &object, 0.6);
        assert!(
            (u0 - -1.1).abs() < 1e-6 && (u1 - 0.6).abs() < 1e-6,
            "{u0} {u1}"
        );
        assert!(
            (v0 - 0.0).abs() < 1e-6,
            "down to the floor, not 0.6 m below the object: {v0}"
        );
        assert!((v1 - 1.6).abs() < 1e-6, "{v1}");
        // With a segment the lowest point, the view starts at it: nothing would be drawn below.
        let (_, _, v0, _) = scene_view(&object, &object, 0.6);
        assert!((v0 - 0.1).abs() < 1e-6, "{v0}");
    }

    /// Points on the view's lowest or rightmost edge are drawn in its last row or column: they
    /// fell one past the image and were dropped (the floor's lowest row, a segment's lowest
    /// point when it is the scene's).
    #[test]
    fn points_on_the_edges_of_a_scene_view_are_in_its_image() {
        let object = vec![
            (0, [2.0, 0.0, 0.1]),
            (1, [2.0, -0.5, 1.0]),
            (2, [2.0, 0.5, 0.4]),
        ];
        for margin in [0.0, 0.6] {
            let view = scene_view(&object, &object, margin);
            let cells = SceneCells::new(view);
            let lowest = cells.of(&object[0].1).unwrap();
            assert_eq!(lowest.0, SCENE_ROWS - 1, "the lowest point in the last row");
            let right = cells.of(&object[1].1).unwrap();
            let left = cells.of(&object[2].1).unwrap();
            assert!(right.1 > left.1 && right.1 < SCENE_COLS);
            if margin == 0.0 {
                assert_eq!(
                    cells.of(&object[1].1).unwrap().0,
                    0,
                    "the highest in the first row"
                );
            }
        }
        // A view twice as wide as tall: the width fills the image, edge to edge.
        let wide = vec![
            (0, [2.0, 1.0, 0.0]),
            (1, [2.0, -1.0, 0.0]),
            (2, [2.0, 0.0, 0.5]),
        ];
        let cells = SceneCells::new(scene_view(&wide, &wide, 0.0));
        assert_eq!(cells.of(&wide[0].1).unwrap().1, 0);
        assert_eq!(cells.of(&wide[1].1).unwrap().1, SCENE_COLS - 1);
        assert_eq!(cells.of(&wide[0].1).unwrap().0, SCENE_ROWS - 1);
        assert_eq!(cells.of(&[2.0, 5.0, 0.0]), None, "outside the image");
        // Spare rows above the view show what is there (the walls).
        let above = cells.of(&[2.0, 0.0, 0.9]).unwrap();
        assert!(above.0 < cells.of(&wide[2].1).unwrap().0);
    }

    #[test]
    fn scene_names_are_clean_and_unique() {
        let mut taken = Vec::new();
        assert_eq!(scene_name("000001.scan", &mut taken), "scene_000001");
        assert_eq!(scene_name("a b/c.scan", &mut taken), "scene_a_b_c");
        assert_eq!(scene_name("000001.ply", &mut taken), "scene_000001_2");
        assert_eq!(scene_name("noext", &mut taken), "scene_noext");
    }
}
