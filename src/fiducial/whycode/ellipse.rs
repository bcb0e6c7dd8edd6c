//! From a segmented blob's pixel moments to the ellipse in undistorted normalised coordinates
//! (fiducials.md §4.5), the observation's image points, and a circle pose's predicted image
//! points for the reprojection error.
//!
//! Owns only the undistortion of the five feature points; detection stays on the distorted image.
//! The design decision a reader may question: the reprojection error of a circle candidate is
//! measured on the same four points the observation carries (centre, both major ends, one minor
//! end), predicted through the candidate's exact image conic and then distorted, so both
//! candidates of one circle get (nearly) the same error, which is the ambiguity's nature.

use nalgebra::{Point2, Vector2, Vector3};

use super::circle_pose::{ellipse_of_circle, NormEllipse};
use super::segment::Blob;
use crate::camera::CameraModel;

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

/// The four image points predicted for a circle of `diameter_m` at (`normal`, `centre_m`),
/// distorted pixels; `None` when it does not image.
///
/// The predicted centre is the candidate ellipse's centre; each axis end is the point of the
/// candidate ellipse in the direction (from its centre) of the observed end, so a near-circle's
/// arbitrary axis direction does not count as error.
pub fn predicted_points(
    camera: &CameraModel,
    normal: &Vector3<f64>,
    centre_m: &Vector3<f64>,
    diameter_m: f64,
    observed: &[Point2<f64>; 4],
) -> Option<[Point2<f64>; 4]> {
    let e = ellipse_of_circle(normal, centre_m, diameter_m)?;
    let to_px = |p: Vector2<f64>| camera.project(&Vector3::new(p.x, p.y, 1.0));
    let c = e.centre.coords;
    let observed_centre = camera.normalise(&observed[0]).coords;
    let minor = Vector2::new(e.major_dir.y, -e.major_dir.x);
    let mut pts = [to_px(c)?; 4];
    for k in 1..4 {
        let d = (camera.normalise(&observed[k]).coords - observed_centre).try_normalize(1e-15)?;
        let (da, db) = (d.dot(&e.major_dir) / e.a, d.dot(&minor) / e.b);
        let r = 1.0 / (da * da + db * db).sqrt();
        pts[k] = to_px(c + r * d)?;
    }
    Some(pts)
}

/// RMS over the points of the residual vector, `sqrt(Σ‖Δ‖² / (2·n))`, pixels (§1.2 step 8).
pub fn rms_px(a: &[Point2<f64>], b: &[Point2<f64>]) -> f64 {
    let n = a.len().min(b.len());
    if n == 0 {
        return 0.0;
    }
    let sum: f64 = a.iter().zip(b).map(|(p, q)| (p - q).norm_squared()).sum();
    (sum / (2.0 * n as f64)).sqrt()
}
