//! Closed triangle meshes of the simulator's particles: the model particles of the paper
//! (sphere, cube, cylinder, flat plate) and seeded random shapes for the RDF fractions
//! (docs/method.md §5): 3D plastics as irregular solids, cardboard as thick flat pieces, foils
//! as thin curved sheets, textiles as light crumpled pieces. Every generator returns a
//! closed, outward-oriented mesh with its volume centroid at the origin; flat pieces lie
//! in the x-y plane (thin along z), cylinders along z.

use std::collections::HashMap;
use std::f64::consts::PI;

use nalgebra::Vector3;
use rand_core::Rng;
use rand_pcg::Pcg64Mcg;

use crate::synth::random::uniform;

use super::TriMesh;

/// Moves the mesh so that its volume centroid is the origin.
fn centred(mut m: TriMesh) -> TriMesh {
    let c = m.volume_integrals().centroid;
    m.translate(&-c);
    m
}

/// A unit icosphere: the icosahedron subdivided `level` times, vertices on the sphere.
pub fn unit_icosphere(level: u32) -> TriMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut vertices: Vec<Vector3<f64>> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|p| Vector3::from(*p).normalize())
    .collect();
    let mut faces: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..level {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut midpoint = |a: u32, b: u32, vs: &mut Vec<Vector3<f64>>| -> u32 {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                vs.push(((vs[a as usize] + vs[b as usize]) * 0.5).normalize());
                (vs.len() - 1) as u32
            })
        };
        let mut next = Vec::with_capacity(faces.len() * 4);
        for [a, b, c] in faces {
            let ab = midpoint(a, b, &mut vertices);
            let bc = midpoint(b, c, &mut vertices);
            let ca = midpoint(c, a, &mut vertices);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        faces = next;
    }
    TriMesh { vertices, faces }
}

/// A sphere of diameter `d` m. The vertices lie slightly outside the sphere so that the
/// polyhedron has the sphere's volume (level ≥ 3 keeps the silhouette within 0.1 %).
pub fn sphere(d: f64, level: u32) -> TriMesh {
    let mut m = unit_icosphere(level);
    let v = m.volume_integrals().volume;
    let scale = d / 2.0 * (4.0 / 3.0 * PI / v).cbrt();
    m.vertices.iter_mut().for_each(|p| *p *= scale);
    m
}

/// A box of sides `lx` × `ly` × `lz` m, centred.
pub fn cuboid(lx: f64, ly: f64, lz: f64) -> TriMesh {
    let h = Vector3::new(lx, ly, lz) / 2.0;
    let vertices = (0..8)
        .map(|i| {
            Vector3::new(
                if i & 1 == 0 { -h.x } else { h.x },
                if i & 2 == 0 { -h.y } else { h.y },
                if i & 4 == 0 { -h.z } else { h.z },
            )
        })
        .collect();
    let faces = vec![
        [0, 2, 1],
        [1, 2, 3], // z = −h
        [4, 5, 6],
        [5, 7, 6], // z = +h
        [0, 1, 4],
        [1, 5, 4], // y = −h
        [2, 6, 3],
        [3, 6, 7], // y = +h
        [0, 4, 2],
        [2, 4, 6], // x = −h
        [1, 3, 5],
        [3, 7, 5], // x = +h
    ];
    TriMesh { vertices, faces }
}

/// A prism: the polygon `outline` (counter-clockwise in x-y, star-shaped about the
/// origin) extruded to `thickness` m along z.
pub fn prism(outline: &[[f64; 2]], thickness: f64) -> TriMesh {
    let n = outline.len() as u32;
    let h = thickness / 2.0;
    let mut vertices = Vec::with_capacity(outline.len() * 2 + 2);
    for z in [-h, h] {
        vertices.extend(outline.iter().map(|p| Vector3::new(p[0], p[1], z)));
    }
    vertices.push(Vector3::new(0.0, 0.0, -h));
    vertices.push(Vector3::new(0.0, 0.0, h));
    let (cb, ct) = (2 * n, 2 * n + 1);
    let mut faces = Vec::new();
    for i in 0..n {
        let j = (i + 1) % n;
        faces.push([cb, j, i]); // bottom, seen from −z
        faces.push([ct, n + i, n + j]); // top
        faces.push([i, j, n + j]); // side
        faces.push([i, n + j, n + i]);
    }
    centred(TriMesh { vertices, faces })
}

/// A closed cylinder of diameter `d` and length `l` m along z, `segments` around.
pub fn cylinder(d: f64, l: f64, segments: u32) -> TriMesh {
    // Circumscribed polygon of equal area, so the volume is the cylinder's.
    let n = segments.max(8);
    let r = d / 2.0 * (2.0 * PI / (f64::from(n) * (2.0 * PI / f64::from(n)).sin())).sqrt();
    let outline: Vec<[f64; 2]> = (0..n)
        .map(|i| {
            let a = 2.0 * PI * f64::from(i) / f64::from(n);
            [r * a.cos(), r * a.sin()]
        })
        .collect();
    prism(&outline, l)
}

/// A sheet over `length` × `width` m with height field `h(x, y)` and `thickness`
/// measured along the surface normal (a real foil's thickness, so that its volume is
/// its mid-surface area × thickness), closed by side walls: a thin solid (foils,
/// textiles).
fn sheet(
    length: f64,
    width: f64,
    thickness: f64,
    cells: (u32, u32),
    h: impl Fn(f64, f64) -> f64,
) -> TriMesh {
    let (nu, nv) = (cells.0.max(2), cells.1.max(2));
    let idx = |i: u32, j: u32, top: bool| (u32::from(top) * (nu + 1) * (nv + 1)) + j * (nu + 1) + i;
    let mut vertices = Vec::with_capacity(2 * ((nu + 1) * (nv + 1)) as usize);
    // The normal of the height field by central differences at a tenth of a cell.
    let (du, dv) = (length / f64::from(nu) * 0.1, width / f64::from(nv) * 0.1);
    let normal = |x: f64, y: f64| {
        let hx = (h(x + du, y) - h(x - du, y)) / (2.0 * du);
        let hy = (h(x, y + dv) - h(x, y - dv)) / (2.0 * dv);
        Vector3::new(-hx, -hy, 1.0).normalize()
    };
    for top in [false, true] {
        let side = if top { 0.5 } else { -0.5 };
        for j in 0..=nv {
            for i in 0..=nu {
                let x = (f64::from(i) / f64::from(nu) - 0.5) * length;
                let y = (f64::from(j) / f64::from(nv) - 0.5) * width;
                vertices.push(Vector3::new(x, y, h(x, y)) + normal(x, y) * (side * thickness));
            }
        }
    }
    let mut faces = Vec::new();
    for j in 0..nv {
        for i in 0..nu {
            let (a, b, c, d) = (
                idx(i, j, true),
                idx(i + 1, j, true),
                idx(i + 1, j + 1, true),
                idx(i, j + 1, true),
            );
            faces.push([a, b, c]);
            faces.push([a, c, d]);
            let (a, b, c, d) = (
                idx(i, j, false),
                idx(i + 1, j, false),
                idx(i + 1, j + 1, false),
                idx(i, j + 1, false),
            );
            faces.push([a, c, b]);
            faces.push([a, d, c]);
        }
    }
    // Side walls along the boundary, walked counter-clockwise seen from +z.
    let mut ring = Vec::new();
    ring.extend((0..nu).map(|i| (i, 0)));
    ring.extend((0..nv).map(|j| (nu, j)));
    ring.extend((0..nu).map(|i| (nu - i, nv)));
    ring.extend((0..nv).map(|j| (0, nv - j)));
    for k in 0..ring.len() {
        let (p, q) = (ring[k], ring[(k + 1) % ring.len()]);
        let (pb, qb, pt, qt) = (
            idx(p.0, p.1, false),
            idx(q.0, q.1, false),
            idx(p.0, p.1, true),
            idx(q.0, q.1, true),
        );
        faces.push([pb, qb, qt]);
        faces.push([pb, qt, pt]);
    }
    centred(TriMesh { vertices, faces })
}

/// A smooth random field: a sum of `n` random plane waves with the given amplitude
/// and wavelength range.
fn waves(rng: &mut Pcg64Mcg, n: usize, amplitude: f64, wavelength: (f64, f64)) -> Vec<[f64; 4]> {
    (0..n)
        .map(|_| {
            let dir = uniform(rng, 0.0, 2.0 * PI);
            let k = 2.0 * PI / uniform(rng, wavelength.0, wavelength.1);
            [
                k * dir.cos(),
                k * dir.sin(),
                uniform(rng, 0.0, 2.0 * PI),
                amplitude * uniform(rng, 0.3, 1.0) / (n as f64).sqrt(),
            ]
        })
        .collect()
}

fn wave_height(w: &[[f64; 4]], x: f64, y: f64) -> f64 {
    w.iter()
        .map(|[kx, ky, ph, a]| a * (kx * x + ky * y + ph).sin())
        .sum()
}

/// A 3D plastic piece: an irregular solid, a sphere of diameter `size` m deformed by
/// random bumps and squashed along two axes.
pub fn plastic(size: f64, rng: &mut Pcg64Mcg) -> TriMesh {
    let mut m = unit_icosphere(3);
    let bumps: Vec<(Vector3<f64>, f64, f64)> = (0..7)
        .map(|_| {
            let z = uniform(rng, -1.0, 1.0);
            let phi = uniform(rng, 0.0, 2.0 * PI);
            let r = (1.0 - z * z).sqrt();
            (
                Vector3::new(r * phi.cos(), r * phi.sin(), z),
                uniform(rng, -0.25, 0.35),
                uniform(rng, 0.35, 0.8),
            )
        })
        .collect();
    let axes = Vector3::new(1.0, uniform(rng, 0.55, 0.9), uniform(rng, 0.35, 0.7));
    for p in &mut m.vertices {
        let r: f64 = 1.0
            + bumps
                .iter()
                .map(|(c, a, s)| a * (-(*p - c).norm_squared() / (2.0 * s * s)).exp())
                .sum::<f64>();
        *p = (*p * r.max(0.2)).component_mul(&axes) * (size / 2.0);
    }
    centred(m)
}

/// A cardboard piece: a random convex-ish polygon about `length` × `width` m, extruded.
pub fn cardboard(length: f64, width: f64, thickness: f64, rng: &mut Pcg64Mcg) -> TriMesh {
    let n = 6 + (rng.next_u32() % 5) as usize;
    let offsets: Vec<f64> = (0..n).map(|_| uniform(rng, -0.25, 0.25)).collect();
    let outline: Vec<[f64; 2]> = (0..n)
        .map(|i| {
            let a = 2.0 * PI * (i as f64 + 0.5 * offsets[i]) / n as f64;
            let r = uniform(rng, 0.85, 1.0);
            // Between an ellipse and a rectangle: superellipse of exponent 4.
            let (c, s) = (a.cos(), a.sin());
            let k = (c.abs().powi(4) + s.abs().powi(4)).powf(-0.25);
            [r * k * c * length / 2.0, r * k * s * width / 2.0]
        })
        .collect();
    prism(&outline, thickness)
}

/// A foil: a thin sheet bent into a random curve with gentle waves.
pub fn foil(length: f64, width: f64, thickness: f64, rng: &mut Pcg64Mcg) -> TriMesh {
    let bend = uniform(rng, 0.6, 1.6) / length; // curvature, 1/m
    let twist = uniform(rng, -0.8, 0.8) / (length * width).sqrt();
    let w = waves(rng, 4, 0.06 * width, (0.6 * length, 2.0 * length));
    sheet(length, width, thickness, (24, 16), move |x, y| {
        0.5 * bend * x * x + twist * x * y + wave_height(&w, x, y)
    })
}

/// A textile piece: a sheet crumpled by random short waves.
pub fn textile(length: f64, width: f64, thickness: f64, rng: &mut Pcg64Mcg) -> TriMesh {
    let w = waves(rng, 10, 0.18 * width, (0.25 * length, 0.8 * length));
    let bend = uniform(rng, -1.0, 1.0) / length;
    sheet(length, width, thickness, (32, 24), move |x, y| {
        0.5 * bend * y * y + wave_height(&w, x, y)
    })
}

#[cfg(test)]
mod tests {
    use rand_core::SeedableRng;

    use super::*;
    use crate::mesh::{cauchy_area, silhouette_area};

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    #[test]
    fn closed_forms_of_the_model_particles() {
        let a = 0.02;
        let cube = cuboid(a, a, a);
        assert!(cube.topology().is_closed());
        let vi = cube.volume_integrals();
        assert!(rel(vi.volume, a * a * a) < 1e-12);
        assert!(vi.centroid.norm() < 1e-15);
        let m = 0.245e-3;
        let i = vi.inertia(m);
        for k in 0..3 {
            assert!(rel(i[(k, k)], m * a * a / 6.0) < 1e-9, "{i}");
        }
        assert!(rel(cube.area(), 6.0 * a * a) < 1e-12);

        let s = sphere(0.03, 4);
        assert!(s.topology().is_closed());
        let vs = s.volume_integrals();
        assert!(rel(vs.volume, PI / 6.0 * 0.03f64.powi(3)) < 1e-12);
        let disc = PI * 0.015 * 0.015;
        let aw = s.area_vectors();
        assert!(rel(cauchy_area(&aw, &Vector3::y()), disc) < 1e-3);
        assert!(rel(silhouette_area(&s, &Vector3::y(), 400), disc) < 3e-3);

        let c = cylinder(0.01, 0.03, 64);
        assert!(c.topology().is_closed());
        assert!(rel(c.volume_integrals().volume, PI * 0.005 * 0.005 * 0.03) < 1e-12);
        let ic = c.volume_integrals().inertia(1.0);
        let v = c.volume_integrals().volume;
        // Solid cylinder: I_zz = m r²/2; the polygon of equal area is within 0.3 %.
        assert!(
            rel(ic[(2, 2)], 0.005 * 0.005 / 2.0) < 3e-3,
            "{}",
            ic[(2, 2)]
        );
        assert!(v > 0.0);
    }

    #[test]
    fn random_fractions_are_closed_solids() {
        let mut rng = Pcg64Mcg::seed_from_u64(7);
        let shapes = [
            plastic(0.04, &mut rng),
            cardboard(0.06, 0.04, 0.003, &mut rng),
            foil(0.08, 0.05, 0.00015, &mut rng),
            textile(0.06, 0.04, 0.001, &mut rng),
        ];
        for m in &shapes {
            let t = m.topology();
            assert!(t.is_closed(), "{t:?}");
            let vi = m.volume_integrals();
            assert!(vi.volume > 0.0, "outward orientation gives positive volume");
            assert!(vi.centroid.norm() < 1e-9);
            // A body's silhouette never exceeds Cauchy's layered projection.
            for d in [Vector3::x(), Vector3::y(), Vector3::z()] {
                let s = silhouette_area(m, &d, 300);
                let c = cauchy_area(&m.area_vectors(), &d);
                assert!(s <= c * 1.01, "{s} vs {c}");
            }
        }
        // Foil volume: mid-surface area × thickness (thickness along the normal). The
        // mid-surface area is half the solid's area less its thin side walls.
        let foil = &shapes[2];
        let foil_v = foil.volume_integrals().volume;
        let mid = (foil.area() - 2.0 * (0.08 + 0.05) * 0.00015) / 2.0;
        assert!(mid > 0.08 * 0.05, "the sheet is curved");
        assert!(
            rel(foil_v, mid * 0.00015) < 2e-3,
            "{foil_v} vs {}",
            mid * 0.00015
        );
    }
}
