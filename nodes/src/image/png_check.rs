//! A PNG file's structure checked without inflating its pixels: the signature, every
//! chunk's length and CRC-32, a valid `IHDR` first, the `IDAT` chunks in one run and
//! `IEND` last. `frames` keeps 8-bit grey PNG frames as they are (their readers decode
//! them as fast as they would unpack decoded frames), and this is how it still refuses a
//! truncated or damaged file at the frame that holds it, at about a hundredth of a
//! decode's cost.
//!
//! Written here because the `png` crate checks CRCs only while it inflates. What the
//! check cannot see is a deflate stream that was already wrong when its CRC was computed
//! (a writer's bug, not damage on the way); the readers name such a frame when they
//! decode it.

/// The eight bytes every PNG file starts with.
const SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";

/// The largest chunk length the format allows (2³¹ − 1).
const MAX_CHUNK: u32 = 0x7fff_ffff;

/// What `IHDR` says of the image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PngHeader {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Bits per sample: 1, 2, 4, 8 or 16.
    pub bit_depth: u8,
    /// Colour type: 0 grey, 2 RGB, 3 palette, 4 grey + alpha, 6 RGBA.
    pub color_type: u8,
    /// Whether the rows are Adam7-interlaced.
    pub interlaced: bool,
}

impl PngHeader {
    /// Whether the samples are 8-bit grey, as the measurement reads them.
    pub fn is_gray8(&self) -> bool {
        self.bit_depth == 8 && self.color_type == 0
    }
}

/// Whether the bytes start like a PNG file.
pub fn is_png(bytes: &[u8]) -> bool {
    bytes.starts_with(SIGNATURE)
}

/// Just the header of a PNG file (signature and `IHDR`, its CRC checked).
pub fn png_header(bytes: &[u8]) -> Result<PngHeader, String> {
    if !is_png(bytes) {
        return Err("not a PNG file (no PNG signature)".into());
    }
    let (kind, data, _) = chunk(bytes, SIGNATURE.len())?;
    if kind != *b"IHDR" {
        return Err(format!(
            "the PNG's first chunk is {}, not IHDR",
            String::from_utf8_lossy(&kind)
        ));
    }
    header(data)
}

/// The header of a PNG file whose structure holds; otherwise what is wrong, with the
/// byte offset of the chunk.
pub fn check_png(bytes: &[u8]) -> Result<PngHeader, String> {
    let head = png_header(bytes)?;
    let mut at = SIGNATURE.len();
    // 0: before the IDAT run, 1: in it, 2: after it.
    let mut idat = 0u8;
    loop {
        if at == bytes.len() {
            return Err("the PNG ends without an IEND chunk (truncated)".into());
        }
        let (kind, _, next) = chunk(bytes, at)?;
        match &kind {
            b"IDAT" => match idat {
                0 | 1 => idat = 1,
                _ => {
                    return Err(format!(
                        "the PNG's image data is split by other chunks (IDAT at byte {at})"
                    ));
                }
            },
            b"IEND" => {
                if idat == 0 {
                    return Err("the PNG has no image data (no IDAT chunk)".into());
                }
                return Ok(head);
            }
            b"IHDR" if at != SIGNATURE.len() => {
                return Err(format!("the PNG has a second IHDR chunk at byte {at}"));
            }
            _ => {
                if idat == 1 {
                    idat = 2;
                }
            }
        }
        at = next;
    }
}

/// The chunk at `at`: its type, its data and where the next chunk starts.
fn chunk(bytes: &[u8], at: usize) -> Result<([u8; 4], &[u8], usize), String> {
    let truncated = || format!("the PNG is truncated (in the chunk at byte {at})");
    let head = bytes.get(at..at + 8).ok_or_else(truncated)?;
    let len = u32::from_be_bytes([head[0], head[1], head[2], head[3]]);
    if len > MAX_CHUNK {
        return Err(format!(
            "the PNG's chunk at byte {at} declares {len} bytes, more than the format allows"
        ));
    }
    let kind = [head[4], head[5], head[6], head[7]];
    if !kind.iter().all(u8::is_ascii_alphabetic) {
        return Err(format!(
            "the PNG has a damaged chunk type at byte {at} ({kind:02x?})"
        ));
    }
    let end = (at + 8).checked_add(len as usize).ok_or_else(truncated)?;
    let data = bytes.get(at + 8..end).ok_or_else(truncated)?;
    let crc = bytes.get(end..end + 4).ok_or_else(truncated)?;
    let stored = u32::from_be_bytes([crc[0], crc[1], crc[2], crc[3]]);
    let mut h = crc32fast::Hasher::new();
    h.update(&kind);
    h.update(data);
    if h.finalize() != stored {
        return Err(format!(
            "the PNG's {} chunk at byte {at} fails its CRC (the file is damaged)",
            String::from_utf8_lossy(&kind)
        ));
    }
    Ok((kind, data, end + 4))
}

/// `IHDR`'s fields, checked as the PNG specification constrains them.
fn header(data: &[u8]) -> Result<PngHeader, String> {
    let [
        w0,
        w1,
        w2,
        w3,
        h0,
        h1,
        h2,
        h3,
        depth,
        color,
        compression,
        filter,
        interlace,
    ] = *data
    else {
        return Err(format!("the PNG's IHDR has {} bytes, not 13", data.len()));
    };
    let (width, height) = (
        u32::from_be_bytes([w0, w1, w2, w3]),
        u32::from_be_bytes([h0, h1, h2, h3]),
    );
    if width == 0 || height == 0 || width > MAX_CHUNK || height > MAX_CHUNK {
        return Err(format!("the PNG declares {width} × {height} pixels"));
    }
    let depth_ok = match color {
        0 => matches!(depth, 1 | 2 | 4 | 8 | 16),
        3 => matches!(depth, 1 | 2 | 4 | 8),
        2 | 4 | 6 => matches!(depth, 8 | 16),
        _ => false,
    };
    if !depth_ok {
        return Err(format!(
            "the PNG's IHDR has colour type {color} with {depth}-bit samples, which PNG does not define"
        ));
    }
    if compression != 0 || filter != 0 || interlace > 1 {
        return Err(format!(
            "the PNG's IHDR names compression {compression}, filter {filter}, interlace {interlace}, \
             which PNG does not define"
        ));
    }
    Ok(PngHeader {
        width,
        height,
        bit_depth: depth,
        color_type: color,
        interlaced: interlace == 1,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::{decode_gray, encode_gray_png};

    fn frame() -> Vec<u8> {
        let px: Vec<u8> = (0..64 * 48).map(|i| (i * 7 % 251) as u8).collect();
        encode_gray_png(&px, 64, 48).unwrap()
    }

    /// Byte offsets of each chunk's start, with its type.
    fn chunks(png: &[u8]) -> Vec<(usize, [u8; 4])> {
        let mut out = Vec::new();
        let mut at = 8;
        while at < png.len() {
            let (kind, _, next) = chunk(png, at).unwrap();
            out.push((at, kind));
            at = next;
        }
        out
    }

    #[test]
    fn a_sound_file_gives_its_header() {
        let png = frame();
        assert!(decode_gray(&png).is_ok());
        let h = check_png(&png).unwrap();
        assert_eq!(
            h,
            PngHeader {
                width: 64,
                height: 48,
                bit_depth: 8,
                color_type: 0,
                interlaced: false
            }
        );
        assert!(h.is_gray8());
        assert_eq!(png_header(&png).unwrap(), h);
    }

    #[test]
    fn every_truncation_is_refused() {
        let png = frame();
        // Cutting the file anywhere (short of the whole) must fail, and say so.
        for cut in 0..png.len() {
            let e = check_png(&png[..cut]).unwrap_err();
            assert!(
                e.contains("truncated") || e.contains("signature") || e.contains("IEND"),
                "cut at {cut}: {e}"
            );
        }
    }

    #[test]
    fn a_flipped_bit_in_any_chunk_is_found() {
        let png = frame();
        // Every bit of every byte after the signature, one at a time: the CRC, a length
        // or a type check catches each (decoding would too, but costs a hundred times more).
        for byte in 8..png.len() {
            for bit in 0..8 {
                let mut bad = png.clone();
                bad[byte] ^= 1 << bit;
                assert!(
                    check_png(&bad).is_err(),
                    "byte {byte} bit {bit} went unseen"
                );
            }
        }
    }

    #[test]
    fn misplaced_and_missing_chunks_are_named() {
        let png = frame();
        let c = chunks(&png);
        let (iend_at, _) = *c.last().unwrap();
        let idat_at = c.iter().find(|(_, k)| k == b"IDAT").unwrap().0;
        // No IEND: the file ends after the image data.
        assert!(check_png(&png[..iend_at]).unwrap_err().contains("IEND"));
        // No IDAT: the header straight to IEND.
        let mut no_data = png[..idat_at].to_vec();
        no_data.extend_from_slice(&png[iend_at..]);
        assert!(check_png(&no_data).unwrap_err().contains("no IDAT"));
        // Image data split by another chunk.
        let text = {
            let mut t = Vec::new();
            t.extend_from_slice(&4u32.to_be_bytes());
            t.extend_from_slice(b"tEXtabcd");
            let mut h = crc32fast::Hasher::new();
            h.update(b"tEXtabcd");
            t.extend_from_slice(&h.finalize().to_be_bytes());
            t
        };
        let idat = png[idat_at..iend_at].to_vec();
        let mut split = png[..iend_at].to_vec();
        split.extend_from_slice(&text);
        split.extend_from_slice(&idat);
        split.extend_from_slice(&png[iend_at..]);
        assert!(check_png(&split).unwrap_err().contains("split"));
        // A text chunk after the data is fine.
        let mut after = png[..iend_at].to_vec();
        after.extend_from_slice(&text);
        after.extend_from_slice(&png[iend_at..]);
        assert!(check_png(&after).is_ok());
        // Not a PNG at all.
        assert!(check_png(b"GIF89a").unwrap_err().contains("signature"));
    }

    #[test]
    fn colour_and_depth_are_read_from_the_header() {
        let mut out = Vec::new();
        let mut e = png::Encoder::new(&mut out, 3, 2);
        e.set_color(png::ColorType::Rgb);
        e.set_depth(png::BitDepth::Sixteen);
        let mut w = e.write_header().unwrap();
        w.write_image_data(&[0u8; 3 * 2 * 6]).unwrap();
        drop(w);
        let h = check_png(&out).unwrap();
        assert_eq!((h.color_type, h.bit_depth, h.is_gray8()), (2, 16, false));
    }
}
