//! A small plotting library for the report: an SVG canvas whose text is outlines of the
//! bundled font ([`font`]), axes with round ticks, and the study's charts ([`charts`]);
//! PNG by rasterising the same SVG ([`png`]). Everything is deterministic: the same data
//! gives the same bytes on every machine.

pub mod charts;
pub mod font;
pub mod multiples;
pub mod png;

use std::fmt::Write;

pub use font::Anchor;

/// Colours of the data series, in order (colour-blind safe, Okabe & Ito).
pub const PALETTE: [&str; 8] = [
    "#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000",
];

/// The shape that marks a data point, so that series stay apart where colours are alike
/// (printed in grey, or read by the colour-blind) and where two series share a colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Marker {
    /// A filled circle.
    Circle,
    /// A filled square.
    Square,
    /// A filled triangle, point up.
    TriangleUp,
    /// A filled diamond.
    Diamond,
    /// A filled triangle, point down.
    TriangleDown,
    /// An upright cross (drawn as a filled plus).
    Plus,
}

/// The markers in the order series take them.
pub const MARKERS: [Marker; 6] = [
    Marker::Circle,
    Marker::Square,
    Marker::TriangleUp,
    Marker::Diamond,
    Marker::TriangleDown,
    Marker::Plus,
];

impl Marker {
    /// The name written into the SVG (`data-marker`), for readers and tests.
    pub fn name(self) -> &'static str {
        match self {
            Marker::Circle => "circle",
            Marker::Square => "square",
            Marker::TriangleUp => "triangle-up",
            Marker::Diamond => "diamond",
            Marker::TriangleDown => "triangle-down",
            Marker::Plus => "plus",
        }
    }
}

/// Colour and marker of series `k`: colour `k mod 8`, marker `k mod 6`, so that no two of
/// the first 24 series (the least common multiple) share both.
pub fn series_style(k: usize) -> (&'static str, Marker) {
    (PALETTE[k % PALETTE.len()], MARKERS[k % MARKERS.len()])
}

/// An SVG picture under construction, in pixels, origin top left.
pub struct Canvas {
    width: f64,
    height: f64,
    body: String,
}

/// How a line is drawn.
#[derive(Clone, Copy, Debug)]
pub struct Stroke<'a> {
    /// Colour (`#rrggbb`).
    pub colour: &'a str,
    /// Width, px.
    pub width: f64,
    /// Dash pattern (`"6 4"`), if any.
    pub dash: Option<&'a str>,
}

impl<'a> Stroke<'a> {
    /// A solid line.
    pub fn solid(colour: &'a str, width: f64) -> Stroke<'a> {
        Stroke {
            colour,
            width,
            dash: None,
        }
    }

    /// A dashed line.
    pub fn dashed(colour: &'a str, width: f64) -> Stroke<'a> {
        Stroke {
            colour,
            width,
            dash: Some("6 4"),
        }
    }

    fn attrs(&self) -> String {
        let mut s = format!(
            r#"stroke="{}" stroke-width="{:.2}" fill="none""#,
            self.colour, self.width
        );
        if let Some(d) = self.dash {
            let _ = write!(s, r#" stroke-dasharray="{d}""#);
        }
        s
    }
}

impl Canvas {
    /// A white canvas of `width` × `height` px.
    pub fn new(width: f64, height: f64) -> Canvas {
        let mut c = Canvas {
            width,
            height,
            body: String::new(),
        };
        c.rect(0.0, 0.0, width, height, "#ffffff", 1.0);
        c
    }

    /// Width, px.
    pub fn width(&self) -> f64 {
        self.width
    }

    /// Height, px.
    pub fn height(&self) -> f64 {
        self.height
    }

    /// A straight line.
    pub fn line(&mut self, x1: f64, y1: f64, x2: f64, y2: f64, s: Stroke<'_>) {
        let _ = writeln!(
            self.body,
            r#"<line x1="{x1:.2}" y1="{y1:.2}" x2="{x2:.2}" y2="{y2:.2}" {}/>"#,
            s.attrs()
        );
    }

    /// A filled rectangle (`opacity` of the fill).
    pub fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, fill: &str, opacity: f64) {
        let _ = writeln!(
            self.body,
            r#"<rect x="{x:.2}" y="{y:.2}" width="{:.2}" height="{:.2}" fill="{fill}" fill-opacity="{opacity:.2}"/>"#,
            w.max(0.0),
            h.max(0.0)
        );
    }

    /// A rectangle outline.
    pub fn frame(&mut self, x: f64, y: f64, w: f64, h: f64, s: Stroke<'_>) {
        let _ = writeln!(
            self.body,
            r#"<rect x="{x:.2}" y="{y:.2}" width="{:.2}" height="{:.2}" {}/>"#,
            w.max(0.0),
            h.max(0.0),
            s.attrs()
        );
    }

    /// A line through `points`.
    pub fn polyline(&mut self, points: &[(f64, f64)], s: Stroke<'_>) {
        if points.len() < 2 {
            return;
        }
        let _ = writeln!(
            self.body,
            r#"<polyline points="{}" {} stroke-linejoin="round"/>"#,
            points_attr(points),
            s.attrs()
        );
    }

    /// A filled polygon (`opacity` of the fill).
    pub fn polygon(&mut self, points: &[(f64, f64)], fill: &str, opacity: f64) {
        if points.len() < 3 {
            return;
        }
        let _ = writeln!(
            self.body,
            r#"<polygon points="{}" fill="{fill}" fill-opacity="{opacity:.2}"/>"#,
            points_attr(points)
        );
    }

    /// A filled dot.
    pub fn dot(&mut self, x: f64, y: f64, r: f64, fill: &str) {
        let _ = writeln!(
            self.body,
            r#"<circle cx="{x:.2}" cy="{y:.2}" r="{r:.2}" fill="{fill}"/>"#
        );
    }

    /// A data-point marker of radius about `r` centred on (`x`, `y`).
    pub fn marker(&mut self, m: Marker, x: f64, y: f64, r: f64, fill: &str) {
        if m == Marker::Circle {
            let _ = writeln!(
                self.body,
                r#"<circle data-marker="circle" cx="{x:.2}" cy="{y:.2}" r="{r:.2}" fill="{fill}"/>"#
            );
            return;
        }
        // Polygons scaled so that each covers about the circle's area.
        let pts: Vec<(f64, f64)> = match m {
            Marker::Square => {
                let h = 0.9 * r;
                vec![(-h, -h), (h, -h), (h, h), (-h, h)]
            }
            Marker::TriangleUp => vec![(0.0, -1.3 * r), (1.15 * r, 0.8 * r), (-1.15 * r, 0.8 * r)],
            Marker::TriangleDown => {
                vec![(0.0, 1.3 * r), (1.15 * r, -0.8 * r), (-1.15 * r, -0.8 * r)]
            }
            Marker::Diamond => vec![
                (0.0, -1.3 * r),
                (1.3 * r, 0.0),
                (0.0, 1.3 * r),
                (-1.3 * r, 0.0),
            ],
            Marker::Plus | Marker::Circle => {
                let (a, b) = (0.4 * r, 1.25 * r);
                vec![
                    (-a, -b),
                    (a, -b),
                    (a, -a),
                    (b, -a),
                    (b, a),
                    (a, a),
                    (a, b),
                    (-a, b),
                    (-a, a),
                    (-b, a),
                    (-b, -a),
                    (-a, -a),
                ]
            }
        };
        let moved: Vec<(f64, f64)> = pts.iter().map(|(dx, dy)| (x + dx, y + dy)).collect();
        let _ = writeln!(
            self.body,
            r#"<polygon data-marker="{}" points="{}" fill="{fill}"/>"#,
            m.name(),
            points_attr(&moved)
        );
    }

    /// Opens a group (`<g>`) whose `data-` attributes name what it holds (`panel`,
    /// `series`), so that a reader or a test can find a panel's series in the SVG. Values
    /// are escaped.
    pub fn begin_group(&mut self, data: &[(&str, &str)]) {
        let mut attrs = String::new();
        for (k, v) in data {
            let v = v
                .replace('&', "&amp;")
                .replace('"', "&quot;")
                .replace('<', "&lt;")
                .replace('>', "&gt;");
            let _ = write!(attrs, r#" data-{k}="{v}""#);
        }
        let _ = writeln!(self.body, "<g{attrs}>");
    }

    /// Closes the group opened last.
    pub fn end_group(&mut self) {
        self.body.push_str("</g>\n");
    }

    /// Text with its baseline at `y`, as outlines of the bundled font.
    pub fn text(&mut self, s: &str, x: f64, y: f64, size: f64, anchor: Anchor, fill: &str) {
        let d = font::text_path(s, x, y, size, anchor);
        if !d.is_empty() {
            let _ = writeln!(self.body, r#"<path d="{d}" fill="{fill}"/>"#);
        }
    }

    /// Text turned a quarter counter-clockwise about (`x`, `y`) (a y-axis label).
    pub fn text_up(&mut self, s: &str, x: f64, y: f64, size: f64, fill: &str) {
        let d = font::text_path(s, x, y, size, Anchor::Middle);
        if !d.is_empty() {
            let _ = writeln!(
                self.body,
                r#"<path d="{d}" fill="{fill}" transform="rotate(-90 {x:.2} {y:.2})"/>"#
            );
        }
    }

    /// The finished SVG document.
    pub fn finish(self) -> String {
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\">\n{}</svg>\n",
            self.body,
            w = self.width,
            h = self.height
        )
    }
}

/// An SVG `points` attribute: `x,y` pairs separated by spaces.
fn points_attr(points: &[(f64, f64)]) -> String {
    let mut p = String::new();
    for (x, y) in points {
        let _ = write!(p, "{x:.2},{y:.2} ");
    }
    p.trim_end().to_string()
}

/// Round tick positions covering `lo`..`hi`, about `n` of them, and the step.
pub fn nice_ticks(lo: f64, hi: f64, n: usize) -> (Vec<f64>, f64) {
    if !(lo.is_finite() && hi.is_finite()) || hi <= lo {
        return (vec![lo], 1.0);
    }
    let raw = (hi - lo) / n.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    // The round step nearest the raw one (1, 2, 2.5, 5 or 10 times a power of ten).
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .min_by(|a, b| (a - raw).abs().total_cmp(&(b - raw).abs()))
        .unwrap_or(mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    let ticks = (first..=last).map(|k| k as f64 * step).collect();
    (ticks, step)
}

/// A tick label with as many decimals as the step needs.
pub fn tick_label(v: f64, step: f64) -> String {
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let decimals = if (step * 10f64.powi(decimals as i32)
        - (step * 10f64.powi(decimals as i32)).round())
    .abs()
        > 1e-9
    {
        decimals + 1
    } else {
        decimals
    };
    let s = format!("{v:.decimals$}");
    // "-0.0" reads as a minus sign on zero.
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_string()
    } else {
        s.replace('-', "−")
    }
}

/// A data range padded by `pad` of its width on both sides (a single value gets ± 1).
pub fn padded(lo: f64, hi: f64, pad: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 * (lo.abs() + hi.abs()).max(1e-300) {
        let d = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
        return (lo - d, hi + d);
    }
    let w = hi - lo;
    (lo - pad * w, hi + pad * w)
}

/// A plot area: a pixel rectangle and the data ranges it shows.
#[derive(Clone, Copy, Debug)]
pub struct Axes {
    /// Left edge, px.
    pub left: f64,
    /// Top edge, px.
    pub top: f64,
    /// Width, px.
    pub width: f64,
    /// Height, px.
    pub height: f64,
    /// Data range along x.
    pub x: (f64, f64),
    /// Data range along y.
    pub y: (f64, f64),
}

impl Axes {
    /// Pixel column of data value `x`.
    pub fn px(&self, x: f64) -> f64 {
        self.left + (x - self.x.0) / (self.x.1 - self.x.0) * self.width
    }

    /// Pixel row of data value `y`.
    pub fn py(&self, y: f64) -> f64 {
        self.top + self.height - (y - self.y.0) / (self.y.1 - self.y.0) * self.height
    }

    /// Frame, grid, numeric y ticks, and the y label.
    pub fn draw_y(&self, c: &mut Canvas, label: &str) {
        let (ticks, step) = nice_ticks(self.y.0, self.y.1, 5);
        for t in ticks {
            let y = self.py(t);
            c.line(
                self.left,
                y,
                self.left + self.width,
                y,
                Stroke::solid("#e4e4e4", 1.0),
            );
            c.line(
                self.left - 4.0,
                y,
                self.left,
                y,
                Stroke::solid("#333333", 1.0),
            );
            c.text(
                &tick_label(t, step),
                self.left - 7.0,
                y + 4.0,
                11.0,
                Anchor::End,
                "#333333",
            );
        }
        c.text_up(
            label,
            self.left - 44.0,
            self.top + self.height / 2.0,
            13.0,
            "#000000",
        );
    }

    /// Numeric x ticks and the x label.
    pub fn draw_x(&self, c: &mut Canvas, label: &str) {
        let (ticks, step) = nice_ticks(self.x.0, self.x.1, 6);
        let bottom = self.top + self.height;
        for t in ticks {
            let x = self.px(t);
            c.line(x, bottom, x, bottom + 4.0, Stroke::solid("#333333", 1.0));
            c.text(
                &tick_label(t, step),
                x,
                bottom + 17.0,
                11.0,
                Anchor::Middle,
                "#333333",
            );
        }
        self.x_label(c, label);
    }

    /// The label under the x axis.
    fn x_label(&self, c: &mut Canvas, label: &str) {
        let y = self.top + self.height + 36.0;
        c.text(
            label,
            self.left + self.width / 2.0,
            y,
            13.0,
            Anchor::Middle,
            "#000000",
        );
    }

    /// Category labels under positions 0, 1, … of a categorical x range.
    pub fn draw_categories(&self, c: &mut Canvas, names: &[String], label: &str) {
        let bottom = self.top + self.height;
        for (k, n) in names.iter().enumerate() {
            let x = self.px(k as f64);
            c.text(n, x, bottom + 17.0, 11.0, Anchor::Middle, "#333333");
        }
        self.x_label(c, label);
    }

    /// The frame around the plot area.
    pub fn draw_frame(&self, c: &mut Canvas) {
        c.frame(
            self.left,
            self.top,
            self.width,
            self.height,
            Stroke::solid("#333333", 1.0),
        );
    }

    /// A title above the plot area.
    pub fn title(&self, c: &mut Canvas, title: &str) {
        c.text(
            title,
            self.left + self.width / 2.0,
            self.top - 10.0,
            14.0,
            Anchor::Middle,
            "#000000",
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        let (t, s) = nice_ticks(0.13, 2.71, 5);
        assert_eq!(s, 0.5);
        assert_eq!(t, vec![0.5, 1.0, 1.5, 2.0, 2.5]);
        let (t, s) = nice_ticks(-3.2, 7.9, 5);
        assert_eq!(s, 2.0);
        assert_eq!(t, vec![-2.0, 0.0, 2.0, 4.0, 6.0]);
        let (t, _) = nice_ticks(0.0, 1.0, 4);
        assert_eq!(t, vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        assert_eq!(tick_label(0.5, 0.5), "0.5");
        assert_eq!(tick_label(2.5, 2.5), "2.5");
        assert_eq!(tick_label(-2.5, 2.5), "−2.5");
        assert_eq!(tick_label(-0.0, 0.1), "0.0");
        assert_eq!(tick_label(1500.0, 500.0), "1500");
        assert_eq!(tick_label(0.25, 0.25), "0.25");
    }

    #[test]
    fn axes_map_the_corners() {
        let a = Axes {
            left: 50.0,
            top: 20.0,
            width: 400.0,
            height: 300.0,
            x: (0.0, 2.0),
            y: (-1.0, 1.0),
        };
        assert_eq!(a.px(0.0), 50.0);
        assert_eq!(a.px(2.0), 450.0);
        assert_eq!(a.py(-1.0), 320.0);
        assert_eq!(a.py(1.0), 20.0);
        assert_eq!(padded(1.0, 1.0, 0.1), (0.9, 1.1));
        assert_eq!(padded(0.0, 10.0, 0.1), (-1.0, 11.0));
    }

    #[test]
    fn the_svg_has_no_text_elements() {
        let mut c = Canvas::new(200.0, 100.0);
        c.text("c_D = 0.47", 10.0, 50.0, 12.0, Anchor::Start, "#000000");
        c.text_up("v_y", 20.0, 50.0, 12.0, "#000000");
        let svg = c.finish();
        assert!(svg.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"200\""));
        assert!(!svg.contains("<text"));
        assert_eq!(svg.matches("<path").count(), 2);
    }
}
