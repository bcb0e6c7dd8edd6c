//! The pad pose from circular members (WhyCode Multi): the plane through several coplanar
//! circles (fiducials.md §6.3, "ours").
//!
//! Owns the plane fit through the member centres, the in-plane rotation by a 2-D Procrustes fit
//! to the layout, the refinement on every member's image points, and the second candidate.
//! Refuses collinear members (W4): the middle singular value of the centred member centres must be
//! above [`COLLINEAR_RATIO`] of the largest (the smallest is the plane's thickness, ≈ 0 for any
//! coplanar set, so the spec's "smallest above 10 %" can only mean the smallest in-plane one).
//! The design decision a reader may question: the refinement fits all four image points of each
//! member (centre and axis ends, predicted through the member circle's exact image conic), not
//! only the centres, because three centres alone have up to four exact P3P fits; and the second
//! candidate is the refinement started from the members' other normals, so that the pose stage
//! always gets two pad poses. With a [`NormalPrior`], the first candidate's refinement also
//! weighs the pad normal's distance from the prior: at 2-3 m, a pixel of size error on a 25 px
//! ellipse moves that member's depth by 0.1-0.2 m, and three such centres tilt the best fit by
//! tens of degrees (docs/benchmarks.md, WhyCode Multi diagnosis). The second candidate stays
//! unweighted, so it is still the mirror pose the ambiguity rule chooses against. Where the
//! image pulls harder than the prior (no level pad at the layout explains the members), a joint
//! fit left beyond [`PRIOR_REFUSAL_SDS`] gives way to the largest member's own pair.

use nalgebra::{Matrix3, Matrix6, Rotation3, UnitQuaternion, Vector2, Vector3, Vector6};

use super::{repick, to_pad_frame, BundleMember, BundlePose, NormalPrior};
use crate::camera::CameraModel;
use crate::geometry::circle_pose::predicted_points;
use crate::geometry::PoseCandidate;

/// Members are collinear when the middle singular value of their centred centres is at most this
/// fraction of the largest (§6.3 "ours" step 1).
pub const COLLINEAR_RATIO: f64 = 0.10;
/// Fewest members for the plane fit; with fewer, the largest member's own pair is used.
pub const MIN_PLANE_MEMBERS: usize = 3;
/// The members' decoded in-plane angles must agree with the layout fit within this, radians
/// (20°, §6.3 "ours" step 2); otherwise the bundle is refused this frame.
pub const MAX_ANGLE_DISAGREEMENT_RAD: f64 = 20.0 * std::f64::consts::PI / 180.0;
/// Levenberg–Marquardt iterations of the refinement.
const REFINE_ITERATIONS: usize = 12;
/// Central-difference step of the refinement's Jacobian: radians for the rotation, and metres
/// scaled by the mean depth for the translation.
const REFINE_STEP: f64 = 1e-6;
/// Initial Levenberg–Marquardt damping, relative to the normal matrix's mean diagonal.
const INITIAL_DAMPING: f64 = 1e-3;
/// The image points' noise a [`NormalPrior`] is weighed against, pixels: a prior row is the
/// normal's offset from the prior in standard deviations times this (the fit's RMS on far
/// members is about a pixel).
pub const PRIOR_PIXEL_SD_PX: f64 = 1.0;
/// Residual rows of a prior: the three components of the normal's offset from it.
const PRIOR_ROWS: usize = 3;
/// With a prior, a joint fit whose candidates are all more than this many standard deviations
/// from it is refused for the largest member's own pair when that pair comes nearer the prior:
/// the members' sizes then disagree with any level pad (docs/benchmarks.md).
pub const PRIOR_REFUSAL_SDS: f64 = 4.0;

/// The centre of a member's current choice, optical frame, metres.
fn chosen_centre(m: &BundleMember) -> Vector3<f64> {
    m.candidates[0].translation_m
}

/// Scratch for the circle fit, sized for the pad's member count.
#[derive(Debug, Clone)]
pub struct CircleSolver {
    residual: Vec<f64>,
    perturbed: Vec<f64>,
    jacobian: Vec<[f64; 6]>,
}

impl CircleSolver {
    /// Buffers for up to `max_members` members.
    pub fn new(max_members: usize) -> Self {
        let n = 8 * max_members.max(1) + PRIOR_ROWS;
        CircleSolver {
            residual: vec![0.0; n],
            perturbed: vec![0.0; n],
            jacobian: vec![[0.0; 6]; n],
        }
    }

    /// Fits the pad pose to `members` (§6.3 "ours"; no more than the solver was sized for). With
    /// fewer than [`MIN_PLANE_MEMBERS`] or collinear members, the largest member's (longest image
    /// major axis) own two candidates are moved to the pad origin. `None` when nothing can be
    /// fitted or the angle check fails.
    ///
    /// With a plane, each member is re-picked against the plane normal before the layout fit and
    /// the angle check, so that both use every member's candidate in the pad's plane: a member's
    /// wrong candidate lies in another plane, and its in-plane axis seen from the pad's plane is
    /// off by tens of degrees, which would refuse a good bundle.
    ///
    /// `prior` weighs the first candidate's pad normal towards it (module docs); the plane, the
    /// checks, the second candidate and every reported RMS (image points only) do not use it.
    /// With a prior, a joint fit whose candidates both stay beyond [`PRIOR_REFUSAL_SDS`] of it
    /// gives way to the one-member fallback when that comes nearer it.
    pub fn fit(
        &mut self,
        camera: &CameraModel,
        members: &mut [BundleMember],
        prior: Option<&NormalPrior>,
    ) -> Option<BundlePose> {
        let plane = if members.len() >= MIN_PLANE_MEMBERS {
            plane_normal(members)
        } else {
            None
        };
        let Some(normal_a) = plane else {
            return self.single_member(camera, members);
        };
        repick(members, &normal_a);
        let members = &*members;
        let (r_a, t_a) = layout_fit(members, &normal_a, chosen_centre)?;
        if !angles_agree(members, &r_a) {
            return None;
        }
        let n_b = other_normal(members, &normal_a);
        let (r_b, t_b) = layout_fit(members, &n_b, chosen_centre).unwrap_or((r_a, t_a));
        let a = self.refine(camera, members, prior, r_a, t_a);
        let b = self.refine(camera, members, None, r_b, t_b);
        let (a, b) = match (a, b) {
            (Some(a), Some(b)) => (a, b),
            (Some(a), None) => (a, a),
            (None, Some(b)) => (b, b),
            (None, None) => return None,
        };
        let [c0, c1] = [a, b].map(|(r, t, rms)| PoseCandidate {
            rotation: r,
            translation_m: t,
            reprojection_rms_px: rms,
            score: rms,
        });
        let candidates = if c1.reprojection_rms_px < c0.reprojection_rms_px {
            [c1, c0]
        } else {
            [c0, c1]
        };
        if let Some(p) = prior {
            let joint_off = off_prior(&candidates, p);
            if joint_off > PRIOR_REFUSAL_SDS * p.sd_rad {
                let own = self.single_member(camera, members)?;
                if off_prior(&own.candidates, p) < joint_off {
                    return Some(own);
                }
            }
        }
        Some(BundlePose {
            candidates,
            members: members.len() as u32,
            joint: true,
        })
    }

    /// The fallback: the largest member's own candidates moved to the pad origin, their errors
    /// over every member.
    fn single_member(
        &mut self,
        camera: &CameraModel,
        members: &[BundleMember],
    ) -> Option<BundlePose> {
        let axis = |m: &BundleMember| (m.image_points[1] - m.image_points[2]).norm();
        let member = members.iter().max_by(|a, b| axis(a).total_cmp(&axis(b)))?;
        let mut out = member
            .candidates
            .map(|c| to_pad_frame(&c, &member.offset_m));
        for c in &mut out {
            let rms = self.cost(camera, members, None, &c.rotation, &c.translation_m)?;
            (c.reprojection_rms_px, c.score) = (rms, rms);
        }
        Some(BundlePose {
            candidates: out,
            members: members.len() as u32,
            joint: false,
        })
    }

    /// Fills `out` with the residuals (predicted − observed, pixels) of every member's points,
    /// then with `prior`'s rows (pixel-equivalent, [`PRIOR_PIXEL_SD_PX`]) when given.
    fn residuals(
        camera: &CameraModel,
        members: &[BundleMember],
        prior: Option<&NormalPrior>,
        r: &UnitQuaternion<f64>,
        t: &Vector3<f64>,
        out: &mut [f64],
    ) -> Option<()> {
        let normal = r * Vector3::z();
        for (j, m) in members.iter().enumerate() {
            let centre = r * Vector3::new(m.offset_m.x, m.offset_m.y, 0.0) + t;
            let pred = predicted_points(camera, &normal, &centre, m.size_m, &m.image_points)?;
            for k in 0..4 {
                out[8 * j + 2 * k] = pred[k].x - m.image_points[k].x;
                out[8 * j + 2 * k + 1] = pred[k].y - m.image_points[k].y;
            }
        }
        if let Some(p) = prior {
            let off = (normal - p.normal) * (PRIOR_PIXEL_SD_PX / p.sd_rad);
            let n = 8 * members.len();
            out[n..n + PRIOR_ROWS].copy_from_slice(off.as_slice());
        }
        Some(())
    }

    /// Residual rows for `members` (and `prior`).
    fn rows(members: &[BundleMember], prior: Option<&NormalPrior>) -> usize {
        8 * members.len() + prior.map_or(0, |_| PRIOR_ROWS)
    }

    /// The refinement's objective: the root of every row's square over the image points' row
    /// count; without a prior, the image points' RMS, pixels.
    fn cost(
        &mut self,
        camera: &CameraModel,
        members: &[BundleMember],
        prior: Option<&NormalPrior>,
        r: &UnitQuaternion<f64>,
        t: &Vector3<f64>,
    ) -> Option<f64> {
        let rows = Self::rows(members, prior);
        Self::residuals(camera, members, prior, r, t, &mut self.residual[..rows])?;
        Some(root_mean_square(&self.residual[..rows], 8 * members.len()))
    }

    /// Levenberg–Marquardt on the pixel residuals (and `prior`'s rows); returns the pose and
    /// its image points' RMS, pixels.
    fn refine(
        &mut self,
        camera: &CameraModel,
        members: &[BundleMember],
        prior: Option<&NormalPrior>,
        r0: UnitQuaternion<f64>,
        t0: Vector3<f64>,
    ) -> Option<(UnitQuaternion<f64>, Vector3<f64>, f64)> {
        let n = Self::rows(members, prior);
        let (mut r, mut t) = (r0, t0);
        let mut cost = self.cost(camera, members, prior, &r, &t)?;
        let mut lambda = None;
        let depth = t.z.abs().max(1e-3);
        for _ in 0..REFINE_ITERATIONS {
            Self::residuals(camera, members, prior, &r, &t, &mut self.residual[..n])?;
            for p in 0..6 {
                let h = if p < 3 {
                    REFINE_STEP
                } else {
                    REFINE_STEP * depth
                };
                for sign in [1.0, -1.0] {
                    let (rp, tp) = perturb(&r, &t, p, sign * h);
                    Self::residuals(camera, members, prior, &rp, &tp, &mut self.perturbed[..n])?;
                    for i in 0..n {
                        let d = self.perturbed[i] * sign / (2.0 * h);
                        if sign > 0.0 {
                            self.jacobian[i][p] = d;
                        } else {
                            self.jacobian[i][p] += d;
                        }
                    }
                }
            }
            let mut jtj = Matrix6::zeros();
            let mut jtr = Vector6::zeros();
            for i in 0..n {
                let row = Vector6::from_column_slice(&self.jacobian[i]);
                jtj += row * row.transpose();
                jtr += row * self.residual[i];
            }
            let mean_diag = jtj.trace() / 6.0;
            let mut lam = lambda.unwrap_or(INITIAL_DAMPING * mean_diag.max(1e-12));
            let mut improved = false;
            for _ in 0..6 {
                let mut a = jtj;
                for d in 0..6 {
                    a[(d, d)] += lam;
                }
                let Some(step) = a.cholesky().map(|c| c.solve(&-jtr)) else {
                    lam *= 10.0;
                    continue;
                };
                let rn =
                    UnitQuaternion::from_scaled_axis(Vector3::new(step[0], step[1], step[2])) * r;
                let tn = t + Vector3::new(step[3], step[4], step[5]);
                match self.cost(camera, members, prior, &rn, &tn) {
                    Some(c) if c < cost => {
                        (r, t, cost) = (rn, tn, c);
                        lam /= 10.0;
                        improved = true;
                        break;
                    }
                    _ => lam *= 10.0,
                }
            }
            lambda = Some(lam);
            if !improved {
                break;
            }
        }
        let rms = self.cost(camera, members, None, &r, &t)?;
        Some((r, t, rms))
    }
}

/// The smallest angle between a candidate's normal and the prior's, radians.
fn off_prior(candidates: &[PoseCandidate; 2], prior: &NormalPrior) -> f64 {
    candidates
        .iter()
        .map(|c| c.normal().angle(&prior.normal))
        .fold(f64::INFINITY, f64::min)
}

/// The root of the sum of `res`'s squares over `count` rows (0 when `count` is 0).
fn root_mean_square(res: &[f64], count: usize) -> f64 {
    if count == 0 {
        return 0.0;
    }
    (res.iter().map(|x| x * x).sum::<f64>() / count as f64).sqrt()
}

fn perturb(
    r: &UnitQuaternion<f64>,
    t: &Vector3<f64>,
    p: usize,
    h: f64,
) -> (UnitQuaternion<f64>, Vector3<f64>) {
    let mut v = [0.0; 6];
    v[p] = h;
    (
        UnitQuaternion::from_scaled_axis(Vector3::new(v[0], v[1], v[2])) * r,
        t + Vector3::new(v[3], v[4], v[5]),
    )
}

/// The plane normal through the members' chosen centres, pointing away from the camera; `None`
/// when they are collinear (§6.3 step 3 and "ours" step 1).
pub fn plane_normal(members: &[BundleMember]) -> Option<Vector3<f64>> {
    let k = members.len() as f64;
    let c = members.iter().map(chosen_centre).sum::<Vector3<f64>>() / k;
    let mut scatter = Matrix3::zeros();
    for m in members {
        let d = chosen_centre(m) - c;
        scatter += d * d.transpose();
    }
    let eig = scatter.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    // Singular values of the centred matrix are the square roots of the scatter's eigenvalues.
    let s_max = eig.eigenvalues[order[0]].max(0.0).sqrt();
    let s_mid = eig.eigenvalues[order[1]].max(0.0).sqrt();
    if s_max.is_nan() || s_max <= 0.0 || s_mid <= COLLINEAR_RATIO * s_max {
        return None;
    }
    let mut n: Vector3<f64> = eig.eigenvectors.column(order[2]).into_owned();
    if n.z < 0.0 {
        n = -n;
    }
    Some(n.normalize())
}

/// In-plane rotation by 2-D Procrustes of the members' centres (projected into the plane with
/// normal `normal`) onto their layout offsets; returns `cam_from_pad` and the pad origin.
pub fn layout_fit(
    members: &[BundleMember],
    normal: &Vector3<f64>,
    centre_of: impl Fn(&BundleMember) -> Vector3<f64>,
) -> Option<(UnitQuaternion<f64>, Vector3<f64>)> {
    let n = normal.try_normalize(1e-12)?;
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let b1 = helper.cross(&n).normalize();
    let b2 = n.cross(&b1);
    let k = members.len() as f64;
    let c = members.iter().map(&centre_of).sum::<Vector3<f64>>() / k;
    let q_mean = members.iter().map(|m| m.offset_m).sum::<Vector2<f64>>() / k;
    let (mut s_cos, mut s_sin) = (0.0, 0.0);
    for m in members {
        let d = centre_of(m) - c;
        let p = Vector2::new(d.dot(&b1), d.dot(&b2));
        let q = m.offset_m - q_mean;
        s_cos += q.dot(&p);
        s_sin += q.x * p.y - q.y * p.x;
    }
    let psi = s_sin.atan2(s_cos);
    let x_m = psi.cos() * b1 + psi.sin() * b2;
    let y_m = n.cross(&x_m);
    let r = Matrix3::from_columns(&[x_m, y_m, n]);
    let r = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = c - r * Vector3::new(q_mean.x, q_mean.y, 0.0);
    Some((r, t))
}

/// The second start: the mean of each member's candidate normal farther from `normal_a`.
fn other_normal(members: &[BundleMember], normal_a: &Vector3<f64>) -> Vector3<f64> {
    let mut n_b = Vector3::zeros();
    for m in members {
        let (n0, n1) = (m.candidates[0].normal(), m.candidates[1].normal());
        n_b += if n0.dot(normal_a) < n1.dot(normal_a) {
            n0
        } else {
            n1
        };
    }
    n_b.try_normalize(1e-12).unwrap_or(*normal_a)
}

/// True when the circular mean of the members' decoded in-plane angles, relative to `r`,
/// is within [`MAX_ANGLE_DISAGREEMENT_RAD`] (W3: a circular mean, not an arithmetic one).
fn angles_agree(members: &[BundleMember], r: &UnitQuaternion<f64>) -> bool {
    let (x_pad, y_pad) = (r * Vector3::x(), r * Vector3::y());
    let (mut sc, mut ss) = (0.0, 0.0);
    for m in members {
        let x_m = m.candidates[0].rotation * Vector3::x();
        let ang = x_m.dot(&y_pad).atan2(x_m.dot(&x_pad));
        sc += ang.cos();
        ss += ang.sin();
    }
    ss.atan2(sc).abs() <= MAX_ANGLE_DISAGREEMENT_RAD
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::circle_pose::{circle_poses, ellipse_of_circle};

    /// Noise-free members: the fit must recover the pose to well below a millimetre / 0.1°.
    const POSE_TOL_M: f64 = 1e-4;
    const ANGLE_TOL_RAD: f64 = 1e-3;

    /// A member at `offset` on a pad at (`r`, `t`), with its two candidates in the wrong order,
    /// as a bad single-marker rule might leave them.
    fn member_at(
        camera: &CameraModel,
        r: &UnitQuaternion<f64>,
        t: &Vector3<f64>,
        offset: Vector2<f64>,
        d: f64,
    ) -> BundleMember {
        let centre = r * Vector3::new(offset.x, offset.y, 0.0) + t;
        member_seen_at(camera, r, &centre, offset, d)
    }

    /// A member at `offset` whose image is that of its circle centred at `centre` (its true
    /// centre when the image is exact; along the same ray when its size is misread).
    fn member_seen_at(
        camera: &CameraModel,
        r: &UnitQuaternion<f64>,
        centre: &Vector3<f64>,
        offset: Vector2<f64>,
        d: f64,
    ) -> BundleMember {
        let normal = r * Vector3::z();
        let centre = *centre;
        let e = ellipse_of_circle(&normal, &centre, d).expect("visible");
        let cands = circle_poses(&e, d).expect("ellipse");
        let to_px = |p: Vector2<f64>| camera.project(&Vector3::new(p.x, p.y, 1.0)).expect("front");
        let c = e.centre.coords;
        let minor = Vector2::new(e.major_dir.y, -e.major_dir.x);
        let image_points = [
            to_px(c),
            to_px(c + e.a * e.major_dir),
            to_px(c - e.a * e.major_dir),
            to_px(c + e.b * minor),
        ];
        // Each candidate keeps the true in-plane direction projected into its own plane.
        let mut candidates = cands.map(|cp| {
            let x = r * Vector3::x();
            let x = (x - cp.normal * x.dot(&cp.normal)).normalize();
            let y = cp.normal.cross(&x);
            PoseCandidate {
                rotation: UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                    Matrix3::from_columns(&[x, y, cp.normal]),
                )),
                translation_m: cp.centre_m,
                reprojection_rms_px: 0.0,
                score: 0.0,
            }
        });
        if candidates[0].normal().angle(&normal) < candidates[1].normal().angle(&normal) {
            candidates.swap(0, 1);
        }
        BundleMember {
            id: 1,
            offset_m: offset,
            size_m: d,
            image_points,
            candidates,
            quality: 1.0,
        }
    }

    #[test]
    fn plane_fit_recovers_the_pad_even_when_every_member_chose_wrong() {
        let camera = CameraModel::spark();
        let r = UnitQuaternion::from_euler_angles(0.6, -0.2, 0.9);
        let t = Vector3::new(0.1, -0.05, 1.5);
        let offsets = [
            Vector2::new(0.0, 0.0),
            Vector2::new(0.11, -0.10),
            Vector2::new(-0.12, -0.11),
            Vector2::new(0.11, 0.12),
            Vector2::new(-0.12, 0.11),
        ];
        let mut members: Vec<_> = offsets
            .iter()
            .map(|&o| member_at(&camera, &r, &t, o, 0.1))
            .collect();
        let mut solver = CircleSolver::new(5);
        let pose = solver.fit(&camera, &mut members, None).expect("fits");
        assert!(pose.joint);
        assert_eq!(pose.members, 5);
        let best = &pose.candidates[0];
        assert!(
            (best.translation_m - t).norm() < POSE_TOL_M,
            "{}",
            best.translation_m
        );
        assert!(
            best.rotation.angle_to(&r) < ANGLE_TOL_RAD,
            "{}",
            best.rotation.angle_to(&r)
        );
        assert!(best.reprojection_rms_px < 1e-3);
    }

    #[test]
    fn collinear_members_fall_back_to_one_member() {
        let camera = CameraModel::spark();
        let r = UnitQuaternion::from_euler_angles(0.5, 0.0, 0.0);
        let t = Vector3::new(0.0, 0.0, 2.0);
        let mut members: Vec<_> = [-0.1, 0.0, 0.1]
            .iter()
            .map(|&x| member_at(&camera, &r, &t, Vector2::new(x, 0.0), 0.08))
            .collect();
        assert!(plane_normal(&members).is_none());
        let pose = CircleSolver::new(3)
            .fit(&camera, &mut members, None)
            .expect("fallback");
        assert!(!pose.joint);
    }

    #[test]
    fn solve_repicks_every_member_in_place() {
        // W1: the corrected choices reach the caller's members.
        let camera = CameraModel::spark();
        let r = UnitQuaternion::from_euler_angles(0.5, 0.3, -0.4);
        let t = Vector3::new(-0.1, 0.05, 1.8);
        let mut members: Vec<_> = [(0.0, 0.0), (0.11, -0.1), (-0.12, -0.11), (0.11, 0.12)]
            .iter()
            .map(|&(x, y)| member_at(&camera, &r, &t, Vector2::new(x, y), 0.1))
            .collect();
        let pose = super::super::BundleSolver::new(4)
            .solve(
                crate::geometry::MarkerShape::Circle,
                &camera,
                &mut members,
                None,
            )
            .expect("fits");
        let truth = r * Vector3::z();
        for m in &members {
            let [a, b] = m.candidates.map(|c| c.normal().angle(&truth));
            assert!(a < b, "member at {} kept the wrong candidate", m.offset_m);
            assert!(m.candidates[0].score <= m.candidates[1].score);
        }
        assert!(pose.candidates[0].normal().angle(&truth) < ANGLE_TOL_RAD);
    }

    /// The level pad of the traced WhyCode Multi jump (docs/benchmarks.md): its normal in the
    /// optical frame, seen by the 1000 x 750 Spark camera at about 2.4 m.
    fn jump_view() -> (CameraModel, UnitQuaternion<f64>, Vector3<f64>) {
        let camera = CameraModel::spark().scaled(1000, 750);
        let n = Vector3::new(0.0, 0.85191, 0.52369).normalize();
        let x = Vector3::x();
        let r = Matrix3::from_columns(&[x, n.cross(&x), n]);
        let r = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        (camera, r, Vector3::new(0.05, 0.2, 2.4))
    }

    /// Three far members whose sizes are misread (their centres' depths off the pad by +7 and
    /// -2 cm, about a third of a pixel of diameter each) and whose axis ends carry up to a pixel
    /// of seeded noise.
    fn misread_members(
        camera: &CameraModel,
        r: &UnitQuaternion<f64>,
        t: &Vector3<f64>,
    ) -> Vec<BundleMember> {
        use rand::{Rng, SeedableRng};
        const NOISE_PX: f64 = 1.0;
        let mut rng = rand::rngs::StdRng::seed_from_u64(2);
        let offsets = [(0.0, 0.0), (0.11, -0.10), (-0.12, -0.11)];
        let depth_scale = [1.03, 0.99, 1.0];
        offsets
            .iter()
            .zip(depth_scale)
            .map(|(&(x, y), k)| {
                let offset = Vector2::new(x, y);
                let centre = (r * Vector3::new(x, y, 0.0) + t) * k;
                let mut m = member_seen_at(camera, r, &centre, offset, 0.1);
                for p in &mut m.image_points[1..] {
                    p.x += NOISE_PX * rng.random_range(-1.0..1.0);
                    p.y += NOISE_PX * rng.random_range(-1.0..1.0);
                }
                m
            })
            .collect()
    }

    /// The joint fit's candidates' angles from `truth`, degrees, the first candidate's first.
    fn angles_deg(pose: &BundlePose, truth: &Vector3<f64>) -> [f64; 2] {
        pose.candidates
            .map(|c| c.normal().angle(truth).to_degrees())
    }

    /// The prior's pull: its candidate within this of the truth (the prior is 1° off), degrees.
    const PRIOR_FIT_TOL_DEG: f64 = 2.0;
    /// A candidate further than this from the truth is a wrong pad, degrees (method.md §5).
    const WRONG_DEG: f64 = 20.0;

    #[test]
    fn level_prior_keeps_misread_far_members_near_the_true_normal() {
        let (camera, r, t) = jump_view();
        let truth = r * Vector3::z();
        let mut solver = CircleSolver::new(3);
        let mut members = misread_members(&camera, &r, &t);
        let free = solver.fit(&camera, &mut members, None).expect("fits");
        let free_deg = angles_deg(&free, &truth);
        eprintln!("without the prior: {free_deg:?} deg");
        assert!(
            free_deg.iter().all(|&a| a > WRONG_DEG),
            "the view no longer tilts the free fit: {free_deg:?}"
        );
        // A level prior one degree off the truth, as a slightly wrong attitude gives.
        let off = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 1f64.to_radians());
        let prior = NormalPrior {
            normal: off * truth,
            sd_rad: 3f64.to_radians(),
        };
        let mut members = misread_members(&camera, &r, &t);
        let held = solver
            .fit(&camera, &mut members, Some(&prior))
            .expect("fits");
        let held_deg = angles_deg(&held, &truth);
        eprintln!("with the prior: {held_deg:?} deg");
        // Gravity takes the candidate nearer the level normal; it must be the pad.
        let nearer = held
            .candidates
            .iter()
            .min_by(|a, b| {
                let d = |c: &PoseCandidate| c.normal().angle(&prior.normal);
                d(a).total_cmp(&d(b))
            })
            .expect("two");
        assert!(nearer.normal().angle(&truth).to_degrees() < PRIOR_FIT_TOL_DEG);
        // The rows of the prior are not in the reported error: it stays the image points' RMS.
        let rms = solver
            .cost(
                &camera,
                &members,
                None,
                &nearer.rotation,
                &nearer.translation_m,
            )
            .expect("in front");
        assert!((rms - nearer.reprojection_rms_px).abs() < 1e-12);
    }

    #[test]
    fn with_a_prior_a_joint_fit_far_from_level_gives_way_to_a_member() {
        // One member's image sits 4 cm (in x and y) from its layout place: no level pad
        // explains all three, and both joint candidates tilt beyond the refusal. With the
        // prior, the largest member's own pair stands instead.
        let (camera, r, t) = jump_view();
        let truth = r * Vector3::z();
        let prior = NormalPrior {
            normal: truth,
            sd_rad: 3f64.to_radians(),
        };
        let mut members: Vec<_> = [(0.0, 0.0), (0.11, -0.10), (-0.12, -0.11)]
            .iter()
            .map(|&(x, y)| member_at(&camera, &r, &t, Vector2::new(x, y), 0.1))
            .collect();
        members[2].offset_m = Vector2::new(-0.08, -0.07);
        let mut solver = CircleSolver::new(3);
        let free = solver
            .fit(&camera, &mut members.clone(), None)
            .expect("fits");
        let refusal_deg = (PRIOR_REFUSAL_SDS * prior.sd_rad).to_degrees();
        let free_deg = angles_deg(&free, &truth);
        assert!(free.joint);
        assert!(free_deg.iter().all(|&a| a > refusal_deg), "{free_deg:?}");
        let held = solver
            .fit(&camera, &mut members, Some(&prior))
            .expect("fits");
        let held_deg = angles_deg(&held, &truth);
        assert!(!held.joint);
        assert!(
            held_deg.iter().any(|&a| a < PRIOR_FIT_TOL_DEG),
            "{held_deg:?}"
        );
    }
}
