//! The study's charts (paper Figs. 11, 12, 14 and 17) as SVG documents, from plain data
//! (the report kinds read the tables).

use super::{Anchor, Axes, Canvas, PALETTE, Stroke, padded};

/// One panel of a histogram figure: a group's counts over bin edges.
#[derive(Clone, Debug, PartialEq)]
pub struct HistPanel {
    /// Group name (a fraction).
    pub name: String,
    /// Bin edges, increasing (one more than `counts`).
    pub edges: Vec<f64>,
    /// Frames per bin.
    pub counts: Vec<f64>,
}

/// Per-group histograms (Fig. 17), one panel per group, two columns; bars show the
/// share of the group's frames in each bin.
pub fn histograms(title: &str, metric: &str, panels: &[HistPanel]) -> String {
    let cols = if panels.len() > 1 { 2 } else { 1 };
    let rows = panels.len().div_ceil(cols).max(1);
    let (pw, ph) = (380.0, 230.0);
    let mut c = Canvas::new(cols as f64 * pw + 20.0, rows as f64 * ph + 50.0);
    c.text(
        title,
        c.width() / 2.0,
        28.0,
        16.0,
        Anchor::Middle,
        "#000000",
    );
    for (k, p) in panels.iter().enumerate() {
        let (col, row) = (k % cols, k / cols);
        let total: f64 = p.counts.iter().sum();
        let share: Vec<f64> = p
            .counts
            .iter()
            .map(|n| if total > 0.0 { 100.0 * n / total } else { 0.0 })
            .collect();
        let top = share.iter().cloned().fold(0.0, f64::max);
        let (lo, hi) = (
            p.edges.first().copied().unwrap_or(0.0),
            p.edges.last().copied().unwrap_or(1.0),
        );
        let a = Axes {
            left: col as f64 * pw + 75.0,
            top: row as f64 * ph + 75.0,
            width: pw - 95.0,
            height: ph - 95.0,
            x: if hi > lo { (lo, hi) } else { (lo, lo + 1.0) },
            y: (0.0, if top > 0.0 { top * 1.1 } else { 1.0 }),
        };
        a.draw_y(&mut c, "frames (%)");
        // Bins pair counts with consecutive edges; surplus counts or edges are not drawn.
        for (s, e) in share.iter().zip(p.edges.windows(2)) {
            let (x0, x1) = (a.px(e[0]), a.px(e[1]));
            c.rect(
                x0 + 0.5,
                a.py(*s),
                (x1 - x0 - 1.0).max(0.5),
                a.py(0.0) - a.py(*s),
                PALETTE[k % PALETTE.len()],
                0.85,
            );
        }
        a.draw_x(&mut c, metric);
        a.draw_frame(&mut c);
        a.title(&mut c, &format!("{} (n = {})", p.name, total as i64));
    }
    c.finish()
}

/// A box of a box plot (Fig. 12): quartiles, whiskers at the extremes of the rows kept,
/// the mean, and a literature range drawn beside it.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxStat {
    /// Group name (a particle).
    pub name: String,
    /// Smallest kept value (lower whisker).
    pub min: f64,
    /// First quartile.
    pub q1: f64,
    /// Median.
    pub median: f64,
    /// Third quartile.
    pub q3: f64,
    /// Largest kept value (upper whisker).
    pub max: f64,
    /// Mean.
    pub mean: f64,
    /// Literature value range (low, high; equal for one value), if any.
    pub literature: Option<(f64, f64)>,
}

/// Box plots of one metric per group with literature lines (Fig. 12).
pub fn boxes(title: &str, ylabel: &str, stats: &[BoxStat]) -> String {
    let n = stats.len().max(1);
    let mut c = Canvas::new(140.0 + 110.0 * n as f64, 420.0);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in stats {
        for v in [s.min, s.max] {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        if let Some((a, b)) = s.literature {
            lo = lo.min(a);
            hi = hi.max(b);
        }
    }
    let (lo, hi) = padded(lo.min(0.0), hi, 0.08);
    let a = Axes {
        left: 80.0,
        top: 50.0,
        width: c.width() - 110.0,
        height: 300.0,
        x: (-0.5, n as f64 - 0.5),
        y: (lo, hi),
    };
    a.draw_y(&mut c, ylabel);
    a.title(&mut c, title);
    for (k, s) in stats.iter().enumerate() {
        let x = a.px(k as f64);
        let half = 22.0;
        let colour = PALETTE[k % PALETTE.len()];
        if [s.min, s.q1, s.median, s.q3, s.max]
            .iter()
            .all(|v| v.is_finite())
        {
            c.line(x, a.py(s.min), x, a.py(s.q1), Stroke::solid("#333333", 1.2));
            c.line(x, a.py(s.q3), x, a.py(s.max), Stroke::solid("#333333", 1.2));
            for w in [s.min, s.max] {
                c.line(
                    x - half / 2.0,
                    a.py(w),
                    x + half / 2.0,
                    a.py(w),
                    Stroke::solid("#333333", 1.2),
                );
            }
            c.rect(
                x - half,
                a.py(s.q3),
                2.0 * half,
                a.py(s.q1) - a.py(s.q3),
                colour,
                0.35,
            );
            c.frame(
                x - half,
                a.py(s.q3),
                2.0 * half,
                a.py(s.q1) - a.py(s.q3),
                Stroke::solid(colour, 1.5),
            );
            c.line(
                x - half,
                a.py(s.median),
                x + half,
                a.py(s.median),
                Stroke::solid("#000000", 2.0),
            );
        }
        if s.mean.is_finite() {
            c.dot(x, a.py(s.mean), 3.5, "#000000");
        }
        if let Some((l, h)) = s.literature {
            let (x0, x1) = (x + half + 4.0, x + half + 16.0);
            if (h - l).abs() < 1e-12 {
                c.line(
                    x - half - 8.0,
                    a.py(l),
                    x1,
                    a.py(l),
                    Stroke::dashed("#D55E00", 1.8),
                );
            } else {
                c.rect(x0, a.py(h), x1 - x0, a.py(l) - a.py(h), "#D55E00", 0.45);
            }
        }
    }
    let names: Vec<String> = stats.iter().map(|s| s.name.clone()).collect();
    a.draw_categories(&mut c, &names, "");
    a.draw_frame(&mut c);
    let ly = a.top + a.height + 52.0;
    c.dot(a.left + 6.0, ly - 4.0, 3.5, "#000000");
    c.text("mean", a.left + 14.0, ly, 11.0, Anchor::Start, "#333333");
    c.line(
        a.left + 60.0,
        ly - 4.0,
        a.left + 80.0,
        ly - 4.0,
        Stroke::dashed("#D55E00", 1.8),
    );
    c.text(
        "literature (value or range)",
        a.left + 86.0,
        ly,
        11.0,
        Anchor::Start,
        "#333333",
    );
    c.finish()
}

/// One bar: a group's mean, its standard deviation and count.
#[derive(Clone, Debug, PartialEq)]
pub struct Bar {
    /// Group name (a fraction).
    pub name: String,
    /// Mean.
    pub mean: f64,
    /// Standard deviation (the error bar is ± this).
    pub std: f64,
    /// Frames.
    pub count: i64,
}

/// Bars with ± std error bars (Fig. 14).
pub fn bars(title: &str, ylabel: &str, bars: &[Bar]) -> String {
    let n = bars.len().max(1);
    let mut c = Canvas::new(140.0 + 110.0 * n as f64, 400.0);
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for b in bars {
        let s = if b.std.is_finite() { b.std } else { 0.0 };
        if b.mean.is_finite() {
            lo = lo.min(b.mean - s);
            hi = hi.max(b.mean + s);
        }
    }
    let (plo, phi) = padded(lo, hi, 0.08);
    let a = Axes {
        left: 80.0,
        top: 50.0,
        width: c.width() - 110.0,
        height: 290.0,
        x: (-0.5, n as f64 - 0.5),
        y: (
            if lo >= 0.0 { 0.0 } else { plo },
            if hi <= 0.0 { 0.0 } else { phi },
        ),
    };
    a.draw_y(&mut c, ylabel);
    a.title(&mut c, title);
    for (k, b) in bars.iter().enumerate() {
        if !b.mean.is_finite() {
            continue;
        }
        let x = a.px(k as f64);
        let (y0, y1) = (a.py(0.0), a.py(b.mean));
        c.rect(
            x - 28.0,
            y0.min(y1),
            56.0,
            (y0 - y1).abs(),
            PALETTE[k % PALETTE.len()],
            0.85,
        );
        if b.std.is_finite() && b.std > 0.0 {
            let (e0, e1) = (a.py(b.mean - b.std), a.py(b.mean + b.std));
            c.line(x, e0, x, e1, Stroke::solid("#000000", 1.4));
            c.line(x - 8.0, e0, x + 8.0, e0, Stroke::solid("#000000", 1.4));
            c.line(x - 8.0, e1, x + 8.0, e1, Stroke::solid("#000000", 1.4));
        }
    }
    let names: Vec<String> = bars
        .iter()
        .map(|b| format!("{} ({})", b.name, b.count))
        .collect();
    a.draw_categories(&mut c, &names, "fraction (frames)");
    a.draw_frame(&mut c);
    c.finish()
}

/// A measured series with its ± σ band and horizontal reference lines (Fig. 11).
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// (x, y, σ of y) per point, in x order.
    pub points: Vec<(f64, f64, f64)>,
    /// Horizontal lines: (value, label).
    pub references: Vec<(f64, String)>,
}

/// A series along x with its band and reference lines.
pub fn series(title: &str, xlabel: &str, ylabel: &str, s: &Series) -> String {
    let mut c = Canvas::new(720.0, 420.0);
    let pts: Vec<&(f64, f64, f64)> = s
        .points
        .iter()
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect();
    let (mut xlo, mut xhi, mut ylo, mut yhi) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for p in &pts {
        let e = if p.2.is_finite() { p.2 } else { 0.0 };
        xlo = xlo.min(p.0);
        xhi = xhi.max(p.0);
        ylo = ylo.min(p.1 - e);
        yhi = yhi.max(p.1 + e);
    }
    for (v, _) in &s.references {
        ylo = ylo.min(*v);
        yhi = yhi.max(*v);
    }
    let a = Axes {
        left: 80.0,
        top: 50.0,
        width: 600.0,
        height: 290.0,
        x: padded(xlo, xhi, 0.02),
        y: padded(ylo, yhi, 0.1),
    };
    a.draw_y(&mut c, ylabel);
    a.title(&mut c, title);
    if pts.len() >= 2 {
        let mut band: Vec<(f64, f64)> = pts
            .iter()
            .map(|p| {
                (
                    a.px(p.0),
                    a.py(p.1 + if p.2.is_finite() { p.2 } else { 0.0 }),
                )
            })
            .collect();
        band.extend(pts.iter().rev().map(|p| {
            (
                a.px(p.0),
                a.py(p.1 - if p.2.is_finite() { p.2 } else { 0.0 }),
            )
        }));
        c.polygon(&band, PALETTE[0], 0.2);
    }
    let line: Vec<(f64, f64)> = pts.iter().map(|p| (a.px(p.0), a.py(p.1))).collect();
    c.polyline(&line, Stroke::solid(PALETTE[0], 1.6));
    for (k, (v, label)) in s.references.iter().enumerate() {
        let colour = PALETTE[(k + 1) % PALETTE.len()];
        c.line(
            a.left,
            a.py(*v),
            a.left + a.width,
            a.py(*v),
            Stroke::dashed(colour, 1.6),
        );
        let ly = a.top + a.height + 52.0;
        let lx = a.left + 200.0 * k as f64;
        c.line(
            lx,
            ly - 4.0,
            lx + 22.0,
            ly - 4.0,
            Stroke::dashed(colour, 1.6),
        );
        c.text(label, lx + 28.0, ly, 11.0, Anchor::Start, "#333333");
    }
    a.draw_x(&mut c, xlabel);
    a.draw_frame(&mut c);
    c.finish()
}

/// Lines of y against x, one per named group (a sweep's metric against a swept value),
/// each point marked, with a legend under the plot.
pub fn lines(
    title: &str,
    xlabel: &str,
    ylabel: &str,
    groups: &[(String, Vec<(f64, f64)>)],
) -> String {
    let rows = groups.len().div_ceil(3);
    let mut c = Canvas::new(720.0, 420.0 + 18.0 * rows as f64);
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let (mut xlo, mut xhi, mut ylo, mut yhi) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for p in groups.iter().flat_map(|(_, pts)| pts.iter()).filter(finite) {
        xlo = xlo.min(p.0);
        xhi = xhi.max(p.0);
        ylo = ylo.min(p.1);
        yhi = yhi.max(p.1);
    }
    let a = Axes {
        left: 80.0,
        top: 50.0,
        width: 600.0,
        height: 290.0,
        x: padded(xlo, xhi, 0.04),
        y: padded(ylo, yhi, 0.1),
    };
    a.draw_y(&mut c, ylabel);
    a.title(&mut c, title);
    for (k, (name, pts)) in groups.iter().enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        let line: Vec<(f64, f64)> = pts
            .iter()
            .filter(finite)
            .map(|p| (a.px(p.0), a.py(p.1)))
            .collect();
        c.polyline(&line, Stroke::solid(colour, 1.6));
        for (x, y) in &line {
            c.dot(*x, *y, 3.0, colour);
        }
        let ly = a.top + a.height + 56.0 + 18.0 * (k / 3) as f64;
        let lx = a.left + 200.0 * (k % 3) as f64;
        c.line(
            lx,
            ly - 4.0,
            lx + 22.0,
            ly - 4.0,
            Stroke::solid(colour, 1.6),
        );
        c.text(name, lx + 28.0, ly, 11.0, Anchor::Start, "#333333");
    }
    a.draw_x(&mut c, xlabel);
    a.draw_frame(&mut c);
    c.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_chart_draws_its_groups() {
        let h = histograms(
            "c_D per fraction",
            "c_D",
            &[
                HistPanel {
                    name: "foils".into(),
                    edges: vec![0.0, 1.0, 2.0, 3.0],
                    counts: vec![1.0, 5.0, 2.0],
                },
                HistPanel {
                    name: "cardboard".into(),
                    edges: vec![0.0, 1.0, 2.0, 3.0],
                    counts: vec![0.0, 3.0, 3.0],
                },
            ],
        );
        // One rectangle per bin plus the background, one frame per panel.
        assert_eq!(h.matches("<rect").count(), 1 + 6 + 2);
        let b = boxes(
            "c_D of the model particles",
            "c_D",
            &[BoxStat {
                name: "sphere".into(),
                min: 0.40,
                q1: 0.45,
                median: 0.47,
                q3: 0.49,
                max: 0.55,
                mean: 0.47,
                literature: Some((0.47, 0.47)),
            }],
        );
        assert!(b.contains("stroke-dasharray"));
        let s = series(
            "c_D along the track",
            "t (s)",
            "c_D",
            &Series {
                points: (0..10).map(|k| (k as f64, 0.47, 0.02)).collect(),
                references: vec![(0.47, "mean".into())],
            },
        );
        assert!(s.contains("<polygon") && s.contains("<polyline"));
        let v = bars(
            "v_y",
            "v_y (m/s)",
            &[Bar {
                name: "foils".into(),
                mean: 1.5,
                std: 0.2,
                count: 40,
            }],
        );
        assert!(v.matches("<line").count() >= 3);
    }
}
