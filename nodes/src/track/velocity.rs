//! Velocity from positions: the paper's particle tracking velocimetry (eq. 7, forward
//! differences), and a local weighted least-squares polynomial fit (Savitzky–Golay with
//! per-point weights), which suppresses the depth noise that dominates eq. 7, with the
//! σ of each fitted velocity from the fit's covariance.

use nalgebra::{DMatrix, DVector, Vector3};

/// Forward differences (eq. 7) along runs of consecutive frames; `None` where frame
/// n + 1 is missing.
pub fn ptv(frames: &[i64], pos: &[Vector3<f64>], fps: f64) -> Vec<Option<Vector3<f64>>> {
    (0..pos.len())
        .map(|k| {
            (k + 1 < pos.len() && frames[k + 1] == frames[k] + 1)
                .then(|| (pos[k + 1] - pos[k]) * fps)
        })
        .collect()
}

/// A fitted velocity and the σ of its fall (y) component.
#[derive(Clone, Copy, Debug)]
pub struct Fitted {
    /// Velocity, m/s.
    pub v: Vector3<f64>,
    /// σ of v_y, m/s.
    pub sigma_vy: f64,
}

/// Local polynomial fits of degree `order` over `window` frames, centred where the
/// run of consecutive frames allows and shifted inside it at its ends. Weights are
/// 1/σ², from `sigma` (per point, of y; x and z scale alike). Runs shorter than
/// order + 2 points get `None`.
pub fn fit(
    frames: &[i64],
    pos: &[Vector3<f64>],
    sigma: &[f64],
    fps: f64,
    window: usize,
    order: usize,
) -> Vec<Option<Fitted>> {
    let n = pos.len();
    let mut out = vec![None; n];
    let mut start = 0;
    while start < n {
        let mut end = start + 1;
        while end < n && frames[end] == frames[end - 1] + 1 {
            end += 1;
        }
        let len = end - start;
        let w = window.min(len);
        if w >= order + 2 {
            for k in start..end {
                let lo = k.saturating_sub(w / 2).max(start).min(end - w);
                out[k] = fit_one(
                    &frames[lo..lo + w],
                    &pos[lo..lo + w],
                    &sigma[lo..lo + w],
                    frames[k],
                    fps,
                    order,
                );
            }
        }
        start = end;
    }
    out
}

fn fit_one(
    frames: &[i64],
    pos: &[Vector3<f64>],
    sigma: &[f64],
    at: i64,
    fps: f64,
    order: usize,
) -> Option<Fitted> {
    let m = frames.len();
    let cols = order + 1;
    // Time in s from the evaluation point, so the linear coefficient is the velocity.
    let mut a = DMatrix::zeros(m, cols);
    let mut wts = DVector::zeros(m);
    for (i, &f) in frames.iter().enumerate() {
        let t = (f - at) as f64 / fps;
        let s = sigma[i].max(1e-12);
        wts[i] = 1.0 / s;
        for c in 0..cols {
            a[(i, c)] = t.powi(c as i32) / s;
        }
    }
    let normal = a.transpose() * &a;
    let inv = normal.try_inverse()?;
    let mut v = Vector3::zeros();
    for axis in 0..3 {
        let b = DVector::from_iterator(m, pos.iter().enumerate().map(|(i, p)| p[axis] * wts[i]));
        let coef = &inv * (a.transpose() * b);
        v[axis] = coef[1];
    }
    Some(Fitted {
        v,
        sigma_vy: inv[(1, 1)].sqrt(),
    })
}

/// The velocities of a track's rows, by row (`None`/NaN where a row has none).
#[derive(Clone, Debug)]
pub struct RowVelocities {
    /// What the track reports: the fit, or eq. 7 with `ptv`.
    pub chosen: Vec<Option<Vector3<f64>>>,
    /// Eq. 7 always.
    pub ptv: Vec<Option<Vector3<f64>>>,
    /// σ of the chosen v_y: the fit's, or √2·σ_y·fps for eq. 7.
    pub sigma_vy: Vec<f64>,
}

/// Velocities of `n` rows of which `used` (ascending) have positions: `frames`, `pos`
/// and `sigma_y` are indexed by row; eq. 7 and the local fits run over the used rows.
#[allow(clippy::too_many_arguments)] // the track's rows and its fit settings, as track.stereo has them
pub fn row_velocities(
    n: usize,
    used: &[usize],
    frames: &[i64],
    pos: &[Vector3<f64>],
    sigma_y: &[f64],
    fps: f64,
    window: usize,
    order: usize,
    use_ptv: bool,
) -> RowVelocities {
    let f: Vec<i64> = used.iter().map(|&k| frames[k]).collect();
    let x: Vec<Vector3<f64>> = used.iter().map(|&k| pos[k]).collect();
    let s: Vec<f64> = used.iter().map(|&k| sigma_y[k]).collect();
    let raw = ptv(&f, &x, fps);
    let fitted = fit(&f, &x, &s, fps, window, order);
    let mut out = RowVelocities {
        chosen: vec![None; n],
        ptv: vec![None; n],
        sigma_vy: vec![f64::NAN; n],
    };
    for (i, &k) in used.iter().enumerate() {
        out.ptv[k] = raw[i];
        if use_ptv {
            out.chosen[k] = raw[i];
            if raw[i].is_some() {
                out.sigma_vy[k] = sigma_y[k] * std::f64::consts::SQRT_2 * fps;
            }
        } else if let Some(fv) = fitted[i] {
            out.chosen[k] = Some(fv.v);
            out.sigma_vy[k] = fv.sigma_vy;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_are_exact_on_polynomials_and_respect_gaps() {
        let fps = 500.0;
        let frames: Vec<i64> = (0..40).chain(45..60).collect();
        let pos: Vec<Vector3<f64>> = frames
            .iter()
            .map(|&f| {
                let t = f as f64 / fps;
                Vector3::new(0.1 + 0.2 * t, 0.5 + 3.8 * t + 4.9 * t * t, -0.3 * t)
            })
            .collect();
        let sigma = vec![1e-4; pos.len()];
        let fitted = fit(&frames, &pos, &sigma, fps, 11, 2);
        for (k, f) in fitted.iter().enumerate() {
            let t = frames[k] as f64 / fps;
            let f = f.unwrap();
            assert!((f.v.y - (3.8 + 9.8 * t)).abs() < 1e-9, "{k}: {}", f.v.y);
            assert!((f.v.x - 0.2).abs() < 1e-9 && (f.v.z + 0.3).abs() < 1e-9);
            // σ of a centred 11-point slope: σ / sqrt(Σ t²).
            if (5..35).contains(&k) {
                let st: f64 = (-5..=5).map(|i| (i as f64 / fps).powi(2)).sum();
                assert!((f.sigma_vy - 1e-4 / st.sqrt()).abs() / f.sigma_vy < 1e-6);
            }
        }
        let raw = ptv(&frames, &pos, fps);
        assert!(raw[39].is_none(), "no difference across the gap");
        let t = frames[10] as f64 / fps;
        let expect = 3.8 + 4.9 * (2.0 * t + 1.0 / fps);
        assert!((raw[10].unwrap().y - expect).abs() < 1e-9);
    }
}
