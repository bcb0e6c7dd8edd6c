//! Parity with OpenCV's `solvePnP(SOLVEPNP_IPPE_SQUARE)` (the reference implementation of the
//! same paper), on the very path the AprilTag detector takes: pixel corners, normalised by the
//! camera model, then [`ippe_square`] and the candidates.
//!
//! The camera has no distortion here: OpenCV undistorts with its own 5-iteration loop, which is
//! not the same function as ours to 1e-6, and parity is about the pose maths.

use nalgebra::{Matrix3, Point2, Rotation3, UnitQuaternion, Vector3};
use opencv::calib3d::{self, SolvePnPMethod};
use opencv::core::{Mat, Point2d, Point3d, Vector, CV_64F};
use opencv::prelude::*;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use super::{ippe_square, square_object_points};
use crate::camera::CameraModel;
use crate::geometry::PoseCandidate;

/// The parity bound: rotation matrix entries and translation, relative.
const PARITY_TOL: f64 = 1e-6;
/// Corner noise, pixels: the two candidates then differ and neither fit is exact.
const NOISE_PX: f64 = 0.3;
const TAG_M: f64 = 0.16;

fn camera() -> CameraModel {
    CameraModel::from_hfov(960, 720, 82.0)
}

/// Our candidates, as the AprilTag detector makes them from pixel corners.
fn ours(cam: &CameraModel, corners_px: &[Point2<f64>; 4]) -> [PoseCandidate; 2] {
    let norm = corners_px.map(|p| cam.normalise(&p));
    ippe_square(&norm, TAG_M)
        .expect("a proper quad")
        .map(|p| p.candidate(cam.focal_px()))
}

/// OpenCV's two solutions, (rotation, translation) each.
fn opencv_ippe(
    cam: &CameraModel,
    corners_px: &[Point2<f64>; 4],
) -> Vec<(Matrix3<f64>, Vector3<f64>)> {
    let object: Vector<Point3d> = square_object_points(TAG_M)
        .iter()
        .map(|p| Point3d::new(p.x, p.y, p.z))
        .collect();
    let image: Vector<Point2d> = corners_px.iter().map(|p| Point2d::new(p.x, p.y)).collect();
    let k = Mat::from_slice_2d(&[
        [cam.fx, 0.0, cam.cx],
        [0.0, cam.fy, cam.cy],
        [0.0, 0.0, 1.0],
    ])
    .expect("K");
    let d = Mat::zeros(1, 5, CV_64F)
        .expect("zeros")
        .to_mat()
        .expect("D");
    let (mut rvecs, mut tvecs) = (Vector::<Mat>::new(), Vector::<Mat>::new());
    let mut errors = Mat::default();
    let n = calib3d::solve_pnp_generic(
        &object,
        &image,
        &k,
        &d,
        &mut rvecs,
        &mut tvecs,
        false,
        SolvePnPMethod::SOLVEPNP_IPPE_SQUARE,
        &Mat::default(),
        &Mat::default(),
        &mut errors,
    )
    .expect("solvePnPGeneric");
    (0..n as usize)
        .map(|i| {
            let v = |m: &Mat| {
                let at = |j| *m.at::<f64>(j).expect("3 doubles");
                Vector3::new(at(0), at(1), at(2))
            };
            let (r, t) = (
                v(&rvecs.get(i).expect("rvec")),
                v(&tvecs.get(i).expect("tvec")),
            );
            (*Rotation3::from_scaled_axis(r).matrix(), t)
        })
        .collect()
}

fn gap(c: &PoseCandidate, (r, t): &(Matrix3<f64>, Vector3<f64>)) -> (f64, f64) {
    let ours_r = *c.rotation.to_rotation_matrix().matrix();
    let dr = (ours_r - r).abs().max();
    let dt = (c.translation_m - t).norm() / t.norm();
    (dr, dt)
}

#[test]
fn our_ippe_candidates_match_opencv_ippe_square() {
    let cam = camera();
    let mut rng = StdRng::seed_from_u64(10);
    let mut worst: (f64, f64) = (0.0, 0.0);
    for view in 0..40 {
        let tilt = UnitQuaternion::from_euler_angles(
            rng.random_range(-0.9..0.9),
            rng.random_range(-0.9..0.9),
            rng.random_range(-3.1..3.1),
        );
        let t = Vector3::new(
            rng.random_range(-0.4..0.4),
            rng.random_range(-0.3..0.3),
            rng.random_range(0.6..3.0),
        );
        let corners = square_object_points(TAG_M).map(|p| {
            let px = cam.project(&(tilt * p + t)).expect("in front");
            Point2::new(
                px.x + rng.random_range(-NOISE_PX..NOISE_PX),
                px.y + rng.random_range(-NOISE_PX..NOISE_PX),
            )
        });
        let theirs = opencv_ippe(&cam, &corners);
        assert_eq!(
            theirs.len(),
            2,
            "view {view}: OpenCV gives both IPPE solutions"
        );
        for (i, c) in ours(&cam, &corners).iter().enumerate() {
            // Each of ours is one of OpenCV's; both sort by reprojection error, so ties may swap.
            let (dr, dt) = theirs
                .iter()
                .map(|s| gap(c, s))
                .min_by(|a, b| (a.0 + a.1).total_cmp(&(b.0 + b.1)))
                .expect("two");
            assert!(
                dr < PARITY_TOL && dt < PARITY_TOL,
                "view {view} candidate {i}: rotation {dr:e}, translation {dt:e}"
            );
            worst = (worst.0.max(dr), worst.1.max(dt));
        }
    }
    eprintln!(
        "worst gap to OpenCV: rotation {:e}, translation {:e} (relative)",
        worst.0, worst.1
    );
}

#[test]
fn opencv_solve_pnp_picks_our_best_candidate() {
    let cam = camera();
    let tilt = UnitQuaternion::from_euler_angles(0.5, -0.3, 0.2);
    let t = Vector3::new(0.1, -0.05, 1.2);
    let corners =
        square_object_points(TAG_M).map(|p| cam.project(&(tilt * p + t)).expect("in front"));
    let object: Vector<Point3d> = square_object_points(TAG_M)
        .iter()
        .map(|p| Point3d::new(p.x, p.y, p.z))
        .collect();
    let image: Vector<Point2d> = corners.iter().map(|p| Point2d::new(p.x, p.y)).collect();
    let k = Mat::from_slice_2d(&[
        [cam.fx, 0.0, cam.cx],
        [0.0, cam.fy, cam.cy],
        [0.0, 0.0, 1.0],
    ])
    .expect("K");
    let (mut rvec, mut tvec) = (Mat::default(), Mat::default());
    let ok = calib3d::solve_pnp(
        &object,
        &image,
        &k,
        &Mat::default(),
        &mut rvec,
        &mut tvec,
        false,
        calib3d::SOLVEPNP_IPPE_SQUARE,
    )
    .expect("solvePnP");
    assert!(ok);
    let v = |m: &Mat| {
        Vector3::new(
            *m.at::<f64>(0).expect("d"),
            *m.at::<f64>(1).expect("d"),
            *m.at::<f64>(2).expect("d"),
        )
    };
    let theirs = (*Rotation3::from_scaled_axis(v(&rvec)).matrix(), v(&tvec));
    let (dr, dt) = gap(&ours(&cam, &corners)[0], &theirs);
    assert!(
        dr < PARITY_TOL && dt < PARITY_TOL,
        "rotation {dr:e}, translation {dt:e}"
    );
}
