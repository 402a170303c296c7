//! Image decoding and encoding without OpenCV's imgcodecs (which would load GDAL, OpenEXR,
//! libcurl and a hundred more shared libraries into every process). PNG goes through the
//! `png` crate (fdeflate: several times faster than libpng on the mostly dark frames of a
//! drop shaft), JPEG, TIFF, BMP and PNM through `image`. Every image comes out as 8-bit
//! grey, converted the way OpenCV's `imdecode` + `cvtColor` + `convertTo` did, so
//! measurements on colour or 16-bit recordings did not change with the codec.

use std::io::Cursor;

/// The eight bytes every PNG file starts with.
const PNG_MAGIC: &[u8] = b"\x89PNG\r\n\x1a\n";

/// What every undecodable file is called, so that callers and users can rely on it.
const UNREADABLE: &str = "not a readable image (corrupt, truncated or unsupported format";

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

/// Encodes an 8-bit grey image as PNG (no row filter: dark noisy frames compress best
/// unfiltered; fast deflate). The bytes depend only on the pixels.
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

/// A decoded grey image at the depth its file stores it: colour already reduced to
/// grey (at that depth), 16-bit samples not yet scaled to 8 bits.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Samples {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Pixels row by row.
    pub pixels: Pixels,
}

/// Grey samples at their stored depth.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Pixels {
    /// 8 bits per sample.
    Eight(Vec<u8>),
    /// 16 bits per sample (also cameras' 10-, 12- and 14-bit samples stored in 16 bits).
    Sixteen(Vec<u16>),
}

impl Samples {
    /// Bits per stored sample: 8 or 16.
    pub fn stored_bits(&self) -> u8 {
        match self.pixels {
            Pixels::Eight(_) => 8,
            Pixels::Sixteen(_) => 16,
        }
    }

    /// 8-bit grey; 16-bit samples are read as `sample_bits`-bit values (see
    /// [`scale_to_8`]). Errors name the first sample above `sample_bits` bits.
    pub fn into_gray(self, sample_bits: u8) -> Result<Gray, String> {
        let data = match self.pixels {
            Pixels::Eight(d) => d,
            Pixels::Sixteen(d) => scale_to_8(&d, sample_bits).map_err(|(k, v)| {
                let w = self.width.max(1) as usize;
                format!(
                    "the sample at x {}, y {} is {v}, more than {sample_bits} bits hold",
                    k % w,
                    k / w
                )
            })?,
        };
        Ok(Gray {
            width: self.width,
            height: self.height,
            data,
        })
    }
}

/// 16-bit samples that carry `bits` significant bits (10 to 16) to 8-bit grey:
/// 2^bits − 1 → 255, rounded. For 16 bits that is ×1/257, OpenCV's `convertTo`
/// arithmetic. A sample above 2^bits − 1 is an error: (its index, its value).
pub fn scale_to_8(samples: &[u16], bits: u8) -> Result<Vec<u8>, (usize, u16)> {
    if bits >= 16 {
        return Ok(samples
            .iter()
            .map(|&v| ((u32::from(v) + 128) / 257) as u8)
            .collect());
    }
    let max = (1u32 << bits.max(8)) - 1;
    samples
        .iter()
        .enumerate()
        .map(|(k, &v)| {
            let v32 = u32::from(v);
            if v32 > max {
                Err((k, v))
            } else {
                Ok(((v32 * 255 + max / 2) / max) as u8)
            }
        })
        .collect()
}

/// Decodes PNG, JPEG, TIFF, BMP or PNM bytes to 8-bit grey. Colour is reduced with
/// OpenCV's BT.601 weights, alpha dropped, 16-bit samples scaled by 1/257. Errors say
/// why: empty, corrupt or truncated, unsupported format or pixel type.
pub fn decode_gray(bytes: &[u8]) -> Result<Gray, String> {
    decode_samples(bytes)?.into_gray(16)
}

/// Decodes PNG, JPEG, TIFF, BMP or PNM bytes to grey at the depth the file stores (see
/// [`decode_gray`] for the conversions and errors).
pub fn decode_samples(bytes: &[u8]) -> Result<Samples, String> {
    if bytes.is_empty() {
        return Err("the file is empty".into());
    }
    if bytes.starts_with(PNG_MAGIC) {
        decode_png(bytes)
    } else {
        decode_other(bytes)
    }
}

/// The largest decoded image accepted (`image`'s default limit, applied to PNG too): a
/// corrupt or hostile header must get an error, not an allocation that aborts.
const MAX_DECODED_BYTES: usize = 512 << 20;

/// PNG through the `png` crate: palettes and sub-byte depths expanded, 16 bit kept so
/// that it is scaled exactly like the other formats.
fn decode_png(bytes: &[u8]) -> Result<Samples, String> {
    let mut dec = png::Decoder::new(Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec
        .read_info()
        .map_err(|e| format!("not a readable PNG ({e})"))?;
    let size = reader
        .output_buffer_size()
        .filter(|&s| s <= MAX_DECODED_BYTES)
        .ok_or_else(|| {
            let i = reader.info();
            format!(
                "the PNG declares {} × {} pixels, more than {} MiB decoded",
                i.width,
                i.height,
                MAX_DECODED_BYTES >> 20
            )
        })?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("not a readable PNG (corrupt or truncated: {e})"))?;
    buf.truncate(info.buffer_size());
    let channels = info.color_type.samples();
    let pixels = match info.bit_depth {
        png::BitDepth::Sixteen => {
            let samples: Vec<u16> = buf
                .chunks_exact(2)
                .map(|b| u16::from_be_bytes([b[0], b[1]]))
                .collect();
            Pixels::Sixteen(gray16(&samples, channels)?)
        }
        _ => Pixels::Eight(gray8(buf, channels)?),
    };
    Ok(Samples {
        width: info.width,
        height: info.height,
        pixels,
    })
}

/// JPEG, TIFF, BMP and PNM through `image`, whose default limits refuse a header that
/// declares more pixels than fit in 512 MiB before anything is allocated.
fn decode_other(bytes: &[u8]) -> Result<Samples, String> {
    let reader = image::ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| format!("{UNREADABLE}: {e})"))?;
    if reader.format().is_none() {
        return Err(format!("{UNREADABLE})"));
    }
    // The header's size, to say what is wrong when it is too large (the decoder's own
    // limit error says only "Memory limit exceeded"); reading it allocates nothing.
    let dims = image::ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .ok()
        .and_then(|r| r.into_dimensions().ok());
    if let Some((w, h)) = dims
        && u64::from(w) * u64::from(h) > MAX_DECODED_BYTES as u64
    {
        return Err(format!(
            "the image declares {w} × {h} pixels, more than {} MiB decoded",
            MAX_DECODED_BYTES >> 20
        ));
    }
    let img = reader.decode().map_err(|e| format!("{UNREADABLE}: {e})"))?;
    let (width, height) = (img.width(), img.height());
    use image::DynamicImage as D;
    let pixels = match img {
        D::ImageLuma8(b) => Pixels::Eight(b.into_raw()),
        D::ImageLumaA8(b) => Pixels::Eight(gray8(b.into_raw(), 2)?),
        D::ImageRgb8(b) => Pixels::Eight(gray8(b.into_raw(), 3)?),
        D::ImageRgba8(b) => Pixels::Eight(gray8(b.into_raw(), 4)?),
        D::ImageLuma16(b) => Pixels::Sixteen(b.into_raw()),
        D::ImageLumaA16(b) => Pixels::Sixteen(gray16(&b.into_raw(), 2)?),
        D::ImageRgb16(b) => Pixels::Sixteen(gray16(&b.into_raw(), 3)?),
        D::ImageRgba16(b) => Pixels::Sixteen(gray16(&b.into_raw(), 4)?),
        other => {
            return Err(format!(
                "unsupported pixel type {:?}: 8- and 16-bit images only",
                other.color()
            ));
        }
    };
    Ok(Samples {
        width,
        height,
        pixels,
    })
}

/// OpenCV's fixed-point RGB → grey (`cvtColor`, 14-bit weights of 0.299, 0.587, 0.114,
/// rounded); the weights sum to 2¹⁴, so grey stored as RGB comes back unchanged.
fn luminance(r: u32, g: u32, b: u32) -> u32 {
    (r * 4899 + g * 9617 + b * 1868 + (1 << 13)) >> 14
}

/// 8-bit samples with `channels` per pixel (grey, grey+alpha, RGB, RGBA) to grey.
fn gray8(samples: Vec<u8>, channels: usize) -> Result<Vec<u8>, String> {
    Ok(match channels {
        1 => samples,
        2 => samples.chunks_exact(2).map(|p| p[0]).collect(),
        3 | 4 => samples
            .chunks_exact(channels)
            .map(|p| luminance(p[0].into(), p[1].into(), p[2].into()) as u8)
            .collect(),
        n => return Err(format!("unsupported image with {n} channels")),
    })
}

/// 16-bit samples with `channels` per pixel to 16-bit grey (luminance at 16 bit: the
/// weights sum to 2¹⁴, so the result fits in 16 bits).
fn gray16(samples: &[u16], channels: usize) -> Result<Vec<u16>, String> {
    Ok(match channels {
        1 => samples.to_vec(),
        2 => samples.chunks_exact(2).map(|p| p[0]).collect(),
        3 | 4 => samples
            .chunks_exact(channels)
            .map(|p| luminance(p[0].into(), p[1].into(), p[2].into()) as u16)
            .collect(),
        n => return Err(format!("unsupported image with {n} channels")),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encode(img: image::DynamicImage, format: image::ImageFormat) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        img.write_to(&mut out, format).unwrap();
        out.into_inner()
    }

    /// CRC-32 (ISO-HDLC, as PNG chunks use), bit by bit.
    fn crc32(bytes: &[u8]) -> u32 {
        let mut c = 0xFFFF_FFFFu32;
        for &b in bytes {
            c ^= u32::from(b);
            for _ in 0..8 {
                c = if c & 1 == 1 {
                    (c >> 1) ^ 0xEDB8_8320
                } else {
                    c >> 1
                };
            }
        }
        !c
    }

    #[test]
    fn a_png_header_declaring_gigapixels_is_refused_not_allocated() {
        // A valid 1 × 1 PNG whose IHDR is rewritten to 60000 × 60000 (3.6 GB decoded).
        let mut png = encode_gray_png(&[7], 1, 1).unwrap();
        // Signature (8), IHDR length (4), "IHDR" (4), width and height, …, CRC.
        png[16..20].copy_from_slice(&60000u32.to_be_bytes());
        png[20..24].copy_from_slice(&60000u32.to_be_bytes());
        let crc = crc32(&png[12..29]);
        png[29..33].copy_from_slice(&crc.to_be_bytes());
        let e = decode_gray(&png).unwrap_err();
        assert!(e.contains("60000 × 60000 pixels, more than 512 MiB"), "{e}");
    }

    #[test]
    fn a_pnm_header_declaring_gigapixels_is_refused_with_its_size() {
        let e = decode_gray(b"P5\n100000 100000\n255\n\0\0").unwrap_err();
        assert!(
            e.contains("100000 × 100000 pixels, more than 512 MiB"),
            "{e}"
        );
    }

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
        assert!(
            decode_gray(b"garbage bytes")
                .unwrap_err()
                .starts_with(UNREADABLE)
        );
        let tiff = decode_gray(b"II*\0 this is not really a TIFF").unwrap_err();
        assert!(tiff.starts_with(UNREADABLE), "{tiff}");
    }

    #[test]
    fn lossless_formats_give_the_same_pixels() {
        let px: Vec<u8> = (0..40 * 30).map(|k| (k * 13 % 256) as u8).collect();
        let img = image::GrayImage::from_raw(40, 30, px.clone()).unwrap();
        for format in [
            image::ImageFormat::Png,
            image::ImageFormat::Tiff,
            image::ImageFormat::Bmp,
            image::ImageFormat::Pnm,
        ] {
            let bytes = encode(image::DynamicImage::ImageLuma8(img.clone()), format);
            let g = decode_gray(&bytes).unwrap_or_else(|e| panic!("{format:?}: {e}"));
            assert_eq!((g.width, g.height), (40, 30), "{format:?}");
            assert_eq!(g.data, px, "{format:?}");
        }
        // Grey stored as RGB comes back unchanged (the weights sum to one).
        let rgb = image::DynamicImage::ImageLuma8(img).to_rgb8();
        let g = decode_gray(&encode(rgb.into(), image::ImageFormat::Tiff)).unwrap();
        assert_eq!(g.data, px);
    }

    #[test]
    fn colour_and_16_bit_follow_opencv_arithmetic() {
        // Pure red, green, blue and a 16-bit ramp, against 0.299 R + 0.587 G + 0.114 B
        // and v / 257 computed here in floating point.
        let rgb = image::RgbImage::from_raw(3, 1, vec![255, 0, 0, 0, 255, 0, 0, 0, 255]).unwrap();
        let g = decode_gray(&encode(rgb.into(), image::ImageFormat::Png)).unwrap();
        let want: Vec<u8> = [0.299f64, 0.587, 0.114]
            .iter()
            .map(|w| (w * 255.0).round() as u8)
            .collect();
        assert_eq!(g.data, want);
        let ramp: Vec<u16> = (0..256).map(|k| (k * 257 + k % 200) as u16).collect();
        let img =
            image::ImageBuffer::<image::Luma<u16>, _>::from_raw(256, 1, ramp.clone()).unwrap();
        for format in [image::ImageFormat::Png, image::ImageFormat::Tiff] {
            let g = decode_gray(&encode(img.clone().into(), format)).unwrap();
            let want: Vec<u8> = ramp
                .iter()
                .map(|&v| (f64::from(v) / 257.0).round() as u8)
                .collect();
            assert_eq!(g.data, want, "{format:?}");
        }
    }

    #[test]
    fn jpeg_is_close_and_float_images_are_refused() {
        let px: Vec<u8> = (0..64 * 64).map(|k| ((k % 64) * 4) as u8).collect();
        let img = image::GrayImage::from_raw(64, 64, px.clone()).unwrap();
        let g = decode_gray(&encode(img.into(), image::ImageFormat::Jpeg)).unwrap();
        let worst = g
            .data
            .iter()
            .zip(&px)
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap();
        assert!(worst <= 8, "JPEG differs by {worst} grey levels");
        let float = image::Rgb32FImage::from_raw(2, 2, vec![0.5; 12]).unwrap();
        let err = decode_gray(&encode(float.into(), image::ImageFormat::Tiff)).unwrap_err();
        assert!(err.contains("unsupported pixel type"), "{err}");
    }

    #[test]
    fn sixteen_bit_samples_kept_and_scaled_by_their_significant_bits() {
        // A 12-bit ramp stored in 16 bits: kept as it is, scaled 4095 → 255 when read as
        // 12 bits (against floating point), refused above 12 bits.
        let ramp: Vec<u16> = (0..4096).step_by(13).map(|v| v as u16).collect();
        let n = ramp.len() as u32;
        let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(n, 1, ramp.clone()).unwrap();
        for format in [image::ImageFormat::Png, image::ImageFormat::Tiff] {
            let s = decode_samples(&encode(img.clone().into(), format)).unwrap();
            assert_eq!(s.stored_bits(), 16);
            assert_eq!(s.pixels, Pixels::Sixteen(ramp.clone()), "{format:?}");
            let g = s.clone().into_gray(12).unwrap();
            let want: Vec<u8> = ramp
                .iter()
                .map(|&v| (f64::from(v) * 255.0 / 4095.0).round() as u8)
                .collect();
            assert_eq!(g.data, want, "{format:?}");
            assert_eq!(*g.data.last().unwrap(), 255);
            // The same file read as 16 bits is dark (4095 → 16).
            assert_eq!(*s.into_gray(16).unwrap().data.last().unwrap(), 16);
        }
        let e = Samples {
            width: 3,
            height: 2,
            pixels: Pixels::Sixteen(vec![0, 0, 0, 0, 4096, 0]),
        }
        .into_gray(12)
        .unwrap_err();
        assert_eq!(e, "the sample at x 1, y 1 is 4096, more than 12 bits hold");
        // 16 bits: the same ×1/257 as decode_gray, over every value.
        let all: Vec<u16> = (0..=u16::MAX).collect();
        let via_bits = scale_to_8(&all, 16).unwrap();
        let via_float: Vec<u8> = all
            .iter()
            .map(|&v| (f64::from(v) / 257.0).round() as u8)
            .collect();
        assert_eq!(via_bits, via_float);
        // 10 and 14 bits against floating point, every value.
        for bits in [10u8, 14] {
            let max = (1u32 << bits) - 1;
            let vals: Vec<u16> = (0..=max as u16).collect();
            let got = scale_to_8(&vals, bits).unwrap();
            for (&v, &g) in vals.iter().zip(&got) {
                let want = (f64::from(v) * 255.0 / f64::from(max)).round() as u8;
                assert_eq!(g, want, "{bits} bits, value {v}");
            }
        }
        // 8-bit images are what they are, whatever `sample_bits` says.
        let eight = Samples {
            width: 2,
            height: 1,
            pixels: Pixels::Eight(vec![3, 250]),
        };
        assert_eq!(eight.into_gray(12).unwrap().data, vec![3, 250]);
    }
}
