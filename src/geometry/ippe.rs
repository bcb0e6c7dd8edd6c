//! IPPE for squares (Collins & Bartoli, IJCV 2014): the two poses of a planar square that fit its
//! four corners, exactly as fiducials.md §1.2 steps 1-8, plus the linear translation solve and the
//! reprojection error they share with the bundle pose (§1.4), and an optional Gauss-Newton polish
//! (§1.2 step 9).
//!
//! It owns the planar pose maths in undistorted **normalised** image coordinates; it refuses
//! pixels, distortion and candidate choice (the caller undistorts, converts errors to pixels by
//! the focal length, and ranks by its own rule).
//!
//! Design decision: [`ippe_square`] returns a `Result` rather than always two poses. A real
//! detection is a convex quad, but the property test feeds arbitrary finite corners; rather than
//! invent a pose for a degenerate set (coincident or collinear corners, coordinates beyond any
//! lens), it reports [`IppeError`], and every `Ok` pose is finite. The other functions here are
//! total: they return finite numbers for finite input of sane size (see each function).

use nalgebra::{
    Matrix2, Matrix3, Matrix6, Point2, Rotation3, SMatrix, SVector, UnitQuaternion, Vector2,
    Vector3, Vector6,
};
use thiserror::Error;

/// A pose of a planar target: `p_cam = rotation * p_target + translation_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarPose {
    /// Rotation of `cam_from_target`.
    pub rotation: UnitQuaternion<f64>,
    /// Target origin in the camera's optical frame, metres.
    pub translation_m: Vector3<f64>,
    /// RMS reprojection error over the points it was fitted to, normalised image units
    /// (multiply by the focal length in pixels for pixels); `+inf` if a point lies behind the
    /// camera.
    pub rms_norm: f64,
}

impl PlanarPose {
    /// As a marker's pose candidate, its error in pixels at `focal_px`, ranked by that error.
    pub fn candidate(&self, focal_px: f64) -> super::PoseCandidate {
        let rms_px = self.rms_norm * focal_px;
        super::PoseCandidate {
            rotation: self.rotation,
            translation_m: self.translation_m,
            reprojection_rms_px: rms_px,
            score: rms_px,
        }
    }
}

/// Why IPPE could not produce poses.
#[derive(Debug, Error, PartialEq)]
pub enum IppeError {
    /// A corner coordinate or the tag size is not a finite number, or out of range.
    #[error(
        "IPPE input out of range: corner ({x}, {y}) or tag size {tag_size_m} m (corners must be \
         finite with |coord| <= 1e6, size finite and > 0)"
    )]
    OutOfRange {
        /// The offending (or first) corner's x̂.
        x: f64,
        /// The offending (or first) corner's ŷ.
        y: f64,
        /// The tag size given.
        tag_size_m: f64,
    },
    /// The corners do not span a quadrilateral (coincident or collinear points).
    #[error("IPPE: the corners are degenerate ({reason})")]
    Degenerate {
        /// Which step failed.
        reason: &'static str,
    },
}

/// Largest accepted normalised coordinate: a ray 89.9999 deg off axis. Beyond it no lens images
/// anything, and squaring such values starts to lose the small quads' precision.
pub const MAX_ABS_NORM: f64 = 1e6;

/// Smallest accepted quad area relative to the squared spread of its corners (Hartley-normalised
/// units, where a square has area 2): below this the corners are collinear to rounding.
const MIN_RELATIVE_AREA: f64 = 1e-9;

/// Depth below which a reprojected point counts as behind the camera, metres (as
/// `CameraModel::project`).
const MIN_DEPTH_M: f64 = 1e-9;

/// The four corners' object coordinates on the unit square, in IPPE_SQUARE order (§1.2): the
/// images of (-1, +1), (+1, +1), (+1, -1), (-1, -1), times s/2.
pub const UNIT_SQUARE: [[f64; 2]; 4] = [[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]];

/// The object points of a square of side `tag_size_m` in IPPE_SQUARE order, z = 0, metres.
pub fn square_object_points(tag_size_m: f64) -> [Vector3<f64>; 4] {
    let h = 0.5 * tag_size_m;
    UNIT_SQUARE.map(|[x, y]| Vector3::new(h * x, h * y, 0.0))
}

/// IPPE's two poses of a square of side `tag_size_m` whose corners, in IPPE_SQUARE order (the
/// images of (-s/2, +s/2), (+s/2, +s/2), (+s/2, -s/2), (-s/2, -s/2)), are `corners_norm`
/// (undistorted, normalised). Sorted ascending by `rms_norm`; they coincide for a fronto-parallel
/// view.
///
/// # Errors
/// [`IppeError::OutOfRange`] for non-finite or huge input or a non-positive size;
/// [`IppeError::Degenerate`] when the corners do not span a quadrilateral.
pub fn ippe_square(
    corners_norm: &[Point2<f64>; 4],
    tag_size_m: f64,
) -> Result<[PlanarPose; 2], IppeError> {
    check_input(corners_norm, tag_size_m)?;
    // Step 1: homography from the unit square to the image. The rotation does not depend on the
    // square's scale (it cancels in A / gamma), so the unit square stands in for the metric one.
    let h = unit_square_homography(corners_norm)?;
    // Step 2: Jacobian at the object origin and the origin's image (p, q).
    let (p, q) = (h[(0, 2)], h[(1, 2)]);
    let j = Matrix2::new(
        h[(0, 0)] - h[(2, 0)] * p,
        h[(0, 1)] - h[(2, 1)] * p,
        h[(1, 0)] - h[(2, 0)] * q,
        h[(1, 1)] - h[(2, 1)] * q,
    );
    // Step 3: Rv turns the optical axis onto the ray through the origin's image.
    let rv = ray_rotation(p, q);
    // Step 4.
    let b = Matrix2::new(
        rv[(0, 0)] - p * rv[(2, 0)],
        rv[(0, 1)] - p * rv[(2, 1)],
        rv[(1, 0)] - q * rv[(2, 0)],
        rv[(1, 1)] - q * rv[(2, 1)],
    );
    let b_inv = b.try_inverse().ok_or(IppeError::Degenerate {
        reason: "ray matrix B is singular",
    })?;
    let a = b_inv * j;
    let gamma = largest_singular_value(&a);
    if !(gamma.is_finite() && gamma > 0.0) {
        return Err(IppeError::Degenerate {
            reason: "homography Jacobian is zero",
        });
    }
    let rt = a / gamma;
    // Step 5.
    let b0 = (1.0 - rt[(0, 0)].powi(2) - rt[(1, 0)].powi(2))
        .max(0.0)
        .sqrt();
    let mut b1 = (1.0 - rt[(0, 1)].powi(2) - rt[(1, 1)].powi(2))
        .max(0.0)
        .sqrt();
    if -(rt[(0, 0)] * rt[(0, 1)] + rt[(1, 0)] * rt[(1, 1)]) < 0.0 {
        b1 = -b1;
    }
    // Steps 6-8.
    let object = square_object_points(tag_size_m);
    let mut poses = [1.0, -1.0].map(|sign| {
        let c1 = Vector3::new(rt[(0, 0)], rt[(1, 0)], sign * b0);
        let c2 = Vector3::new(rt[(0, 1)], rt[(1, 1)], sign * b1);
        let m = rv * Matrix3::from_columns(&[c1, c2, c1.cross(&c2)]);
        let rotation = rotation_from_orthonormal(&m);
        let translation_m = solve_translation(&rotation, &object, corners_norm);
        let rms_norm = reprojection_rms(&rotation, &translation_m, &object, corners_norm);
        PlanarPose {
            rotation,
            translation_m,
            rms_norm,
        }
    });
    if !poses.iter().all(pose_is_sane) {
        return Err(IppeError::Degenerate {
            reason: "pose is not finite",
        });
    }
    if poses[1].rms_norm < poses[0].rms_norm {
        poses.swap(0, 1);
    }
    Ok(poses)
}

/// The quaternion of a matrix that is a rotation up to rounding (Shepperd's method, robust at
/// 180 deg, unlike an iterative fit started at the identity), renormalised.
fn rotation_from_orthonormal(m: &Matrix3<f64>) -> UnitQuaternion<f64> {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*m));
    UnitQuaternion::new_normalize(q.into_inner())
}

fn pose_is_sane(p: &PlanarPose) -> bool {
    p.rotation.coords.iter().all(|c| c.is_finite())
        && p.translation_m.iter().all(|c| c.is_finite())
        && !p.rms_norm.is_nan()
}

fn check_input(corners: &[Point2<f64>; 4], tag_size_m: f64) -> Result<(), IppeError> {
    let bad_size = !(tag_size_m.is_finite() && tag_size_m > 0.0);
    let bad = corners
        .iter()
        .find(|c| !(c.x.abs() <= MAX_ABS_NORM && c.y.abs() <= MAX_ABS_NORM));
    match (bad, bad_size) {
        (None, false) => Ok(()),
        (c, _) => {
            let c = c.unwrap_or(&corners[0]);
            Err(IppeError::OutOfRange {
                x: c.x,
                y: c.y,
                tag_size_m,
            })
        }
    }
}

/// Step 1: the exact homography from the unit square (object (X, Y, 1)) to the image, scaled so
/// that H22 = 1 (the DLT's null vector, solved directly in its H22 = 1 form). The image points are Hartley-normalised first so that a small, far tag is as
/// well conditioned as a near one.
fn unit_square_homography(corners: &[Point2<f64>; 4]) -> Result<Matrix3<f64>, IppeError> {
    let mean = corners
        .iter()
        .fold(Vector2::zeros(), |acc, c| acc + c.coords * 0.25);
    let spread = corners
        .iter()
        .map(|c| (c.coords - mean).norm())
        .sum::<f64>()
        * 0.25;
    if !(spread > 0.0 && spread.is_finite()) {
        return Err(IppeError::Degenerate {
            reason: "corners coincide",
        });
    }
    let scale = std::f64::consts::SQRT_2 / spread;
    let local = corners.map(|c| (c.coords - mean) * scale);
    // Shoelace area of the normalised quad: a collinear set has none.
    let area2: f64 = (0..4)
        .map(|i| {
            let (a, b) = (local[i], local[(i + 1) % 4]);
            a.x * b.y - a.y * b.x
        })
        .sum();
    if area2.abs() < MIN_RELATIVE_AREA {
        return Err(IppeError::Degenerate {
            reason: "corners are collinear",
        });
    }
    // With H22 = 1, 8 equations in the other 8 entries (row-major). In the normalised frame H22
    // is the depth scale of the square's centre, which images near the origin, so fixing it
    // loses no non-degenerate quad; full-pivot LU solves it to rounding.
    let mut m = SMatrix::<f64, 8, 8>::zeros();
    let mut rhs = SVector::<f64, 8>::zeros();
    for (i, (obj, img)) in UNIT_SQUARE.iter().zip(local.iter()).enumerate() {
        let (xo, yo) = (obj[0], obj[1]);
        let (r0, r1) = (2 * i, 2 * i + 1);
        m[(r0, 0)] = xo;
        m[(r0, 1)] = yo;
        m[(r0, 2)] = 1.0;
        m[(r0, 6)] = -img.x * xo;
        m[(r0, 7)] = -img.x * yo;
        rhs[r0] = img.x;
        m[(r1, 3)] = xo;
        m[(r1, 4)] = yo;
        m[(r1, 5)] = 1.0;
        m[(r1, 6)] = -img.y * xo;
        m[(r1, 7)] = -img.y * yo;
        rhs[r1] = img.y;
    }
    let hv = m.full_piv_lu().solve(&rhs).ok_or(IppeError::Degenerate {
        reason: "homography system is singular",
    })?;
    let h_local = Matrix3::new(hv[0], hv[1], hv[2], hv[3], hv[4], hv[5], hv[6], hv[7], 1.0);
    // Undo the normalisation: x = mean + x_local / scale.
    let t_inv = Matrix3::new(
        1.0 / scale,
        0.0,
        mean.x,
        0.0,
        1.0 / scale,
        mean.y,
        0.0,
        0.0,
        1.0,
    );
    let h = t_inv * h_local;
    let h22 = h[(2, 2)];
    // Also catches NaN: the comparison is false.
    if h22.abs().partial_cmp(&(f64::EPSILON * h.abs().max())) != Some(std::cmp::Ordering::Greater) {
        return Err(IppeError::Degenerate {
            reason: "the square's centre images at infinity",
        });
    }
    Ok(h / h22)
}

/// Step 3: the rotation taking the optical z axis onto the ray through (p, q, 1).
fn ray_rotation(p: f64, q: f64) -> Matrix3<f64> {
    let r = Vector3::new(p, q, 1.0).normalize();
    let axis = Vector3::z().cross(&r);
    let s = axis.norm();
    if s < 1e-14 {
        return Matrix3::identity();
    }
    let angle = r.z.clamp(-1.0, 1.0).acos();
    *Rotation3::from_axis_angle(&nalgebra::Unit::new_unchecked(axis / s), angle).matrix()
}

fn largest_singular_value(a: &Matrix2<f64>) -> f64 {
    let f2 = a.norm_squared();
    let det = a.determinant();
    let disc = (f2 * f2 - 4.0 * det * det).max(0.0).sqrt();
    (0.5 * (f2 + disc)).sqrt()
}

/// The translation that best fits `rotation` to the image points by linear least squares
/// (§1.2 step 7): for each pair, with `P = rotation * object`,
/// `[1 0 -x̂] t = x̂ P_z - P_x` and `[0 1 -ŷ] t = ŷ P_z - P_y`.
///
/// Pairs up to the shorter slice. With fewer than two distinct image points the system is
/// rank-deficient and the minimum-norm solution is returned (zero for no points).
pub fn solve_translation(
    rotation: &UnitQuaternion<f64>,
    object_m: &[Vector3<f64>],
    image_norm: &[Point2<f64>],
) -> Vector3<f64> {
    // Normal equations, accumulated without allocating.
    let mut ata = Matrix3::<f64>::zeros();
    let mut atb = Vector3::<f64>::zeros();
    for (obj, img) in object_m.iter().zip(image_norm.iter()) {
        let p = rotation * obj;
        for (row, rhs) in [
            (Vector3::new(1.0, 0.0, -img.x), img.x * p.z - p.x),
            (Vector3::new(0.0, 1.0, -img.y), img.y * p.z - p.y),
        ] {
            ata += row * row.transpose();
            atb += row * rhs;
        }
    }
    let svd = ata.svd(true, true);
    let eps = svd.singular_values.max() * 1e-12;
    svd.solve(&atb, eps).unwrap_or_else(|_| Vector3::zeros())
}

/// RMS reprojection error `sqrt(Σ‖Δ_i‖² / (2n))` of the pose over the pairs, in normalised
/// units (§1.2 step 8). `+inf` if any point lies behind the camera; 0 for no points. Pairs up to
/// the shorter slice.
pub fn reprojection_rms(
    rotation: &UnitQuaternion<f64>,
    translation_m: &Vector3<f64>,
    object_m: &[Vector3<f64>],
    image_norm: &[Point2<f64>],
) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for (obj, img) in object_m.iter().zip(image_norm.iter()) {
        let p = rotation * obj + translation_m;
        if p.z <= MIN_DEPTH_M {
            return f64::INFINITY;
        }
        sum += (p.x / p.z - img.x).powi(2) + (p.y / p.z - img.y).powi(2);
        n += 1;
    }
    if n == 0 {
        0.0
    } else {
        (sum / (2 * n) as f64).sqrt()
    }
}

/// Rotation angle between two poses' rotations, radians (used to tell duplicates apart).
pub fn rotation_distance_rad(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    a.angle_to(b)
}

/// Two refined poses closer than this (rotation, radians) are the same minimum (§1.2 step 9).
pub const REFINE_DUPLICATE_RAD: f64 = 1e-4;

/// Gauss-Newton steps on the normalised reprojection error of one pose (§1.2 step 9, ours): at
/// most `iterations` steps, each accepted only if it lowers the error (so the result is never
/// worse than the start). Works for any number of points (at least three for a determined
/// problem); a degenerate step is skipped.
pub fn refine_pose(
    start: &PlanarPose,
    object_m: &[Vector3<f64>],
    image_norm: &[Point2<f64>],
    iterations: u32,
) -> PlanarPose {
    let mut best = PlanarPose {
        rms_norm: reprojection_rms(&start.rotation, &start.translation_m, object_m, image_norm),
        ..*start
    };
    for _ in 0..iterations {
        if !best.rms_norm.is_finite() {
            break;
        }
        // Left-perturbation: R <- exp(w) R, t <- t + dt. d(P)/d(w) = -[P - t]x, d(P)/d(t) = I.
        let mut jtj = Matrix6::<f64>::zeros();
        let mut jtr = Vector6::<f64>::zeros();
        for (obj, img) in object_m.iter().zip(image_norm.iter()) {
            let rp = best.rotation * obj;
            let p = rp + best.translation_m;
            let iz = 1.0 / p.z;
            let r = Vector2::new(p.x * iz - img.x, p.y * iz - img.y);
            // d(proj)/d(P)
            let dproj = SMatrix::<f64, 2, 3>::new(iz, 0.0, -p.x * iz * iz, 0.0, iz, -p.y * iz * iz);
            let dw = -rp.cross_matrix();
            let mut jac = SMatrix::<f64, 2, 6>::zeros();
            jac.fixed_view_mut::<2, 3>(0, 0).copy_from(&(dproj * dw));
            jac.fixed_view_mut::<2, 3>(0, 3).copy_from(&dproj);
            jtj += jac.transpose() * jac;
            jtr += jac.transpose() * r;
        }
        let Some(step) = jtj.cholesky().map(|c| c.solve(&(-jtr))) else {
            break;
        };
        if !step.iter().all(|s| s.is_finite()) {
            break;
        }
        let w = Vector3::new(step[0], step[1], step[2]);
        let rotation = UnitQuaternion::from_scaled_axis(w) * best.rotation;
        let translation_m = best.translation_m + Vector3::new(step[3], step[4], step[5]);
        let rms_norm = reprojection_rms(&rotation, &translation_m, object_m, image_norm);
        if rms_norm < best.rms_norm {
            best = PlanarPose {
                rotation,
                translation_m,
                rms_norm,
            };
        } else {
            break;
        }
    }
    best
}

/// Refines both IPPE candidates separately (§1.2 step 9) and re-sorts them. Returns the pair and
/// `true` when both converged to the same minimum (within [`REFINE_DUPLICATE_RAD`]): the second
/// is then a duplicate of the first and carries no ambiguity information.
pub fn refine_candidates(
    candidates: &[PlanarPose; 2],
    object_m: &[Vector3<f64>],
    image_norm: &[Point2<f64>],
    iterations: u32,
) -> ([PlanarPose; 2], bool) {
    let mut out = candidates.map(|c| refine_pose(&c, object_m, image_norm, iterations));
    if out[1].rms_norm < out[0].rms_norm {
        out.swap(0, 1);
    }
    let duplicate =
        rotation_distance_rad(&out[0].rotation, &out[1].rotation) < REFINE_DUPLICATE_RAD;
    (out, duplicate)
}

#[cfg(all(test, feature = "opencv"))]
mod opencv_parity;

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// Noise-free corners are exact to rounding; 1e-6 leaves room for the SVD's accuracy.
    const EXACT_TOL: f64 = 1e-6;
    /// fiducials.md §1.2: < 1 deg from 4 noisy corners.
    const NOISY_TOL_DEG: f64 = 1.0;
    /// Corner noise for the noisy test: 0.1 px at the focal length below, a good detector's
    /// sub-pixel accuracy.
    const NOISE_PX: f64 = 0.1;
    /// Focal length to convert the pixel noise into normalised units.
    const FOCAL_PX: f64 = 800.0;
    /// Noise draws per pose in the noisy test.
    const NOISE_DRAWS: usize = 20;
    const TAG_M: f64 = 0.2;
    /// The noisy test covers views at least 20 deg oblique: cos(19.9 deg).
    const MIN_OBLIQUE_COS: f64 = 0.9403;

    fn project(rot: &UnitQuaternion<f64>, t: &Vector3<f64>, s: f64) -> [Point2<f64>; 4] {
        square_object_points(s).map(|p| {
            let c = rot * p + t;
            Point2::new(c.x / c.z, c.y / c.z)
        })
    }

    /// A pose tilted by `tilt_deg` about an axis in the image plane at `axis_deg`, turned in its
    /// plane by `roll_deg`, at `t`.
    fn pose(tilt_deg: f64, axis_deg: f64, roll_deg: f64) -> UnitQuaternion<f64> {
        let a = axis_deg.to_radians();
        let axis = nalgebra::Unit::new_normalize(Vector3::new(a.cos(), a.sin(), 0.0));
        UnitQuaternion::from_axis_angle(&axis, tilt_deg.to_radians())
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll_deg.to_radians())
    }

    fn cases() -> Vec<(UnitQuaternion<f64>, Vector3<f64>)> {
        let mut v = Vec::new();
        for &tilt in &[0.0, 20.0, 35.0, 50.0, 60.0] {
            for &roll in &[0.0, 37.0, 90.0, 180.0, -120.0] {
                for &axis in &[0.0, 60.0, 135.0] {
                    for t in [
                        Vector3::new(0.0, 0.0, 1.0),
                        Vector3::new(0.3, -0.2, 1.5),
                        Vector3::new(-0.5, 0.4, 2.5),
                    ] {
                        v.push((pose(tilt, axis, roll), t));
                    }
                }
            }
        }
        v
    }

    #[test]
    fn noise_free_best_is_the_truth() {
        for (rot, t) in cases() {
            let img = project(&rot, &t, TAG_M);
            let [best, second] = ippe_square(&img, TAG_M).expect("valid quad");
            assert!(best.rms_norm <= second.rms_norm);
            let ang = best.rotation.angle_to(&rot);
            let dt = (best.translation_m - t).norm();
            assert!(
                ang < EXACT_TOL && dt < EXACT_TOL && best.rms_norm < EXACT_TOL,
                "rot {rot:?} t {t:?}: angle {ang} dt {dt} rms {}",
                best.rms_norm
            );
        }
    }

    #[test]
    fn second_candidate_is_the_mirrored_pose() {
        for (rot, t) in cases() {
            let img = project(&rot, &t, TAG_M);
            let [best, second] = ippe_square(&img, TAG_M).expect("valid quad");
            // §1.2 step 6: in the frame of the ray through the centre, the two rotations differ
            // by D R D with D = diag(1, 1, -1), i.e. the normal turned 180 deg about the ray.
            let rv = ray_rotation(t.x / t.z, t.y / t.z);
            let d = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
            let r1 = best.rotation.to_rotation_matrix().into_inner();
            let mirrored = rv * d * rv.transpose() * r1 * d;
            let r2 = second.rotation.to_rotation_matrix().into_inner();
            assert!(
                (mirrored - r2).abs().max() < EXACT_TOL,
                "tilt case {rot:?}: {mirrored} vs {r2}"
            );
            let ray = t.normalize();
            let n1 = r1.column(2).into_owned();
            let n2 = r2.column(2).into_owned();
            let n1_turned = 2.0 * n1.dot(&ray) * ray - n1;
            assert!((n1_turned - n2).norm() < EXACT_TOL);
        }
    }

    #[test]
    fn fronto_parallel_candidates_coincide() {
        for &roll in &[0.0, 45.0, 90.0, 200.0] {
            let rot = pose(0.0, 0.0, roll);
            let t = Vector3::new(0.0, 0.0, 1.2);
            let [a, b] = ippe_square(&project(&rot, &t, TAG_M), TAG_M).expect("valid quad");
            assert!(
                a.rotation.angle_to(&b.rotation) < EXACT_TOL,
                "roll {roll}: {a:?} {b:?}"
            );
            assert!((a.translation_m - b.translation_m).norm() < EXACT_TOL);
            assert!(a.rotation.angle_to(&rot) < EXACT_TOL);
        }
    }

    #[test]
    fn noisy_corners_stay_within_a_degree() {
        let mut rng = StdRng::seed_from_u64(7);
        let sigma = NOISE_PX / FOCAL_PX;
        for (rot, t) in cases() {
            // Near a frontal view the tilt is first-order insensitive to the corners (a 160 px
            // tag moves its corners ~8 px per radian of tilt), so 0.1 px noise gives degrees
            // there; fiducials.md's < 1 deg holds for oblique views of tags >= 160 px.
            if t.z > 1.0 || rot.transform_vector(&Vector3::z()).z > MIN_OBLIQUE_COS {
                continue;
            }
            for _ in 0..NOISE_DRAWS {
                let mut img = project(&rot, &t, TAG_M);
                for c in &mut img {
                    // Uniform noise with standard deviation sigma.
                    let k = sigma * 3f64.sqrt();
                    c.x += rng.random_range(-k..k);
                    c.y += rng.random_range(-k..k);
                }
                let cands = ippe_square(&img, TAG_M).expect("valid quad");
                let nearest = cands
                    .iter()
                    .map(|c| c.rotation.angle_to(&rot).to_degrees())
                    .fold(f64::INFINITY, f64::min);
                assert!(nearest < NOISY_TOL_DEG, "{rot:?} {t:?}: {nearest} deg");
            }
        }
    }

    #[test]
    fn translation_solve_recovers_any_number_of_points() {
        let rot = pose(40.0, 30.0, 10.0);
        let t = Vector3::new(0.1, 0.2, 3.0);
        let obj: Vec<Vector3<f64>> = (0..7)
            .map(|i| Vector3::new(0.1 * i as f64, -0.05 * (i * i) as f64, 0.0))
            .collect();
        let img: Vec<Point2<f64>> = obj
            .iter()
            .map(|p| {
                let c = rot * p + t;
                Point2::new(c.x / c.z, c.y / c.z)
            })
            .collect();
        let got = solve_translation(&rot, &obj, &img);
        assert!((got - t).norm() < EXACT_TOL);
        assert!(reprojection_rms(&rot, &got, &obj, &img) < EXACT_TOL);
        assert_eq!(solve_translation(&rot, &[], &[]), Vector3::zeros());
        assert_eq!(reprojection_rms(&rot, &t, &[], &[]), 0.0);
        let behind = Vector3::new(0.0, 0.0, -1.0);
        assert_eq!(reprojection_rms(&rot, &behind, &obj, &img), f64::INFINITY);
    }

    #[test]
    fn reprojection_rms_is_per_coordinate() {
        // One point off by (3, 4) normalised units: ‖Δ‖² = 25 over 2 coordinates.
        let obj = [Vector3::zeros()];
        let img = [Point2::new(3.0, 4.0)];
        let rms = reprojection_rms(
            &UnitQuaternion::identity(),
            &Vector3::new(0.0, 0.0, 1.0),
            &obj,
            &img,
        );
        assert!((rms - (12.5f64).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn refinement_polishes_noisy_poses_and_flags_duplicates() {
        let mut rng = StdRng::seed_from_u64(3);
        let rot = pose(45.0, 20.0, 30.0);
        let t = Vector3::new(0.1, -0.1, 1.0);
        let mut img = project(&rot, &t, TAG_M);
        for c in &mut img {
            c.x += rng.random_range(-1e-3..1e-3);
            c.y += rng.random_range(-1e-3..1e-3);
        }
        let cands = ippe_square(&img, TAG_M).expect("valid quad");
        let obj = square_object_points(TAG_M);
        let (refined, _) = refine_candidates(&cands, &obj, &img, 10);
        assert!(refined[0].rms_norm <= cands[0].rms_norm);
        // Fronto-parallel: both candidates are one minimum.
        let rot0 = pose(0.0, 0.0, 10.0);
        let img0 = project(&rot0, &Vector3::new(0.0, 0.0, 1.0), TAG_M);
        let c0 = ippe_square(&img0, TAG_M).expect("valid quad");
        let (_, dup) = refine_candidates(&c0, &obj, &img0, 10);
        assert!(dup);
        let (_, dup) = refine_candidates(&cands, &obj, &img, 10);
        assert!(!dup, "a 45 deg view has two distinct minima");
    }

    #[test]
    fn degenerate_sets_are_errors() {
        let p = Point2::new(0.1, 0.2);
        assert!(matches!(
            ippe_square(&[p; 4], TAG_M),
            Err(IppeError::Degenerate { .. })
        ));
        let line = [0.0, 1.0, 2.0, 3.0].map(|k| Point2::new(0.1 * k, 0.05 * k));
        assert!(matches!(
            ippe_square(&line, TAG_M),
            Err(IppeError::Degenerate { .. })
        ));
        let mut q = project(&pose(10.0, 0.0, 0.0), &Vector3::new(0.0, 0.0, 1.0), TAG_M);
        assert!(ippe_square(&q, 0.0).is_err());
        q[2].x = f64::NAN;
        assert!(matches!(
            ippe_square(&q, TAG_M),
            Err(IppeError::OutOfRange { .. })
        ));
    }

    fn coord() -> impl Strategy<Value = f64> {
        prop_oneof![
            -2.0..2.0f64,
            -MAX_ABS_NORM..MAX_ABS_NORM,
            any::<f64>().prop_filter("finite", |v| v.is_finite()),
            Just(0.0),
        ]
    }

    proptest! {
        #[test]
        fn never_panics_nor_returns_nan(
            c in prop::array::uniform8(coord()),
            s in prop_oneof![1e-3..10.0f64, any::<f64>()],
        ) {
            let corners = [
                Point2::new(c[0], c[1]),
                Point2::new(c[2], c[3]),
                Point2::new(c[4], c[5]),
                Point2::new(c[6], c[7]),
            ];
            if let Ok(poses) = ippe_square(&corners, s) {
                for p in &poses {
                    prop_assert!(pose_is_sane(p));
                    prop_assert!((p.rotation.norm() - 1.0).abs() < 1e-9);
                }
                prop_assert!(poses[0].rms_norm <= poses[1].rms_norm);
            }
        }
    }
}
