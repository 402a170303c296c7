//! Text as outlines from the bundled font (assets/fonts), so that a plot never depends
//! on the fonts of the machine that draws or views it: the SVG holds paths, not `<text>`,
//! and the PNG is rasterised from that SVG.

use std::fmt::Write;
use std::sync::OnceLock;

use ttf_parser::{Face, OutlineBuilder};

/// DejaVu Sans, cut down to the characters the plots use (assets/fonts/README.md).
static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans-subset.ttf");

fn face() -> Option<&'static Face<'static>> {
    static FACE: OnceLock<Option<Face<'static>>> = OnceLock::new();
    FACE.get_or_init(|| Face::parse(FONT, 0).ok()).as_ref()
}

/// Horizontal placement of a string relative to its anchor point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Anchor {
    /// The string starts at the point.
    Start,
    /// The string is centred on the point.
    Middle,
    /// The string ends at the point.
    End,
}

/// Width of `text` at `size` px (em size), px. Characters the font lacks count as the
/// width of `?`.
pub fn text_width(text: &str, size: f64) -> f64 {
    let Some(face) = face() else {
        return 0.6 * size * text.chars().count() as f64;
    };
    let scale = size / face.units_per_em() as f64;
    text.chars()
        .map(|c| {
            let g = face.glyph_index(c).or_else(|| face.glyph_index('?'));
            g.and_then(|g| face.glyph_hor_advance(g)).unwrap_or(0) as f64 * scale
        })
        .sum()
}

/// Collects a glyph's outline as SVG path commands, moved and scaled (y up in the font,
/// down in the picture).
struct PathSink<'a> {
    d: &'a mut String,
    x: f64,
    y: f64,
    scale: f64,
}

impl PathSink<'_> {
    fn pt(&self, x: f32, y: f32) -> (f64, f64) {
        (
            self.x + x as f64 * self.scale,
            self.y - y as f64 * self.scale,
        )
    }
}

impl OutlineBuilder for PathSink<'_> {
    fn move_to(&mut self, x: f32, y: f32) {
        let (a, b) = self.pt(x, y);
        let _ = write!(self.d, "M{a:.2} {b:.2}");
    }
    fn line_to(&mut self, x: f32, y: f32) {
        let (a, b) = self.pt(x, y);
        let _ = write!(self.d, "L{a:.2} {b:.2}");
    }
    fn quad_to(&mut self, x1: f32, y1: f32, x: f32, y: f32) {
        let (a, b) = self.pt(x1, y1);
        let (c, d) = self.pt(x, y);
        let _ = write!(self.d, "Q{a:.2} {b:.2} {c:.2} {d:.2}");
    }
    fn curve_to(&mut self, x1: f32, y1: f32, x2: f32, y2: f32, x: f32, y: f32) {
        let (a, b) = self.pt(x1, y1);
        let (c, d) = self.pt(x2, y2);
        let (e, f) = self.pt(x, y);
        let _ = write!(self.d, "C{a:.2} {b:.2} {c:.2} {d:.2} {e:.2} {f:.2}");
    }
    fn close(&mut self) {
        self.d.push('Z');
    }
}

/// SVG path data of `text` at `size` px with its baseline at `y` and anchored at `x`.
pub fn text_path(text: &str, x: f64, y: f64, size: f64, anchor: Anchor) -> String {
    let mut d = String::new();
    let Some(face) = face() else {
        return d;
    };
    let scale = size / face.units_per_em() as f64;
    let width = text_width(text, size);
    let mut pen = match anchor {
        Anchor::Start => x,
        Anchor::Middle => x - width / 2.0,
        Anchor::End => x - width,
    };
    for c in text.chars() {
        let Some(g) = face.glyph_index(c).or_else(|| face.glyph_index('?')) else {
            continue;
        };
        let mut sink = PathSink {
            d: &mut d,
            x: pen,
            y,
            scale,
        };
        let _ = face.outline_glyph(g, &mut sink);
        pen += face.glyph_hor_advance(g).unwrap_or(0) as f64 * scale;
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bundled_font_has_the_plot_characters() {
        let face = face().expect("the bundled font parses");
        for c in "c_D c_L ρ σ φ⊥ φ∥ v_y m/s ² ± ° − · α Re 0123456789".chars() {
            assert!(face.glyph_index(c).is_some(), "{c:?}");
        }
    }

    #[test]
    fn widths_add_and_anchors_move_the_text() {
        let (a, b) = (text_width("c_D", 12.0), text_width("ab", 12.0));
        assert!((text_width("c_Dab", 12.0) - a - b).abs() < 1e-9);
        assert!((text_width("c_D", 24.0) - 2.0 * a).abs() < 1e-9);
        let start = text_path("I", 100.0, 50.0, 20.0, Anchor::Start);
        let end = text_path("I", 100.0, 50.0, 20.0, Anchor::End);
        assert!(start.starts_with('M') && start.ends_with('Z'));
        assert_ne!(start, end);
        assert!(text_path(" ", 0.0, 0.0, 10.0, Anchor::Start).is_empty());
    }
}
