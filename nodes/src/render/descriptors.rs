//! Shape descriptors of a silhouette: image moments, the seven Hu invariants (as
//! OpenCV's `HuMoments`, pixel (i, j) at (i, j)), the principal axis, and the paper's
//! bounding-rectangle angle and side (minimum-area rectangle by rotating calipers).

use super::mask::Mask;

/// Raw and central moments of a weighted pixel set up to third order.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Moments {
    /// Σ w (the area in pixels for a binary mask).
    pub m00: f64,
    /// Centroid column.
    pub cx: f64,
    /// Centroid row.
    pub cy: f64,
    /// Central moments μ_pq, indexed [p][q] for p + q ≤ 3.
    pub mu: [[f64; 4]; 4],
}

impl Moments {
    /// Moments of the set pixels of `mask`, summed run by run in closed form (two
    /// passes over the runs: the centroid, then the central moments about it).
    pub fn of_mask(mask: &Mask) -> Moments {
        let (mut m00, mut m10, mut m01) = (0.0, 0.0, 0.0);
        mask.for_each_run(|j, i0, i1| {
            let n = (i1 - i0) as f64;
            m00 += n;
            m10 += run_power_sum(1, i0 as f64, i1 as f64);
            m01 += n * j as f64;
        });
        if m00 <= 0.0 {
            return Moments::default();
        }
        let (cx, cy) = (m10 / m00, m01 / m00);
        let mut mu = [[0.0; 4]; 4];
        mask.for_each_run(|j, i0, i1| {
            let (a, b) = (i0 as f64 - cx, i1 as f64 - cx);
            let sx = [
                (i1 - i0) as f64,
                run_power_sum(1, a, b),
                run_power_sum(2, a, b),
                run_power_sum(3, a, b),
            ];
            let dy = j as f64 - cy;
            let mut yq = 1.0;
            for q in 0..4 {
                for (p, row) in mu.iter_mut().enumerate().take(4 - q) {
                    row[q] += sx[p] * yq;
                }
                yq *= dy;
            }
        });
        Moments { m00, cx, cy, mu }
    }

    /// Moments of weighted points (x, y, w): two passes, centred, for accuracy.
    pub fn of_points(points: impl Iterator<Item = (f64, f64, f64)> + Clone) -> Moments {
        let (mut m00, mut m10, mut m01) = (0.0, 0.0, 0.0);
        for (x, y, w) in points.clone() {
            m00 += w;
            m10 += w * x;
            m01 += w * y;
        }
        if m00 <= 0.0 {
            return Moments::default();
        }
        let (cx, cy) = (m10 / m00, m01 / m00);
        let mut mu = [[0.0; 4]; 4];
        for (x, y, w) in points {
            let (dx, dy) = (x - cx, y - cy);
            let mut xp = 1.0;
            for row in mu.iter_mut() {
                let mut yq = 1.0;
                for v in row.iter_mut() {
                    *v += w * xp * yq;
                    yq *= dy;
                }
                xp *= dx;
            }
        }
        for (p, row) in mu.iter_mut().enumerate() {
            for (q, v) in row.iter_mut().enumerate() {
                if p + q > 3 {
                    *v = 0.0;
                }
            }
        }
        Moments { m00, cx, cy, mu }
    }

    /// The seven Hu moment invariants (Hu 1962, in OpenCV's order and signs).
    pub fn hu(&self) -> [f64; 7] {
        if self.m00 <= 0.0 {
            return [0.0; 7];
        }
        let eta = |p: usize, q: usize| self.mu[p][q] / self.m00.powf(1.0 + (p + q) as f64 / 2.0);
        let (n20, n02, n11) = (eta(2, 0), eta(0, 2), eta(1, 1));
        let (n30, n03, n21, n12) = (eta(3, 0), eta(0, 3), eta(2, 1), eta(1, 2));
        let t0 = n30 + n12;
        let t1 = n21 + n03;
        let (q0, q1) = (t0 * t0, t1 * t1);
        let n4 = 4.0 * n11;
        let s = n20 + n02;
        let d = n20 - n02;
        [
            s,
            d * d + n4 * n11,
            (n30 - 3.0 * n12).powi(2) + (3.0 * n21 - n03).powi(2),
            q0 + q1,
            (n30 - 3.0 * n12) * t0 * (q0 - 3.0 * q1) + (3.0 * n21 - n03) * t1 * (3.0 * q0 - q1),
            d * (q0 - q1) + n4 * t0 * t1,
            (3.0 * n21 - n03) * t0 * (q0 - 3.0 * q1) - (n30 - 3.0 * n12) * t1 * (3.0 * q0 - q1),
        ]
    }

    /// Angle of the principal (major) axis from the image x axis, radians in
    /// (−π/2, π/2] (y down, so positive angles turn clockwise on screen).
    pub fn principal_angle(&self) -> f64 {
        0.5 * (2.0 * self.mu[1][1]).atan2(self.mu[2][0] - self.mu[0][2])
    }

    /// Ratio of the minor to the major axis of the equivalent ellipse (0..1).
    pub fn elongation(&self) -> f64 {
        let (a, b, c) = (self.mu[2][0], self.mu[1][1], self.mu[0][2]);
        let root = ((a - c).powi(2) + 4.0 * b * b).sqrt();
        let (l1, l2) = ((a + c + root) / 2.0, (a + c - root) / 2.0);
        if l1 <= 0.0 {
            0.0
        } else {
            (l2.max(0.0) / l1).sqrt()
        }
    }
}

/// Σ x^p over x = a, a + 1, …, b − 1 (b − a a whole number, a and b any reals), from
/// the polynomials F_p with F_p(t + 1) − F_p(t) = t^p: F_1 = t(t−1)/2,
/// F_2 = t(t−1)(2t−1)/6, F_3 = F_1².
fn run_power_sum(p: u32, a: f64, b: f64) -> f64 {
    let f = |t: f64| match p {
        1 => t * (t - 1.0) / 2.0,
        2 => t * (t - 1.0) * (2.0 * t - 1.0) / 6.0,
        _ => (t * (t - 1.0) / 2.0).powi(2),
    };
    f(b) - f(a)
}

/// The log-scaled distance of two Hu vectors as OpenCV's `matchShapes`
/// (`CONTOURS_MATCH_I1`): Σ |1/m_a − 1/m_b| with m = sign(h)·log₁₀|h|, over the
/// invariants that are not negligible in both.
pub fn hu_distance(a: &[f64; 7], b: &[f64; 7]) -> f64 {
    const EPS: f64 = 1e-5;
    let mut d = 0.0;
    for k in 0..7 {
        let (ha, hb) = (a[k], b[k]);
        if ha.abs() > EPS && hb.abs() > EPS {
            let ma = ha.signum() * ha.abs().log10();
            let mb = hb.signum() * hb.abs().log10();
            d += (1.0 / ma - 1.0 / mb).abs();
        }
    }
    d
}

/// The minimum-area bounding rectangle of a silhouette.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rectangle {
    /// Direction of the long side from the image x axis, degrees in [0, 180), counted
    /// towards −y (counter-clockwise as the image is displayed).
    pub long_side_deg: f64,
    /// Long side, px.
    pub long_px: f64,
    /// Short side, px.
    pub short_px: f64,
}

impl Rectangle {
    /// The paper's angle (Fig. 7): the tilt of the rectangle in [0°, 90°), measured
    /// between the horizontal and the side that rises to the right of the lowest corner.
    pub fn paper_angle_deg(&self) -> f64 {
        self.long_side_deg % 90.0
    }

    /// Whether that side is the long one (the paper's second piece of information).
    pub fn paper_side_is_long(&self) -> bool {
        self.long_side_deg < 90.0
    }

    /// short / long (1 for a square).
    pub fn ratio(&self) -> f64 {
        if self.long_px > 0.0 {
            self.short_px / self.long_px
        } else {
            0.0
        }
    }
}

/// Convex hull (Andrew's monotone chain), counter-clockwise, without collinear points.
pub fn convex_hull(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(pts.len() * 2);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// The minimum-area rectangle around the set pixels of `mask` (pixel squares, so a
/// single pixel is 1 × 1), or `None` for an empty mask.
pub fn min_area_rect(mask: &Mask) -> Option<Rectangle> {
    // The hull of the pixel squares is the hull of the outer corners of each row's
    // first and last run.
    let mut rows: Vec<(usize, usize, usize)> = Vec::new(); // row, first, end of last
    mask.for_each_run(|j, i0, i1| match rows.last_mut() {
        Some(r) if r.0 == j => r.2 = i1,
        _ => rows.push((j, i0, i1)),
    });
    let mut pts = Vec::with_capacity(rows.len() * 4);
    for &(j, first, end) in &rows {
        let (y0, y1) = (j as f64, j as f64 + 1.0);
        let (x0, x1) = (first as f64, end as f64);
        pts.extend([[x0, y0], [x0, y1], [x1, y0], [x1, y1]]);
    }
    rect_of_points(pts)
}

/// The minimum-area rectangle around points (rotating calipers over the hull edges).
pub fn rect_of_points(pts: Vec<[f64; 2]>) -> Option<Rectangle> {
    let hull = convex_hull(pts);
    if hull.is_empty() {
        return None;
    }
    let mut best: Option<(f64, f64, f64, f64)> = None; // area, angle, extent along, across
    for k in 0..hull.len().max(1) {
        let (a, b) = (hull[k], hull[(k + 1) % hull.len()]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = (dx * dx + dy * dy).sqrt();
        let (ux, uy) = if len > 0.0 {
            (dx / len, dy / len)
        } else {
            (1.0, 0.0)
        };
        let (mut lo_u, mut hi_u, mut lo_v, mut hi_v) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for p in &hull {
            let u = p[0] * ux + p[1] * uy;
            let v = -p[0] * uy + p[1] * ux;
            lo_u = lo_u.min(u);
            hi_u = hi_u.max(u);
            lo_v = lo_v.min(v);
            hi_v = hi_v.max(v);
        }
        let (along, across) = (hi_u - lo_u, hi_v - lo_v);
        let area = along * across;
        if best.is_none_or(|b| area < b.0 - 1e-9) {
            best = Some((area, uy.atan2(ux), along, across));
        }
    }
    let (_, angle, along, across) = best?;
    // Direction of the long side, with y flipped so angles count counter-clockwise on
    // screen, folded into [0°, 180°).
    let long_dir = if along >= across {
        angle
    } else {
        angle + std::f64::consts::FRAC_PI_2
    };
    let deg = (-long_dir).to_degrees().rem_euclid(180.0);
    Some(Rectangle {
        long_side_deg: if deg >= 180.0 - 1e-9 { 0.0 } else { deg },
        long_px: along.max(across),
        short_px: along.min(across),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A filled rotated rectangle (w × h px, long side at `deg` counter-clockwise).
    fn rotated(w: f64, h: f64, deg: f64, size: usize) -> Mask {
        let (s, c) = (-deg.to_radians()).sin_cos();
        let mut m = Mask::new(size, size);
        let o = size as f64 / 2.0;
        for j in 0..size {
            for i in 0..size {
                let (x, y) = (i as f64 + 0.5 - o, j as f64 + 0.5 - o);
                let (u, v) = (x * c + y * s, -x * s + y * c);
                if u.abs() <= w / 2.0 && v.abs() <= h / 2.0 {
                    m.set(i, j);
                }
            }
        }
        m
    }

    #[test]
    fn rectangle_angle_side_and_ratio() {
        for deg in [0.0, 12.0, 37.0, 65.0, 90.0, 118.0, 161.0] {
            let m = rotated(120.0, 40.0, deg, 200);
            let r = min_area_rect(&m).unwrap();
            let err = ((r.long_side_deg - deg + 90.0).rem_euclid(180.0) - 90.0).abs();
            assert!(err < 1.5, "{deg}: {r:?}");
            assert!((r.ratio() - 1.0 / 3.0).abs() < 0.03, "{deg}: {r:?}");
            let expect_long = deg % 180.0 < 90.0;
            if err < 0.5 && (deg % 90.0) > 1.0 {
                assert_eq!(r.paper_side_is_long(), expect_long, "{deg}");
                assert!((r.paper_angle_deg() - deg % 90.0).abs() < 1.5);
            }
        }
        assert!(min_area_rect(&Mask::new(4, 4)).is_none());
        let mut one = Mask::new(4, 4);
        one.set(1, 2);
        let r = min_area_rect(&one).unwrap();
        assert!((r.long_px - 1.0).abs() < 1e-9 && (r.short_px - 1.0).abs() < 1e-9);
    }

    #[test]
    fn hu_moments_are_invariant_and_match_opencv() {
        use opencv::core::Mat;
        use opencv::imgproc;
        let a = rotated(90.0, 30.0, 20.0, 160);
        let b = rotated(45.0, 15.0, 75.0, 160);
        let (ha, hb) = (Moments::of_mask(&a).hu(), Moments::of_mask(&b).hu());
        // Scale and rotation invariance (up to pixelisation).
        assert!((ha[0] - hb[0]).abs() / ha[0] < 0.02, "{ha:?} {hb:?}");
        assert!((ha[1] - hb[1]).abs() / ha[1] < 0.05);
        assert!(hu_distance(&ha, &hb) < 0.05);
        // OpenCV on the same image, binary.
        let gray = a.to_gray();
        let mat = Mat::new_rows_cols_with_data(160, 160, &gray).unwrap();
        let m = imgproc::moments(&mat, true).unwrap();
        let mut hu = [0.0f64; 7];
        imgproc::hu_moments(m, &mut hu).unwrap();
        for k in 0..7 {
            let (ours, theirs) = (ha[k], hu[k]);
            assert!(
                (ours - theirs).abs() <= 1e-9 * theirs.abs().max(1e-12) + 1e-15,
                "hu[{k}] {ours} vs OpenCV {theirs}"
            );
        }
        let mine = Moments::of_mask(&a);
        assert!((mine.m00 - m.m00).abs() < 1e-9);
        assert!((mine.cx - m.m10 / m.m00).abs() < 1e-9);
    }

    #[test]
    fn run_moments_equal_pixel_sums() {
        for (w, h, deg) in [(90.0, 30.0, 20.0), (41.0, 40.0, 161.0), (7.0, 120.0, 33.0)] {
            let m = rotated(w, h, deg, 150);
            let mut pts = Vec::new();
            m.for_each_set(|i, j| pts.push((i as f64, j as f64, 1.0)));
            let (runs, pixels) = (Moments::of_mask(&m), Moments::of_points(pts.into_iter()));
            assert_eq!(runs.m00, pixels.m00);
            assert!((runs.cx - pixels.cx).abs() < 1e-9 && (runs.cy - pixels.cy).abs() < 1e-9);
            for p in 0..4 {
                for q in 0..4 - p {
                    let (a, b) = (runs.mu[p][q], pixels.mu[p][q]);
                    assert!(
                        (a - b).abs() <= 1e-9 * b.abs().max(1e3),
                        "mu{p}{q}: {a} vs {b}"
                    );
                }
            }
        }
        assert_eq!(Moments::of_mask(&Mask::new(8, 8)), Moments::default());
    }

    #[test]
    fn principal_axis_of_an_ellipse() {
        let m = rotated(100.0, 20.0, 30.0, 200);
        let mo = Moments::of_mask(&m);
        // 30° counter-clockwise on screen is −30° with y down.
        assert!((mo.principal_angle().to_degrees() + 30.0).abs() < 0.5);
        assert!((mo.elongation() - 0.2).abs() < 0.02, "{}", mo.elongation());
    }
}
