//! Dense point clouds in PLY, as COLMAP's `stereo_fusion` writes `fused.ply`.
//!
//! The reader takes any PLY 1.0 file the shared reader (`crate::ply`) takes (ASCII,
//! binary little or big endian, LF or CRLF header) with a `vertex` element: it keeps
//! `x y z`, `nx ny nz` and `red green blue` (or `diffuse_red`..., or `r g b`) of any
//! scalar type and skips every other property and element, lists included, so meshes
//! read too. The writer writes exactly what
//! COLMAP writes: binary little endian, `float` position and normal, `uchar` colour,
//! leaving out the normals or colours the cloud does not have, as COLMAP does.

use crate::sfm::error::ColmapError;
use dragflow_geometry::ply::{
    Body, BodyError, Element, Format, Header, HeaderError, Place, PointLayout, Record,
};

/// A dense point cloud: positions, with normals and colours if the file has them.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct DenseCloud {
    /// Point positions.
    pub positions: Vec<[f64; 3]>,
    /// One normal per position, if present.
    pub normals: Option<Vec<[f64; 3]>>,
    /// One colour per position, if present.
    pub colors: Option<Vec<[u8; 3]>>,
}

impl DenseCloud {
    /// How many points the cloud holds.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the cloud holds no point.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
}

/// Parses a PLY file through the shared reader (`crate::ply`); `origin` names it in
/// errors, which give header and ASCII body lines, or byte offsets in a binary body.
/// Elements before the vertices are skipped, elements after them never looked at.
pub fn parse_ply(bytes: &[u8], origin: &str) -> Result<DenseCloud, ColmapError> {
    let header = Header::parse(bytes).map_err(|e| header_error(&e, origin))?;
    let layout = PointLayout::find(&header).map_err(|m| ColmapError::in_file(origin, m))?;
    let mut body = Body::new(bytes, &header);
    let format = header.format;
    for element in &header.elements[..layout.element] {
        body.skip(element)
            .map_err(|e| body_error(&e, format, origin))?;
    }
    let vertex = &header.elements[layout.element];
    if body.check_room(vertex).is_err() {
        // Say how many vertices the file does hold: skipping (which allocates nothing)
        // finds where it runs out. It always does, `check_room` being a necessary
        // condition; were it not to, the count would be proven to fit.
        if let Some(e) = body.locate_end(vertex) {
            return Err(body_error(&e, format, origin));
        }
    }
    read_vertices(&mut body, vertex, &layout, format, origin)
}

fn read_vertices(
    body: &mut Body,
    vertex: &Element,
    layout: &PointLayout,
    format: Format,
    origin: &str,
) -> Result<DenseCloud, ColmapError> {
    // `check_room` bounded the count by the body's length.
    let n = vertex.count as usize;
    let mut cloud = DenseCloud {
        positions: Vec::with_capacity(n),
        normals: layout.has_normals().then(|| Vec::with_capacity(n)),
        colors: layout.has_colors().then(|| Vec::with_capacity(n)),
    };
    let mut rec = Record::new(vertex, |_| false);
    for k in 0..vertex.count {
        body.read(vertex, k, &mut rec)
            .map_err(|e| body_error(&e, format, origin))?;
        cloud.positions.push(layout.position(&rec));
        if let (Some(v), Some(nrm)) = (cloud.normals.as_mut(), layout.normal(&rec)) {
            v.push(nrm);
        }
        if let (Some(v), Some(c)) = (cloud.colors.as_mut(), layout.color(&rec)) {
            v.push(c);
        }
    }
    Ok(cloud)
}

fn header_error(e: &HeaderError, origin: &str) -> ColmapError {
    match e.line {
        Some(n) => ColmapError::at_line(origin, n, e.problem.to_string()),
        None => ColmapError::in_file(origin, e.problem.to_string()),
    }
}

/// In a binary body every failure is a body too short for what the header declares,
/// reported where the property that did not fit starts; ASCII failures say what is
/// wrong, on the line of the token.
fn body_error(e: &BodyError, format: Format, origin: &str) -> ColmapError {
    let (place, message) = match format {
        Format::Binary(_) => (e.property_at, e.shortfall()),
        Format::Ascii => (e.at, e.message()),
    };
    match place {
        Place::Byte(o) => ColmapError::at_byte(origin, o as u64, message),
        Place::Line(l) => ColmapError::at_line(origin, l, message),
    }
}

/// Writes `cloud` as COLMAP writes `fused.ply`: binary little endian, `float x y z`,
/// then `float nx ny nz` if it has normals, then `uchar red green blue` if it has
/// colours. Coordinates are narrowed to `f32`, as in COLMAP's files. Fails when the
/// normals or colours are not one per position.
pub fn write_ply(cloud: &DenseCloud) -> Result<Vec<u8>, ColmapError> {
    let n = cloud.positions.len();
    check_len("normals", cloud.normals.as_ref().map(Vec::len), n)?;
    check_len("colours", cloud.colors.as_ref().map(Vec::len), n)?;
    let mut out = ply_header(n, cloud.normals.is_some(), cloud.colors.is_some()).into_bytes();
    let normals = cloud.normals.as_deref();
    let colors = cloud.colors.as_deref();
    for (k, p) in cloud.positions.iter().enumerate() {
        put_f32s(&mut out, p);
        if let Some(nrm) = normals.and_then(|v| v.get(k)) {
            put_f32s(&mut out, nrm);
        }
        if let Some(c) = colors.and_then(|v| v.get(k)) {
            out.extend_from_slice(c);
        }
    }
    Ok(out)
}

fn check_len(what: &str, len: Option<usize>, n: usize) -> Result<(), ColmapError> {
    match len {
        Some(m) if m != n => Err(ColmapError::in_file(
            "dense cloud",
            format!("{m} {what} for {n} positions"),
        )),
        _ => Ok(()),
    }
}

fn put_f32s(out: &mut Vec<u8>, v: &[f64; 3]) {
    for &x in v {
        out.extend_from_slice(&(x as f32).to_le_bytes());
    }
}

fn ply_header(n: usize, normals: bool, colors: bool) -> String {
    let mut h = format!("ply\nformat binary_little_endian 1.0\nelement vertex {n}\n");
    h.push_str("property float x\nproperty float y\nproperty float z\n");
    if normals {
        h.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if colors {
        h.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    h.push_str("end_header\n");
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values that `f32` holds exactly, so the narrowing write loses nothing.
    fn cloud(normals: bool, colors: bool) -> DenseCloud {
        DenseCloud {
            positions: vec![[1.5, -2.25, 3.0], [0.125, 1e-3_f32 as f64, -7.0]],
            normals: normals.then(|| vec![[0.0, 0.0, 1.0], [0.75, -0.5, 0.25]]),
            colors: colors.then(|| vec![[255, 0, 10], [1, 2, 3]]),
        }
    }

    const FUSED_HEADER: &str = "ply\nformat binary_little_endian 1.0\nelement vertex 2\n\
property float x\nproperty float y\nproperty float z\n\
property float nx\nproperty float ny\nproperty float nz\n\
property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";

    #[test]
    fn writes_colmap_fused_layout_and_reads_it_back() {
        let c = cloud(true, true);
        let bytes = write_ply(&c).unwrap();
        assert!(bytes.starts_with(FUSED_HEADER.as_bytes()));
        assert_eq!(bytes.len(), FUSED_HEADER.len() + 2 * (6 * 4 + 3));
        let body = &bytes[FUSED_HEADER.len()..];
        assert_eq!(&body[..4], &1.5f32.to_le_bytes());
        assert_eq!(&body[24..27], &[255, 0, 10]);
        assert_eq!(parse_ply(&bytes, "fused.ply").unwrap(), c);
    }

    #[test]
    fn leaves_out_missing_normals_and_colors_like_colmap() {
        let c = cloud(false, true);
        let bytes = write_ply(&c).unwrap();
        // What `colmap model_converter --output_type PLY` writes for a sparse model.
        let sparse_header = "ply\nformat binary_little_endian 1.0\nelement vertex 2\n\
property float x\nproperty float y\nproperty float z\n\
property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
        assert!(bytes.starts_with(sparse_header.as_bytes()));
        assert_eq!(parse_ply(&bytes, "sparse.ply").unwrap(), c);
        let c = cloud(true, false);
        assert_eq!(parse_ply(&write_ply(&c).unwrap(), "p").unwrap(), c);
        let c = cloud(false, false);
        assert_eq!(parse_ply(&write_ply(&c).unwrap(), "p").unwrap(), c);
    }

    #[test]
    fn write_refuses_mismatched_lengths() {
        let mut c = cloud(true, true);
        c.colors = Some(vec![[0, 0, 0]]);
        assert_eq!(
            write_ply(&c).unwrap_err().to_string(),
            "dense cloud: 1 colours for 2 positions"
        );
    }

    #[test]
    fn reads_ascii_with_comments_and_a_face_element() {
        let text = "ply\r\nformat ascii 1.0\ncomment made by hand\nobj_info nothing\n\
element vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
property uchar red\nproperty uchar green\nproperty uchar blue\n\
element face 1\nproperty list uchar int vertex_indices\nend_header\n\
0 0 0 255 0 0\n1 0 0 0 255 0\n0 1.5 -2 0 0 255\n3 0 1 2\n";
        let c = parse_ply(text.as_bytes(), "mesh.ply").unwrap();
        assert_eq!(
            c.positions,
            vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.5, -2.0]]
        );
        assert_eq!(c.normals, None);
        assert_eq!(c.colors, Some(vec![[255, 0, 0], [0, 255, 0], [0, 0, 255]]));
    }

    #[test]
    fn reads_ascii_with_an_element_before_the_vertices() {
        let text = "ply\nformat ascii 1.0\nelement empty 1000000000000000000\n\
element camera 1\nproperty list uchar float k\nproperty int id\nelement vertex 1\nproperty double x\nproperty double y\nproperty double z\n\
property double nx\nproperty double ny\nproperty double nz\nend_header\n\
2 0.5 0.25 7\n0.1 0.2 0.3 0 0 1\n";
        let c = parse_ply(text.as_bytes(), "a.ply").unwrap();
        assert_eq!(c.positions, vec![[0.1, 0.2, 0.3]]);
        assert_eq!(c.normals, Some(vec![[0.0, 0.0, 1.0]]));
        assert_eq!(c.colors, None);
    }

    fn binary_ply(header: &str, body: &[u8]) -> Vec<u8> {
        let mut b = header.as_bytes().to_vec();
        b.extend_from_slice(body);
        b
    }

    #[test]
    fn reads_binary_with_extra_properties_and_skipped_elements() {
        // A face element (with a list) before the vertices and one after, extra
        // vertex properties of every width, double positions and aliased colours.
        let header = "ply\nformat binary_little_endian 1.0\ncomment x\n\
element nothing 99999999999\nelement face 2\nproperty list uchar int vertex_indices\nproperty uint8 flags\n\
element vertex 2\nproperty int8 a\nproperty double x\nproperty float32 confidence\n\
property double y\nproperty ushort b\nproperty double z\nproperty uint8 diffuse_red\n\
property uint8 diffuse_green\nproperty uint8 diffuse_blue\nproperty int c\nproperty uchar alpha\n\
element face 1\nproperty list uchar uint vertex_indices\nend_header\n";
        let mut body = Vec::new();
        for n in [3u8, 1] {
            body.push(n);
            for k in 0..n {
                body.extend_from_slice(&i32::from(k).to_le_bytes());
            }
            body.push(9);
        }
        for (k, xyz) in [[1.0f64, 2.0, 3.0], [-4.0, 5.5, 0.1]].iter().enumerate() {
            body.push(0x80);
            body.extend_from_slice(&xyz[0].to_le_bytes());
            body.extend_from_slice(&0.5f32.to_le_bytes());
            body.extend_from_slice(&xyz[1].to_le_bytes());
            body.extend_from_slice(&7u16.to_le_bytes());
            body.extend_from_slice(&xyz[2].to_le_bytes());
            body.extend_from_slice(&[10 + k as u8, 20, 30]);
            body.extend_from_slice(&(-1i32).to_le_bytes());
            body.push(255);
        }
        body.extend_from_slice(&[3, 0, 0, 0, 0]); // the trailing face, cut short: ignored
        let c = parse_ply(&binary_ply(header, &body), "mesh.ply").unwrap();
        assert_eq!(c.positions, vec![[1.0, 2.0, 3.0], [-4.0, 5.5, 0.1]]);
        assert_eq!(c.colors, Some(vec![[10, 20, 30], [11, 20, 30]]));
        assert_eq!(c.normals, None);
    }

    #[test]
    fn reads_big_endian_and_float_colours() {
        let header = "ply\nformat binary_big_endian 1.0\nelement vertex 1\n\
property float x\nproperty float y\nproperty float z\n\
property float red\nproperty float green\nproperty float blue\nend_header\n";
        let mut body = Vec::new();
        for v in [1.5f32, -2.0, 8.0, 1.0, 0.5, 2.0] {
            body.extend_from_slice(&v.to_be_bytes());
        }
        let c = parse_ply(&binary_ply(header, &body), "be.ply").unwrap();
        assert_eq!(c.positions, vec![[1.5, -2.0, 8.0]]);
        // Float colours are 0–1: 0.5 → 128, out of range clamps.
        assert_eq!(c.colors, Some(vec![[255, 128, 255]]));
    }

    fn error(bytes: &[u8]) -> String {
        parse_ply(bytes, "fused.ply").unwrap_err().to_string()
    }

    #[test]
    fn short_bodies_say_how_many_vertices_there_are() {
        let c = cloud(true, true);
        let bytes = write_ply(&c).unwrap();
        let short = &bytes[..bytes.len() - 1];
        assert_eq!(
            error(short),
            format!(
                "fused.ply: byte {}: 2 vertices declared but the file holds only 1",
                FUSED_HEADER.len()
            )
        );
        let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n\
property float y\nproperty float z\nend_header\n1 2 3\n4 5 6\n7 8\n";
        assert_eq!(
            error(text.as_bytes()),
            "fused.ply: line 10: 3 vertices declared but the file holds only 2"
        );
        let text = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n\
property float y\nproperty float z\nend_header\n1 abc 3\n";
        assert_eq!(
            error(text.as_bytes()),
            "fused.ply: line 8: property 'y' of vertex 0 is not a number: 'abc'"
        );
        // A list-bearing element before the vertices, cut inside its second item.
        let header = "ply\nformat binary_little_endian 1.0\nelement face 2\n\
property list uchar int vertex_indices\nelement vertex 0\nproperty float x\n\
property float y\nproperty float z\nend_header\n";
        let body = [1u8, 0, 0, 0, 0, 2, 0, 0];
        assert_eq!(
            error(&binary_ply(header, &body)),
            format!(
                "fused.ply: byte {}: element 'face' declares 2 items but the file holds only 1",
                header.len() + 5
            )
        );
    }

    #[test]
    fn header_errors_name_the_line() {
        let cases = [
            (
                "plx\n",
                "fused.ply: line 1: not a PLY file: the first line is 'plx', not 'ply'",
            ),
            (
                "ply\nformat binary_middle_endian 1.0\nend_header\n",
                "fused.ply: line 2: unknown PLY format 'binary_middle_endian'",
            ),
            (
                "ply\nformat ascii 2.0\nend_header\n",
                "fused.ply: line 2: unsupported PLY version '2.0' (only 1.0)",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n",
                "fused.ply: line 4: unknown property type 'quad'",
            ),
            (
                "ply\nformat ascii 1.0\nproperty float x\nend_header\n",
                "fused.ply: line 3: property before any element",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex many\nend_header\n",
                "fused.ply: line 3: element vertex: count is not a number: 'many'",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n",
                "fused.ply: the PLY header has no end_header line",
            ),
            (
                "ply\nelement vertex 0\nend_header\n",
                "fused.ply: line 3: the header has no format line",
            ),
            (
                "ply\nformat ascii 1.0\nbogus\nend_header\n",
                "fused.ply: line 3: not a PLY header line: 'bogus'",
            ),
            (
                "ply\nformat ascii 1.0\nelement face 0\nend_header\n",
                "fused.ply: the PLY file has no 'vertex' element",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float z\nend_header\n",
                "fused.ply: the vertex element has only some of its position properties (x y z)",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n\
property float z\nproperty float nx\nend_header\n",
                "fused.ply: the vertex element has only some of its normal properties (nx ny nz)",
            ),
        ];
        for (text, want) in cases {
            assert_eq!(error(text.as_bytes()), want);
        }
    }
}
