//! The three readers agree: the same small cloud and mesh, written in every encoding
//! the shared reader takes, read by the mesh, dense-cloud and point-cloud readers with
//! equal results; and each reader reads the others' writers.

use nalgebra::Vector3;

use crate::mesh::{TriMesh, read_ply, write_ply as write_mesh};
use crate::pointcloud::cloud::{PointCloud, decode_cloud, encode_cloud};
use crate::sfm::fused_ply::{DenseCloud, parse_ply, write_ply as write_fused};

/// Values that `f32` holds exactly, so every encoding stores the same numbers.
const POSITIONS: [[f64; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [0.5, 0.0, 0.0],
    [0.0, 0.25, 0.0],
    [0.0, 0.0, -0.125],
];
const NORMALS: [[f64; 3]; 4] = [
    [0.0, 0.0, 1.0],
    [1.0, 0.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.5, 0.5, 0.5],
];
const COLORS: [[u8; 3]; 4] = [[255, 0, 0], [0, 255, 0], [0, 0, 255], [7, 8, 9]];
const ERRORS: [f64; 4] = [0.5, 1.0, 0.25, 2.0];
const FACES: [[u32; 3]; 4] = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];

/// The encodings: a `format` word, and whether header lines end in CRLF.
const ENCODINGS: [(&str, bool); 5] = [
    ("ascii", false),
    ("ascii", true),
    ("binary_little_endian", false),
    ("binary_big_endian", false),
    ("binary_big_endian", true),
];

/// The sample as one PLY: a `camera` element with a list before the vertices (to be
/// skipped), vertices with every point property, triangle faces, and a trailing
/// element after them.
fn sample_ply(format: &str, crlf: bool) -> Vec<u8> {
    let eol = if crlf { "\r\n" } else { "\n" };
    let lines = [
        "ply".to_string(),
        format!("format {format} 1.0"),
        "comment the readers' agreement sample".into(),
        "obj_info made by a test".into(),
        "element camera 1".into(),
        "property list uchar float k".into(),
        "property short id".into(),
        "element vertex 4".into(),
        "property float x".into(),
        "property float y".into(),
        "property float z".into(),
        "property float nx".into(),
        "property float ny".into(),
        "property float nz".into(),
        "property uchar red".into(),
        "property uchar green".into(),
        "property uchar blue".into(),
        "property float error".into(),
        "element face 4".into(),
        "property list uchar int vertex_indices".into(),
        "element note 2".into(),
        "property uint flags".into(),
        "end_header".into(),
    ];
    let mut out: Vec<u8> = lines
        .iter()
        .flat_map(|l| format!("{l}{eol}").into_bytes())
        .collect();
    out.extend(body(format));
    out
}

/// The sample's body in `format`.
fn body(format: &str) -> Vec<u8> {
    let mut b = Body::new(format);
    b.list_f32(&[1.5, -2.0]);
    b.i16(3);
    b.end();
    for k in 0..4 {
        POSITIONS[k]
            .iter()
            .chain(&NORMALS[k])
            .for_each(|v| b.f32(*v));
        COLORS[k].iter().for_each(|c| b.u8(*c));
        b.f32(ERRORS[k]);
        b.end();
    }
    for f in FACES {
        b.u8(3);
        f.iter().for_each(|i| b.i32(*i as i32));
        b.end();
    }
    for flags in [1, 2] {
        b.u32(flags);
        b.end();
    }
    b.out
}

/// Writes values in one encoding.
struct Body {
    format: String,
    out: Vec<u8>,
}

impl Body {
    fn new(format: &str) -> Body {
        Body {
            format: format.into(),
            out: Vec::new(),
        }
    }

    fn put(&mut self, text: String, le: &[u8], be: &[u8]) {
        match self.format.as_str() {
            "ascii" => self.out.extend(format!("{text} ").into_bytes()),
            "binary_little_endian" => self.out.extend_from_slice(le),
            _ => self.out.extend_from_slice(be),
        }
    }

    fn f32(&mut self, v: f64) {
        let v = v as f32;
        self.put(v.to_string(), &v.to_le_bytes(), &v.to_be_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.put(v.to_string(), &v.to_le_bytes(), &v.to_be_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.put(v.to_string(), &v.to_le_bytes(), &v.to_be_bytes());
    }
    fn i16(&mut self, v: i16) {
        self.put(v.to_string(), &v.to_le_bytes(), &v.to_be_bytes());
    }
    fn u8(&mut self, v: u8) {
        self.put(v.to_string(), &[v], &[v]);
    }
    fn list_f32(&mut self, v: &[f64]) {
        self.u8(v.len() as u8);
        v.iter().for_each(|x| self.f32(*x));
    }
    /// Ends an item: a line break in ASCII.
    fn end(&mut self) {
        if self.format == "ascii" {
            self.out.push(b'\n');
        }
    }
}

fn vectors(v: &[[f64; 3]]) -> Vec<Vector3<f64>> {
    v.iter().map(|p| Vector3::from(*p)).collect()
}

#[test]
fn every_reader_reads_every_encoding_alike() {
    for (format, crlf) in ENCODINGS {
        let bytes = sample_ply(format, crlf);
        let what = format!("{format}, crlf {crlf}");
        let mesh = read_ply(&bytes, "s.ply").unwrap_or_else(|e| panic!("{what}: {e}"));
        assert_eq!(mesh.vertices, vectors(&POSITIONS), "{what}");
        assert_eq!(mesh.faces, FACES.to_vec(), "{what}");
        let dense = parse_ply(&bytes, "s.ply").unwrap_or_else(|e| panic!("{what}: {e}"));
        assert_eq!(
            dense,
            DenseCloud {
                positions: POSITIONS.to_vec(),
                normals: Some(NORMALS.to_vec()),
                colors: Some(COLORS.to_vec()),
            },
            "{what}"
        );
        let cloud = decode_cloud(&bytes, "s.ply").unwrap_or_else(|e| panic!("{what}: {e}"));
        assert_eq!(
            cloud,
            PointCloud {
                positions: vectors(&POSITIONS),
                normals: Some(vectors(&NORMALS)),
                colors: Some(COLORS.to_vec()),
                errors: Some(ERRORS.to_vec()),
            },
            "{what}"
        );
    }
}

#[test]
fn every_reader_reads_every_writer() {
    let mesh = TriMesh {
        vertices: vectors(&POSITIONS),
        faces: FACES.to_vec(),
    };
    let dense = DenseCloud {
        positions: POSITIONS.to_vec(),
        normals: Some(NORMALS.to_vec()),
        colors: Some(COLORS.to_vec()),
    };
    let cloud = PointCloud {
        positions: vectors(&POSITIONS),
        normals: Some(vectors(&NORMALS)),
        colors: Some(COLORS.to_vec()),
        errors: Some(ERRORS.to_vec()),
    };
    let files = [
        ("mesh write_ply", write_mesh(&mesh)),
        ("fused write_ply", write_fused(&dense).unwrap()),
        ("encode_cloud", encode_cloud(&cloud)),
    ];
    for (writer, bytes) in &files {
        let m = read_ply(bytes, "w.ply").unwrap_or_else(|e| panic!("{writer}: {e}"));
        assert_eq!(m.vertices, mesh.vertices, "{writer}");
        let faces = if *writer == "mesh write_ply" {
            FACES.to_vec()
        } else {
            Vec::new()
        };
        assert_eq!(m.faces, faces, "{writer}");
        let d = parse_ply(bytes, "w.ply").unwrap_or_else(|e| panic!("{writer}: {e}"));
        assert_eq!(d.positions, dense.positions, "{writer}");
        let c = decode_cloud(bytes, "w.ply").unwrap_or_else(|e| panic!("{writer}: {e}"));
        assert_eq!(c.positions, cloud.positions, "{writer}");
        // What a writer stores, the others' readers give back the same.
        if *writer != "mesh write_ply" {
            assert_eq!(d.normals, dense.normals, "{writer}");
            assert_eq!(d.colors, dense.colors, "{writer}");
            assert_eq!(c.normals, cloud.normals, "{writer}");
            assert_eq!(c.colors, cloud.colors, "{writer}");
        }
    }
    assert_eq!(decode_cloud(&files[2].1, "w.ply").unwrap(), cloud);
}

/// A header declaring `count` vertices of x y z and one face, with a few body bytes.
fn huge(format: &str, count: u64) -> Vec<u8> {
    let mut b = format!(
        "ply\r\nformat {format} 1.0\r\nelement vertex {count}\r\nproperty float x\r\n\
         property float y\r\nproperty float z\r\nelement face 1\r\n\
         property list uchar int vertex_indices\r\nend_header\r\n"
    )
    .into_bytes();
    b.extend_from_slice(b"0 0 0 1 0 0 0 1 0\n");
    b
}

#[test]
fn corrupt_counts_fail_at_once_in_every_encoding() {
    for (format, _) in ENCODINGS {
        let bytes = huge(format, 1 << 60);
        let e = read_ply(&bytes, "h.ply").unwrap_err();
        assert!(
            e.contains("h.ply: line 3: element `vertex` declares 1152921504606846976 items"),
            "{e}"
        );
        let e = parse_ply(&bytes, "h.ply").unwrap_err().to_string();
        assert!(
            e.contains("1152921504606846976 vertices declared but the file holds only"),
            "{e}"
        );
        let e = decode_cloud(&bytes, "h.ply").unwrap_err();
        assert!(
            e.starts_with("h.ply: ") && e.contains("1152921504606846976"),
            "{e}"
        );
    }
}

#[test]
fn a_list_longer_than_the_body_is_refused_before_it_is_read() {
    let ascii = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                 property float z\nproperty list uint float extra\nelement face 1\n\
                 property list uint int vertex_indices\nend_header\n\
                 0 0 0 0\n1 0 0 0\n0 1 0 0\n4000000000 0 1 2\n";
    let e = read_ply(ascii.as_bytes(), "l.ply").unwrap_err();
    assert_eq!(e, "l.ply: body line 4: face 0: bad list length 4000000000");
    let cut = ascii.replace("0 1 0 0\n", "0 1 0 99999999999\n");
    let e = parse_ply(cut.as_bytes(), "l.ply").unwrap_err().to_string();
    assert_eq!(
        e,
        "l.ply: line 13: the count of property 'extra' of vertex 2 is not a valid list length: 99999999999"
    );
    let e = decode_cloud(cut.as_bytes(), "l.ply").unwrap_err();
    assert!(
        e.starts_with("l.ply: line 13: ") && e.contains("not a valid list length"),
        "{e}"
    );
}

#[test]
fn non_finite_positions_are_refused_where_they_were() {
    let text = "ply\r\nformat ascii 1.0\r\nelement vertex 2\r\nproperty double x\r\n\
                property double y\r\nproperty double z\r\nend_header\r\n0 0 0\r\n1 inf 0\r\n";
    let e = decode_cloud(text.as_bytes(), "p.ply").unwrap_err();
    assert_eq!(e, "p.ply: line 9: point 1 is not finite (1 inf 0)");
    let e = read_ply(text.as_bytes(), "p.ply").unwrap_err();
    assert_eq!(e, "p.ply: body line 2: vertex 1 has no finite x y z");
    // The dense reader reads what the file holds; `sfm.colmap` refuses it, naming it.
    let d = parse_ply(text.as_bytes(), "p.ply").unwrap();
    assert_eq!(d.positions[1], [1.0, f64::INFINITY, 0.0]);
}
