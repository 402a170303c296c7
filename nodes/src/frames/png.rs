//! Fast 8-bit PNG encoding and decoding with the `png` crate (fdeflate), which is
//! several times faster than libpng on the mostly dark frames of a drop shaft. Other
//! formats and bit depths go through OpenCV.

use std::io::Cursor;

/// Encodes an 8-bit grey image as PNG (no row filter: dark noisy frames compress best
/// unfiltered; fast deflate).
pub fn encode_gray_png(pixels: &[u8], width: u32, height: u32) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(pixels.len() / 4);
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        enc.set_filter(png::Filter::NoFilter);
        let mut w = enc.write_header().map_err(|e| format!("PNG header: {e}"))?;
        w.write_image_data(pixels)
            .map_err(|e| format!("PNG data: {e}"))?;
        w.finish().map_err(|e| format!("PNG end: {e}"))?;
    }
    Ok(out)
}

/// A decoded 8-bit grey image.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Gray {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Pixels row by row.
    pub data: Vec<u8>,
}

/// Decodes an image to 8-bit grey: PNG with the `png` crate (grey, grey+alpha, RGB,
/// RGBA, palette; 16 bit reduced to 8), anything else through OpenCV.
pub fn decode_gray(bytes: &[u8]) -> Result<Gray, String> {
    if bytes.is_empty() {
        return Err("the file is empty".into());
    }
    if !bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        return decode_with_opencv(bytes);
    }
    let mut dec = png::Decoder::new(Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec
        .read_info()
        .map_err(|e| format!("not a readable PNG ({e})"))?;
    let size = reader
        .output_buffer_size()
        .ok_or("the PNG is too large to decode")?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("not a readable PNG (corrupt or truncated: {e})"))?;
    buf.truncate(info.buffer_size());
    let channels = info.color_type.samples();
    let data = match channels {
        1 => buf,
        2 => buf.chunks_exact(2).map(|p| p[0]).collect(),
        3 | 4 => buf
            .chunks_exact(channels)
            .map(|p| {
                // OpenCV's RGB → grey weights.
                (0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2]))
                    .round() as u8
            })
            .collect(),
        n => return Err(format!("PNG with {n} channels")),
    };
    Ok(Gray {
        width: info.width,
        height: info.height,
        data,
    })
}

fn decode_with_opencv(bytes: &[u8]) -> Result<Gray, String> {
    use opencv::prelude::*;
    let m = crate::image::decode_gray8(bytes)?;
    let (w, h) = (m.cols() as u32, m.rows() as u32);
    let data = m
        .data_bytes()
        .map_err(|e| format!("reading decoded pixels: {e}"))?
        .to_vec();
    Ok(Gray {
        width: w,
        height: h,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_bad_bytes() {
        let px: Vec<u8> = (0..64 * 48).map(|k| (k * 7 % 251) as u8).collect();
        let png = encode_gray_png(&px, 64, 48).unwrap();
        let g = decode_gray(&png).unwrap();
        assert_eq!((g.width, g.height), (64, 48));
        assert_eq!(g.data, px);
        assert!(
            decode_gray(&png[..png.len() / 2])
                .unwrap_err()
                .contains("corrupt or truncated")
        );
        assert!(decode_gray(b"").unwrap_err().contains("empty"));
        assert!(decode_gray(b"garbage bytes").is_err());
    }
}
