//! The particle's silhouettes along a track, cut once and kept: an artifact of type
//! `Silhouettes`, which `match.silhouettes` writes and `match.orientation` reads in
//! place of cutting them itself. Orientations that differ only downstream of the cut
//! (another bank resolution, another refinement) then share one cut: in a sweep over
//! the bank size, the images are decoded and thresholded once per track.
//!
//! The file is binary, so every number comes back to the bit. A header says what the cut
//! was made with: the number of cameras cut per frame, the particle's radius that sized
//! the search, the hash of the calibration file and the cut's parameters, so that
//! `match.orientation` can refuse silhouettes cut for another mesh or calibration. Then
//! per frame: its number, the tracked position the grid was centred on, the silhouettes
//! cut (in camera order, left first) and why the next one could not be, if one could not.
//! Moments are not stored; they are recomputed from the masks, which gives the same bits.
//! Everything read is checked to be what a cut can write (finite geometry, square grids
//! `supersample` times finer than the coarse one, bounded sizes), so no later step works
//! on what no camera could have seen.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use dragflow_engine::{Artifact, NodeContext, NodeError};

use super::observe::{ObserveParams, Observed, WorldCamera, observe};
use super::silhouettes_kind::CutParams;
use crate::frames::PairSource;
use crate::render::Mask;

/// Artifact type of the silhouettes cut along a track.
pub const SILHOUETTES: &str = "Silhouettes";
/// The file of a `Silhouettes` artifact.
pub const SILHOUETTES_FILE: &str = "silhouettes.bin";

/// First bytes of the file: a name and the format's version.
const MAGIC: &[u8; 8] = b"DFSILH\x00\x02";
/// Most samples of a fine or coarse grid (8192²): a particle many times the size of any
/// camera image.
const MAX_GRID_SAMPLES: usize = 1 << 26;
/// Most samples of a raw crop (5792²): larger than any high-speed camera's image.
const MAX_RAW_SAMPLES: usize = 1 << 25;
/// Frame pairs decoded at once.
const CHUNK: usize = 16;
/// The camera names, in the order they are cut.
const CAMERAS: [&str; 2] = ["left", "right"];

/// What a cut was made with.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    /// Cameras cut per frame (1: the left; 2: left and right).
    pub cameras: usize,
    /// The particle's circumscribed radius that sized the search, m.
    pub radius_m: f64,
    /// blake3 of the calibration file the cameras came from.
    pub calibration: [u8; 32],
    /// The cut's parameters.
    pub cut: CutParams,
}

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
/// decoding the frames chunk by chunk: one entry per wanted frame, in their order. A
/// frame whose image cannot be read, holds no silhouette or is not among the frames says
/// why; the others are cut. Progress is reported as frames read out of `progress_total`.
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
    // A track frame the frames do not hold keeps why it has no silhouette.
    for w in wanted {
        if w.frame < 0 || w.frame as u64 >= count as u64 {
            out.push(FrameSilhouettes {
                frame: w.frame,
                position: w.position,
                sides: Vec::new(),
                error: Some(format!("frame {} is not among the {count} frames", w.frame)),
            });
        }
    }
    out.sort_by_key(|f| f.frame);
    out
}

/// The file's bytes for silhouettes cut as `header` says.
pub fn encode(header: &Header, frames: &[FrameSilhouettes]) -> Vec<u8> {
    let mut b = Vec::new();
    let f64s = |b: &mut Vec<u8>, v: &[f64]| {
        for x in v {
            b.extend_from_slice(&x.to_le_bytes());
        }
    };
    let text = |b: &mut Vec<u8>, t: &str| {
        b.extend_from_slice(&(t.len() as u32).to_le_bytes());
        b.extend_from_slice(t.as_bytes());
    };
    let mask = |b: &mut Vec<u8>, m: &Mask| {
        b.extend_from_slice(&(m.width as u32).to_le_bytes());
        b.extend_from_slice(&(m.height as u32).to_le_bytes());
        b.extend_from_slice(&m.to_bytes());
    };
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&(header.cameras as u32).to_le_bytes());
    f64s(&mut b, &[header.radius_m]);
    b.extend_from_slice(&header.calibration);
    let c = &header.cut;
    f64s(&mut b, &[c.threshold]);
    text(&mut b, &c.threshold_method);
    b.extend_from_slice(&(c.supersample as u32).to_le_bytes());
    f64s(&mut b, &[c.min_area_px, c.edge_level]);
    b.extend_from_slice(&(frames.len() as u64).to_le_bytes());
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
                text(&mut b, e);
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

    fn text(&mut self, what: &str) -> Result<String, String> {
        let len = self.u32(what)? as usize;
        let bytes = self.take(len, what)?;
        String::from_utf8(bytes.to_vec()).map_err(|_| format!("{what}: its text is not UTF-8"))
    }

    /// A mask of at most `max` samples.
    fn mask(&mut self, what: &str, max: usize) -> Result<Mask, String> {
        let (w, h) = (self.u32(what)? as usize, self.u32(what)? as usize);
        // An empty side would let the other be any length, and a scan of the mask walk
        // it: every grid holds a sample.
        if w == 0 || h == 0 {
            return Err(format!("{what}: a mask of {w} × {h} samples"));
        }
        if w.saturating_mul(h) > max {
            return Err(format!(
                "{what}: a mask of {w} × {h} samples, more than {max}"
            ));
        }
        let bytes = (w * h).div_ceil(64) * 8;
        if bytes > self.bytes.len() - self.at {
            return Err(format!(
                "{what} of {w} × {h} samples is larger than the rest of the file"
            ));
        }
        let data = self.take(bytes, what)?;
        let mask = Mask::from_bytes(w, h, data)
            .ok_or_else(|| format!("{what}: its words do not fit {w} × {h}"))?;
        // Bits past the last sample would be counted as silhouette.
        let used = w * h % 64;
        if let Some(last) = data.last_chunk::<8>()
            && used != 0
            && u64::from_le_bytes(*last) >> used != 0
        {
            return Err(format!("{what}: samples are set past its {w} × {h}"));
        }
        Ok(mask)
    }
}

/// The header of a file, checked.
fn read_header(r: &mut Reader<'_>) -> Result<Header, String> {
    let what = "the header";
    if r.take(MAGIC.len(), what)? != MAGIC {
        return Err("not a silhouettes file of this version".into());
    }
    let cameras = r.u32(what)? as usize;
    if !(1..=2).contains(&cameras) {
        return Err(format!("it says {cameras} cameras were cut (1 or 2)"));
    }
    let [radius_m] = r.f64s::<1>(what)?;
    let calibration = r.array::<32>(what)?;
    let [threshold] = r.f64s::<1>(what)?;
    let threshold_method = r.text(what)?;
    let supersample = r.u32(what)? as usize;
    let [min_area_px, edge_level] = r.f64s::<2>(what)?;
    if !(radius_m.is_finite() && radius_m > 0.0) {
        return Err(format!("the particle's radius is {radius_m} m"));
    }
    if !(1..=16).contains(&supersample) {
        return Err(format!("supersample {supersample} (1 to 16)"));
    }
    if ![threshold, min_area_px, edge_level]
        .iter()
        .all(|v| v.is_finite())
    {
        return Err("a cut parameter is not finite".into());
    }
    Ok(Header {
        cameras,
        radius_m,
        calibration,
        cut: CutParams {
            threshold,
            threshold_method,
            supersample,
            min_area_px,
            edge_level,
        },
    })
}

/// One camera's silhouette, checked to be what [`observe`] can give: finite geometry, a
/// rotation for the ray frame, square grids with the fine one `supersample` times finer.
fn read_observed(r: &mut Reader<'_>, what: &str, supersample: usize) -> Result<Observed, String> {
    let m = r.f64s::<9>(what)?;
    let [distance_m, spacing_m, coarse_spacing_m, threshold] = r.f64s::<4>(what)?;
    let mask = r.mask(what, MAX_GRID_SAMPLES)?;
    let coarse = r.mask(what, MAX_GRID_SAMPLES)?;
    let raw = r.mask(what, MAX_RAW_SAMPLES)?;
    let world_to_ray = Matrix3::from_column_slice(&m);
    let orthonormal =
        (world_to_ray * world_to_ray.transpose() - Matrix3::identity()).amax() <= 1e-9;
    if !(m.iter().all(|v| v.is_finite()) && orthonormal) {
        return Err(format!("{what}: the ray frame is not a rotation"));
    }
    if !([distance_m, coarse_spacing_m]
        .iter()
        .all(|v| v.is_finite() && *v > 0.0)
        && threshold.is_finite())
    {
        return Err(format!(
            "{what}: distance {distance_m} m, spacing {coarse_spacing_m} m, threshold {threshold}"
        ));
    }
    if spacing_m.to_bits() != (coarse_spacing_m / supersample as f64).to_bits() {
        return Err(format!(
            "{what}: the fine spacing {spacing_m} m is not 1/{supersample} of the coarse {coarse_spacing_m} m"
        ));
    }
    if mask.width != mask.height
        || coarse.width != coarse.height
        || mask.width != coarse.width * supersample
    {
        return Err(format!(
            "{what}: grids of {} × {} and {} × {} samples, where square ones {supersample} times finer belong",
            mask.width, mask.height, coarse.width, coarse.height
        ));
    }
    Ok(Observed::new(
        world_to_ray,
        distance_m,
        coarse_spacing_m,
        supersample,
        [mask, coarse, raw],
        threshold,
    ))
}

/// The header and silhouettes of a file written by [`encode`].
pub fn decode(bytes: &[u8]) -> Result<(Header, Vec<FrameSilhouettes>), String> {
    let mut r = Reader { bytes, at: 0 };
    let header = read_header(&mut r)?;
    let cameras = header.cameras;
    let n = r.u64("the header")?;
    let mut frames: Vec<FrameSilhouettes> = Vec::new();
    for k in 0..n {
        let what = format!("frame entry {k}");
        let frame = i64::from_le_bytes(r.array(&what)?);
        let position = Vector3::from(r.f64s::<3>(&what)?);
        if !position.iter().all(|c| c.is_finite()) {
            return Err(format!("frame {frame}: the tracked position is not finite"));
        }
        let cut = r.u8(&what)? as usize;
        if cut > cameras {
            return Err(format!("{what}: {cut} silhouettes of {cameras} cameras"));
        }
        let mut sides = Vec::with_capacity(cut);
        for camera in &CAMERAS[..cut] {
            let what = format!("frame {frame}, {camera} camera");
            sides.push(read_observed(&mut r, &what, header.cut.supersample)?);
        }
        let error = match r.u8(&what)? {
            0 => None,
            1 => Some(r.text(&what)?),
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
    Ok((header, frames))
}

/// What the reader of a cut expects of it.
pub struct Expected<'a> {
    /// The track's valid frames, as [`track_frames`] gives them.
    pub wanted: &'a [Wanted],
    /// Cameras needed.
    pub cameras: usize,
    /// The radius of the reader's mesh, m.
    pub radius_m: f64,
    /// blake3 of the reader's calibration file.
    pub calibration: [u8; 32],
    /// The reader's own cut parameters: the cut's, or the defaults (left unset).
    pub cut: &'a CutParams,
    /// The cut parameters' defaults.
    pub defaults: &'a CutParams,
}

/// The silhouettes of a `Silhouettes` input, checked to be cut along the frames and
/// positions of this track, for the same mesh and calibration, in enough cameras, with
/// the reader's cut parameters unless the reader left them at their defaults.
pub fn load(
    ctx: &NodeContext<'_>,
    a: &Artifact,
    expected: &Expected<'_>,
) -> Result<Vec<FrameSilhouettes>, NodeError> {
    let fail = |e: String| NodeError::new(format!("{SILHOUETTES_FILE}: {e}"));
    let (header, frames) = decode(&ctx.read_file(a, SILHOUETTES_FILE)?).map_err(fail)?;
    if header.cameras < expected.cameras {
        return Err(fail(format!(
            "cut in {} camera(s), and this method needs {}",
            header.cameras, expected.cameras
        )));
    }
    if header.radius_m.to_bits() != expected.radius_m.to_bits() {
        return Err(fail(format!(
            "cut for a particle of radius {} m, and `mesh` has {} m: connect the silhouettes cut with this mesh",
            header.radius_m, expected.radius_m
        )));
    }
    if header.calibration != expected.calibration {
        return Err(fail(
            "cut with another calibration than `calibration`: connect the silhouettes cut with this calibration".into(),
        ));
    }
    if expected.cut != &header.cut && expected.cut != expected.defaults {
        return Err(fail(format!(
            "cut with {:?}, and this node sets {:?}: set the cut's parameters on the node that cuts",
            header.cut, expected.cut
        )));
    }
    let same = |f: &FrameSilhouettes, w: &Wanted| {
        f.frame == w.frame
            && f.position
                .iter()
                .zip(w.position.iter())
                .all(|(a, b)| a.to_bits() == b.to_bits())
    };
    let wanted = expected.wanted;
    if frames.len() != wanted.len() || !frames.iter().zip(wanted).all(|(f, w)| same(f, w)) {
        let first = frames
            .iter()
            .zip(wanted)
            .position(|(f, w)| !same(f, w))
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
    use dragflow_geometry::test_random::Lcg;
    use nalgebra::UnitQuaternion;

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

    /// A silhouette as `observe` shapes it: supersample 4, a 9 × 9 coarse grid.
    fn observed(rng: &mut Lcg) -> Observed {
        let (mask, coarse, raw) = (
            random_mask(rng, 36, 36),
            random_mask(rng, 9, 9),
            random_mask(rng, 13, 11),
        );
        let q = UnitQuaternion::from_euler_angles(
            rng.uniform() * 3.0,
            rng.uniform(),
            rng.uniform() * 6.0,
        );
        let coarse_spacing_m = 1e-4 + rng.uniform() * 4e-4;
        Observed::new(
            *q.to_rotation_matrix().matrix(),
            1.0 + rng.uniform(),
            coarse_spacing_m,
            4,
            [mask, coarse, raw],
            40.0 + rng.uniform(),
        )
    }

    fn header(cameras: usize) -> Header {
        Header {
            cameras,
            radius_m: 0.0123,
            calibration: [7; 32],
            cut: CutParams {
                threshold: 40.0,
                threshold_method: "fixed".into(),
                supersample: 4,
                min_area_px: 3.0,
                edge_level: 0.3,
            },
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

    /// Where frame 0's first side starts: after the header, the frame count, the frame
    /// number, its position and its count of sides.
    fn first_side() -> usize {
        encode(&header(2), &[]).len() + 8 + 24 + 1
    }

    /// The file of the first frame alone, with `change` made to its bytes.
    fn changed(change: impl Fn(&mut Vec<u8>)) -> String {
        let mut b = encode(&header(2), &sample()[..1]);
        change(&mut b);
        decode(&b).err().unwrap_or_default()
    }

    #[test]
    fn silhouettes_come_back_to_the_bit() {
        let frames = sample();
        let bytes = encode(&header(2), &frames);
        let (head, back) = decode(&bytes).unwrap();
        assert_eq!(head, header(2));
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
        assert_eq!(encode(&head, &back), bytes);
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
        let bytes = encode(&header(2), &sample());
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
        // The fine grid's size is at first_side() + 13 doubles.
        let at = first_side() + 13 * 8;
        let size = |w: u32, h: u32| {
            move |b: &mut Vec<u8>| {
                b[at..at + 4].copy_from_slice(&w.to_le_bytes());
                b[at + 4..at + 8].copy_from_slice(&h.to_le_bytes());
            }
        };
        // A huge mask fails before anything is allocated; an empty side too (its other
        // side could be 2³² − 1 rows).
        let e = changed(size(u32::MAX, u32::MAX));
        assert!(e.contains("more than 67108864"), "{e}");
        let e = changed(size(0, u32::MAX));
        assert!(e.contains("a mask of 0 × 4294967295 samples"), "{e}");
        // A bit past the last sample: the 36 × 36 grid holds 1296 samples in 21 words,
        // 48 bits of the last unused.
        let e = changed(|b| b[at + 8 + 21 * 8 - 1] |= 0x80);
        assert!(e.contains("samples are set past its 36 × 36"), "{e}");
        // Unsorted frames and a count beyond the cameras are refused.
        let mut frames = sample();
        frames.swap(0, 1);
        let e = decode(&encode(&header(2), &frames))
            .err()
            .unwrap_or_default();
        assert!(e.contains("comes after"), "{e}");
        let e = decode(&encode(&header(1), &sample()))
            .err()
            .unwrap_or_default();
        assert!(e.contains("2 silhouettes of 1 cameras"), "{e}");
    }

    #[test]
    fn only_what_a_cut_can_write_is_read() {
        let at = first_side();
        let double = |k: usize, v: f64| {
            move |b: &mut Vec<u8>| b[at + 8 * k..at + 8 * k + 8].copy_from_slice(&v.to_le_bytes())
        };
        // A ray frame that is not a rotation (NaN, or stretched).
        let e = changed(double(4, f64::NAN));
        assert!(e.contains("the ray frame is not a rotation"), "{e}");
        let e = changed(double(0, 1.5));
        assert!(e.contains("the ray frame is not a rotation"), "{e}");
        // Distance, spacings and threshold.
        let e = changed(double(9, -1.0));
        assert!(e.contains("distance -1 m"), "{e}");
        let e = changed(double(10, 1e-5));
        assert!(e.contains("is not 1/4 of the coarse"), "{e}");
        let e = changed(double(12, f64::INFINITY));
        assert!(e.contains("threshold inf"), "{e}");
        // A fine grid that is not 4 times the coarse one.
        let mut frames = sample();
        frames[0].sides[0].mask = Mask::new(32, 32);
        let e = decode(&encode(&header(2), &frames[..1]))
            .err()
            .unwrap_or_default();
        assert!(e.contains("grids of 32 × 32 and 9 × 9 samples"), "{e}");
        // The header's own numbers.
        let mut h = header(2);
        h.radius_m = 0.0;
        assert!(
            decode(&encode(&h, &[]))
                .err()
                .unwrap_or_default()
                .contains("radius is 0 m")
        );
        let mut h = header(2);
        h.cut.supersample = 17;
        assert!(
            decode(&encode(&h, &[]))
                .err()
                .unwrap_or_default()
                .contains("supersample 17")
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
