//! A small SVG writer, colour maps and axis ticks: just what the report's figures need.
//!
//! Coordinates are written with at most two decimals so that the same figure always gives the
//! same bytes, and the files stay small.

use std::fmt::Write as _;

/// The font every figure names; the PNG copies render it from the embedded DejaVu Sans.
pub const FONT_FAMILY: &str = "DejaVu Sans";

/// An SVG document under construction: a fixed canvas and its body.
#[derive(Debug, Clone)]
pub struct Svg {
    width: u32,
    height: u32,
    body: String,
}

/// Horizontal text anchoring.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Anchor {
    /// The text starts at x.
    Start,
    /// The text is centred on x.
    Middle,
    /// The text ends at x.
    End,
}

/// A number with at most two decimals and no trailing zeros ("12", "3.5", "-0.25").
pub fn num(v: f64) -> String {
    let v = if v.is_finite() { v } else { 0.0 };
    let r = (v * 100.0).round() / 100.0;
    let r = if r == 0.0 { 0.0 } else { r };
    let mut s = format!("{r:.2}");
    while s.ends_with('0') {
        s.pop();
    }
    if s.ends_with('.') {
        s.pop();
    }
    s
}

/// A rectangle from (x0, y0) to (x1, y1) as path data in absolute coordinates. Cells of a grid
/// drawn with it from their cumulative edges share the very same rounded numbers, so they abut
/// exactly: a width rounded on its own (`h7.8` for a 7.8049 cell) leaves gaps that crisp edges
/// turn into whole white pixel columns where a gap falls on a pixel centre.
pub fn rect_path(x0: f64, y0: f64, x1: f64, y1: f64) -> String {
    let (x0, y0, x1, y1) = (num(x0), num(y0), num(x1), num(y1));
    format!("M{x0} {y0}H{x1}V{y1}H{x0}z")
}

/// Escapes text for XML content and attribute values.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c if c.is_control() => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

impl Svg {
    /// A white canvas of `width` × `height` pixels.
    pub fn new(width: u32, height: u32) -> Self {
        let mut svg = Self {
            width,
            height,
            body: String::new(),
        };
        svg.rect(0.0, 0.0, f64::from(width), f64::from(height), "#ffffff");
        svg
    }

    /// The canvas width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// The canvas height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// A filled rectangle.
    pub fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, fill: &str) {
        let _ = writeln!(
            self.body,
            r#"<rect x="{}" y="{}" width="{}" height="{}" fill="{fill}"/>"#,
            num(x),
            num(y),
            num(w.max(0.0)),
            num(h.max(0.0))
        );
    }

    /// An unfilled rectangle outline.
    pub fn frame(&mut self, x: f64, y: f64, w: f64, h: f64, stroke: &str) {
        let _ = writeln!(
            self.body,
            r#"<rect x="{}" y="{}" width="{}" height="{}" fill="none" stroke="{stroke}"/>"#,
            num(x),
            num(y),
            num(w.max(0.0)),
            num(h.max(0.0))
        );
    }

    /// A straight line.
    pub fn line(&mut self, x1: f64, y1: f64, x2: f64, y2: f64, stroke: &str, width: f64) {
        let _ = writeln!(
            self.body,
            r#"<line x1="{}" y1="{}" x2="{}" y2="{}" stroke="{stroke}" stroke-width="{}"/>"#,
            num(x1),
            num(y1),
            num(x2),
            num(y2),
            num(width)
        );
    }

    /// A polyline through `points` (nothing for fewer than two).
    pub fn polyline(&mut self, points: &[(f64, f64)], stroke: &str, width: f64) {
        if points.len() < 2 {
            return;
        }
        let coords: Vec<String> = points
            .iter()
            .map(|&(x, y)| format!("{},{}", num(x), num(y)))
            .collect();
        let _ = writeln!(
            self.body,
            r#"<polyline points="{}" fill="none" stroke="{stroke}" stroke-width="{}"/>"#,
            coords.join(" "),
            num(width)
        );
    }

    /// A filled circle.
    pub fn circle(&mut self, x: f64, y: f64, r: f64, fill: &str) {
        let _ = writeln!(
            self.body,
            r#"<circle cx="{}" cy="{}" r="{}" fill="{fill}"/>"#,
            num(x),
            num(y),
            num(r)
        );
    }

    /// A filled path from raw path data (already formatted by the caller).
    pub fn path(&mut self, d: &str, fill: &str) {
        if !d.is_empty() {
            // Crisp edges: cells that touch must not leave anti-aliased seams between them.
            let _ = writeln!(
                self.body,
                r#"<path d="{d}" fill="{fill}" shape-rendering="crispEdges"/>"#
            );
        }
    }

    /// Text at (x, y) (y is the baseline), `size` pixels high.
    pub fn text(&mut self, x: f64, y: f64, size: f64, anchor: Anchor, content: &str) {
        self.text_styled(x, y, size, anchor, content, "#000000", false, 0.0);
    }

    /// Text with a colour, optional bold weight and a rotation (degrees, about (x, y)).
    #[allow(clippy::too_many_arguments)]
    pub fn text_styled(
        &mut self,
        x: f64,
        y: f64,
        size: f64,
        anchor: Anchor,
        content: &str,
        fill: &str,
        bold: bool,
        rotate: f64,
    ) {
        let anchor = match anchor {
            Anchor::Start => "start",
            Anchor::Middle => "middle",
            Anchor::End => "end",
        };
        let weight = if bold { r#" font-weight="bold""# } else { "" };
        let transform = if rotate == 0.0 {
            String::new()
        } else {
            format!(
                r#" transform="rotate({} {} {})""#,
                num(rotate),
                num(x),
                num(y)
            )
        };
        let _ = writeln!(
            self.body,
            r#"<text x="{}" y="{}" font-size="{}" text-anchor="{anchor}" fill="{fill}"{weight}{transform}>{}</text>"#,
            num(x),
            num(y),
            num(size),
            escape(content)
        );
    }

    /// The finished document (no XML declaration, so it can be inlined in HTML as it is).
    pub fn finish(&self) -> String {
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" \
             viewBox=\"0 0 {w} {h}\" font-family=\"{FONT_FAMILY}, sans-serif\">\n{}</svg>\n",
            self.body,
            w = self.width,
            h = self.height
        )
    }
}

/// Viridis sampled at nine evenly spaced points (matplotlib's map), interpolated linearly.
const VIRIDIS: [[u8; 3]; 9] = [
    [0x44, 0x01, 0x54],
    [0x47, 0x2d, 0x7b],
    [0x3b, 0x52, 0x8b],
    [0x2c, 0x72, 0x8e],
    [0x21, 0x91, 0x8c],
    [0x28, 0xae, 0x80],
    [0x5e, 0xc9, 0x62],
    [0xad, 0xdc, 0x30],
    [0xfd, 0xe7, 0x25],
];

/// The viridis colour of `t` in 0..1 (clamped; NaN maps to 0), as `#rrggbb`.
pub fn viridis(t: f64) -> String {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let pos = t * (VIRIDIS.len() - 1) as f64;
    let i = (pos.floor() as usize).min(VIRIDIS.len() - 2);
    let f = pos - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    let mix = |k: usize| -> u8 {
        (f64::from(a[k]) + (f64::from(b[k]) - f64::from(a[k])) * f).round() as u8
    };
    format!("#{:02x}{:02x}{:02x}", mix(0), mix(1), mix(2))
}

/// Whether text on the viridis colour of `t` should be white rather than black.
pub fn viridis_dark(t: f64) -> bool {
    t < 0.6
}

/// A qualitative palette without greys (grey means background): tab20's colours, strong ones
/// first. Beyond 18 topics the colours repeat.
const QUALITATIVE: [&str; 18] = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#bcbd22",
    "#17becf", "#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94", "#f7b6d2",
    "#dbdb8d", "#9edae5",
];

/// The colour of topic (or series) `i`.
pub fn category(i: usize) -> &'static str {
    QUALITATIVE[i % QUALITATIVE.len()]
}

/// The colour of topic `i` as RGB bytes (for point clouds).
pub fn category_rgb(i: usize) -> [u8; 3] {
    let hex = category(i);
    let byte = |k: usize| {
        hex.get(k..k + 2)
            .and_then(|h| u8::from_str_radix(h, 16).ok())
    };
    [byte(1), byte(3), byte(5)].map(|b| b.unwrap_or(0))
}

/// The background grey as RGB bytes.
pub const BACKGROUND_RGB: [u8; 3] = [0xc8, 0xc8, 0xc8];

/// The colour of background and unsegmented points.
pub const BACKGROUND: &str = "#c8c8c8";

/// Up to about `target` round tick values (1, 2 or 5 × 10^k steps) covering `lo..=hi`; at
/// least two when the range is valid (the step shrinks until two fit).
pub fn ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite()) || hi <= lo || target == 0 {
        return vec![if lo.is_finite() { lo } else { 0.0 }];
    }
    let raw = (hi - lo) / target as f64;
    let mag = 10f64.powf(raw.log10().floor());
    // Steps from coarse to fine: the first one at least `raw` that gives two ticks wins.
    let steps = [10.0, 5.0, 2.0, 1.0, 0.5, 0.2, 0.1].map(|m| m * mag);
    let first_fit = steps.iter().rposition(|s| *s >= raw).unwrap_or(0);
    let mut out = Vec::new();
    for &step in &steps[first_fit..] {
        out = ticks_with(lo, hi, step);
        if out.len() >= 2 {
            break;
        }
    }
    out
}

fn ticks_with(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let first = (lo / step).ceil();
    let last = (hi / step).floor();
    let mut out = Vec::new();
    let mut k = first;
    while k <= last + 1e-9 {
        let v = k * step;
        out.push(if v.abs() < step * 1e-9 { 0.0 } else { v });
        k += 1.0;
    }
    out
}

/// The smallest round tick value (as [`ticks`] picks them) at or above `max` (> 0).
pub fn nice_top(max: f64) -> f64 {
    let ts = ticks(0.0, max, 4);
    let step = if ts.len() > 1 { ts[1] - ts[0] } else { max };
    if step <= 0.0 || !step.is_finite() {
        return max;
    }
    (max / step - 1e-9).ceil() * step
}

/// The smallest round tick value (as [`ticks`] picks them) above `max` (> 0): [`nice_top`],
/// or the tick after it when that is `max` itself, so that a bar as tall as the axis's top
/// value stays inside the frame with room above it.
pub fn nice_above(max: f64) -> f64 {
    let top = nice_top(max);
    if top > max * (1.0 + 1e-9) {
        return top;
    }
    let ts = ticks(0.0, max, 4);
    let step = if ts.len() > 1 { ts[1] - ts[0] } else { max };
    if step <= 0.0 || !step.is_finite() {
        return top;
    }
    top + step
}

/// A tick label: as few decimals as the step needs.
pub fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10()).ceil().max(0.0) as usize
    };
    format!("{v:.decimals$}")
}

/// A linear map from a data interval onto a pixel interval.
#[derive(Debug, Clone, Copy)]
pub struct Scale {
    d0: f64,
    d1: f64,
    p0: f64,
    p1: f64,
}

impl Scale {
    /// Maps `d0..d1` onto `p0..p1` (a zero-width data interval maps to the middle).
    pub fn new(d0: f64, d1: f64, p0: f64, p1: f64) -> Self {
        Self { d0, d1, p0, p1 }
    }

    /// The pixel position of `v`.
    pub fn at(&self, v: f64) -> f64 {
        if self.d1 == self.d0 {
            (self.p0 + self.p1) / 2.0
        } else {
            self.p0 + (v - self.d0) / (self.d1 - self.d0) * (self.p1 - self.p0)
        }
    }
}

/// A vertical colour bar for viridis over `lo..=hi`, at (x, y) of size w × h, with ticks.
#[allow(clippy::too_many_arguments)]
pub fn colour_bar(svg: &mut Svg, x: f64, y: f64, w: f64, h: f64, lo: f64, hi: f64, label: &str) {
    const STEPS: usize = 64;
    let step_h = h / STEPS as f64;
    for k in 0..STEPS {
        let t = (k as f64 + 0.5) / STEPS as f64;
        // Top is the high end; overlap by a pixel so no seams show between the steps.
        let top = y + h - (k + 1) as f64 * step_h;
        svg.rect(x, top, w, step_h + 0.6, &viridis(t));
    }
    svg.frame(x, y, w, h, "#333333");
    let (lo, hi) = if hi > lo { (lo, hi) } else { (lo, lo + 1.0) };
    let scale = Scale::new(lo, hi, y + h, y);
    let ts = ticks(lo, hi, 5);
    let step = if ts.len() > 1 { ts[1] - ts[0] } else { 1.0 };
    for t in &ts {
        let py = scale.at(*t);
        svg.line(x + w, py, x + w + 4.0, py, "#333333", 1.0);
        svg.text(
            x + w + 6.0,
            py + 4.0,
            11.0,
            Anchor::Start,
            &tick_label(*t, step),
        );
    }
    svg.text_styled(
        x + w + 44.0,
        y + h / 2.0,
        12.0,
        Anchor::Middle,
        label,
        "#000000",
        false,
        90.0,
    );
}

/// Everything needed to draw one pair of numeric axes.
#[derive(Debug, Clone)]
pub struct Axes {
    /// Left edge of the plot area.
    pub x: f64,
    /// Top edge of the plot area.
    pub y: f64,
    /// Width of the plot area.
    pub w: f64,
    /// Height of the plot area.
    pub h: f64,
    /// The y data range (bottom, top).
    pub y_range: (f64, f64),
    /// The y axis label.
    pub y_label: String,
    /// The x axis label.
    pub x_label: String,
    /// The panel's title.
    pub title: String,
}

impl Axes {
    /// The y scale (data → pixels).
    pub fn y_scale(&self) -> Scale {
        Scale::new(self.y_range.0, self.y_range.1, self.y + self.h, self.y)
    }

    /// Draws the frame, the y ticks with light grid lines, the labels and the title.
    pub fn draw(&self, svg: &mut Svg) {
        let ys = self.y_scale();
        let ts = ticks(self.y_range.0, self.y_range.1, 5);
        let step = if ts.len() > 1 { ts[1] - ts[0] } else { 1.0 };
        for t in &ts {
            let py = ys.at(*t);
            svg.line(self.x, py, self.x + self.w, py, "#e4e4e4", 1.0);
            svg.line(self.x - 4.0, py, self.x, py, "#333333", 1.0);
            svg.text(
                self.x - 6.0,
                py + 4.0,
                11.0,
                Anchor::End,
                &tick_label(*t, step),
            );
        }
        svg.frame(self.x, self.y, self.w, self.h, "#333333");
        svg.text_styled(
            self.x - 40.0,
            self.y + self.h / 2.0,
            12.0,
            Anchor::Middle,
            &self.y_label,
            "#000000",
            false,
            -90.0,
        );
        svg.text(
            self.x + self.w / 2.0,
            self.y + self.h + 34.0,
            12.0,
            Anchor::Middle,
            &self.x_label,
        );
        svg.text_styled(
            self.x + self.w / 2.0,
            self.y - 8.0,
            13.0,
            Anchor::Middle,
            &self.title,
            "#000000",
            true,
            0.0,
        );
    }
}

/// A legend: one coloured square and label per entry, in rows from (x, y) downwards.
pub fn legend(svg: &mut Svg, x: f64, y: f64, entries: &[(String, String)]) {
    for (k, (colour, label)) in entries.iter().enumerate() {
        let row = y + k as f64 * 16.0;
        svg.rect(x, row, 11.0, 11.0, colour);
        svg.text(x + 16.0, row + 10.0, 11.0, Anchor::Start, label);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_short_and_stable() {
        assert_eq!(num(12.0), "12");
        assert_eq!(num(3.5), "3.5");
        assert_eq!(num(-0.254), "-0.25");
        assert_eq!(num(-0.001), "0");
        assert_eq!(num(f64::NAN), "0");
        assert_eq!(num(1.005_1), "1.01");
    }

    #[test]
    fn escaping_covers_markup() {
        assert_eq!(escape(r#"a<b>&"c'"#), "a&lt;b&gt;&amp;&quot;c&apos;");
    }

    #[test]
    fn viridis_ends_and_middle() {
        assert_eq!(viridis(0.0), "#440154");
        assert_eq!(viridis(1.0), "#fde725");
        assert_eq!(viridis(0.5), "#21918c");
        assert_eq!(viridis(-3.0), "#440154");
        assert_eq!(viridis(f64::NAN), "#440154");
        // Halfway between the first two stops.
        assert_eq!(viridis(0.0625), "#461768");
    }

    #[test]
    fn ticks_are_round() {
        assert_eq!(
            ticks(0.0, 1.0, 5),
            vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        assert_eq!(
            ticks(0.0, 100.0, 5),
            vec![0.0, 20.0, 40.0, 60.0, 80.0, 100.0]
        );
        assert_eq!(ticks(3.0, 17.0, 3), vec![5.0, 10.0, 15.0]);
        assert_eq!(ticks(1.0, 1.0, 5), vec![1.0]);
        assert_eq!(tick_label(0.6000000000000001, 0.2), "0.6");
        assert_eq!(tick_label(40.0, 20.0), "40");
        assert_eq!(nice_top(0.7), 0.8);
        assert_eq!(nice_top(763.0), 800.0);
        assert_eq!(nice_top(14.0), 15.0);
        assert_eq!(nice_top(1.0), 1.0);
        assert_eq!(nice_above(6.0), 8.0);
        assert_eq!(nice_above(5.0), 6.0);
        assert_eq!(nice_above(10.0), 15.0);
        assert_eq!(nice_above(14.0), 15.0);
    }

    #[test]
    fn scale_maps_ends_and_degenerate_interval() {
        let s = Scale::new(0.0, 10.0, 100.0, 0.0);
        assert_eq!(s.at(0.0), 100.0);
        assert_eq!(s.at(10.0), 0.0);
        assert_eq!(s.at(2.5), 75.0);
        assert_eq!(Scale::new(1.0, 1.0, 0.0, 50.0).at(7.0), 25.0);
    }

    #[test]
    fn categories_avoid_background_grey() {
        for i in 0..40 {
            assert_ne!(category(i), BACKGROUND);
        }
        assert_eq!(category(0), category(18));
        assert_eq!(category_rgb(0), [0x1f, 0x77, 0xb4]);
        for i in 0..18 {
            let [r, g, b] = category_rgb(i);
            assert_eq!(format!("#{r:02x}{g:02x}{b:02x}"), category(i));
        }
        assert_eq!(BACKGROUND, "#c8c8c8");
    }
}

#[cfg(test)]
mod props {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn ticks_are_sorted_round_and_inside(
            lo in -1e4f64..1e4,
            width in 1e-3f64..1e4,
            target in 1usize..10,
        ) {
            let hi = lo + width;
            let ts = ticks(lo, hi, target);
            prop_assert!(ts.len() >= 2);
            // The first step gives at most target + 1; a finer one is only taken when that gave
            // one tick, and is at least 1/2.5 of it: fewer than 6.
            prop_assert!(ts.len() <= (target + 1).max(6));
            let eps = width * 1e-9;
            for w in ts.windows(2) {
                prop_assert!(w[0] < w[1]);
            }
            for t in &ts {
                prop_assert!(*t >= lo - eps && *t <= hi + eps, "{} outside {}..{}", t, lo, hi);
            }
        }

        #[test]
        fn nice_top_covers_the_maximum(max in 1e-3f64..1e6) {
            let top = nice_top(max);
            prop_assert!(top >= max * (1.0 - 1e-12));
            prop_assert!(top <= max * 2.5 + 1e-9);
            let above = nice_above(max);
            prop_assert!(above > max);
            prop_assert!(above <= max * 3.0 + 1e-9);
        }

        #[test]
        fn viridis_is_always_a_colour(t in proptest::num::f64::ANY) {
            let c = viridis(t);
            prop_assert_eq!(c.len(), 7);
            prop_assert!(c.starts_with('#'));
            prop_assert!(c[1..].chars().all(|ch| ch.is_ascii_hexdigit()));
        }

        #[test]
        fn escaped_text_has_no_markup(text in ".{0,40}") {
            let e = escape(&text);
            prop_assert!(!e.contains('<') && !e.contains('>') && !e.contains('"'));
        }
    }
}
