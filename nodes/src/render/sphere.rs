//! Directions on the Fibonacci sphere (paper §2.1, Fig. 2) and the image frame of a view.
//!
//! View `i` of `n` sits at z_i = 1 − (2i+1)/n, r_i = √(1 − z_i²), φ_i = i·π(3 − √5):
//! d_i = (r_i cos φ_i, r_i sin φ_i, z_i), a virtual camera at c + d_i looking at the
//! centre c. Neighbouring views are about 193°/√n apart.

use nalgebra::Vector3;

/// The `n` unit vectors of the Fibonacci sphere, in index order.
pub fn fibonacci(n: usize) -> Vec<Vector3<f64>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = i as f64 * golden;
            Vector3::new(r * phi.cos(), r * phi.sin(), z)
        })
        .collect()
}

/// The image axes of a camera that looks along `look` (unit): x to the right, y down,
/// x × y = look (a right-handed camera frame with z forward). Image "up" (−y) is the
/// body z axis projected into the image, or the body x axis when `look` is within
/// about 8° of ±z, so every view has one well-defined in-plane orientation.
pub fn image_axes(look: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let up = if look.z.abs() < 0.99 {
        Vector3::z()
    } else {
        Vector3::x()
    };
    // y points down the image: away from `up`.
    let x = (-up).cross(look).normalize();
    let y = look.cross(&x);
    (x, y)
}

/// Index of the view nearest to unit direction `d` (largest dot product; ties to the
/// lower index).
pub fn nearest(views: &[Vector3<f64>], d: &Vector3<f64>) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, v) in views.iter().enumerate() {
        let c = v.dot(d);
        if best.is_none_or(|(_, b)| c > b) {
            best = Some((i, c));
        }
    }
    best.map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fibonacci_points_follow_the_formula_and_cover_the_sphere() {
        let n = 1000;
        let d = fibonacci(n);
        assert_eq!(d.len(), n);
        for (i, v) in d.iter().enumerate() {
            assert!((v.norm() - 1.0).abs() < 1e-12);
            assert!((v.z - (1.0 - (2.0 * i as f64 + 1.0) / n as f64)).abs() < 1e-12);
        }
        // Mean of the points ≈ 0 (uniform), and the mean nearest-neighbour spacing is
        // close to the 193°/√n of METHOD (≈ 6.1° for n = 1000).
        let mean: Vector3<f64> = d.iter().sum::<Vector3<f64>>() / n as f64;
        assert!(mean.norm() < 1e-3, "{mean:?}");
        let spacing: f64 = d
            .iter()
            .enumerate()
            .map(|(i, a)| {
                d.iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, b)| a.dot(b).clamp(-1.0, 1.0).acos())
                    .fold(f64::INFINITY, f64::min)
            })
            .sum::<f64>()
            / n as f64;
        let deg = spacing.to_degrees();
        assert!((deg - 193.0 / (n as f64).sqrt()).abs() < 0.8, "{deg}");
        // The farthest any direction is from its nearest view: covering radius.
        let probe = fibonacci(20_000);
        let worst = probe
            .iter()
            .map(|p| d[nearest(&d, p).unwrap()].dot(p).clamp(-1.0, 1.0).acos())
            .fold(0.0, f64::max)
            .to_degrees();
        assert!(worst < 6.0, "covering radius {worst}°");
    }

    #[test]
    fn image_axes_are_a_right_handed_frame() {
        for look in fibonacci(200) {
            let (x, y) = image_axes(&look);
            assert!((x.norm() - 1.0).abs() < 1e-12 && (y.norm() - 1.0).abs() < 1e-12);
            assert!(x.dot(&y).abs() < 1e-12 && x.dot(&look).abs() < 1e-12);
            assert!((x.cross(&y) - look).norm() < 1e-12);
        }
    }
}
