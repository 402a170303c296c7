//! The rendered checkerboard agrees with the camera model: corners detected in a
//! rendered image lie where the model projects them.

use dragflow_nodes::calib::{Detector, find_corners};
use dragflow_nodes::camera::Camera;
use dragflow_nodes::synth::board::Board;
use dragflow_nodes::synth::render::{PlanePose, RayGrid, render_board};
use dragflow_nodes::synth::sensor::SensorParams;
use nalgebra::{Rotation3, Vector3};
use opencv::core::Mat;
use opencv::prelude::MatTraitConst;

fn sensor(blur_px: f64, read_noise_dn: f64, gain: f64) -> SensorParams {
    SensorParams {
        blur_px,
        black_level_dn: 0.0,
        white_dn: 235.0,
        read_noise_dn,
        gain_dn_per_e: gain,
    }
}

/// RMS and max distance between detected and true corners over a few poses.
fn corner_errors(cam: &Camera, s: &SensorParams, detector: Detector) -> (f64, f64, usize) {
    let board = Board {
        cols: 9,
        rows: 6,
        square_m: 0.06,
        margin_m: 0.06,
    };
    let grid = RayGrid::new(cam);
    let (mut sum, mut max, mut n) = (0.0, 0.0f64, 0);
    for (k, (tx, ty, roll, x, y, z)) in [
        (0.3, -0.4, 0.1, 0.1, 0.05, 1.4),
        (-0.5, 0.2, -0.2, -0.3, -0.1, 1.8),
        (0.1, 0.6, 0.05, 0.4, 0.2, 2.1),
    ]
    .into_iter()
    .enumerate()
    {
        let rotation = *(Rotation3::from_axis_angle(&Vector3::z_axis(), roll)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), ty)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), tx))
        .matrix();
        let [bx, by] = board.centre();
        let origin = Vector3::new(x, y, z) - rotation * Vector3::new(bx, by, 0.0);
        let pose = PlanePose { rotation, origin };
        let (w, h) = (cam.width as usize, cam.height as usize);
        let img = s.expose(render_board(&grid, &board, &pose), w, h, 11 + k as u64);
        let mat = Mat::new_rows_cols_with_data(h as i32, w as i32, &img)
            .unwrap()
            .try_clone()
            .unwrap();
        let found = find_corners(&mat, 9, 6, detector).expect("board found");
        for (c, p) in board.inner_corners().iter().zip(&found) {
            let truth = cam
                .project(&(rotation * Vector3::new(c[0], c[1], 0.0) + origin))
                .unwrap();
            let d =
                ((f64::from(p[0]) - truth.x).powi(2) + (f64::from(p[1]) - truth.y).powi(2)).sqrt();
            sum += d * d;
            max = max.max(d);
            n += 1;
        }
    }
    ((sum / n as f64).sqrt(), max, n)
}

fn drop_shaft_camera(dist: [f64; 5]) -> Camera {
    Camera::from_sensor(1920, 1080, 4.8, 4.5, dist)
}

#[test]
fn noise_free_corners_match_the_model() {
    // The renderer alone agrees with the model to < 0.01 px (unit test in synth::render);
    // what remains here is cornerSubPix's own error on blurred, tilted, distorted boards.
    for dist in [
        [0.0; 5],
        [-0.05, 0.012, 0.0002, -0.0001, 0.0],
        [-0.22, 0.06, 0.0, 0.0, 0.0],
    ] {
        let (rms, max, n) = corner_errors(
            &drop_shaft_camera(dist),
            &sensor(0.8, 0.0, 0.0),
            Detector::Classic,
        );
        eprintln!(
            "classic, no noise, dist {dist:?}: rms {rms:.4} px, max {max:.4} px over {n} corners"
        );
        assert_eq!(n, 3 * 54);
        assert!(rms < 0.05 && max < 0.1, "rms {rms}, max {max}");
    }
    let (rms, max, _) = corner_errors(
        &drop_shaft_camera([0.0; 5]),
        &sensor(0.8, 0.0, 0.0),
        Detector::Sb,
    );
    eprintln!("sb, no noise: rms {rms:.4} px, max {max:.4} px");
    assert!(rms < 0.3, "{rms}");
}

#[test]
fn the_noisy_setting_of_the_calibration_test_scatters_corners_by_about_0_2_px() {
    // blur 1.5 px, read noise 10 DN, gain 0.5 DN/e⁻: what the calibration test calls
    // 0.2 px-equivalent noise.
    let (rms, max, _) = corner_errors(
        &drop_shaft_camera([-0.05, 0.012, 0.0002, -0.0001, 0.0]),
        &sensor(1.5, 10.0, 0.5),
        Detector::Classic,
    );
    eprintln!("classic, noisy: rms {rms:.4} px, max {max:.4} px");
    assert!(rms > 0.12 && rms < 0.3, "{rms}");
}
