//! The scene of the photogrammetry station, in metres around the particle's centroid:
//! points on the particle's surface and on everything else that SfM reconstructs
//! (mounting rod and its shadow, black background at the particle's rim, a scale bar
//! with two coloured targets, stray outliers), each with a colour and a normal.

use nalgebra::{Rotation3, Unit, Vector3};
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;

use crate::mesh::TriMesh;
use crate::synth::random::uniform;

/// What a scene point is, for the truth counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Label {
    /// On the particle.
    Particle,
    /// On the mounting rod (its shadowed end included).
    Rod,
    /// Near-black background seen at the particle's rim.
    Dark,
    /// On the reference object (scale bar and targets).
    Reference,
    /// A stray outlier.
    Outlier,
}

/// A scene point.
#[derive(Clone, Debug)]
pub struct ScenePoint {
    /// Position, m.
    pub p: Vector3<f64>,
    /// Surface normal (unit, outward).
    pub n: Vector3<f64>,
    /// Colour.
    pub rgb: [u8; 3],
    /// What it is.
    pub label: Label,
}

/// Settings of the scene.
#[derive(Clone, Debug)]
pub struct SceneSettings {
    /// Surface samples on the particle.
    pub particle_points: usize,
    /// Noise of every position (isotropic, per axis), m.
    pub noise_m: f64,
    /// Rod diameter and length, m; the rod leaves the particle's lowest point downwards.
    pub rod_diameter_m: f64,
    /// See `rod_diameter_m`.
    pub rod_length_m: f64,
    /// Length of the rod's shadowed (near-black) end at the particle, m.
    pub shadow_m: f64,
    /// Near-black points, as a fraction of the particle points.
    pub dark_fraction: f64,
    /// Outliers, as a fraction of the particle points.
    pub outlier_fraction: f64,
    /// Centre distance of the two targets of the scale bar, m.
    pub reference_m: f64,
    /// Diameter of the targets, m.
    pub target_diameter_m: f64,
    /// The particle's albedo (its grey level).
    pub albedo: f64,
    /// Grey levels of the black background at the rim and of the rod's shadow: a
    /// uniform range, lowest and highest.
    pub background_grey: [f64; 2],
    /// Colours of the two targets of the scale bar.
    pub target_colours: [[u8; 3]; 2],
}

/// The simulator's default colours of the two targets of the scale bar (red and blue).
pub const TARGET_COLOURS: [[u8; 3]; 2] = [[220, 40, 40], [40, 70, 220]];

/// The scene and where the targets' centres are (m).
pub struct Scene {
    /// All points, particle first.
    pub points: Vec<ScenePoint>,
    /// Centres of the two targets.
    pub targets: [Vector3<f64>; 2],
}

/// Area-weighted uniform samples on a mesh: positions and the faces' normals.
pub fn sample_surface(
    mesh: &TriMesh,
    n: usize,
    rng: &mut Pcg64Mcg,
) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let mut cum = Vec::with_capacity(mesh.faces.len());
    let mut total = 0.0;
    for f in &mesh.faces {
        let [a, b, c] = mesh.triangle(f);
        total += (b - a).cross(&(c - a)).norm() / 2.0;
        cum.push(total);
    }
    let mut out = Vec::with_capacity(n);
    if total <= 0.0 {
        return out;
    }
    for _ in 0..n {
        let u = uniform(rng, 0.0, total);
        let i = cum.partition_point(|&c| c < u).min(mesh.faces.len() - 1);
        let [a, b, c] = mesh.triangle(&mesh.faces[i]);
        let (mut s, mut t) = (uniform(rng, 0.0, 1.0), uniform(rng, 0.0, 1.0));
        if s + t > 1.0 {
            s = 1.0 - s;
            t = 1.0 - t;
        }
        let nrm = (b - a)
            .cross(&(c - a))
            .try_normalize(1e-300)
            .unwrap_or_else(Vector3::z);
        out.push((a + (b - a) * s + (c - a) * t, nrm));
    }
    out
}

fn gauss(rng: &mut Pcg64Mcg) -> f64 {
    StandardNormal.sample(rng)
}

fn grey(level: f64) -> [u8; 3] {
    let v = level.round().clamp(0.0, 255.0) as u8;
    [v, v, v]
}

/// Builds the scene around `mesh` (metres, centroid at the origin).
pub fn build(mesh: &TriMesh, s: &SceneSettings, rng: &mut Pcg64Mcg) -> Scene {
    let mut points = Vec::new();
    let lowest = mesh
        .vertices
        .iter()
        .copied()
        .min_by(|a, b| a.z.total_cmp(&b.z))
        .unwrap_or_default();
    let rod_r = s.rod_diameter_m / 2.0;
    let radius = mesh.radius();
    // The particle: a textured grey (SfM needs texture), lit evenly (a light box).
    for (p, n) in sample_surface(mesh, s.particle_points, rng) {
        // Where the rod enters, the surface is hidden.
        let d = p - lowest;
        if d.z < s.shadow_m && (d.x * d.x + d.y * d.y).sqrt() < rod_r {
            continue;
        }
        let level = 255.0 * s.albedo * uniform(rng, 0.65, 1.0);
        points.push(noisy(p, n, grey(level), Label::Particle, s.noise_m, rng));
    }
    let spacing = (mesh.area() / s.particle_points.max(1) as f64).sqrt();
    add_rod(&mut points, lowest, s, spacing, rng);
    add_dark(&mut points, mesh, s, rng);
    let targets = add_reference(&mut points, radius, s, spacing, rng);
    add_outliers(&mut points, radius, s, rng);
    Scene { points, targets }
}

fn noisy(
    p: Vector3<f64>,
    n: Vector3<f64>,
    rgb: [u8; 3],
    label: Label,
    noise: f64,
    rng: &mut Pcg64Mcg,
) -> ScenePoint {
    let e = Vector3::new(gauss(rng), gauss(rng), gauss(rng)) * noise;
    ScenePoint {
        p: p + e,
        n,
        rgb,
        label,
    }
}

/// The mounting: a metal rod from the particle's lowest point straight down, dark in
/// the shadow next to the particle, then bright metal.
fn add_rod(
    points: &mut Vec<ScenePoint>,
    top: Vector3<f64>,
    s: &SceneSettings,
    spacing: f64,
    rng: &mut Pcg64Mcg,
) {
    let r = s.rod_diameter_m / 2.0;
    let area = std::f64::consts::PI * s.rod_diameter_m * s.rod_length_m;
    let n = (area / (spacing * spacing)).round() as usize;
    for _ in 0..n {
        let phi = uniform(rng, 0.0, std::f64::consts::TAU);
        let along = uniform(rng, 0.0, s.rod_length_m);
        let nrm = Vector3::new(phi.cos(), phi.sin(), 0.0);
        let p = top + nrm * r - Vector3::z() * along;
        let colour = if along < s.shadow_m {
            grey(uniform(rng, s.background_grey[0], s.background_grey[1]))
        } else {
            grey(uniform(rng, 140.0, 200.0))
        };
        points.push(noisy(p, nrm, colour, Label::Rod, s.noise_m, rng));
    }
}

/// Black background reconstructed at the rim: a thin dark halo up to a few percent
/// of the particle's size outside its surface.
fn add_dark(points: &mut Vec<ScenePoint>, mesh: &TriMesh, s: &SceneSettings, rng: &mut Pcg64Mcg) {
    let n = (s.particle_points as f64 * s.dark_fraction).round() as usize;
    let size = mesh.radius();
    for (p, nrm) in sample_surface(mesh, n, rng) {
        let off = uniform(rng, 0.0, 0.08 * size);
        let colour = grey(uniform(rng, s.background_grey[0], s.background_grey[1]));
        points.push(noisy(
            p + nrm * off,
            nrm,
            colour,
            Label::Dark,
            s.noise_m,
            rng,
        ));
    }
}

/// The scale bar beside the particle: two coloured spherical targets at the reference
/// distance on a thin grey bar.
fn add_reference(
    points: &mut Vec<ScenePoint>,
    radius: f64,
    s: &SceneSettings,
    spacing: f64,
    rng: &mut Pcg64Mcg,
) -> [Vector3<f64>; 2] {
    let mid = Vector3::new(0.0, 2.0 * radius + s.target_diameter_m + 0.01, -radius);
    let half = Vector3::x() * (s.reference_m / 2.0);
    let targets = [mid - half, mid + half];
    let rt = s.target_diameter_m / 2.0;
    let per_target = ((4.0 * std::f64::consts::PI * rt * rt) / (spacing * spacing))
        .round()
        .max(200.0) as usize;
    for (t, colour) in targets.iter().zip(s.target_colours) {
        for _ in 0..per_target {
            let d = loop {
                let v = Vector3::new(gauss(rng), gauss(rng), gauss(rng));
                if let Some(u) = v.try_normalize(1e-9) {
                    break u;
                }
            };
            // Shading varies over the sphere: 80 … 100 % of the colour.
            let shade = uniform(rng, 0.8, 1.0);
            let rgb = colour.map(|c| (c as f64 * shade).round().clamp(0.0, 255.0) as u8);
            points.push(noisy(t + d * rt, d, rgb, Label::Reference, s.noise_m, rng));
        }
    }
    // The bar between the targets (grey, square section of a third of a target).
    let bar = s.target_diameter_m / 3.0;
    let bar_len = s.reference_m - s.target_diameter_m;
    let n_bar = ((4.0 * bar * bar_len) / (spacing * spacing)).round() as usize;
    for _ in 0..n_bar {
        let x = uniform(rng, -bar_len / 2.0, bar_len / 2.0);
        let side = (uniform(rng, 0.0, 4.0) as usize).min(3);
        let u = uniform(rng, -bar / 2.0, bar / 2.0);
        let (off, nrm) = match side {
            0 => (Vector3::new(0.0, bar / 2.0, u), Vector3::y()),
            1 => (Vector3::new(0.0, -bar / 2.0, u), -Vector3::y()),
            2 => (Vector3::new(0.0, u, bar / 2.0), Vector3::z()),
            _ => (Vector3::new(0.0, u, -bar / 2.0), -Vector3::z()),
        };
        let p = mid + Vector3::x() * x + off;
        points.push(noisy(
            p,
            nrm,
            grey(uniform(rng, 110.0, 160.0)),
            Label::Reference,
            s.noise_m,
            rng,
        ));
    }
    targets
}

/// Stray points: half scattered through the station's volume, half within a few
/// percent of the particle's size of its surface (mismatched features).
fn add_outliers(points: &mut Vec<ScenePoint>, radius: f64, s: &SceneSettings, rng: &mut Pcg64Mcg) {
    let n = (s.particle_points as f64 * s.outlier_fraction).round() as usize;
    for k in 0..n {
        let p = if k % 2 == 0 {
            Vector3::new(
                uniform(rng, -3.0, 3.0),
                uniform(rng, -3.0, 3.0),
                uniform(rng, -3.0, 3.0),
            ) * radius
        } else {
            let d = Vector3::new(gauss(rng), gauss(rng), gauss(rng)).normalize();
            d * radius * uniform(rng, 0.3, 1.3)
        };
        let colour = grey(uniform(rng, 60.0, 230.0));
        let n = Unit::new_normalize(Vector3::new(gauss(rng), gauss(rng), gauss(rng) + 1e-9))
            .into_inner();
        points.push(ScenePoint {
            p,
            n,
            rgb: colour,
            label: Label::Outlier,
        });
    }
}

/// A random rotation (uniform on SO(3), from a random unit quaternion).
pub fn random_rotation(rng: &mut Pcg64Mcg) -> Rotation3<f64> {
    let q = nalgebra::Quaternion::new(gauss(rng), gauss(rng), gauss(rng), gauss(rng));
    nalgebra::UnitQuaternion::from_quaternion(q).to_rotation_matrix()
}
