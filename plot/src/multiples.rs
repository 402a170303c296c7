//! Small multiples: one panel per group (a sweep's fractions), the same series in every
//! panel with the same colour and marker, one legend for all panels, and one x range so
//! that panels compare along x while each panel's y range fits its own values (a
//! fraction's c_D moves by a few per cent, while the fractions lie a factor of two apart:
//! one shared y range would flatten every line).

use super::{Anchor, Axes, Canvas, Stroke, font, padded, series_style};

/// One panel: its name and, per series (in the order of the chart's series names), the
/// (x, y) points of that series in x order. A series without points in this panel has an
/// empty list.
#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    /// The group shown (a fraction).
    pub name: String,
    /// Per series, its points.
    pub lines: Vec<Vec<(f64, f64)>>,
}

/// A figure of small multiples.
pub struct Multiples<'a> {
    /// The figure's title.
    pub title: &'a str,
    /// The x axis title, in words with its unit.
    pub xlabel: &'a str,
    /// The y axis title, in words with its unit.
    pub ylabel: &'a str,
    /// The series' names (legend entries); an empty list or one empty name: no legend.
    pub series: &'a [String],
    /// The panels, in reading order.
    pub panels: &'a [Panel],
    /// Draw a dashed line at y = 0 (the reference of a relative view).
    pub zero_line: bool,
    /// A logarithmic x axis (a bank size from 500 to 10 000: linear, the small values
    /// would crowd at the left edge). Needs every x > 0.
    pub log_x: bool,
}

/// Whether `xs` (every x of a figure) span a factor of ten or more, all positive: a log
/// axis then shows them evenly.
pub fn wants_log_x(xs: &[f64]) -> bool {
    let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    lo > 0.0 && hi.is_finite() && hi / lo >= 10.0
}

/// A swept value as a tick label: integers without decimals, others as short as they read.
fn value_label(v: f64) -> String {
    if v == v.trunc() && v.abs() < 1e15 {
        format!("{}", v as i64).replace('-', "−")
    } else {
        let s = format!("{v}");
        if s.len() > 8 { format!("{v:.3e}") } else { s }.replace('-', "−")
    }
}

/// The ticks to label among the distinct x values (pixel position, label): left to right,
/// a tick is kept when its label clears the last kept one's; the last value is always
/// kept, in place of a kept one it would overlap.
fn x_ticks(values: &[f64], px: impl Fn(f64) -> f64) -> Vec<(f64, String)> {
    let mut kept: Vec<(f64, String, f64)> = Vec::new();
    let size = 11.0;
    for (k, v) in values.iter().enumerate() {
        let (x, label) = (px(*v), value_label(*v));
        let w = font::text_width(&label, size);
        let clears = |(px0, _, w0): &(f64, String, f64)| x - px0 >= (w0 + w) / 2.0 + 6.0;
        if kept.last().is_none_or(clears) {
            kept.push((x, label, w));
        } else if k + 1 == values.len() {
            kept.pop();
            if kept.last().is_none_or(clears) {
                kept.push((x, label, w));
            }
        }
    }
    kept.into_iter().map(|(x, l, _)| (x, l)).collect()
}

/// Width of a panel, px.
const PANEL_W: f64 = 310.0;
/// Height of a panel, px.
const PANEL_H: f64 = 230.0;
/// Room left of the panels for the figure's y title, px.
const MARGIN_LEFT: f64 = 40.0;
/// Legend text size, px.
const LEGEND_SIZE: f64 = 11.0;
/// Height of a legend row, px.
const LEGEND_ROW: f64 = 18.0;
/// Width of an entry's sample (a line with its marker) before the text, px.
const SAMPLE_W: f64 = 30.0;
/// Space after an entry's text, px.
const ENTRY_GAP: f64 = 22.0;

/// Columns of panels for `n` panels: one row up to three, two columns for four, then
/// three columns.
fn columns(n: usize) -> usize {
    match n {
        0 | 1 => 1,
        2 | 3 => n,
        4 => 2,
        _ => 3,
    }
}

/// One placed legend entry: its left edge, baseline and total width (sample, text, gap
/// excluded), px.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LegendSlot {
    /// Left edge of the sample.
    pub x: f64,
    /// Baseline of the text.
    pub y: f64,
    /// Width of sample and text.
    pub width: f64,
}

/// Places the legend entries left to right from `left`, wrapping before an entry that
/// would pass `right`; the first row's baseline is `top`. Returns the slots and the
/// number of rows.
pub fn legend_layout(
    names: &[String],
    left: f64,
    right: f64,
    top: f64,
) -> (Vec<LegendSlot>, usize) {
    let mut slots = Vec::with_capacity(names.len());
    let (mut x, mut row) = (left, 0usize);
    for name in names {
        let width = SAMPLE_W + font::text_width(name, LEGEND_SIZE);
        if x > left && x + width > right {
            row += 1;
            x = left;
        }
        slots.push(LegendSlot {
            x,
            y: top + LEGEND_ROW * row as f64,
            width,
        });
        x += width + ENTRY_GAP;
    }
    let rows = if names.is_empty() { 0 } else { row + 1 };
    (slots, rows)
}

/// The finite (x, y) points of every panel and series.
fn finite_points<'a>(panels: &'a [Panel]) -> impl Iterator<Item = &'a (f64, f64)> + 'a {
    panels
        .iter()
        .flat_map(|p| p.lines.iter().flatten())
        .filter(|p| p.0.is_finite() && p.1.is_finite())
}

/// The SVG of the figure.
pub fn small_multiples(m: &Multiples<'_>) -> String {
    let n = m.panels.len().max(1);
    let cols = columns(n);
    let rows = n.div_ceil(cols);
    let width = (MARGIN_LEFT + cols as f64 * PANEL_W + 10.0).max(560.0);
    let legend_names: &[String] = if m.series.len() == 1 && m.series[0].is_empty() {
        &[]
    } else {
        m.series
    };
    let (slots, legend_rows) = legend_layout(legend_names, MARGIN_LEFT + 10.0, width - 10.0, 56.0);
    let top0 = 56.0 + LEGEND_ROW * legend_rows as f64;
    let height = top0 + rows as f64 * PANEL_H + 46.0;
    let mut c = Canvas::new(width, height);
    c.text(m.title, width / 2.0, 26.0, 16.0, Anchor::Middle, "#000000");

    // The legend: each entry a short line with the series' marker, then its name.
    for (k, (slot, name)) in slots.iter().zip(legend_names).enumerate() {
        let (colour, marker) = series_style(k);
        c.begin_group(&[("legend", name)]);
        c.line(
            slot.x,
            slot.y - 4.0,
            slot.x + 22.0,
            slot.y - 4.0,
            Stroke::solid(colour, 1.6),
        );
        c.marker(marker, slot.x + 11.0, slot.y - 4.0, 3.2, colour);
        c.text(
            name,
            slot.x + SAMPLE_W,
            slot.y,
            LEGEND_SIZE,
            Anchor::Start,
            "#333333",
        );
        c.end_group();
    }

    let (mut xlo, mut xhi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in finite_points(m.panels) {
        xlo = xlo.min(p.0);
        xhi = xhi.max(p.0);
    }
    // The axis works in log10(x) where it is logarithmic; ticks sit at the swept values.
    let log_x = m.log_x && xlo > 0.0;
    let tx = |v: f64| if log_x { v.log10() } else { v };
    let x = if xlo.is_finite() {
        padded(tx(xlo), tx(xhi), 0.06)
    } else {
        (0.0, 1.0)
    };
    let mut values: Vec<f64> = finite_points(m.panels).map(|p| p.0).collect();
    values.sort_by(f64::total_cmp);
    values.dedup();
    for (k, panel) in m.panels.iter().enumerate() {
        let (col, row) = (k % cols, k / cols);
        let (mut ylo, mut yhi) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in finite_points(std::slice::from_ref(panel)) {
            ylo = ylo.min(p.1);
            yhi = yhi.max(p.1);
        }
        if m.zero_line && ylo.is_finite() {
            ylo = ylo.min(0.0);
            yhi = yhi.max(0.0);
        }
        let a = Axes {
            left: MARGIN_LEFT + col as f64 * PANEL_W + 58.0,
            top: top0 + row as f64 * PANEL_H + 28.0,
            width: PANEL_W - 72.0,
            height: PANEL_H - 64.0,
            x,
            y: padded(ylo, yhi, 0.12),
        };
        c.begin_group(&[("panel", &panel.name)]);
        a.draw_y(&mut c, "");
        if m.zero_line && a.y.0 < 0.0 && a.y.1 > 0.0 {
            c.line(
                a.left,
                a.py(0.0),
                a.left + a.width,
                a.py(0.0),
                Stroke::dashed("#666666", 1.0),
            );
        }
        for (s, pts) in panel.lines.iter().enumerate() {
            let (colour, marker) = series_style(s);
            let name = m.series.get(s).map(String::as_str).unwrap_or("");
            let line: Vec<(f64, f64)> = pts
                .iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .map(|p| (a.px(tx(p.0)), a.py(p.1)))
                .collect();
            if line.is_empty() {
                continue;
            }
            c.begin_group(&[
                ("series", name),
                ("colour", colour),
                ("marker", marker.name()),
            ]);
            c.polyline(&line, Stroke::solid(colour, 1.6));
            for (px, py) in &line {
                c.marker(marker, *px, *py, 3.2, colour);
            }
            c.end_group();
        }
        let bottom = a.top + a.height;
        for (px, label) in x_ticks(&values, |v| a.px(tx(v))) {
            c.line(px, bottom, px, bottom + 4.0, Stroke::solid("#333333", 1.0));
            c.text(&label, px, bottom + 17.0, 11.0, Anchor::Middle, "#333333");
        }
        a.draw_frame(&mut c);
        a.title(&mut c, &panel.name);
        c.end_group();
    }
    c.text(
        m.xlabel,
        MARGIN_LEFT + (width - MARGIN_LEFT) / 2.0,
        height - 14.0,
        13.0,
        Anchor::Middle,
        "#000000",
    );
    c.text_up(
        m.ylabel,
        18.0,
        top0 + rows as f64 * PANEL_H / 2.0,
        13.0,
        "#000000",
    );
    c.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(n: usize, stem: &str) -> Vec<String> {
        (0..n)
            .map(|k| format!("{stem} = {}", 500 * (k + 1)))
            .collect()
    }

    #[test]
    fn legend_entries_fit_and_do_not_overlap() {
        for n in [1, 3, 9, 30] {
            let names = names(n, "views.views");
            let (slots, rows) = legend_layout(&names, 50.0, 600.0, 56.0);
            assert_eq!(slots.len(), n);
            assert!(rows >= 1 && rows <= n);
            for (k, s) in slots.iter().enumerate() {
                assert!(s.x >= 50.0 && s.x + s.width <= 600.0, "entry {k}: {s:?}");
                for t in &slots[..k] {
                    let same_row = (s.y - t.y).abs() < 1e-9;
                    assert!(!same_row || t.x + t.width <= s.x, "{t:?} overlaps {s:?}");
                }
            }
            assert_eq!(
                slots.last().map(|s| s.y),
                Some(56.0 + LEGEND_ROW * (rows - 1) as f64)
            );
        }
    }

    #[test]
    fn every_series_of_a_panel_has_its_own_colour_and_marker() {
        let styles: Vec<_> = (0..24).map(series_style).collect();
        for (k, s) in styles.iter().enumerate() {
            assert!(!styles[..k].contains(s), "series {k} repeats {s:?}");
        }
        // Three series, as a 3 × 3 sweep draws per panel: colours and markers both differ.
        let first: Vec<_> = styles[..3].to_vec();
        for (k, (c, m)) in first.iter().enumerate() {
            assert!(first[..k].iter().all(|(c2, m2)| c2 != c && m2 != m));
        }
    }

    #[test]
    fn x_ticks_sit_at_the_swept_values_and_clear_each_other() {
        let linear = |v: f64| 100.0 + 240.0 * (v - 500.0) / 9500.0;
        // 500 and 2000 lie 38 px apart on a linear axis: both labels fit.
        let t = x_ticks(&[500.0, 2000.0, 10000.0], linear);
        assert_eq!(
            t.iter().map(|(_, l)| l.as_str()).collect::<Vec<_>>(),
            ["500", "2000", "10000"]
        );
        // 500, 600, 700 … crowd: every other one is dropped, the last kept.
        let values: Vec<f64> = (5..=100).map(|k| 100.0 * k as f64).collect();
        let t = x_ticks(&values, linear);
        assert_eq!(t.first().map(|x| x.1.as_str()), Some("500"));
        assert_eq!(t.last().map(|x| x.1.as_str()), Some("10000"));
        assert!(t.len() < 10, "{t:?}");
        for w in t.windows(2) {
            let need = (font::text_width(&w[0].1, 11.0) + font::text_width(&w[1].1, 11.0)) / 2.0;
            assert!(w[1].0 - w[0].0 >= need, "{w:?}");
        }
        assert_eq!(value_label(2.5), "2.5");
        assert_eq!(value_label(-40.0), "−40");
        assert!(wants_log_x(&[500.0, 2000.0, 10000.0]));
        assert!(!wants_log_x(&[30.0, 40.0, 50.0]));
        assert!(!wants_log_x(&[0.0, 10.0, 100.0]));
    }

    #[test]
    fn panels_share_x_and_fit_their_own_y() {
        let series = names(2, "views.views");
        let panels = vec![
            Panel {
                name: "foils".into(),
                lines: vec![
                    vec![(30.0, 2.0), (50.0, 2.1)],
                    vec![(30.0, 2.02), (50.0, 2.05)],
                ],
            },
            Panel {
                name: "model".into(),
                lines: vec![vec![(30.0, 0.9), (40.0, 0.95)], vec![]],
            },
        ];
        let svg = small_multiples(&Multiples {
            title: "mean c_D",
            xlabel: "threshold (DN)",
            ylabel: "mean c_D",
            series: &series,
            panels: &panels,
            zero_line: false,
            log_x: false,
        });
        assert_eq!(svg.matches("data-panel=").count(), 2);
        // Three series groups with points (the model's second has none), two legend entries.
        assert_eq!(svg.matches("data-series=").count(), 3);
        assert_eq!(svg.matches("data-legend=").count(), 2);
        assert_eq!(svg.matches("<polyline").count(), 3);
        // Six markers in the panels, two in the legend.
        assert_eq!(svg.matches("data-marker=").count(), 6 + 2 + 3);
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
    }
}
