//! Mesh files from other tools: Wavefront OBJ and STL (ASCII and binary), next to
//! PLY (`ply`). Errors name the file and the line (text) or byte offset (binary).

use std::collections::HashMap;

use nalgebra::Vector3;

use super::TriMesh;

/// Reads an OBJ file: `v x y z` vertices and `f` faces (polygons are fanned into
/// triangles; `a/b/c` references and negative, relative indices are understood);
/// everything else (normals, texture coordinates, groups, materials) is ignored.
pub fn read_obj(bytes: &[u8], origin: &str) -> Result<TriMesh, String> {
    let text = std::str::from_utf8(bytes)
        .map_err(|e| format!("{origin}: not UTF-8 text (byte {})", e.valid_up_to()))?;
    let mut mesh = TriMesh {
        vertices: Vec::new(),
        faces: Vec::new(),
    };
    for (n, line) in text.lines().enumerate() {
        let at = |m: String| format!("{origin}: line {}: {m}", n + 1);
        let mut w = line.split_whitespace();
        match w.next() {
            Some("v") => {
                let mut xyz = [0.0; 3];
                for (k, c) in xyz.iter_mut().enumerate() {
                    let s = w
                        .next()
                        .ok_or_else(|| at(format!("vertex has {k} coordinates, needs 3")))?;
                    *c = s
                        .parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| at(format!("`{s}` is not a number")))?;
                }
                mesh.vertices.push(Vector3::from(xyz));
            }
            Some("f") => {
                let nv = mesh.vertices.len() as i64;
                let idx: Vec<u32> = w
                    .map(|tok| {
                        let first = tok.split('/').next().unwrap_or("");
                        let i: i64 = first
                            .parse()
                            .map_err(|_| at(format!("`{tok}` is not a vertex reference")))?;
                        // 1-based; negative counts back from the latest vertex.
                        let abs = if i < 0 { nv + i } else { i - 1 };
                        if abs < 0 || abs >= nv {
                            return Err(at(format!("vertex {i} does not exist ({nv} so far)")));
                        }
                        Ok(abs as u32)
                    })
                    .collect::<Result<_, _>>()?;
                if idx.len() < 3 {
                    return Err(at(format!("a face needs 3 vertices, got {}", idx.len())));
                }
                for k in 1..idx.len() - 1 {
                    mesh.faces.push([idx[0], idx[k], idx[k + 1]]);
                }
            }
            _ => {}
        }
    }
    if mesh.faces.is_empty() {
        return Err(format!("{origin}: no faces"));
    }
    Ok(mesh)
}

/// Merges the corners of STL's separate triangles that have identical coordinates.
struct Welder {
    ids: HashMap<[u64; 3], u32>,
    mesh: TriMesh,
}

impl Welder {
    fn vertex(&mut self, p: [f64; 3]) -> u32 {
        let key = p.map(|c| (c + 0.0).to_bits());
        let mesh = &mut self.mesh;
        *self.ids.entry(key).or_insert_with(|| {
            mesh.vertices.push(Vector3::from(p));
            (mesh.vertices.len() - 1) as u32
        })
    }
}

/// Reads an STL file, ASCII (`solid … facet … vertex x y z … endsolid`) or binary
/// (80-byte header, triangle count, 50 bytes per triangle), welding equal corners.
pub fn read_stl(bytes: &[u8], origin: &str) -> Result<TriMesh, String> {
    let mut w = Welder {
        ids: HashMap::new(),
        mesh: TriMesh {
            vertices: Vec::new(),
            faces: Vec::new(),
        },
    };
    // Binary files may begin with "solid" too: trust the size arithmetic first.
    let binary_size = (bytes.len() >= 84)
        .then(|| u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64 * 50 + 84);
    if binary_size == Some(bytes.len() as u64) {
        let n = (bytes.len() - 84) / 50;
        for t in 0..n {
            let o = 84 + t * 50 + 12;
            let f = |k: usize| {
                f32::from_le_bytes([
                    bytes[o + 4 * k],
                    bytes[o + 4 * k + 1],
                    bytes[o + 4 * k + 2],
                    bytes[o + 4 * k + 3],
                ]) as f64
            };
            let mut face = [0u32; 3];
            for (c, slot) in face.iter_mut().enumerate() {
                let p = [f(3 * c), f(3 * c + 1), f(3 * c + 2)];
                if p.iter().any(|v| !v.is_finite()) {
                    return Err(format!(
                        "{origin}: byte {}: triangle {t} has a non-finite corner",
                        o + 12 * c
                    ));
                }
                *slot = w.vertex(p);
            }
            w.mesh.faces.push(face);
        }
    } else if bytes.starts_with(b"solid") {
        let text = std::str::from_utf8(bytes).map_err(|e| match binary_size {
            // Binary files may begin with "solid" too: then the count is what is wrong.
            Some(s) => format!(
                "{origin}: neither ASCII STL (byte {} is not text) nor binary STL ({} triangles \
                 need {s} bytes, the file has {})",
                e.valid_up_to(),
                (s - 84) / 50,
                bytes.len()
            ),
            None => format!("{origin}: ASCII STL is not text (byte {})", e.valid_up_to()),
        })?;
        let mut corners = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let mut it = line.split_whitespace();
            match it.next() {
                Some("vertex") => {
                    let mut p = [0.0; 3];
                    for c in p.iter_mut() {
                        let s = it.next().ok_or_else(|| {
                            format!("{origin}: line {}: vertex needs 3 coordinates", n + 1)
                        })?;
                        *c = s
                            .parse::<f64>()
                            .ok()
                            .filter(|v| v.is_finite())
                            .ok_or_else(|| {
                                format!("{origin}: line {}: `{s}` is not a number", n + 1)
                            })?;
                    }
                    corners.push(w.vertex(p));
                }
                Some("endfacet") => {
                    if corners.len() != 3 {
                        return Err(format!(
                            "{origin}: line {}: a facet has {} vertices, needs 3",
                            n + 1,
                            corners.len()
                        ));
                    }
                    w.mesh.faces.push([corners[0], corners[1], corners[2]]);
                    corners.clear();
                }
                _ => {}
            }
        }
        if !corners.is_empty() {
            return Err(format!(
                "{origin}: the file ends inside a facet (truncated?), after {} of its vertices",
                corners.len()
            ));
        }
    } else {
        return Err(match binary_size {
            Some(s) => format!(
                "{origin}: binary STL of {} triangles needs {s} bytes, the file has {}",
                (s - 84) / 50,
                bytes.len()
            ),
            None => format!("{origin}: not an STL file (too short, no `solid`)"),
        });
    }
    if w.mesh.faces.is_empty() {
        return Err(format!("{origin}: no triangles"));
    }
    Ok(w.mesh)
}

/// Writes a binary STL (for tests and for handing meshes to other tools).
pub fn write_stl(mesh: &TriMesh) -> Vec<u8> {
    let mut out = vec![0u8; 80];
    out.extend_from_slice(&(mesh.faces.len() as u32).to_le_bytes());
    for f in &mesh.faces {
        let [a, b, c] = mesh.triangle(f);
        let n = (b - a)
            .cross(&(c - a))
            .try_normalize(1e-300)
            .unwrap_or_default();
        for v in [n, a, b, c] {
            for k in 0..3 {
                out.extend_from_slice(&(v[k] as f32).to_le_bytes());
            }
        }
        out.extend_from_slice(&[0, 0]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::cuboid;

    #[test]
    fn obj_and_stl_read_a_box() {
        let obj = "# box\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n\
                   f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2/1 3/1 7/1 6/1\nf -5 -1 -2 -6\nf 4 1 5 8\n";
        let m = read_obj(obj.as_bytes(), "box.obj").unwrap();
        assert_eq!(m.faces.len(), 12);
        assert!(m.topology().is_closed());
        assert!((m.volume_integrals().volume - 1.0).abs() < 1e-12);
        let c = cuboid(0.02, 0.03, 0.01);
        let s = read_stl(&write_stl(&c), "c.stl").unwrap();
        assert_eq!(s.vertices.len(), c.vertices.len());
        assert!(s.topology().is_closed());
        let ascii = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
        assert_eq!(read_stl(ascii.as_bytes(), "t.stl").unwrap().faces.len(), 1);
    }

    #[test]
    fn bad_files_name_the_place() {
        let e = read_obj(b"v 0 0 0\nv 1 x 0\n", "a.obj").unwrap_err();
        assert!(e.contains("a.obj: line 2") && e.contains("`x`"), "{e}");
        let e = read_obj(b"v 0 0 0\nf 1 2 3\n", "b.obj").unwrap_err();
        assert!(e.contains("line 2") && e.contains("does not exist"), "{e}");
        let mut stl = write_stl(&cuboid(1.0, 1.0, 1.0));
        stl.truncate(stl.len() - 7);
        let e = read_stl(&stl, "c.stl").unwrap_err();
        assert!(e.contains("c.stl") && e.contains("needs"), "{e}");
        let e = read_stl(b"solid x\nfacet\nvertex 0 0\n", "d.stl").unwrap_err();
        assert!(e.contains("line 3"), "{e}");
        let e = read_stl(b"solid x\nfacet\nvertex 0 0 0\n", "e.stl").unwrap_err();
        assert!(e.contains("e.stl: the file ends inside a facet"), "{e}");
        let mut solid = write_stl(&cuboid(1.0, 1.0, 1.0));
        solid[..5].copy_from_slice(b"solid");
        solid[80..84].copy_from_slice(&7u32.to_le_bytes());
        solid[100] = 0xff;
        let e = read_stl(&solid, "f.stl").unwrap_err();
        assert!(e.contains("7 triangles need 434 bytes"), "{e}");
    }
}
