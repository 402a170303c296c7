//! The particle's silhouettes along a track, cut once and kept: an artifact of type
//! `Silhouettes`, which `match.silhouettes` writes and `match.orientation` reads in
//! place of cutting them itself. Orientations that differ only downstream of the cut
//! (another bank resolution, another refinement) then share one cut: in a sweep over
//! the bank size, the images are decoded and thresholded once per track.
//!
//! The file is binary, so every number comes back to the bit: a magic and version, the
//! number of cameras cut per frame, then per frame its number, the tracked position the
//! grid was centred on, the silhouettes cut (in camera order, left first) and why the
//! next one could not be, if one could not. Moments are not stored; they are
//! recomputed from the masks, which gives the same bits.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use dragflow_engine::{Artifact, NodeContext, NodeError};

use super::observe::{ObserveParams, Observed, WorldCamera, observe};
use crate::frames::PairSource;
use crate::render::Mask;
use crate::render::descriptors::Moments;

/// Artifact type of the silhouettes cut along a track.
pub const SILHOUETTES: &str = "Silhouettes";
/// The file of a `Silhouettes` artifact.
pub const SILHOUETTES_FILE: &str = "silhouettes.bin";

/// First bytes of the file: a name and the format's version.
const MAGIC: &[u8; 8] = b"DFSILH\x00\x01";
/// Frame pairs decoded at once.
const CHUNK: usize = 16;
/// The camera names, in the order they are cut.
const CAMERAS: [&str; 2] = ["left", "right"];

/// What was cut in one frame of the track.
#[derive(Clone, Debug)]
pub struct FrameSilhouettes {
    /// The frame number.
    pub frame: i64,
    /// The tracked position the grids are centred on, m.
    pub position: Vector3<f64>,
    /// The silhouettes cut, in camera order (left, right) up to the first that could
    /// not be.
    pub sides: Vec<Observed>,
    /// Why the next camera's silhouette could not be cut, if one could not.
    pub error: Option<String>,
}

impl FrameSilhouettes {
    /// The first `cameras` silhouettes, or why they are not all there.
    pub fn into_first(mut self, cameras: usize) -> Result<Vec<Observed>, String> {
        if self.sides.len() < cameras {
            let cut = self.sides.len();
            return Err(self
                .error
                .unwrap_or_else(|| format!("only {cut} silhouette(s) were cut")));
        }
        self.sides.truncate(cameras);
        Ok(self.sides)
    }
}

/// A frame of a track that silhouettes are cut in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wanted {
    /// The frame number.
    pub frame: i64,
    /// Its row in the track.
    pub row: usize,
    /// The tracked position, m.
    pub position: Vector3<f64>,
}

/// The frames of a track the silhouettes are cut in: its valid frames with a finite
/// position, sorted by frame (of a frame listed twice, the last row).
pub fn track_frames(frames: &[i64], valid: &[bool], pos: &[Vector3<f64>]) -> Vec<Wanted> {
    let by_frame: std::collections::BTreeMap<i64, Wanted> = frames
        .iter()
        .zip(valid)
        .zip(pos)
        .enumerate()
        .filter(|(_, ((_, v), p))| **v && p.iter().all(|c| c.is_finite()))
        .map(|(row, ((f, _), p))| {
            (
                *f,
                Wanted {
                    frame: *f,
                    row,
                    position: *p,
                },
            )
        })
        .collect();
    by_frame.into_values().collect()
}

/// Cuts the silhouettes of the particle (circumscribed radius `radius_m`) in the first
/// `cameras` cameras at the `wanted` frames (sorted, as [`track_frames`] gives them),
/// decoding the frames chunk by chunk. A frame whose image cannot be read or holds no
/// silhouette says why; the others are cut. Progress is reported as frames read out
/// of `progress_total`.
#[allow(clippy::too_many_arguments)] // the cut's whole context; a struct would only rename it
pub fn cut(
    ctx: &NodeContext<'_>,
    source: &mut PairSource<'_>,
    cams: &[WorldCamera; 2],
    wanted: &[Wanted],
    radius_m: f64,
    params: &ObserveParams,
    cameras: usize,
    progress_total: u64,
) -> Vec<FrameSilhouettes> {
    let index: std::collections::BTreeMap<i64, Vector3<f64>> =
        wanted.iter().map(|w| (w.frame, w.position)).collect();
    let mut out = Vec::with_capacity(wanted.len());
    let count = source.count;
    let mut start = 0;
    while start < count {
        let pairs = source.read(ctx, start, CHUNK);
        let chunk: Vec<FrameSilhouettes> = pairs
            .into_par_iter()
            .enumerate()
            .filter_map(|(k, (l, r))| {
                let frame = (start + k) as i64;
                let position = *index.get(&frame)?;
                let mut cut = FrameSilhouettes {
                    frame,
                    position,
                    sides: Vec::with_capacity(cameras),
                    error: None,
                };
                for (side, img) in [l, r].into_iter().enumerate().take(cameras) {
                    let name = CAMERAS[side];
                    let seen = img
                        .map_err(|e| format!("{name} image: {e}"))
                        .and_then(|img| {
                            observe(&img, &cams[side], &position, radius_m, params, name)
                        });
                    match seen {
                        Ok(o) => cut.sides.push(o),
                        Err(e) => {
                            cut.error = Some(e);
                            break;
                        }
                    }
                }
                Some(cut)
            })
            .collect();
        out.extend(chunk);
        start += CHUNK;
        ctx.progress(start.min(count) as u64, progress_total, "frames observed");
    }
    out
}

/// The file's bytes for silhouettes cut in `cameras` cameras.
pub fn encode(cameras: usize, frames: &[FrameSilhouettes]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&(cameras as u32).to_le_bytes());
    b.extend_from_slice(&(frames.len() as u64).to_le_bytes());
    let f64s = |b: &mut Vec<u8>, v: &[f64]| {
        for x in v {
            b.extend_from_slice(&x.to_le_bytes());
        }
    };
    let mask = |b: &mut Vec<u8>, m: &Mask| {
        b.extend_from_slice(&(m.width as u32).to_le_bytes());
        b.extend_from_slice(&(m.height as u32).to_le_bytes());
        b.extend_from_slice(&m.to_bytes());
    };
    for f in frames {
        b.extend_from_slice(&f.frame.to_le_bytes());
        f64s(&mut b, f.position.as_slice());
        b.push(f.sides.len() as u8);
        for o in &f.sides {
            // Column-major, as nalgebra stores it.
            f64s(&mut b, o.world_to_ray.as_slice());
            f64s(
                &mut b,
                &[o.distance_m, o.spacing_m, o.coarse_spacing_m, o.threshold],
            );
            for m in [&o.mask, &o.coarse, &o.raw] {
                mask(&mut b, m);
            }
        }
        match &f.error {
            Some(e) => {
                b.push(1);
                b.extend_from_slice(&(e.len() as u32).to_le_bytes());
                b.extend_from_slice(e.as_bytes());
            }
            None => b.push(0),
        }
    }
    b
}

/// Reads the bytes of a file in order, every length checked against what is left.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or_else(|| format!("the file ends inside {what} (byte {})", self.at))?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N, what)?);
        Ok(a)
    }

    fn u8(&mut self, what: &str) -> Result<u8, String> {
        Ok(self.array::<1>(what)?[0])
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }

    fn f64s<const N: usize>(&mut self, what: &str) -> Result<[f64; N], String> {
        let mut v = [0.0; N];
        for x in &mut v {
            *x = f64::from_le_bytes(self.array(what)?);
        }
        Ok(v)
    }

    fn mask(&mut self, what: &str) -> Result<Mask, String> {
        let (w, h) = (self.u32(what)? as usize, self.u32(what)? as usize);
        // An empty side would let the other be any length, and a scan of the mask walk
        // it: every grid holds a sample.
        if w == 0 || h == 0 {
            return Err(format!("{what}: a mask of {w} × {h} samples"));
        }
        let bytes = w
            .checked_mul(h)
            .map(|n| n.div_ceil(64) * 8)
            .filter(|&n| n <= self.bytes.len() - self.at)
            .ok_or_else(|| {
                format!("{what} of {w} × {h} samples is larger than the rest of the file")
            })?;
        let data = self.take(bytes, what)?;
        let mask = Mask::from_bytes(w, h, data)
            .ok_or_else(|| format!("{what}: its words do not fit {w} × {h}"))?;
        // Bits past the last sample would be counted as silhouette.
        let used = w * h % 64;
        if used != 0 && data.len() >= 8 {
            let last = u64::from_le_bytes(data[data.len() - 8..].try_into().unwrap_or([0; 8]));
            if last >> used != 0 {
                return Err(format!("{what}: samples are set past its {w} × {h}"));
            }
        }
        Ok(mask)
    }
}

/// The silhouettes of a file written by [`encode`], and the number of cameras they
/// were cut in.
pub fn decode(bytes: &[u8]) -> Result<(usize, Vec<FrameSilhouettes>), String> {
    let mut r = Reader { bytes, at: 0 };
    if r.take(MAGIC.len(), "the header")? != MAGIC {
        return Err("not a silhouettes file of this version".into());
    }
    let cameras = r.u32("the header")? as usize;
    if !(1..=2).contains(&cameras) {
        return Err(format!("it says {cameras} cameras were cut (1 or 2)"));
    }
    let n = r.u64("the header")?;
    let mut frames: Vec<FrameSilhouettes> = Vec::new();
    for k in 0..n {
        let what = format!("frame entry {k}");
        let frame = i64::from_le_bytes(r.array(&what)?);
        let position = Vector3::from(r.f64s::<3>(&what)?);
        let cut = r.u8(&what)? as usize;
        if cut > cameras {
            return Err(format!("{what}: {cut} silhouettes of {cameras} cameras"));
        }
        let mut sides = Vec::with_capacity(cut);
        for camera in &CAMERAS[..cut] {
            let what = format!("frame {frame}, {camera} camera");
            let m = r.f64s::<9>(&what)?;
            let [distance_m, spacing_m, coarse_spacing_m, threshold] = r.f64s::<4>(&what)?;
            let mask = r.mask(&what)?;
            let coarse = r.mask(&what)?;
            let raw = r.mask(&what)?;
            sides.push(Observed {
                world_to_ray: Matrix3::from_column_slice(&m),
                distance_m,
                spacing_m,
                moments: Moments::of_mask(&mask),
                mask,
                coarse_moments: Moments::of_mask(&coarse),
                coarse,
                coarse_spacing_m,
                raw,
                threshold,
            });
        }
        let error = match r.u8(&what)? {
            0 => None,
            1 => {
                let len = r.u32(&what)? as usize;
                let text = r.take(len, &what)?;
                Some(
                    String::from_utf8(text.to_vec())
                        .map_err(|_| format!("{what}: its reason is not UTF-8"))?,
                )
            }
            b => {
                return Err(format!(
                    "{what}: byte {b} where 0 or 1 (a reason follows) belongs"
                ));
            }
        };
        if sides.len() < cameras && error.is_none() {
            return Err(format!(
                "frame {frame}: {} of {cameras} silhouettes and no reason",
                sides.len()
            ));
        }
        if let Some(p) = frames.last()
            && p.frame >= frame
        {
            return Err(format!(
                "frame {frame} comes after frame {} (frames are sorted)",
                p.frame
            ));
        }
        frames.push(FrameSilhouettes {
            frame,
            position,
            sides,
            error,
        });
    }
    if r.at != bytes.len() {
        return Err(format!(
            "{} bytes follow the last frame",
            bytes.len() - r.at
        ));
    }
    Ok((cameras, frames))
}

/// The silhouettes of a `Silhouettes` input, checked to be cut along the `wanted`
/// frames and positions of this track in at least `cameras` cameras.
pub fn load(
    ctx: &NodeContext<'_>,
    a: &Artifact,
    wanted: &[Wanted],
    cameras: usize,
) -> Result<Vec<FrameSilhouettes>, NodeError> {
    let fail = |e: String| NodeError::new(format!("{SILHOUETTES_FILE}: {e}"));
    let (cut, frames) = decode(&ctx.read_file(a, SILHOUETTES_FILE)?).map_err(fail)?;
    if cut < cameras {
        return Err(fail(format!(
            "cut in {cut} camera(s), and this method needs {cameras}"
        )));
    }
    let same = frames.len() == wanted.len()
        && frames.iter().zip(wanted).all(|(f, w)| {
            f.frame == w.frame
                && f.position
                    .iter()
                    .zip(w.position.iter())
                    .all(|(a, b)| a.to_bits() == b.to_bits())
        });
    if !same {
        let first = frames
            .iter()
            .zip(wanted)
            .position(|(f, w)| (f.frame, f.position) != (w.frame, w.position))
            .unwrap_or(frames.len().min(wanted.len()));
        return Err(fail(format!(
            "cut along another track: {} frames against the track's {} valid ones, the first difference at entry {first} \
             (connect the silhouettes cut along this `track`)",
            frames.len(),
            wanted.len()
        )));
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_random::Lcg;

    fn random_mask(rng: &mut Lcg, w: usize, h: usize) -> Mask {
        let mut m = Mask::new(w, h);
        for j in 0..h {
            for i in 0..w {
                if rng.uniform() < 0.4 {
                    m.set(i, j);
                }
            }
        }
        m
    }

    fn observed(rng: &mut Lcg) -> Observed {
        let (mask, coarse, raw) = (
            random_mask(rng, 37, 37),
            random_mask(rng, 9, 9),
            random_mask(rng, 13, 11),
        );
        Observed {
            world_to_ray: Matrix3::from_fn(|i, j| rng.uniform() - 0.5 + (i * 3 + j) as f64 * 1e-17),
            distance_m: 1.0 + rng.uniform(),
            spacing_m: rng.uniform() * 1e-4,
            moments: Moments::of_mask(&mask),
            mask,
            coarse_moments: Moments::of_mask(&coarse),
            coarse,
            coarse_spacing_m: rng.uniform() * 4e-4,
            raw,
            threshold: 40.0 + rng.uniform(),
        }
    }

    fn sample() -> Vec<FrameSilhouettes> {
        let mut rng = Lcg(5);
        (0..5)
            .map(|k| FrameSilhouettes {
                frame: 3 + 2 * k,
                position: Vector3::new(rng.uniform(), -rng.uniform(), 0.1 / 3.0),
                sides: (0..[2, 2, 1, 0, 2][k as usize])
                    .map(|_| observed(&mut rng))
                    .collect(),
                error: [
                    None,
                    None,
                    Some("no silhouette near the tracked position in the right image"),
                    Some("left image: truncated PNG"),
                    None,
                ][k as usize]
                    .map(String::from),
            })
            .collect()
    }

    fn same_observed(a: &Observed, b: &Observed) -> bool {
        let bits = |m: &Matrix3<f64>| m.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        bits(&a.world_to_ray) == bits(&b.world_to_ray)
            && [a.distance_m, a.spacing_m, a.coarse_spacing_m, a.threshold]
                .iter()
                .zip([b.distance_m, b.spacing_m, b.coarse_spacing_m, b.threshold])
                .all(|(x, y)| x.to_bits() == y.to_bits())
            && a.mask == b.mask
            && a.coarse == b.coarse
            && a.raw == b.raw
            && format!("{:?}{:?}", a.moments, a.coarse_moments)
                == format!("{:?}{:?}", b.moments, b.coarse_moments)
    }

    #[test]
    fn silhouettes_come_back_to_the_bit() {
        let frames = sample();
        let bytes = encode(2, &frames);
        let (cameras, back) = decode(&bytes).unwrap();
        assert_eq!(cameras, 2);
        assert_eq!(back.len(), frames.len());
        for (a, b) in frames.iter().zip(&back) {
            assert_eq!(
                (a.frame, a.position, &a.error),
                (b.frame, b.position, &b.error)
            );
            assert_eq!(a.sides.len(), b.sides.len());
            assert!(
                a.sides
                    .iter()
                    .zip(&b.sides)
                    .all(|(x, y)| same_observed(x, y))
            );
        }
        // The same bytes again: the format has one spelling.
        assert_eq!(encode(2, &back), bytes);
        let first = |k: usize, n: usize| back[k].clone().into_first(n).map(|s| s.len());
        assert_eq!(first(2, 1), Ok(1));
        assert_eq!(
            first(2, 2),
            Err("no silhouette near the tracked position in the right image".into())
        );
        assert_eq!(first(3, 1), Err("left image: truncated PNG".into()));
        assert_eq!(first(0, 1), Ok(1));
    }

    #[test]
    fn every_cut_of_the_file_fails_with_a_reason() {
        let bytes = encode(2, &sample());
        for n in 0..bytes.len() {
            let e = decode(&bytes[..n]).err().unwrap_or_default();
            assert!(!e.is_empty(), "{n} of {} bytes were accepted", bytes.len());
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert_eq!(
            decode(&longer).err(),
            Some("1 bytes follow the last frame".into())
        );
        // A huge mask size fails before anything is allocated.
        let mut huge = encode(2, &sample()[..1]);
        let at = MAGIC.len() + 4 + 8 + 8 + 24 + 1 + 13 * 8;
        huge[at..at + 8].copy_from_slice(&[0xff; 8]);
        let e = decode(&huge).err().unwrap_or_default();
        assert!(e.contains("larger than the rest of the file"), "{e}");
        // A bit past the last sample of a mask is refused (frame 3's left fine grid is
        // 37 × 37: 1369 samples, 22 words, 25 bits past them).
        let mut stray = encode(2, &sample()[..1]);
        let end = MAGIC.len() + 4 + 8 + 8 + 24 + 1 + 13 * 8 + 8 + 22 * 8;
        stray[end - 1] |= 0x80;
        let e = decode(&stray).err().unwrap_or_default();
        assert!(e.contains("samples are set past its 37 × 37"), "{e}");
        // A mask with an empty side is refused (its other side could be 2³² − 1 rows).
        let mut empty = encode(2, &sample()[..1]);
        let at = MAGIC.len() + 4 + 8 + 8 + 24 + 1 + 13 * 8;
        empty[at..at + 8].copy_from_slice(&[0, 0, 0, 0, 0xff, 0xff, 0xff, 0xff]);
        let e = decode(&empty).err().unwrap_or_default();
        assert!(e.contains("a mask of 0 × 4294967295 samples"), "{e}");
        // Unsorted frames and a count beyond the cameras are refused.
        let mut frames = sample();
        frames.swap(0, 1);
        assert!(
            decode(&encode(2, &frames))
                .err()
                .unwrap_or_default()
                .contains("comes after")
        );
        assert!(
            decode(&encode(1, &sample()))
                .err()
                .unwrap_or_default()
                .contains("2 silhouettes of 1 cameras")
        );
    }

    #[test]
    fn the_frames_cut_are_the_valid_finite_ones_in_order() {
        let p = |x: f64| Vector3::new(x, 0.0, 1.0);
        let w = track_frames(
            &[4, 2, 3, 5, 6, 4],
            &[true, true, false, true, true, true],
            &[p(4.0), p(2.0), p(3.0), p(f64::NAN), p(6.0), p(4.5)],
        );
        let at = |frame: i64, row: usize, x: f64| Wanted {
            frame,
            row,
            position: p(x),
        };
        assert_eq!(w, vec![at(2, 1, 2.0), at(4, 5, 4.5), at(6, 4, 6.0)]);
    }
}
