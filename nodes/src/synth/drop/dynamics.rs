//! Rigid-body motion of a particle in still air with the quasi-steady aerodynamics of
//! [`AeroModel`]: translation under gravity, optional buoyancy and the aerodynamic
//! force; rotation by Euler's equations under the aerodynamic torque. Classical RK4 on a
//! fixed step, states stored on the grid and interpolated between steps (cubic Hermite
//! for position, linear for velocity and angular velocity, slerp for orientation).

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use crate::mesh::{AeroModel, TriMesh, cauchy_area};

/// The still air the particle falls through.
#[derive(Clone, Copy, Debug)]
pub struct Air {
    /// Density, kg/m³.
    pub rho: f64,
    /// Gravity along +y, m/s².
    pub g: f64,
    /// Whether the weight is reduced by the displaced air.
    pub buoyancy: bool,
}

/// What the dynamics need of a particle.
pub struct Body {
    /// Mass, kg.
    pub mass: f64,
    /// Volume, m³.
    pub volume: f64,
    /// Inertia tensor about the centre of mass, body frame, kg·m².
    pub inertia: Matrix3<f64>,
    inertia_inv: Matrix3<f64>,
    /// Area vectors of the mesh (body frame), for the projected area.
    pub area_vectors: Vec<Vector3<f64>>,
    /// Largest extent, m (lever arm scale of the centre of pressure).
    pub size: f64,
    /// Aerodynamic model.
    pub aero: AeroModel,
}

/// State of the particle: position and velocity of the centre of mass (world),
/// orientation (body → world), angular velocity (body frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State {
    /// Position, m.
    pub p: Vector3<f64>,
    /// Velocity, m/s.
    pub v: Vector3<f64>,
    /// Orientation, body → world.
    pub q: UnitQuaternion<f64>,
    /// Angular velocity in the body frame, rad/s.
    pub w: Vector3<f64>,
}

/// The aerodynamic force at a state and what it means in coefficients.
#[derive(Clone, Copy, Debug, Default)]
pub struct AeroForce {
    /// Force on the particle, world frame, N.
    pub force: Vector3<f64>,
    /// Torque about the centre of mass, body frame, N·m.
    pub torque: Vector3<f64>,
}

impl Body {
    /// The body of a mesh (centroid at the origin) with mass `mass` kg.
    pub fn new(mesh: &TriMesh, mass: f64, aero: AeroModel) -> Result<Body, String> {
        let vi = mesh.volume_integrals();
        if vi.volume.is_nan() || vi.volume <= 0.0 {
            return Err(format!("the mesh encloses no volume ({} m³)", vi.volume));
        }
        let inertia = vi.inertia(mass);
        let inertia_inv = inertia
            .try_inverse()
            .ok_or("the inertia tensor is singular (a degenerate mesh)")?;
        let mut centred = mesh.clone();
        centred.translate(&-vi.centroid);
        let e = centred.extent();
        Ok(Body {
            mass,
            volume: vi.volume,
            inertia,
            inertia_inv,
            area_vectors: centred.area_vectors(),
            size: e.x.max(e.y).max(e.z),
            aero,
        })
    }

    /// Drag and lift coefficients and the reference area for flow along unit body
    /// direction `e`.
    pub fn coefficients(&self, e: &Vector3<f64>) -> (f64, f64, f64, Vector3<f64>) {
        let a = &self.aero;
        let ce = Vector3::new(a.cd_body[0] * e.x, a.cd_body[1] * e.y, a.cd_body[2] * e.z);
        let corner = a.cd_corner * 1.5 * (1.0 - (e.x.powi(4) + e.y.powi(4) + e.z.powi(4)));
        let along = e.dot(&ce);
        let lift = ce - e * along;
        let area = cauchy_area(&self.area_vectors, e);
        (along + corner, lift.norm(), area, ce + e * corner)
    }

    /// The aerodynamic force and torque at state `s`.
    pub fn aero(&self, air: &Air, s: &State) -> AeroForce {
        let speed = s.v.norm();
        let mut out = AeroForce::default();
        if speed > 1e-12 {
            let e = s.q.inverse_transform_vector(&(s.v / speed));
            let (_, _, area, c) = self.coefficients(&e);
            let dyn_pressure = 0.5 * air.rho * speed * speed;
            let f_body = -c * dyn_pressure * area;
            let cp = &self.aero.cp_body;
            let r = Vector3::new(cp[0] * e.x, cp[1] * e.y, cp[2] * e.z) * self.size;
            out = AeroForce {
                force: s.q.transform_vector(&f_body),
                torque: r.cross(&f_body),
            };
        }
        let damping = self.aero.rot_damping * 0.5 * air.rho * self.size.powi(5) * s.w.norm();
        out.torque -= s.w * damping;
        out
    }

    /// Time derivative of the state.
    fn derivative(
        &self,
        air: &Air,
        s: &State,
    ) -> (Vector3<f64>, Vector3<f64>, Quaternion<f64>, Vector3<f64>) {
        let f = self.aero(air, s);
        let weight = if air.buoyancy {
            (self.mass - air.rho * self.volume) * air.g
        } else {
            self.mass * air.g
        };
        let acc = (f.force + Vector3::new(0.0, weight, 0.0)) / self.mass;
        let w_dot = self.inertia_inv * (f.torque - s.w.cross(&(self.inertia * s.w)));
        let q_dot = s.q.quaternion() * Quaternion::from_imag(s.w) * 0.5;
        (s.v, acc, q_dot, w_dot)
    }

    /// One classical Runge–Kutta step of length `h`.
    pub fn step(&self, air: &Air, s: &State, h: f64) -> State {
        let add = |s: &State,
                   k: &(Vector3<f64>, Vector3<f64>, Quaternion<f64>, Vector3<f64>),
                   f: f64| State {
            p: s.p + k.0 * f,
            v: s.v + k.1 * f,
            q: UnitQuaternion::new_normalize(s.q.quaternion() + k.2 * f),
            w: s.w + k.3 * f,
        };
        let k1 = self.derivative(air, s);
        let k2 = self.derivative(air, &add(s, &k1, h / 2.0));
        let k3 = self.derivative(air, &add(s, &k2, h / 2.0));
        let k4 = self.derivative(air, &add(s, &k3, h));
        let sixth = h / 6.0;
        State {
            p: s.p + (k1.0 + (k2.0 + k3.0) * 2.0 + k4.0) * sixth,
            v: s.v + (k1.1 + (k2.1 + k3.1) * 2.0 + k4.1) * sixth,
            q: UnitQuaternion::new_normalize(
                s.q.quaternion() + (k1.2 + (k2.2 + k3.2) * 2.0 + k4.2) * sixth,
            ),
            w: s.w + (k1.3 + (k2.3 + k3.3) * 2.0 + k4.3) * sixth,
        }
    }
}

/// States on a uniform time grid from t = 0.
pub struct Trajectory {
    /// Step, s.
    pub h: f64,
    /// State at t = k·h.
    pub states: Vec<State>,
}

impl Trajectory {
    /// Integrates from `start` for `duration` s with step `h`.
    pub fn integrate(body: &Body, air: &Air, start: State, duration: f64, h: f64) -> Trajectory {
        let n = (duration / h).ceil() as usize + 2;
        let mut states = Vec::with_capacity(n);
        let mut s = start;
        states.push(s);
        for _ in 1..n {
            s = body.step(air, &s, h);
            states.push(s);
        }
        Trajectory { h, states }
    }

    /// The state at time `t` (clamped to the grid).
    pub fn at(&self, t: f64) -> State {
        let x = (t / self.h).max(0.0);
        let k = (x.floor() as usize).min(self.states.len().saturating_sub(2));
        let s = (x - k as f64).clamp(0.0, 1.0);
        let (a, b) = (&self.states[k], &self.states[k + 1]);
        // Cubic Hermite for the position with the velocities as tangents.
        let (h00, h10, h01, h11) = (
            2.0 * s * s * s - 3.0 * s * s + 1.0,
            s * s * s - 2.0 * s * s + s,
            -2.0 * s * s * s + 3.0 * s * s,
            s * s * s - s * s,
        );
        State {
            p: a.p * h00 + a.v * (h10 * self.h) + b.p * h01 + b.v * (h11 * self.h),
            v: a.v.lerp(&b.v, s),
            q: a.q.slerp(&b.q, s),
            w: a.w.lerp(&b.w, s),
        }
    }
}

/// Falls from rest from `start` until the centre has dropped `distance` m (the drop
/// tube), and returns the state there.
pub fn fall(body: &Body, air: &Air, start: State, distance: f64, h: f64) -> State {
    let mut s = start;
    let y_end = start.p.y + distance;
    // A generous cap: 20 s of fall covers any tube a shaft has.
    for _ in 0..(20.0 / h) as usize {
        if s.p.y >= y_end {
            break;
        }
        s = body.step(air, &s, h);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes;

    fn air() -> Air {
        Air {
            rho: 1.204,
            g: 9.81,
            buoyancy: false,
        }
    }

    fn sphere_body() -> Body {
        let aero = AeroModel {
            cd_body: [0.47; 3],
            cd_corner: 0.0,
            cp_body: [0.0; 3],
            rot_damping: 0.05,
        };
        Body::new(&shapes::sphere(0.03, 4), 0.3e-3, aero).unwrap()
    }

    #[test]
    fn sphere_reaches_the_closed_form_terminal_velocity() {
        let b = sphere_body();
        let start = State {
            p: Vector3::zeros(),
            v: Vector3::zeros(),
            q: UnitQuaternion::identity(),
            w: Vector3::zeros(),
        };
        let s = fall(&b, &air(), start, 30.0, 1e-4);
        let area = b.coefficients(&Vector3::y()).2;
        let vt = (2.0 * 0.3e-3 * 9.81 / (1.204 * area * 0.47)).sqrt();
        assert!((s.v.y - vt).abs() / vt < 1e-6, "{} vs {vt}", s.v.y);
        // And that is 3.84 m/s for the mesh's area (paper Table 3).
        assert!((vt - 3.836).abs() < 0.005, "{vt}");
        assert!(s.v.x.abs() < 1e-12 && s.v.z.abs() < 1e-12);
        // Free fall in the first millisecond: y = g t²/2.
        let t = Trajectory::integrate(&b, &air(), start, 0.001, 1e-4);
        let y = t.at(0.001).p.y;
        assert!((y - 0.5 * 9.81 * 1e-6).abs() < 1e-9, "{y}");
    }

    #[test]
    fn plate_model_has_the_flat_plate_coefficients() {
        let aero = AeroModel {
            cd_body: [0.4, 0.4, 1.2],
            cd_corner: 0.0,
            cp_body: [0.1, 0.1, 0.0],
            rot_damping: 0.05,
        };
        let b = Body::new(&shapes::cuboid(0.04, 0.03, 0.002), 1e-3, aero).unwrap();
        let th = 30f64.to_radians();
        let e = Vector3::new(th.sin(), 0.0, th.cos());
        let (cd, cl, area, _) = b.coefficients(&e);
        assert!((cd - (1.2 * th.cos().powi(2) + 0.4 * th.sin().powi(2))).abs() < 1e-12);
        assert!((cl - 0.4 * (2.0 * th).sin()).abs() < 1e-12);
        // Projected area of a box: Σ |e·n| A.
        let expect = 0.04 * 0.03 * th.cos() + 0.03 * 0.002 * th.sin();
        assert!((area - expect).abs() < 1e-12);
        // Cube corner term: 1.05 face-on, 0.80 along the diagonal.
        let cube = AeroModel {
            cd_body: [1.05; 3],
            cd_corner: -0.25,
            cp_body: [0.0; 3],
            rot_damping: 0.05,
        };
        let c = Body::new(&shapes::cuboid(0.02, 0.02, 0.02), 0.245e-3, cube).unwrap();
        assert!((c.coefficients(&Vector3::z()).0 - 1.05).abs() < 1e-12);
        let d = Vector3::new(1.0, 1.0, 1.0).normalize();
        assert!((c.coefficients(&d).0 - 0.80).abs() < 1e-12);
    }

    #[test]
    fn torque_free_rotation_keeps_energy_and_momentum() {
        let aero = AeroModel {
            cd_body: [0.0; 3],
            cd_corner: 0.0,
            cp_body: [0.0; 3],
            rot_damping: 0.0,
        };
        let b = Body::new(&shapes::cuboid(0.04, 0.02, 0.01), 1e-3, aero).unwrap();
        let still = Air {
            rho: 0.0,
            g: 0.0,
            buoyancy: false,
        };
        let start = State {
            p: Vector3::zeros(),
            v: Vector3::zeros(),
            q: UnitQuaternion::identity(),
            w: Vector3::new(3.0, 20.0, 1.0),
        };
        let t = Trajectory::integrate(&b, &still, start, 1.0, 1e-4);
        let end = t.states.last().unwrap();
        let energy = |s: &State| 0.5 * s.w.dot(&(b.inertia * s.w));
        let momentum = |s: &State| s.q.transform_vector(&(b.inertia * s.w));
        assert!((energy(end) - energy(&start)).abs() / energy(&start) < 1e-8);
        assert!((momentum(end) - momentum(&start)).norm() / momentum(&start).norm() < 1e-8);
    }
}
