//! PLY meshes: binary little-endian writing (double vertices, int indices), and reading
//! through the shared PLY reader (`crate::ply`) of any PLY 1.0 file with vertex `x y z`
//! and a `vertex_indices` face list (triangles; larger polygons are fanned).

use nalgebra::Vector3;

use super::TriMesh;
use dragflow_geometry::ply::{
    Body, BodyError, BodyProblem, Element, Header, HeaderError, HeaderProblem, Kind, Place, Record,
    RoomError, scalar_index,
};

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

/// Decodes a PLY mesh: vertex `x y z` (any scalar type, other properties skipped) and
/// face `vertex_indices` (or `vertex_index`) lists, triangles or larger polygons, which
/// are fanned; other elements are skipped. Any encoding the shared reader takes (ASCII,
/// binary little or big endian, LF or CRLF header). `origin` names the file in errors,
/// which give header lines, or body lines and bytes counted from the end of the header.
pub fn read_ply(bytes: &[u8], origin: &str) -> Result<TriMesh, String> {
    let header = Header::parse(bytes).map_err(|e| header_error(&e, origin))?;
    let mut body = Body::new(bytes, &header);
    let at = Where {
        origin,
        header: &header,
        body_len: body.remaining(),
    };
    let mut mesh = TriMesh::default();
    // Elements after the last vertex or face element are never looked at.
    let used = header
        .elements
        .iter()
        .rposition(is_mesh_element)
        .map_or(0, |last| last + 1);
    for el in &header.elements[..used] {
        if el.properties.is_empty() && is_mesh_element(el) && el.count > 0 {
            return Err(format!(
                "{origin}: line {}: element `{}` has no properties",
                el.line, el.name
            ));
        }
        body.check_room(el).map_err(|e| at.room(el, &e))?;
        match el.name.as_str() {
            "vertex" => read_vertices(&mut body, el, &mut mesh, &at)?,
            "face" => read_faces(&mut body, el, &mut mesh, &at)?,
            _ => body.skip(el).map_err(|e| at.body(&e))?,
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

fn is_mesh_element(el: &Element) -> bool {
    matches!(el.name.as_str(), "vertex" | "face")
}

fn read_vertices(
    body: &mut Body,
    el: &Element,
    mesh: &mut TriMesh,
    at: &Where,
) -> Result<(), String> {
    let xyz = ["x", "y", "z"].map(|n| scalar_index(el, &[n]));
    let [x, y, z] = xyz.map(|i| i.map_err(|m| format!("{}: {m}", at.origin)));
    let (x, y, z) = (x?, y?, z?);
    let mut rec = Record::new(el, |_| false);
    // `check_room` bounded the count by the body's length.
    mesh.vertices.reserve(el.count as usize);
    for item in 0..el.count {
        body.read(el, item, &mut rec).map_err(|e| at.body(&e))?;
        // A missing coordinate reads as NaN, and is refused here with the others.
        let v = Vector3::new(rec.value(x), rec.value(y), rec.value(z));
        if !v.iter().all(|c| c.is_finite()) {
            return Err(at.place(rec.end, &format!("vertex {item} has no finite x y z")));
        }
        mesh.vertices.push(v);
    }
    Ok(())
}

fn read_faces(body: &mut Body, el: &Element, mesh: &mut TriMesh, at: &Where) -> Result<(), String> {
    let is_indices = |name: &str| name == "vertex_indices" || name == "vertex_index";
    let list = el
        .properties
        .iter()
        .position(|p| is_indices(&p.name) && matches!(p.kind, Kind::List { .. }));
    let mut rec = Record::new(el, |p| is_indices(&p.name));
    mesh.faces.reserve(el.count as usize);
    for item in 0..el.count {
        body.read(el, item, &mut rec).map_err(|e| at.body(&e))?;
        let face = rec.list(list);
        if face.len() < 3 {
            return Err(at.place(rec.end, &format!("face {item} has {} vertices", face.len())));
        }
        if let Some(bad) = face
            .iter()
            .find(|i| !(i.fract() == 0.0 && (0.0..=f64::from(u32::MAX)).contains(*i)))
        {
            return Err(at.place(
                rec.end,
                &format!("face {item} refers to vertex {bad}, not a vertex index"),
            ));
        }
        for k in 1..face.len() - 1 {
            mesh.faces
                .push([face[0] as u32, face[k] as u32, face[k + 1] as u32]);
        }
    }
    Ok(())
}

/// How the mesh reader words errors: places in the body count from the end of the
/// header ("body byte 37", "body line 4"), as they always have.
struct Where<'a> {
    origin: &'a str,
    header: &'a Header,
    /// The body's length in bytes.
    body_len: usize,
}

impl Where<'_> {
    fn place(&self, p: Place, m: &str) -> String {
        match p {
            Place::Byte(o) => format!(
                "{}: body byte {}: {m}",
                self.origin,
                o.saturating_sub(self.header.body_start)
            ),
            Place::Line(l) => format!(
                "{}: body line {}: {m}",
                self.origin,
                l.saturating_sub(self.header.lines)
            ),
        }
    }

    fn body(&self, e: &BodyError) -> String {
        let m = match &e.problem {
            BodyProblem::Truncated => "the file ends early (truncated)".to_string(),
            BodyProblem::NotANumber(t) | BodyProblem::CountNotANumber(t) => {
                format!(
                    "property `{}` of {} {}: `{t}` is not a number",
                    e.property, e.element, e.item
                )
            }
            BodyProblem::BadListLength(n) => {
                format!("{} {}: bad list length {n}", e.element, e.item)
            }
        };
        self.place(e.at, &m)
    }

    fn room(&self, el: &Element, e: &RoomError) -> String {
        // The first element sees the whole body; later ones what the earlier left.
        let holds = if e.left == self.body_len {
            format!("the body holds only {} bytes", e.left)
        } else {
            format!("only {} bytes of the body are left", e.left)
        };
        format!(
            "{}: line {}: element `{}` declares {} items of at least {} bytes each, \
             but {holds} (truncated or corrupt header)",
            self.origin, el.line, el.name, el.count, e.min_size
        )
    }
}

/// Words a header error as the mesh reader always has where tests check it, and as the
/// shared reader does otherwise.
fn header_error(e: &HeaderError, origin: &str) -> String {
    match (&e.problem, e.line) {
        (HeaderProblem::NoEndHeader, _) => {
            format!("{origin}: not a PLY file (no `end_header` line)")
        }
        (HeaderProblem::NotPly(_), _) => format!("{origin}: line 1: expected `ply`"),
        (HeaderProblem::BadCount { text, .. }, Some(n)) => {
            format!("{origin}: line {n}: bad element count `{text}`")
        }
        (p, Some(n)) => format!("{origin}: line {n}: {p}"),
        (p, None) => format!("{origin}: {p}"),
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
