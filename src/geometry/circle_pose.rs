//! A circle's two poses from its image ellipse (fiducials.md §1.1), and the inverse: the image
//! ellipse of a circle at a known pose, and the four image points it predicts (for reprojection
//! errors, the pad's circle fit and tests).
//!
//! Owns the geometry in undistorted normalised coordinates, plus one way back to pixels through
//! the camera ([`predicted_points`]); finding ellipses in pixels belongs to the detector. The
//! design decision a reader may question: we enumerate the sign pairs rather than all eight
//! triples, which gives exactly two candidates by construction even when the view is
//! fronto-parallel (the two then coincide) instead of depending on a strict `n_z > 0` test.
//! A second one: a candidate's reprojection error is measured on the four points a WhyCode
//! observation carries, predicted through the candidate's exact image conic and then distorted,
//! so both candidates of one circle get (nearly) the same error, which is the ambiguity's nature.

use nalgebra::{Matrix3, Point2, Vector2, Vector3};

use crate::camera::CameraModel;

/// An ellipse in undistorted normalised image coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormEllipse {
    /// Centre (x̂, ŷ).
    pub centre: Point2<f64>,
    /// Unit direction of the major axis.
    pub major_dir: Vector2<f64>,
    /// Semi-major axis, normalised units.
    pub a: f64,
    /// Semi-minor axis, normalised units (`b <= a`).
    pub b: f64,
}

/// One solution of the circle pose: the plane normal and the centre, optical frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CirclePose {
    /// Unit normal of the circle's plane, pointing away from the camera (`n_z > 0`).
    pub normal: Vector3<f64>,
    /// Circle centre, metres (for the diameter the pose was computed with).
    pub centre_m: Vector3<f64>,
}

/// The conic matrix `Q` of an ellipse: `[x̂ ŷ 1] Q [x̂ ŷ 1]ᵀ = 0` on it (§1.1 step 1).
pub fn conic_of(e: &NormEllipse) -> Matrix3<f64> {
    let (v0, v1) = (e.major_dir.x, e.major_dir.y);
    let (ia2, ib2) = (1.0 / (e.a * e.a), 1.0 / (e.b * e.b));
    let a = v0 * v0 * ia2 + v1 * v1 * ib2;
    let b = v0 * v1 * (ia2 - ib2);
    let c = v0 * v0 * ib2 + v1 * v1 * ia2;
    let (x, y) = (e.centre.x, e.centre.y);
    let d = -a * x - b * y;
    let ee = -c * y - b * x;
    let f = a * x * x + c * y * y + 2.0 * b * x * y - 1.0;
    Matrix3::new(a, b, d, b, c, ee, d, ee, f)
}

/// The two poses of a circle of diameter `diameter_m` whose image is `e` (§1.1 steps 2–4).
///
/// Returns `None` when the conic is not a real ellipse (degenerate axes or eigenvalue signs).
pub fn circle_poses(e: &NormEllipse, diameter_m: f64) -> Option<[CirclePose; 2]> {
    if !(e.a > 0.0 && e.b > 0.0 && e.a.is_finite() && e.b.is_finite()) {
        return None;
    }
    let mut q = conic_of(e);
    let eig = q.symmetric_eigen();
    let negatives = eig.eigenvalues.iter().filter(|&&l| l < 0.0).count();
    if negatives == 2 {
        q = -q;
    } else if negatives != 1 {
        return None;
    }
    let eig = q.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    let (l0, l1, l2) = (
        eig.eigenvalues[order[0]],
        eig.eigenvalues[order[1]],
        eig.eigenvalues[order[2]],
    );
    if !(l1 > 0.0 && l2 < 0.0) {
        return None;
    }
    let e0: Vector3<f64> = eig.eigenvectors.column(order[0]).into_owned();
    let e2: Vector3<f64> = eig.eigenvectors.column(order[2]).into_owned();
    let g0 = ((l0 - l1) / (l0 - l2)).max(0.0).sqrt();
    let g1 = ((l1 - l2) / (l0 - l2)).max(0.0).sqrt();
    let k = diameter_m / (2.0 * (-l0 * l2).sqrt());
    // (s0, s1) and (−s0, −s1) give opposite normals: one of each pair faces away from the camera.
    let mut out = [CirclePose {
        normal: Vector3::z(),
        centre_m: Vector3::zeros(),
    }; 2];
    for (slot, s1_init) in [1.0f64, -1.0].into_iter().enumerate() {
        let (mut s0, mut s1) = (1.0f64, s1_init);
        let mut n = s0 * g0 * e0 + s1 * g1 * e2;
        if n.z < 0.0 {
            s0 = -s0;
            s1 = -s1;
            n = -n;
        }
        let mut t = k * (s0 * l2 * g0 * e0 + s1 * l0 * g1 * e2);
        if t.z < 0.0 {
            t = -t;
        }
        let norm = n.norm();
        if norm.is_nan() || norm <= 0.0 {
            return None;
        }
        out[slot] = CirclePose {
            normal: n / norm,
            centre_m: t,
        };
    }
    Some(out)
}

/// The image ellipse (normalised coordinates) of a circle of diameter `diameter_m` centred at
/// `centre_m` with plane normal `normal`, both in the optical frame. `None` when the circle does
/// not image as an ellipse (it crosses the camera's plane or is seen edge-on).
pub fn ellipse_of_circle(
    normal: &Vector3<f64>,
    centre_m: &Vector3<f64>,
    diameter_m: f64,
) -> Option<NormEllipse> {
    let n = normal.try_normalize(1e-12)?;
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let b1 = n.cross(&helper).normalize();
    let b2 = n.cross(&b1);
    // Plane point (X, Y, 1) -> ray H·(X, Y, 1); circle X² + Y² = r².
    let h = Matrix3::from_columns(&[b1, b2, *centre_m]);
    let h_inv = h.try_inverse()?;
    let r = diameter_m / 2.0;
    let c = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -r * r));
    let q = h_inv.transpose() * c * h_inv;
    ellipse_from_conic(&q)
}

/// Centre, axes and direction of the ellipse with conic `q`; `None` if it is not a real ellipse.
pub fn ellipse_from_conic(q: &Matrix3<f64>) -> Option<NormEllipse> {
    let m = nalgebra::Matrix2::new(q[(0, 0)], q[(0, 1)], q[(1, 0)], q[(1, 1)]);
    let lin = Vector2::new(q[(0, 2)], q[(1, 2)]);
    let centre = -(m.try_inverse()? * lin);
    let fc = q[(2, 2)] + lin.dot(&centre);
    // (p − c)ᵀ M (p − c) = −fc.
    let scaled = m / (-fc);
    let eig = scaled.symmetric_eigen();
    let (i_small, i_large) = if eig.eigenvalues[0] <= eig.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    let (l_small, l_large) = (eig.eigenvalues[i_small], eig.eigenvalues[i_large]);
    if !(l_small > 0.0 && l_large > 0.0) {
        return None;
    }
    let dir: Vector2<f64> = eig.eigenvectors.column(i_small).into_owned();
    Some(NormEllipse {
        centre: Point2::from(centre),
        major_dir: dir.normalize(),
        a: 1.0 / l_small.sqrt(),
        b: 1.0 / l_large.sqrt(),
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Noise-free conics: the formula must reproduce the truth to rounding error.
    const EXACT_TOL: f64 = 1e-6;

    fn tilted_normal(tilt_rad: f64, azimuth_rad: f64) -> Vector3<f64> {
        Vector3::new(
            tilt_rad.sin() * azimuth_rad.cos(),
            tilt_rad.sin() * azimuth_rad.sin(),
            tilt_rad.cos(),
        )
    }

    #[test]
    fn one_of_exactly_two_candidates_is_the_truth() {
        let diameter_m = 0.122;
        let mut checked = 0;
        for &(x, y, z) in &[
            (0.0, 0.0, 1.0),
            (0.3, -0.2, 2.0),
            (-0.5, 0.4, 1.5),
            (0.8, 0.6, 3.0),
        ] {
            for &tilt_deg in &[5.0f64, 25.0, 45.0, 70.0] {
                for &az_deg in &[0.0f64, 60.0, 135.0, 250.0] {
                    let centre = Vector3::new(x, y, z);
                    let normal = tilted_normal(tilt_deg.to_radians(), az_deg.to_radians());
                    let e = ellipse_of_circle(&normal, &centre, diameter_m).expect("visible");
                    let cands = circle_poses(&e, diameter_m).expect("real ellipse");
                    assert_eq!(cands.len(), 2);
                    let best = cands
                        .iter()
                        .map(|c| (c.normal - normal).norm() + (c.centre_m - centre).norm())
                        .fold(f64::INFINITY, f64::min);
                    assert!(
                        best < EXACT_TOL,
                        "{x},{y},{z} tilt {tilt_deg} az {az_deg}: {best}"
                    );
                    for c in &cands {
                        assert!(c.normal.z > 0.0 && c.centre_m.z > 0.0);
                        // The other candidate also images to the same ellipse.
                        let e2 =
                            ellipse_of_circle(&c.normal, &c.centre_m, diameter_m).expect("visible");
                        assert!((e2.centre - e.centre).norm() < EXACT_TOL);
                        assert!((e2.a - e.a).abs() < EXACT_TOL && (e2.b - e.b).abs() < EXACT_TOL);
                    }
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 64);
    }

    #[test]
    fn fronto_parallel_candidates_coincide() {
        let centre = Vector3::new(0.0, 0.0, 2.0);
        let e = ellipse_of_circle(&Vector3::z(), &centre, 0.2).expect("visible");
        let c = circle_poses(&e, 0.2).expect("real ellipse");
        for cand in &c {
            assert!((cand.normal - Vector3::z()).norm() < EXACT_TOL);
            assert!((cand.centre_m - centre).norm() < EXACT_TOL);
        }
    }

    #[test]
    fn degenerate_ellipses_are_refused() {
        let e = NormEllipse {
            centre: Point2::origin(),
            major_dir: Vector2::x(),
            a: 0.1,
            b: 0.0,
        };
        assert!(circle_poses(&e, 0.1).is_none());
        let e = NormEllipse { b: f64::NAN, ..e };
        assert!(circle_poses(&e, 0.1).is_none());
    }
}
