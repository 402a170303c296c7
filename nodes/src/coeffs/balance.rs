//! The force balance of one frame (paper §3, eqs. 9–13, and the full balance).
//!
//! World axes as everywhere in dragflow: y is depth from the cameras, the direction of
//! the fall, so gravity is +y.
//!
//! - `paper`: the particle is taken to fall at constant velocity without buoyancy, so the
//!   aerodynamic force balances the weight: α = arcsin(|v_y|/|v|) (9), F_D = m·g·sin α
//!   (10), F_L = m·g·cos α (11), c = 2F/(ρ|v|²A) (12, 13).
//! - `full`: F_aero = m·a − (m − ρV)·g from the fitted acceleration, drag its component
//!   along −v, lift the rest.
//!
//! σ of c_D and c_L come from σ of v_y (the track's, depth being by far the noisiest
//! axis), the flow area's relative σ and, for `full`, σ of the fitted acceleration, by
//! first-order propagation with central differences.

use nalgebra::Vector3;

/// Properties of the air and of gravity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Air {
    /// Density, kg/m³.
    pub rho: f64,
    /// Dynamic viscosity, Pa·s.
    pub mu: f64,
    /// Gravitational acceleration, m/s² (along +y).
    pub g: f64,
}

/// Which balance gives the aerodynamic force.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Model {
    /// Eqs. 9–13: constant velocity, no buoyancy.
    Paper,
    /// m·a − (m − ρV)·g.
    Full,
}

/// The particle: mass, volume, volume-equivalent diameter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Particle {
    /// kg.
    pub mass: f64,
    /// m³.
    pub volume: f64,
    /// m.
    pub d_v: f64,
}

/// What one frame measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameInput {
    /// Velocity, m/s.
    pub v: Vector3<f64>,
    /// σ of v_y, m/s.
    pub sigma_vy: f64,
    /// Fitted acceleration and its σ per axis, m/s² (`full` only).
    pub a: Option<(Vector3<f64>, Vector3<f64>)>,
    /// Flow area, m².
    pub area: f64,
    /// Its relative σ (0.01 = 1 %).
    pub area_rel_sigma: f64,
}

/// One frame's coefficients.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameCoefficients {
    /// Angle of the velocity below the horizontal (eq. 9), degrees.
    pub alpha_deg: f64,
    /// Drag force, N.
    pub drag_n: f64,
    /// Lift force (magnitude), N.
    pub lift_n: f64,
    /// Drag coefficient on the flow area.
    pub cd: f64,
    /// Lift coefficient on the flow area.
    pub cl: f64,
    /// σ of `cd`.
    pub sigma_cd: f64,
    /// σ of `cl`.
    pub sigma_cl: f64,
    /// Reynolds number ρ|v|d_v/μ.
    pub re: f64,
}

/// Drag and lift force of `model` for velocity `v` and acceleration `a`.
fn forces(model: Model, air: &Air, p: &Particle, v: &Vector3<f64>, a: &Vector3<f64>) -> (f64, f64) {
    let speed = v.norm();
    match model {
        Model::Paper => {
            let sin = (v.y.abs() / speed).min(1.0);
            let cos = (1.0 - sin * sin).max(0.0).sqrt();
            (p.mass * air.g * sin, p.mass * air.g * cos)
        }
        Model::Full => {
            let g = Vector3::new(0.0, air.g, 0.0);
            let f = a * p.mass - g * (p.mass - air.rho * p.volume);
            let e = v / speed;
            let along = f.dot(&e);
            ((-along), (f - e * along).norm())
        }
    }
}

/// c_D and c_L of `model` for velocity `v`, acceleration `a`, flow area `area`.
fn coefficients(
    model: Model,
    air: &Air,
    p: &Particle,
    v: &Vector3<f64>,
    a: &Vector3<f64>,
    area: f64,
) -> (f64, f64) {
    let (d, l) = forces(model, air, p, v, a);
    let q = 0.5 * air.rho * v.norm_squared() * area;
    (d / q, l / q)
}

/// The coefficients of one frame, or why there are none.
pub fn frame(
    model: Model,
    air: &Air,
    p: &Particle,
    x: &FrameInput,
) -> Result<FrameCoefficients, String> {
    let speed = x.v.norm();
    if !x.v.iter().all(|c| c.is_finite()) || speed <= 0.0 {
        return Err("no velocity".into());
    }
    if !(x.area.is_finite() && x.area > 0.0) {
        return Err("no flow area".into());
    }
    let (a, sigma_a) = match (model, x.a) {
        (Model::Full, Some((a, s))) if a.iter().chain(s.iter()).all(|c| c.is_finite()) => (a, s),
        (Model::Full, _) => {
            return Err("no fitted acceleration (too few valid neighbours on either side)".into());
        }
        (Model::Paper, _) => (Vector3::zeros(), Vector3::zeros()),
    };
    let (drag, lift) = forces(model, air, p, &x.v, &a);
    let (cd, cl) = coefficients(model, air, p, &x.v, &a, x.area);
    // First-order propagation: ∂c/∂v_y and ∂c/∂a_i by central differences, the
    // area's share in closed form (c ∝ 1/A).
    let mut var = [0.0f64; 2];
    let mut add = |dv: Vector3<f64>, da: Vector3<f64>, sigma: f64| {
        if sigma > 0.0 && sigma.is_finite() {
            let (hi, lo) = (
                coefficients(model, air, p, &(x.v + dv), &(a + da), x.area),
                coefficients(model, air, p, &(x.v - dv), &(a - da), x.area),
            );
            let h = 2.0 * (dv.norm() + da.norm());
            var[0] += ((hi.0 - lo.0) / h * sigma).powi(2);
            var[1] += ((hi.1 - lo.1) / h * sigma).powi(2);
        }
    };
    let step = 1e-6 * speed.max(1e-3);
    add(Vector3::new(0.0, step, 0.0), Vector3::zeros(), x.sigma_vy);
    if model == Model::Full {
        let s = 1e-6 * (a.norm() + air.g);
        for k in 0..3 {
            let mut d = Vector3::zeros();
            d[k] = s;
            add(Vector3::zeros(), d, sigma_a[k]);
        }
    }
    var[0] += (cd * x.area_rel_sigma).powi(2);
    var[1] += (cl * x.area_rel_sigma).powi(2);
    Ok(FrameCoefficients {
        alpha_deg: (x.v.y.abs() / speed).min(1.0).asin().to_degrees(),
        drag_n: drag,
        lift_n: lift,
        cd,
        cl,
        sigma_cd: var[0].sqrt(),
        sigma_cl: var[1].sqrt(),
        re: air.rho * speed * p.d_v / air.mu,
    })
}

/// The share of the half window an acceleration's samples must reach on either side.
pub const BALANCED_REACH: f64 = 0.75;

/// Local least-squares slopes of `v` over time `t`: the acceleration at each valid
/// sample from the valid samples within `half_s` seconds of it (at least 3, reaching at
/// least [`BALANCED_REACH`] of `half_s` on both sides: at the ends of a track the
/// fitted velocities are extrapolations and a one-sided slope of them is off by
/// several m/s², so those frames get none), and its
/// σ per axis: the slope's standard error from the residuals, but at least what the
/// σ of v_y (`sigma_vy`, for every axis) allows over the span, √2·σ_vy / span, because
/// fitted velocities are smooth and their residuals understate their errors.
pub fn fitted_acceleration(
    t: &[f64],
    v: &[Vector3<f64>],
    valid: &[bool],
    sigma_vy: &[f64],
    half_s: f64,
) -> Vec<Option<(Vector3<f64>, Vector3<f64>)>> {
    let n = t.len();
    let usable = |j: usize| valid[j] && t[j].is_finite() && v[j].iter().all(|c| c.is_finite());
    // The usable samples ordered by time, so each window is a slice found by bisection
    // (the track's order is the frames', not necessarily the times').
    let mut by_time: Vec<usize> = (0..n).filter(|&j| usable(j)).collect();
    by_time.sort_by(|&a, &b| t[a].total_cmp(&t[b]).then(a.cmp(&b)));
    (0..n)
        .map(|k| {
            if !usable(k) {
                return None;
            }
            let from = by_time.partition_point(|&j| t[j] < t[k] - half_s - 1e-12);
            let to = by_time.partition_point(|&j| t[j] <= t[k] + half_s + 1e-12);
            let mut idx = by_time[from..to].to_vec();
            idx.sort_unstable();
            if idx.len() < 3 {
                return None;
            }
            let (first, last) = (t[by_time[from]], t[by_time[to - 1]]);
            if t[k] - first < BALANCED_REACH * half_s - 1e-12
                || last - t[k] < BALANCED_REACH * half_s - 1e-12
            {
                return None;
            }
            let m = idx.len() as f64;
            let tm = idx.iter().map(|&j| t[j]).sum::<f64>() / m;
            let stt: f64 = idx.iter().map(|&j| (t[j] - tm).powi(2)).sum();
            let span = idx.iter().map(|&j| t[j]).fold(f64::NEG_INFINITY, f64::max)
                - idx.iter().map(|&j| t[j]).fold(f64::INFINITY, f64::min);
            if stt <= 0.0 || span <= 0.0 {
                return None;
            }
            let floor = if sigma_vy[k].is_finite() {
                std::f64::consts::SQRT_2 * sigma_vy[k] / span
            } else {
                0.0
            };
            let (mut slope, mut se) = (Vector3::zeros(), Vector3::zeros());
            for axis in 0..3 {
                let vm = idx.iter().map(|&j| v[j][axis]).sum::<f64>() / m;
                let b = idx
                    .iter()
                    .map(|&j| (t[j] - tm) * (v[j][axis] - vm))
                    .sum::<f64>()
                    / stt;
                let rss: f64 = idx
                    .iter()
                    .map(|&j| (v[j][axis] - vm - b * (t[j] - tm)).powi(2))
                    .sum();
                slope[axis] = b;
                se[axis] = (rss / (m - 2.0).max(1.0) / stt).sqrt().max(floor);
            }
            Some((slope, se))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const AIR: Air = Air {
        rho: 1.204,
        mu: 1.81e-5,
        g: 9.81,
    };

    fn sphere() -> Particle {
        // 30 mm, 0.3 g (the paper's validation sphere).
        let d: f64 = 0.03;
        Particle {
            mass: 0.3e-3,
            volume: std::f64::consts::PI * d.powi(3) / 6.0,
            d_v: d,
        }
    }

    #[test]
    fn the_paper_balance_gives_the_terminal_velocitys_coefficient() {
        // At v_t = √(2mg/(ρAc_D)) straight down, eq. 12 returns c_D and c_L = 0.
        let p = sphere();
        let area = std::f64::consts::PI * 0.015f64.powi(2);
        let vt = (2.0 * p.mass * AIR.g / (AIR.rho * area * 0.47)).sqrt();
        let x = FrameInput {
            v: Vector3::new(0.0, vt, 0.0),
            sigma_vy: 0.0,
            a: None,
            area,
            area_rel_sigma: 0.0,
        };
        let c = frame(Model::Paper, &AIR, &p, &x).unwrap();
        assert!((c.cd - 0.47).abs() < 1e-12 && c.cl.abs() < 1e-12, "{c:?}");
        assert!((c.alpha_deg - 90.0).abs() < 1e-9);
        assert!((c.re - AIR.rho * vt * 0.03 / AIR.mu).abs() < 1e-9);
        // An oblique fall: F_D = mg sin α, F_L = mg cos α, α = 60°.
        let v = Vector3::new(0.5 * 3.0, 3.0f64.sqrt() / 2.0 * 3.0, 0.0);
        let c = frame(Model::Paper, &AIR, &p, &FrameInput { v, ..x }).unwrap();
        let q = 0.5 * AIR.rho * 9.0 * area;
        assert!((c.alpha_deg - 60.0).abs() < 1e-9);
        assert!((c.cd - p.mass * AIR.g * 60f64.to_radians().sin() / q).abs() < 1e-12);
        assert!((c.cl - p.mass * AIR.g * 0.5 / q).abs() < 1e-12);
    }

    #[test]
    fn the_full_balance_recovers_a_known_force() {
        // Make a frame from a known aerodynamic force: drag 0.8 and lift 0.3 on A,
        // lift perpendicular to v; a = (F_aero + (m − ρV) g) / m.
        let p = sphere();
        let (area, v) = (7e-4, Vector3::new(0.4, 3.5, -0.2));
        let q = 0.5 * AIR.rho * v.norm_squared() * area;
        let e = v.normalize();
        let side = e.cross(&Vector3::z()).normalize();
        let f = -e * (0.8 * q) + side * (0.3 * q);
        let a = (f + Vector3::new(0.0, AIR.g, 0.0) * (p.mass - AIR.rho * p.volume)) / p.mass;
        let x = FrameInput {
            v,
            sigma_vy: 0.05,
            a: Some((a, Vector3::new(0.1, 0.2, 0.1))),
            area,
            area_rel_sigma: 0.02,
        };
        let c = frame(Model::Full, &AIR, &p, &x).unwrap();
        assert!(
            (c.cd - 0.8).abs() < 1e-9 && (c.cl - 0.3).abs() < 1e-9,
            "{c:?}"
        );
        // σ: at least the area's share, and the drag's growing with σ_a.
        assert!(c.sigma_cd > 0.8 * 0.02 && c.sigma_cl > 0.3 * 0.02);
        let wider = FrameInput {
            a: Some((a, Vector3::new(0.1, 0.4, 0.1))),
            ..x
        };
        assert!(frame(Model::Full, &AIR, &p, &wider).unwrap().sigma_cd > c.sigma_cd);
        // Without an acceleration the full balance refuses the frame.
        assert!(frame(Model::Full, &AIR, &p, &FrameInput { a: None, ..x }).is_err());
    }

    #[test]
    fn sigma_of_the_paper_coefficients_matches_the_closed_form() {
        // Straight down, c_D = 2mg/(ρ v² A) (sin α = 1): σ_cD = 2 c_D σ_v / v ⊕ c_D σ_A.
        let p = sphere();
        let x = FrameInput {
            v: Vector3::new(0.0, 4.0, 0.0),
            sigma_vy: 0.04,
            a: None,
            area: 7.07e-4,
            area_rel_sigma: 0.01,
        };
        let c = frame(Model::Paper, &AIR, &p, &x).unwrap();
        let expect = c.cd * ((2.0 * 0.04 / 4.0f64).powi(2) + 0.01f64.powi(2)).sqrt();
        assert!(
            (c.sigma_cd / expect - 1.0).abs() < 1e-5,
            "{} vs {expect}",
            c.sigma_cd
        );
    }

    #[test]
    fn fitted_acceleration_of_a_parabola() {
        let t: Vec<f64> = (0..40).map(|k| k as f64 * 0.002).collect();
        let v: Vec<Vector3<f64>> = t
            .iter()
            .map(|&t| Vector3::new(0.1, 3.0 + 2.5 * t, -t))
            .collect();
        let mut valid = vec![true; 40];
        valid[10] = false;
        let no_sigma = vec![0.0; 40];
        let a = fitted_acceleration(&t, &v, &valid, &no_sigma, 0.008);
        assert!(a[10].is_none());
        // Within 0.75 · 8 ms = 6 ms (3 samples) of either end the window is one-sided.
        for k in [0, 1, 2, 37, 38, 39] {
            assert!(a[k].is_none(), "{k}");
        }
        for (k, x) in a
            .iter()
            .enumerate()
            .filter(|(k, _)| ![10, 0, 1, 2, 37, 38, 39].contains(k))
        {
            let (s, se) = x.unwrap();
            assert!((s - Vector3::new(0.0, 2.5, -1.0)).norm() < 1e-9, "{k}: {s}");
            assert!(se.norm() < 1e-9);
        }
        // σ of v_y bounds σ of the slope from below: √2 σ / span (span 16 ms inside).
        let a = fitted_acceleration(&t, &v, &valid, &vec![0.01; 40], 0.008);
        let (_, se) = a[20].unwrap();
        assert!(
            (se.y - std::f64::consts::SQRT_2 * 0.01 / 0.016).abs() < 1e-9,
            "{se}"
        );
        // Too few valid neighbours: none.
        let lonely = vec![false, true, false, false, false];
        assert!(fitted_acceleration(&t[..5], &v[..5], &lonely, &no_sigma, 0.002)[1].is_none());
    }
}
