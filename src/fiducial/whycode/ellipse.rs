//! From a segmented blob's pixel moments to the ellipse in undistorted normalised coordinates
//! (fiducials.md §4.5) and the observation's image points.
//!
//! Owns only the undistortion of the five feature points; detection stays on the distorted image.
//! The design decision a reader may question: the observation carries four points (centre, both
//! major ends, one minor end) rather than the ellipse's parameters, because the reprojection
//! error of a candidate (`geometry::circle_pose::predicted_points`) and the pad's circle fit are
//! measured on those same points.

use nalgebra::{Point2, Vector2};

use super::segment::Blob;
use crate::camera::CameraModel;
use crate::geometry::circle_pose::NormEllipse;

/// The observation's four image points, distorted pixels: centre, major end 1 (`+v`), major end 2
/// (`−v`), minor end (`+(v1, −v0)`).
pub fn image_points(blob: &Blob) -> [Point2<f64>; 4] {
    let (c, v) = (Point2::new(blob.x, blob.y), Vector2::new(blob.v0, blob.v1));
    let minor = Vector2::new(blob.v1, -blob.v0);
    [
        c,
        c + 2.0 * blob.m0 * v,
        c - 2.0 * blob.m0 * v,
        c + 2.0 * blob.m1 * minor,
    ]
}

/// The blob's ellipse in undistorted normalised coordinates; `None` when degenerate.
pub fn normalised_ellipse(camera: &CameraModel, blob: &Blob) -> Option<NormEllipse> {
    let [c, p1, p2, _] = image_points(blob);
    let (v, minor) = (
        Vector2::new(blob.v0, blob.v1),
        Vector2::new(blob.v1, -blob.v0),
    );
    let q1 = camera.normalise(&(c + 2.0 * blob.m1 * minor));
    let q2 = camera.normalise(&(c - 2.0 * blob.m1 * minor));
    let (n1, n2) = (camera.normalise(&p1), camera.normalise(&p2));
    let major = n1 - n2;
    let a = major.norm() / 2.0;
    let b = (q1 - q2).norm() / 2.0;
    if !(a > 0.0 && b > 0.0) || v.norm() == 0.0 {
        return None;
    }
    let (a, b, dir) = if b > a {
        // Distortion swapped the axes' order: keep a ≥ b with the perpendicular direction.
        let d = (q1 - q2) / (2.0 * b);
        (b, a, d)
    } else {
        (a, b, major / (2.0 * a))
    };
    Some(NormEllipse {
        centre: camera.normalise(&c),
        major_dir: dir,
        a,
        b,
    })
}
