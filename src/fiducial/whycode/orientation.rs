//! The marker frame of a circle candidate from its normal and the decoded code's zero mark
//! (fiducials.md §5.4).
//!
//! Owns the construction of `cam_from_marker` in our marker frame (§0: x right of the print, y
//! down it, z into it). The design decision a reader may question: instead of §5.4's affine
//! construction (the in-plane axis from the projection's Jacobian, then θ0 measured in it), the
//! zero mark's **image point** on the sampled ring is back-projected onto the candidate's plane,
//! and x_m points from the circle centre to it. That is exact under perspective, so the in-plane
//! angle does not degrade at close range and steep tilt where the affine model does (several
//! degrees at 0.5 m for a 0.28 m marker), and it includes the lens distortion.

use nalgebra::{Matrix3, Point2, Rotation3, UnitQuaternion, Vector3};

use crate::camera::CameraModel;

/// `cam_from_marker` for a circle candidate with plane normal `normal` (away from the camera)
/// and centre `centre_m` (optical frame), whose code's zero mark is seen at `zero_mark_px`
/// (distorted pixels). `None` when the mark's ray misses the plane or lies on the centre.
pub fn marker_rotation(
    camera: &CameraModel,
    normal: &Vector3<f64>,
    centre_m: &Vector3<f64>,
    zero_mark_px: &Point2<f64>,
) -> Option<UnitQuaternion<f64>> {
    let n = normal.try_normalize(1e-12)?;
    let q = camera.normalise(zero_mark_px);
    let ray = Vector3::new(q.x, q.y, 1.0);
    let denom = n.dot(&ray);
    if denom.abs() < 1e-12 {
        return None;
    }
    let on_plane = ray * (n.dot(centre_m) / denom);
    let radial = on_plane - centre_m;
    let x_m = (radial - n * radial.dot(&n)).try_normalize(1e-12)?;
    let y_m = n.cross(&x_m);
    let r = Matrix3::from_columns(&[x_m, y_m, n]);
    Some(UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(r),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact geometry: only rounding error.
    const EXACT_TOL: f64 = 1e-9;

    #[test]
    fn upright_fronto_parallel_marker_is_identity() {
        let camera = CameraModel::spark();
        let centre = Vector3::new(0.0, 0.0, 2.0);
        // The zero mark of an upright marker is to the right of the centre (3 o'clock).
        let mark = camera
            .project(&(centre + Vector3::new(0.05, 0.0, 0.0)))
            .expect("front");
        let r = marker_rotation(&camera, &Vector3::z(), &centre, &mark).expect("valid");
        assert!(r.angle() < EXACT_TOL, "{}", r.angle());
    }

    #[test]
    fn back_projection_recovers_a_tilted_marker() {
        let camera = CameraModel::spark();
        let truth = UnitQuaternion::from_euler_angles(0.7, -0.4, 2.0);
        let centre = Vector3::new(0.2, -0.1, 0.8);
        let mark = camera
            .project(&(centre + truth * Vector3::new(0.07, 0.0, 0.0)))
            .expect("front");
        let r = marker_rotation(&camera, &(truth * Vector3::z()), &centre, &mark).expect("valid");
        assert!(r.angle_to(&truth) < EXACT_TOL);
    }
}
