//! `mesh.properties`: the geometry of a closed particle mesh in metres (paper §2.1,
//! Table 1): volume, surface area, centre of mass, inertia tensor about it (parry3d's
//! polyhedral mass properties, Mirtich's integrals), principal moments and axes,
//! volume-equivalent diameter, sphericity, bounding dimensions, density. Output
//! `Geometry` (`geometry.json`).

use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};
use parry3d_f64::mass_properties::MassProperties;
use serde::{Deserialize, Serialize};
use serde_json::json;

use dragflow_engine::{
    Artifact, KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec,
};

use super::TriMesh;
use super::particle::{MESH, load_mesh};
use crate::pointcloud::Units;

/// Artifact type of mesh geometry.
pub const GEOMETRY: &str = "Geometry";
/// The file of a `Geometry` artifact.
pub const GEOMETRY_FILE: &str = "geometry.json";

/// The geometry of a particle, SI units, in the mesh's frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Geometry {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Where the mass came from (`parameter mass_g` or `parameter density_kg_m3 × volume`).
    pub mass_source: String,
    /// Enclosed volume, m³.
    pub volume_m3: f64,
    /// Surface area, m².
    pub area_m2: f64,
    /// Density, kg/m³.
    pub density_kg_m3: f64,
    /// Centre of mass, m.
    pub com_m: [f64; 3],
    /// Inertia tensor about the centre of mass, kg·m², row-major.
    pub inertia_kg_m2: [[f64; 3]; 3],
    /// Principal moments, ascending, kg·m².
    pub principal_moments_kg_m2: [f64; 3],
    /// Principal axes (unit, columns of a proper rotation; row k is axis k).
    pub principal_axes: [[f64; 3]; 3],
    /// Volume-equivalent sphere diameter d_v = (6V/π)^(1/3), m.
    pub d_v_m: f64,
    /// Sphericity ψ = π^(1/3) (6V)^(2/3) / A.
    pub sphericity: f64,
    /// Extent along the mesh axes x, y, z, m.
    pub bbox_m: [f64; 3],
    /// Extent along the principal axes (smallest moment first), m.
    pub principal_extent_m: [f64; 3],
    /// Vertices and faces of the mesh.
    pub vertices: usize,
    /// See `vertices`.
    pub faces: usize,
    /// How the mesh was made.
    pub source: String,
}

/// The `mesh.properties` kind.
pub struct MeshProperties {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    mass_g: f64,
    density_kg_m3: f64,
}

impl MeshProperties {
    /// The kind with its spec.
    pub fn new() -> MeshProperties {
        MeshProperties {
            spec: KindSpec {
                name: "mesh.properties".into(),
                version: 2, // 2: no mass from particle.json (truth)
                summary: "Volume, area, centre of mass, inertia, d_v, sphericity of a closed mesh".into(),
                doc: "Mass from mass_g, else from density_kg_m3 × volume (never from a simulated particle's truth). \
                      The mesh must be closed, consistently oriented and in metres (mesh.scale converts SfM \
                      units). Inertia about the centre of mass by parry3d (exact for the polyhedron); \
                      principal moments ascending with their axes; sphericity ψ = π^⅓ (6V)^⅔ / A."
                    .into(),
                inputs: vec![PortSpec::new("mesh", MESH, "closed mesh in metres")],
                any_inputs: None,
                outputs: vec![PortSpec::new("geometry", GEOMETRY, "geometry.json")],
                params: vec![
                    ParamSpec::optional("mass_g", ParamType::Float, json!(0.0), "particle mass (0: from density_kg_m3)")
                        .unit("g")
                        .range(Some(0.0), None),
                    ParamSpec::optional("density_kg_m3", ParamType::Float, json!(0.0), "density (when mass_g is 0)")
                        .unit("kg/m³")
                        .range(Some(0.0), None),
                ],
            },
        }
    }
}

impl Default for MeshProperties {
    fn default() -> Self {
        MeshProperties::new()
    }
}

/// Extent of points along three unit axes.
fn extent_along(mesh: &TriMesh, axes: &[Vector3<f64>; 3]) -> [f64; 3] {
    axes.map(|a| {
        let (lo, hi) = mesh
            .vertices
            .iter()
            .map(|v| v.dot(&a))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
                (l.min(x), h.max(x))
            });
        hi - lo
    })
}

/// The geometry of a closed, outward mesh in metres with the given mass.
pub fn geometry(mesh: &TriMesh, mass_kg: f64) -> Result<Geometry, String> {
    let topo = mesh.topology();
    if !topo.is_closed() {
        return Err(format!(
            "the mesh is not closed and consistently oriented ({topo:?})"
        ));
    }
    // parry3d returns |V| for inward meshes: the sign comes from the divergence theorem.
    let signed = mesh.volume_integrals().volume;
    if signed.is_nan() || signed <= 0.0 {
        return Err(format!(
            "the mesh encloses a volume of {signed:e} m³ (inward normals?)"
        ));
    }
    let vertices: Vec<Point3<f64>> = mesh.vertices.iter().map(|v| Point3::from(*v)).collect();
    // parry3d integrates with unit density; the mass scales the tensor afterwards.
    let mp = MassProperties::from_trimesh(1.0, &vertices, &mesh.faces);
    let volume = mp.mass();
    if volume.is_nan() || volume <= 0.0 {
        return Err(format!(
            "the mesh encloses a volume of {volume:e} m³ (inward normals?)"
        ));
    }
    let density = mass_kg / volume;
    let inertia: Matrix3<f64> = mp.reconstruct_inertia_matrix() * density;
    let area = mesh.area();
    let eig = SymmetricEigen::new(inertia);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let mut axes: [Vector3<f64>; 3] = order.map(|i| eig.eigenvectors.column(i).into_owned());
    for a in axes.iter_mut().take(2) {
        let big = a.iamax();
        if a[big] < 0.0 {
            *a = -*a;
        }
    }
    axes[2] = axes[0].cross(&axes[1]);
    let d_v = (6.0 * volume / std::f64::consts::PI).cbrt();
    Ok(Geometry {
        mass_kg,
        mass_source: String::new(),
        volume_m3: volume,
        area_m2: area,
        density_kg_m3: density,
        com_m: [mp.local_com.x, mp.local_com.y, mp.local_com.z],
        inertia_kg_m2: [0, 1, 2].map(|r| [0, 1, 2].map(|c| inertia[(r, c)])),
        principal_moments_kg_m2: order.map(|i| eig.eigenvalues[i]),
        principal_axes: axes.map(|a| [a.x, a.y, a.z]),
        d_v_m: d_v,
        sphericity: std::f64::consts::PI.cbrt() * (6.0 * volume).powf(2.0 / 3.0) / area,
        bbox_m: extent_along(mesh, &[Vector3::x(), Vector3::y(), Vector3::z()]),
        principal_extent_m: extent_along(mesh, &axes),
        vertices: mesh.vertices.len(),
        faces: mesh.faces.len(),
        source: String::new(),
    })
}

/// Reads a `Geometry` artifact.
pub fn load_geometry(ctx: &NodeContext<'_>, a: &Artifact) -> Result<Geometry, NodeError> {
    let bytes = ctx.read_file(a, GEOMETRY_FILE)?;
    serde_json::from_slice(&bytes).map_err(|e| NodeError::new(format!("{GEOMETRY_FILE}: {e}")))
}

impl NodeKind for MeshProperties {
    fn spec(&self) -> &KindSpec {
        &self.spec
    }

    fn check(
        &self,
        params: &dragflow_engine::Params,
        _wired: &[String],
    ) -> Vec<dragflow_engine::ParamIssue> {
        crate::params::decode_issues::<Params>(&self.spec, params)
    }

    fn run(&self, ctx: &mut NodeContext<'_>) -> Result<(), NodeError> {
        let p: Params = ctx.params_as()?;
        let loaded = load_mesh(ctx, ctx.input("mesh")?)?;
        if loaded.info.units != Units::M {
            return Err(NodeError::new(
                "the mesh is in SfM model units: scale it to metres with mesh.scale first",
            ));
        }
        let volume = loaded.mesh.volume_integrals().volume;
        let (mass, source) = if p.mass_g > 0.0 {
            (p.mass_g * 1e-3, "parameter mass_g".to_string())
        } else if p.density_kg_m3 > 0.0 {
            (
                p.density_kg_m3 * volume,
                "parameter density_kg_m3 × volume".to_string(),
            )
        } else {
            // Never particle.json: a measurement does not read the simulator's truth.
            return Err(NodeError::new(
                "no mass: set mass_g (the weighed mass, e.g. `${particle.mass_g}` from the \
                 particle manifest) or density_kg_m3",
            ));
        };
        let mut g = geometry(&loaded.mesh, mass).map_err(NodeError::new)?;
        g.mass_source = source;
        g.source = loaded.info.source;
        let json = serde_json::to_vec_pretty(&g)
            .map_err(|e| NodeError::new(format!("{GEOMETRY_FILE}: {e}")))?;
        std::fs::write(ctx.out_dir("geometry")?.join(GEOMETRY_FILE), json)
            .map_err(|e| NodeError::new(format!("writing {GEOMETRY_FILE}: {e}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::{cuboid, cylinder};

    fn rel(a: f64, b: f64) -> f64 {
        (a / b - 1.0).abs()
    }

    #[test]
    fn box_closed_forms() {
        let (a, b, c) = (0.03, 0.02, 0.01);
        let m = 0.004;
        let g = geometry(&cuboid(a, b, c), m).unwrap();
        assert!(rel(g.volume_m3, a * b * c) < 1e-9);
        assert!(rel(g.area_m2, 2.0 * (a * b + b * c + a * c)) < 1e-9);
        let ix = m * (b * b + c * c) / 12.0;
        let iy = m * (a * a + c * c) / 12.0;
        let iz = m * (a * a + b * b) / 12.0;
        assert!(
            rel(g.inertia_kg_m2[0][0], ix) < 1e-9,
            "{} vs {ix}",
            g.inertia_kg_m2[0][0]
        );
        assert!(rel(g.inertia_kg_m2[1][1], iy) < 1e-9);
        assert!(rel(g.inertia_kg_m2[2][2], iz) < 1e-9);
        assert!(g.inertia_kg_m2[0][1].abs() < 1e-9 * ix);
        let mut want = [ix, iy, iz];
        want.sort_by(f64::total_cmp);
        for (got, want) in g.principal_moments_kg_m2.iter().zip(want) {
            assert!(rel(*got, want) < 1e-9);
        }
        assert!(g.com_m.iter().all(|x| x.abs() < 1e-12));
        assert!(rel(g.d_v_m, (6.0 * a * b * c / std::f64::consts::PI).cbrt()) < 1e-9);
        assert!(rel(g.bbox_m[0], a) < 1e-12 && rel(g.principal_extent_m[2], c) < 1e-9);
        // The 20 mm, 0.245 g cube of Table 1: I = m a²/6 = 16.33e-9 kg·m².
        let cube = geometry(&cuboid(0.02, 0.02, 0.02), 0.245e-3).unwrap();
        let i0 = 0.245e-3 * 0.02 * 0.02 / 6.0;
        assert!(rel(cube.inertia_kg_m2[1][1], i0) < 1e-9);
        assert!((i0 - 16.33e-9).abs() < 0.01e-9);
        assert!(
            rel(
                cube.sphericity,
                std::f64::consts::PI.cbrt() * 6f64.powf(2.0 / 3.0) / 6.0
            ) < 1e-9
        );
    }

    #[test]
    fn cylinder_closed_forms() {
        // shapes::cylinder is a prism over a regular n-gon (circumradius R) of the
        // circle's area. Its closed forms: V = A l; I_zz = m R² (2 + cos 2π/n) / 6;
        // I_xx = I_yy = m (R² (2 + cos 2π/n) / 12 + l² / 12); → m r²/2 as n → ∞.
        let (d, l, n) = (0.01, 0.03, 64u32);
        let mesh = cylinder(d, l, n);
        let m = 0.002;
        let g = geometry(&mesh, m).unwrap();
        let r = d / 2.0;
        let nf = f64::from(n);
        let big_r = r
            * (2.0 * std::f64::consts::PI / (nf * (2.0 * std::f64::consts::PI / nf).sin())).sqrt();
        let c = 2.0 + (2.0 * std::f64::consts::PI / nf).cos();
        assert!(rel(g.volume_m3, std::f64::consts::PI * r * r * l) < 1e-9);
        let izz = m * big_r * big_r * c / 6.0;
        let ixx = m * (big_r * big_r * c / 12.0 + l * l / 12.0);
        assert!(
            rel(g.inertia_kg_m2[2][2], izz) < 1e-9,
            "{} vs {izz}",
            g.inertia_kg_m2[2][2]
        );
        assert!(rel(g.inertia_kg_m2[0][0], ixx) < 1e-9);
        assert!(rel(g.inertia_kg_m2[1][1], ixx) < 1e-9);
        assert!(
            rel(izz, m * r * r / 2.0) < 2e-3,
            "the polygon is close to the circle"
        );
        // parry3d agrees with the project's own polyhedral integrals.
        let own = mesh.volume_integrals().inertia(m);
        assert!(rel(g.inertia_kg_m2[0][0], own[(0, 0)]) < 1e-9);
    }

    #[test]
    fn open_or_inverted_meshes_are_refused() {
        let mut m = cuboid(1.0, 1.0, 1.0);
        m.faces.pop();
        assert!(geometry(&m, 1.0).unwrap_err().contains("not closed"));
        let mut inv = cuboid(1.0, 1.0, 1.0);
        inv.faces.iter_mut().for_each(|f| f.swap(1, 2));
        assert!(geometry(&inv, 1.0).unwrap_err().contains("volume"));
    }
}
