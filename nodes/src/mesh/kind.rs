//! `synth.shape`: a particle mesh with mass, from a generator and its dimensions.

use rand_core::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{KindSpec, NodeContext, NodeError, NodeKind, ParamSpec, ParamType, PortSpec};

use super::particle::{AeroModel, MESH, MESH_FILE, PARTICLE_FILE, Particle};
use super::{TriMesh, shapes, write_ply};

/// The shapes `synth.shape` makes.
const SHAPES: [&str; 8] = [
    "sphere",
    "cube",
    "cylinder",
    "plate",
    "plastic",
    "cardboard",
    "foil",
    "textile",
];

/// The `synth.shape` kind.
pub struct SynthShape {
    spec: KindSpec,
}

#[derive(Deserialize)]
struct Params {
    shape: String,
    diameter_mm: f64,
    edge_mm: f64,
    length_mm: f64,
    width_mm: f64,
    thickness_mm: f64,
    mass_g: f64,
    density_kg_m3: f64,
    albedo: f64,
    resolution: u32,
    seed: u64,
}

/// Per-shape defaults: dimensions (mm), density (kg/m³), fraction and aerodynamics.
struct Defaults {
    diameter: f64,
    edge: f64,
    length: f64,
    width: f64,
    thickness: f64,
    mass_g: f64,
    density: f64,
    fraction: &'static str,
    aero: AeroModel,
}

fn defaults(shape: &str) -> Defaults {
    let aero = |cd: [f64; 3], corner: f64, cp: [f64; 3]| AeroModel {
        cd_body: cd,
        cd_corner: corner,
        cp_body: cp,
        rot_damping: 0.05,
    };
    let base = Defaults {
        diameter: 30.0,
        edge: 20.0,
        length: 0.0,
        width: 0.0,
        thickness: 0.0,
        mass_g: 0.0,
        density: 0.0,
        fraction: "model",
        aero: aero([0.47; 3], 0.0, [0.0; 3]),
    };
    match shape {
        // The paper's Styrofoam ball (Table 3) and cube (§4.1).
        "sphere" => Defaults {
            mass_g: 0.3,
            ..base
        },
        "cube" => Defaults {
            mass_g: 0.245,
            aero: aero([1.05; 3], -0.25, [0.0; 3]),
            ..base
        },
        "cylinder" => Defaults {
            diameter: 10.0,
            length: 30.0,
            density: 200.0,
            aero: aero([1.2, 1.2, 0.82], 0.0, [0.0, 0.0, 0.1]),
            ..base
        },
        "plate" => Defaults {
            length: 40.0,
            width: 30.0,
            thickness: 2.0,
            density: 300.0,
            aero: aero([0.9, 0.9, 1.17], 0.0, [0.1, 0.1, 0.0]),
            ..base
        },
        "plastic" => Defaults {
            length: 40.0,
            density: 75.0,
            fraction: "plastics",
            aero: aero([1.3, 1.65, 2.0], 0.0, [0.03, 0.05, 0.08]),
            ..base
        },
        "cardboard" => Defaults {
            length: 60.0,
            width: 40.0,
            thickness: 3.0,
            density: 190.0,
            fraction: "cardboard",
            aero: aero([0.9, 0.9, 1.6], 0.0, [0.12, 0.12, 0.0]),
            ..base
        },
        "foil" => Defaults {
            length: 80.0,
            width: 50.0,
            thickness: 0.1,
            density: 920.0,
            fraction: "foils",
            aero: aero([0.6, 0.6, 2.0], 0.0, [0.15, 0.15, 0.0]),
            ..base
        },
        _ => Defaults {
            length: 60.0,
            width: 40.0,
            thickness: 1.0,
            density: 250.0,
            fraction: "textiles",
            aero: aero([1.1, 1.1, 1.6], 0.0, [0.1, 0.1, 0.0]),
            ..base
        },
    }
}

fn or(v: f64, default: f64) -> f64 {
    if v > 0.0 { v } else { default }
}

impl SynthShape {
    /// The kind with its spec.
    pub fn new() -> SynthShape {
        let mm = |name: &str, doc: &str| {
            ParamSpec::optional(name, ParamType::Float, json!(0.0), doc)
                .unit("mm")
                .range(Some(0.0), Some(10_000.0))
        };
        SynthShape {
            spec: KindSpec {
                name: "synth.shape".into(),
                version: 2,
                summary: "A closed particle mesh with mass: model particles and random RDF shapes".into(),
                doc: "Shapes: sphere (diameter_mm, default 30 mm, 0.3 g: the paper's Styrofoam ball), cube \
                      (edge_mm, 20 mm, 0.245 g), cylinder (diameter_mm 10, length_mm 30, along z), plate \
                      (length × width × thickness 40 × 30 × 2 mm), and seeded random RDF-like shapes: plastic \
                      (irregular solid about length_mm = 40 mm), cardboard (thick flat piece, 60 × 40 × 3 mm), \
                      foil (thin curved sheet, 80 × 50 × 0.1 mm), textile (crumpled piece, 60 × 40 × 1 mm). \
                      A dimension of 0 takes the shape's default. Mass from mass_g, else from density_kg_m3, \
                      else the shape's default density. The mesh is in metres, centroid at the origin, flat \
                      pieces in the x-y plane; particle.json carries the shape's default aerodynamic model."
                    .into(),
                inputs: vec![],
                any_inputs: None,
                outputs: vec![PortSpec::new("mesh", MESH, "mesh.ply (metres) and particle.json")],
                params: vec![
                    ParamSpec::required(
                        "shape",
                        ParamType::Choice(SHAPES.iter().map(|s| s.to_string()).collect()),
                        "which particle",
                    ),
                    mm("diameter_mm", "sphere and cylinder diameter (0: default)"),
                    mm("edge_mm", "cube edge (0: default)"),
                    mm("length_mm", "cylinder length; longest side of plates and RDF pieces (0: default)"),
                    mm("width_mm", "width of plates and sheets (0: default)"),
                    mm("thickness_mm", "thickness of plates and sheets (0: default)"),
                    ParamSpec::optional("mass_g", ParamType::Float, json!(0.0), "mass (0: from the density)")
                        .unit("g")
                        .range(Some(0.0), Some(1e6)),
                    ParamSpec::optional(
                        "density_kg_m3",
                        ParamType::Float,
                        json!(0.0),
                        "density when mass_g is 0 (0: the shape's default)",
                    )
                    .unit("kg/m³")
                    .range(Some(0.0), Some(30_000.0)),
                    ParamSpec::optional("albedo", ParamType::Float, json!(0.85), "diffuse reflectance")
                        .range(Some(0.0), Some(1.0)),
                    ParamSpec::optional(
                        "resolution",
                        ParamType::Int,
                        json!(4),
                        "sphere: icosphere subdivisions (4: 5120 triangles); cylinder: 16 × this segments",
                    )
                    .range(Some(1.0), Some(7.0)),
                    ParamSpec::optional("seed", ParamType::Int, json!(1), "seed of the random shapes")
                        .range(Some(0.0), None),
                ],
            },
        }
    }
}

impl Default for SynthShape {
    fn default() -> Self {
        SynthShape::new()
    }
}

/// The mesh and particle description for these parameters.
fn build(p: &Params) -> Result<(TriMesh, Particle), NodeError> {
    let d = defaults(&p.shape);
    let mm = 1e-3;
    let mut rng = Pcg64Mcg::seed_from_u64(p.seed);
    let length = or(p.length_mm, d.length) * mm;
    let width = or(p.width_mm, d.width) * mm;
    let thickness = or(p.thickness_mm, d.thickness) * mm;
    let random = matches!(
        p.shape.as_str(),
        "plastic" | "cardboard" | "foil" | "textile"
    );
    let mesh = match p.shape.as_str() {
        "sphere" => shapes::sphere(or(p.diameter_mm, d.diameter) * mm, p.resolution),
        "cube" => {
            let a = or(p.edge_mm, d.edge) * mm;
            shapes::cuboid(a, a, a)
        }
        "cylinder" => shapes::cylinder(
            or(p.diameter_mm, d.diameter) * mm,
            length,
            16 * p.resolution,
        ),
        "plate" => shapes::cuboid(length, width, thickness),
        "plastic" => shapes::plastic(length, &mut rng),
        "cardboard" => shapes::cardboard(length, width, thickness, &mut rng),
        "foil" => shapes::foil(length, width, thickness, &mut rng),
        "textile" => shapes::textile(length, width, thickness, &mut rng),
        other => return Err(NodeError::new(format!("unknown shape `{other}`"))),
    };
    let volume = mesh.volume_integrals().volume;
    let mass_kg = if p.mass_g > 0.0 {
        p.mass_g * 1e-3
    } else if p.density_kg_m3 > 0.0 {
        p.density_kg_m3 * volume
    } else if d.mass_g > 0.0 {
        d.mass_g * 1e-3
    } else {
        d.density * volume
    };
    let e = mesh.extent() * 1e3;
    let particle = Particle {
        shape: p.shape.clone(),
        fraction: d.fraction.into(),
        mass_kg,
        volume_m3: volume,
        density_kg_m3: mass_kg / volume,
        extent_mm: [e.x, e.y, e.z],
        albedo: p.albedo,
        aero: d.aero,
        seed: if random { p.seed } else { 0 },
    };
    Ok((mesh, particle))
}

impl NodeKind for SynthShape {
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
        let (mesh, particle) = build(&p)?;
        let dir = ctx.out_dir("mesh")?;
        let write = |name: &str, bytes: &[u8]| {
            std::fs::write(dir.join(name), bytes)
                .map_err(|e| NodeError::new(format!("writing {name}: {e}")))
        };
        write(MESH_FILE, &write_ply(&mesh))?;
        let json = serde_json::to_vec_pretty(&particle)
            .map_err(|e| NodeError::new(format!("{PARTICLE_FILE}: {e}")))?;
        write(PARTICLE_FILE, &json)
    }
}
