//! PNG from a plot's SVG: resvg rasterises it (no text nodes, so no font lookup), the
//! `png` crate encodes it.

/// The SVG `svg` rasterised at `scale` × its size, as PNG bytes (8-bit RGB: the plots
/// have an opaque white background).
pub fn svg_to_png(svg: &str, scale: f32) -> Result<Vec<u8>, String> {
    use resvg::{tiny_skia, usvg};
    let tree = usvg::Tree::from_str(svg, &usvg::Options::default())
        .map_err(|e| format!("plot SVG: {e}"))?;
    let size = tree.size();
    let (w, h) = (
        (size.width() * scale).ceil() as u32,
        (size.height() * scale).ceil() as u32,
    );
    let mut pixmap =
        tiny_skia::Pixmap::new(w, h).ok_or_else(|| format!("plot of {w} × {h} px: too large"))?;
    pixmap.fill(tiny_skia::Color::WHITE);
    resvg::render(
        &tree,
        tiny_skia::Transform::from_scale(scale, scale),
        &mut pixmap.as_mut(),
    );
    // Opaque pixels: premultiplied RGBA equals straight RGBA, so alpha can be dropped.
    let rgb: Vec<u8> = pixmap
        .data()
        .chunks_exact(4)
        .flat_map(|p| [p[0], p[1], p[2]])
        .collect();
    let mut out = Vec::new();
    {
        let mut enc = ::png::Encoder::new(&mut out, w, h);
        enc.set_color(::png::ColorType::Rgb);
        enc.set_depth(::png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(|e| format!("PNG: {e}"))?;
        writer
            .write_image_data(&rgb)
            .map_err(|e| format!("PNG: {e}"))?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Anchor, Canvas, Stroke};

    #[test]
    fn the_png_shows_what_the_svg_draws() {
        let mut c = Canvas::new(100.0, 50.0);
        c.rect(10.0, 10.0, 30.0, 20.0, "#0000ff", 1.0);
        c.line(60.0, 0.0, 60.0, 50.0, Stroke::solid("#ff0000", 2.0));
        c.text("Ag", 70.0, 40.0, 20.0, Anchor::Start, "#000000");
        let png = svg_to_png(&c.finish(), 2.0).unwrap();
        let dec = ::png::Decoder::new(std::io::Cursor::new(png));
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (200, 100));
        let px = |x: usize, y: usize| {
            let k = (y * 200 + x) * 3;
            [buf[k], buf[k + 1], buf[k + 2]]
        };
        assert_eq!(px(50, 40), [0, 0, 255], "inside the blue rectangle");
        assert_eq!(px(5, 5), [255, 255, 255], "background");
        assert_eq!(px(120, 10), [255, 0, 0], "on the red line");
        // The glyphs are drawn from the bundled font: dark pixels right of the line.
        let dark = (140..200)
            .flat_map(|x| (40..90).map(move |y| (x, y)))
            .filter(|&(x, y)| px(x, y)[0] < 100)
            .count();
        assert!(dark > 200, "{dark}");
    }
}
