//! PLY meshes: binary little-endian writing (double vertices, int indices), and reading
//! of the ASCII and binary little-endian variants with vertex `x y z` (float or double,
//! other vertex properties skipped) and a `vertex_indices` face list (triangles; larger
//! polygons are fanned).

use nalgebra::Vector3;

use super::TriMesh;
use crate::ply_scalar::{Endian, Scalar};

/// Encodes `mesh` as a binary little-endian PLY.
pub fn write_ply(mesh: &TriMesh) -> Vec<u8> {
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment dragflow mesh, metres\n\
         element vertex {}\nproperty double x\nproperty double y\nproperty double z\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.vertices.len(),
        mesh.faces.len()
    );
    let mut out = header.into_bytes();
    out.reserve(mesh.vertices.len() * 24 + mesh.faces.len() * 13);
    for v in &mesh.vertices {
        for c in [v.x, v.y, v.z] {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    for f in &mesh.faces {
        out.push(3);
        for i in f {
            out.extend_from_slice(&(*i as i32).to_le_bytes());
        }
    }
    out
}

enum Property {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
    /// Its `element` line in the header, for messages.
    line: usize,
}

impl Element {
    /// The fewest bytes one item takes in the body: binary, its scalars and list counts
    /// (every list empty); ASCII, one character and a separator per value.
    fn min_size(&self, binary: bool) -> usize {
        self.props
            .iter()
            .map(|p| match (p, binary) {
                (Property::Scalar(_, t) | Property::List(_, t, _), true) => t.size(),
                (_, false) => 2,
            })
            .sum()
    }
}

/// Decodes a PLY mesh; `origin` names the file in error messages.
pub fn read_ply(bytes: &[u8], origin: &str) -> Result<TriMesh, String> {
    let end = find(bytes, b"end_header\n")
        .ok_or_else(|| format!("{origin}: not a PLY file (no `end_header` line)"))?;
    let header = std::str::from_utf8(&bytes[..end])
        .map_err(|_| format!("{origin}: the PLY header is not text"))?;
    let body = &bytes[end + b"end_header\n".len()..];
    let mut lines = header.lines().enumerate();
    if lines.next().map(|(_, l)| l.trim()) != Some("ply") {
        return Err(format!("{origin}: line 1: expected `ply`"));
    }
    let mut binary = None;
    let mut elements: Vec<Element> = Vec::new();
    for (n, line) in lines {
        let at = |m: &str| format!("{origin}: line {}: {m}", n + 1);
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["format", "ascii", _] => binary = Some(false),
            ["format", "binary_little_endian", _] => binary = Some(true),
            ["format", other, _] => {
                return Err(at(&format!(
                    "format `{other}` is not supported (ascii or binary_little_endian)"
                )));
            }
            ["element", name, count] => elements.push(Element {
                name: (*name).into(),
                count: count
                    .parse()
                    .map_err(|_| at(&format!("bad element count `{count}`")))?,
                props: Vec::new(),
                line: n + 1,
            }),
            ["property", "list", c, i, name] => {
                let (c, i) = (
                    Scalar::from_name(c).ok_or_else(|| at(&format!("unknown type `{c}`")))?,
                    Scalar::from_name(i).ok_or_else(|| at(&format!("unknown type `{i}`")))?,
                );
                elements
                    .last_mut()
                    .ok_or_else(|| at("property before any element"))?
                    .props
                    .push(Property::List((*name).into(), c, i));
            }
            ["property", t, name] => {
                let t = Scalar::from_name(t).ok_or_else(|| at(&format!("unknown type `{t}`")))?;
                elements
                    .last_mut()
                    .ok_or_else(|| at("property before any element"))?
                    .props
                    .push(Property::Scalar((*name).into(), t));
            }
            ["comment", ..] | ["obj_info", ..] | [] => {}
            _ => return Err(at(&format!("unexpected header line `{line}`"))),
        }
    }
    let binary = binary.ok_or_else(|| format!("{origin}: no `format` line"))?;
    // Every count is checked against the body before it is read, so a corrupt header
    // (10^12 vertices) fails at once instead of looping or growing without end.
    let mut room = body.len() + 1;
    for el in &elements {
        let min = el.min_size(binary);
        if min == 0 && matches!(el.name.as_str(), "vertex" | "face") && el.count > 0 {
            return Err(format!(
                "{origin}: line {}: element `{}` has no properties",
                el.line, el.name
            ));
        }
        let need = el.count.checked_mul(min);
        match need {
            Some(need) if need <= room => room -= need,
            _ => {
                return Err(format!(
                    "{origin}: line {}: element `{}` declares {} items of at least {min} bytes each, \
                     but the body holds only {} bytes (truncated or corrupt header)",
                    el.line,
                    el.name,
                    el.count,
                    body.len()
                ));
            }
        }
    }
    let mut mesh = TriMesh::default();
    let mut reader = Body::new(body, binary, origin);
    // Elements without properties take no bytes, whatever their count: nothing to read.
    for el in elements.iter().filter(|e| !e.props.is_empty()) {
        for item in 0..el.count {
            let mut xyz = [f64::NAN; 3];
            let mut face: Vec<f64> = Vec::new();
            for p in &el.props {
                match p {
                    Property::Scalar(name, t) => {
                        let v = reader.scalar(*t)?;
                        match name.as_str() {
                            "x" => xyz[0] = v,
                            "y" => xyz[1] = v,
                            "z" => xyz[2] = v,
                            _ => {}
                        }
                    }
                    Property::List(name, c, i) => {
                        let n = reader.scalar(*c)?;
                        if !(0.0..=1e6).contains(&n) {
                            return Err(
                                reader.error(&format!("{} {item}: bad list length {n}", el.name))
                            );
                        }
                        let vals = (0..n as usize)
                            .map(|_| reader.scalar(*i))
                            .collect::<Result<Vec<_>, _>>()?;
                        if name == "vertex_indices" || name == "vertex_index" {
                            face = vals;
                        }
                    }
                }
            }
            match el.name.as_str() {
                "vertex" => {
                    if xyz.iter().any(|c| !c.is_finite()) {
                        return Err(reader.error(&format!("vertex {item} has no finite x y z")));
                    }
                    mesh.vertices.push(Vector3::from(xyz));
                }
                "face" => {
                    if face.len() < 3 {
                        return Err(
                            reader.error(&format!("face {item} has {} vertices", face.len()))
                        );
                    }
                    if let Some(bad) = face
                        .iter()
                        .find(|i| !(i.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(*i)))
                    {
                        return Err(reader.error(&format!(
                            "face {item} refers to vertex {bad}, not a vertex index"
                        )));
                    }
                    for k in 1..face.len() - 1 {
                        mesh.faces
                            .push([face[0] as u32, face[k] as u32, face[k + 1] as u32]);
                    }
                }
                _ => {}
            }
        }
    }
    let n = mesh.vertices.len() as u32;
    if let Some((k, _)) = mesh
        .faces
        .iter()
        .enumerate()
        .find(|(_, f)| f.iter().any(|&i| i >= n))
    {
        return Err(format!(
            "{origin}: face {k} refers to a vertex beyond the {n} vertices"
        ));
    }
    Ok(mesh)
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// Reads values from the body, binary or ASCII, with positions for errors.
struct Body<'a> {
    bytes: &'a [u8],
    pos: usize,
    binary: bool,
    origin: &'a str,
}

impl<'a> Body<'a> {
    fn new(bytes: &'a [u8], binary: bool, origin: &'a str) -> Body<'a> {
        Body {
            bytes,
            pos: 0,
            binary,
            origin,
        }
    }

    fn error(&self, m: &str) -> String {
        if self.binary {
            format!("{}: body byte {}: {m}", self.origin, self.pos)
        } else {
            let line = self.bytes[..self.pos]
                .iter()
                .filter(|&&b| b == b'\n')
                .count()
                + 1;
            format!("{}: body line {line}: {m}", self.origin)
        }
    }

    fn scalar(&mut self, t: Scalar) -> Result<f64, String> {
        if self.binary {
            let n = t.size();
            if self.pos + n > self.bytes.len() {
                return Err(self.error("the file ends early (truncated)"));
            }
            let v = t.decode(&self.bytes[self.pos..self.pos + n], Endian::Little);
            self.pos += n;
            return Ok(v);
        }
        while self.pos < self.bytes.len() && self.bytes[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        let start = self.pos;
        while self.pos < self.bytes.len() && !self.bytes[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        if start == self.pos {
            return Err(self.error("the file ends early (truncated)"));
        }
        let word = String::from_utf8_lossy(&self.bytes[start..self.pos]).to_string();
        word.parse::<f64>()
            .map_err(|_| self.error(&format!("`{word}` is not a number")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::cuboid;

    #[test]
    fn round_trip_and_ascii() {
        let m = cuboid(0.01, 0.02, 0.03);
        assert_eq!(read_ply(&write_ply(&m), "cube.ply").unwrap(), m);
        let ascii = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n\
                     property float z\nproperty uchar red\nelement face 1\nproperty list uchar int vertex_indices\n\
                     end_header\n0 0 0 1\n1 0 0 2\n1 1 0 3\n0 1 0 4\n4 0 1 2 3\n";
        let q = read_ply(ascii.as_bytes(), "quad.ply").unwrap();
        assert_eq!(q.faces, vec![[0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn bad_files_name_the_place() {
        let m = cuboid(0.01, 0.02, 0.03);
        let bytes = write_ply(&m);
        let e = read_ply(&bytes[..bytes.len() - 5], "cut.ply").unwrap_err();
        assert!(
            e.contains("cut.ply: body byte") && e.contains("truncated"),
            "{e}"
        );
        let e = read_ply(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 zero 0\n", "a.ply").unwrap_err();
        assert!(
            e.contains("a.ply: body line 1") && e.contains("`zero`"),
            "{e}"
        );
        assert!(
            read_ply(b"hello", "x.ply")
                .unwrap_err()
                .contains("not a PLY")
        );
        let head = "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\n\
                    property float x\nproperty float y\nproperty float z\nend_header\n";
        let e = read_ply(head.as_bytes(), "h.ply").unwrap_err();
        assert!(
            e.contains("h.ply: line 3") && e.contains("declares 1000000000000 items"),
            "{e}"
        );
        let neg = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                   property float z\nelement face 1\nproperty list uchar int vertex_indices\n\
                   end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n";
        let e = read_ply(neg.as_bytes(), "n.ply").unwrap_err();
        assert!(e.contains("refers to vertex -1"), "{e}");
    }
}
