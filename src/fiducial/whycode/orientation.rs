//! The marker frame of a circle candidate from its normal and the decoded zero-mark angle
//! (fiducials.md §5.4).
//!
//! Owns the construction of `cam_from_marker` in our marker frame (§0: x right of the print, y
//! down it, z into it). The design decision a reader may question: the in-plane reference axis
//! `e1` comes from the Jacobian of the full camera projection (distortion included, by central
//! differences), not the pinhole alone, because the ring was sampled on the distorted image.

use nalgebra::{Matrix2, Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};

use crate::camera::CameraModel;

/// Step of the central differences, as a fraction of the marker diameter: small enough that the
/// projection is linear over it, large enough to stay far above rounding.
const JACOBIAN_STEP_FRACTION: f64 = 1e-3;

/// `cam_from_marker` for a circle candidate with plane normal `normal` (away from the camera) and
/// centre `centre_m`, diameter `diameter_m`, whose ring was sampled with pixel major direction
/// `major_px`, and whose code's zero mark lies at `theta0_rad` from the major axis toward
/// `(v1, −v0)`. `None` when the projection Jacobian is degenerate.
pub fn marker_rotation(
    camera: &CameraModel,
    normal: &Vector3<f64>,
    centre_m: &Vector3<f64>,
    diameter_m: f64,
    major_px: &Vector2<f64>,
    theta0_rad: f64,
) -> Option<UnitQuaternion<f64>> {
    let n = normal.try_normalize(1e-12)?;
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let b1 = helper.cross(&n).normalize();
    let b2 = n.cross(&b1);
    debug_assert!((b1.cross(&b2) - n).norm() < 1e-9);
    let h = JACOBIAN_STEP_FRACTION * diameter_m;
    let mut j = Matrix2::zeros();
    for (col, b) in [b1, b2].iter().enumerate() {
        let plus = camera.project(&(centre_m + h * b))?;
        let minus = camera.project(&(centre_m - h * b))?;
        let d = (plus - minus) / (2.0 * h);
        j[(0, col)] = d.x;
        j[(1, col)] = d.y;
    }
    let svd = j.svd(true, true);
    let v_t = svd.v_t?;
    let s = svd.singular_values;
    let i_max = if s[0] >= s[1] { 0 } else { 1 };
    let mut w1 = Vector2::new(v_t[(i_max, 0)], v_t[(i_max, 1)]);
    if (j * w1).dot(major_px) < 0.0 {
        w1 = -w1;
    }
    let e1 = (w1.x * b1 + w1.y * b2).normalize();
    let e2 = e1.cross(&n);
    let x_m = theta0_rad.cos() * e1 + theta0_rad.sin() * e2;
    let y_m = n.cross(&x_m);
    let r = Matrix3::from_columns(&[x_m, y_m, n]);
    Some(UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(r),
    ))
}
