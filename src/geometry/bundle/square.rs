//! The pad pose from square members (a nested AprilTag pad), from every corner of every member
//! (fiducials.md §1.4 "ours", §11 processing).
//!
//! It owns the members' size-consistency check and the joint evaluation of all members'
//! candidate rotations; it refuses to run a non-linear fit: every candidate rotation comes from
//! some member's IPPE pair, and only the translation is re-solved over all corners.
//!
//! Design decision: the pad is assumed rigid and planar with every member in the pad plane at
//! its offset, unrotated; the member rotations are therefore candidates for the pad rotation as
//! they are, and a small member's noisy rotation is judged by how well it explains the big
//! member's corners. Fixed-size buffers of [`MAX_MEMBERS`] keep the per-frame path allocation-free.

use nalgebra::{Point2, UnitQuaternion, Vector3};

use super::{to_pad_frame, BundleMember, BundlePose, MAX_MEMBERS};
use crate::camera::CameraModel;
use crate::geometry::ippe::{reprojection_rms, solve_translation, square_object_points};
use crate::geometry::PoseCandidate;

/// Members' image sizes must match their configured size ratio within this fraction (§11).
pub const SIZE_RATIO_TOLERANCE: f64 = 0.20;

/// The two kept rotations must differ by more than this, radians (§1.4: 5 deg).
pub const MIN_CANDIDATE_SEPARATION_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// One member with its normalised corners and image side length.
#[derive(Clone, Copy)]
struct Member<'a> {
    m: &'a BundleMember,
    corners_norm: [Point2<f64>; 4],
    side_norm: f64,
}

/// The pad pose from square `members` seen by `camera` (the first [`MAX_MEMBERS`]). Members
/// whose image size disagrees with the others are dropped (§11 step 2). `None` when no member
/// is left.
pub fn fit(camera: &CameraModel, members: &[BundleMember]) -> Option<BundlePose> {
    let mut found: [Option<Member>; MAX_MEMBERS] = [None; MAX_MEMBERS];
    let mut n = 0;
    for m in members.iter().take(MAX_MEMBERS) {
        let corners_norm = m.image_points.map(|p| camera.normalise(&p));
        let side_norm = (0..4)
            .map(|k| (corners_norm[(k + 1) % 4] - corners_norm[k]).norm())
            .sum::<f64>()
            / 4.0;
        if !(side_norm.is_finite() && side_norm > 0.0 && m.size_m > 0.0) {
            continue;
        }
        found[n] = Some(Member {
            m,
            corners_norm,
            side_norm,
        });
        n += 1;
    }
    let keep = consistent_subset(&found[..n]);
    let mut kept: [Option<Member>; MAX_MEMBERS] = [None; MAX_MEMBERS];
    let mut k = 0;
    for (i, member) in found[..n].iter().enumerate() {
        if keep & (1 << i) != 0 {
            kept[k] = *member;
            k += 1;
        }
    }
    match &kept[..k] {
        [] => None,
        [Some(only)] => Some(BundlePose {
            candidates: only
                .m
                .candidates
                .map(|c| to_pad_frame(&c, &only.m.offset_m)),
            members: 1,
            joint: false,
        }),
        several => Some(joint_pose(several, camera.focal_px())),
    }
}

/// The largest set of members whose pairwise size ratios agree (§11 step 2), as a bit mask; ties
/// go to the set with the larger total detection quality, then to the earlier members.
fn consistent_subset(found: &[Option<Member>]) -> u32 {
    let n = found.len();
    let agrees = |i: usize, j: usize| -> bool {
        let (Some(a), Some(b)) = (&found[i], &found[j]) else {
            return false;
        };
        let observed = a.side_norm / b.side_norm;
        let configured = a.m.size_m / b.m.size_m;
        (observed / configured - 1.0).abs() <= SIZE_RATIO_TOLERANCE
    };
    let mut pair_ok = [[false; MAX_MEMBERS]; MAX_MEMBERS];
    for (i, row) in pair_ok.iter_mut().enumerate().take(n) {
        for (j, ok) in row.iter_mut().enumerate().take(n) {
            *ok = i == j || agrees(i, j);
        }
    }
    let mut best = (0u32, f64::NEG_INFINITY, 0u32);
    for mask in 1u32..(1u32 << n) {
        let ok = (0..n)
            .all(|i| mask & (1 << i) == 0 || (0..n).all(|j| mask & (1 << j) == 0 || pair_ok[i][j]));
        if !ok {
            continue;
        }
        let count = mask.count_ones();
        let quality: f64 = (0..n)
            .filter(|i| mask & (1 << i) != 0)
            .filter_map(|i| found[i].as_ref().map(|m| m.m.quality))
            .sum();
        if count > best.0 || (count == best.0 && quality > best.1) {
            best = (count, quality, mask);
        }
    }
    best.2
}

/// §1.4 "ours": every member's candidate rotations on all members' corners, translation
/// re-solved over all corners; the best and the best distinct second.
fn joint_pose(members: &[Option<Member>], focal_px: f64) -> BundlePose {
    let mut object = [Vector3::zeros(); 4 * MAX_MEMBERS];
    let mut image = [Point2::origin(); 4 * MAX_MEMBERS];
    let mut k = 0;
    for m in members.iter().flatten() {
        let offset = Vector3::new(m.m.offset_m.x, m.m.offset_m.y, 0.0);
        for (p, q) in square_object_points(m.m.size_m)
            .iter()
            .zip(m.corners_norm.iter())
        {
            object[k] = p + offset;
            image[k] = *q;
            k += 1;
        }
    }
    let (object, image) = (&object[..k], &image[..k]);
    let mut evaluated =
        [(UnitQuaternion::identity(), Vector3::zeros(), f64::INFINITY); 2 * MAX_MEMBERS];
    let mut e = 0;
    for m in members.iter().flatten() {
        for c in &m.m.candidates {
            let t = solve_translation(&c.rotation, object, image);
            let rms = reprojection_rms(&c.rotation, &t, object, image);
            evaluated[e] = (
                c.rotation,
                t,
                if rms.is_nan() { f64::INFINITY } else { rms },
            );
            e += 1;
        }
    }
    let evaluated = &mut evaluated[..e];
    evaluated.sort_by(|a, b| a.2.total_cmp(&b.2));
    let best = evaluated[0];
    let second = evaluated[1..]
        .iter()
        .find(|c| c.0.angle_to(&best.0) > MIN_CANDIDATE_SEPARATION_RAD)
        .unwrap_or(&evaluated[1]);
    let to_candidate =
        |(rotation, translation_m, rms): (UnitQuaternion<f64>, Vector3<f64>, f64)| PoseCandidate {
            rotation,
            translation_m,
            reprojection_rms_px: rms * focal_px,
            score: rms * focal_px,
        };
    BundlePose {
        candidates: [to_candidate(best), to_candidate(*second)],
        members: members.len() as u32,
        joint: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::ippe::ippe_square;
    use nalgebra::Vector2;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// Noise-free corners: the bundle recovers the truth to rounding.
    const EXACT_TOL: f64 = 1e-6;
    /// With 0.2 px corner noise on a 3-level nested pad at 40 deg tilt, the outer member's
    /// corners pin the rotation well below a degree.
    const NOISY_TOL_DEG: f64 = 1.0;
    const NOISE_PX: f64 = 0.2;
    const OUTER_M: f64 = 0.5;

    fn camera() -> CameraModel {
        CameraModel::from_hfov(960, 720, 82.0)
    }

    /// (id, size, offset) of a member of a pad.
    type Spec = (u32, f64, (f64, f64));

    fn nested() -> [Spec; 3] {
        [
            (2, OUTER_M, (0.0, 0.0)),
            (1, OUTER_M / 5.0, (0.0, 0.0)),
            (0, OUTER_M / 25.0, (0.0, 0.0)),
        ]
    }

    fn pose(tilt_deg: f64, yaw_deg: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt_deg.to_radians())
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians())
    }

    /// What the detector would report for member `spec` on a pad at (`rot`, `t`): corners in
    /// pixels (optionally noisy) and the member's own IPPE pair.
    fn observe(
        spec: &Spec,
        rot: &UnitQuaternion<f64>,
        t: &Vector3<f64>,
        cam: &CameraModel,
        noise: Option<&mut StdRng>,
    ) -> BundleMember {
        let &(id, size_m, (x, y)) = spec;
        let offset = Vector3::new(x, y, 0.0);
        let mut px = square_object_points(size_m)
            .map(|p| cam.project(&(rot * (p + offset) + t)).expect("in front"));
        if let Some(rng) = noise {
            for p in &mut px {
                p.x += rng.random_range(-NOISE_PX..NOISE_PX);
                p.y += rng.random_range(-NOISE_PX..NOISE_PX);
            }
        }
        let norm = px.map(|p| cam.normalise(&p));
        let poses = ippe_square(&norm, size_m).expect("valid quad");
        let f = cam.focal_px();
        BundleMember {
            id,
            offset_m: Vector2::new(x, y),
            size_m,
            image_points: px,
            candidates: poses.map(|p| p.candidate(f)),
            quality: 50.0,
        }
    }

    fn observe_all(
        specs: &[Spec],
        rot: &UnitQuaternion<f64>,
        t: &Vector3<f64>,
    ) -> Vec<BundleMember> {
        specs
            .iter()
            .map(|s| observe(s, rot, t, &camera(), None))
            .collect()
    }

    #[test]
    fn nested_pad_recovers_the_truth() {
        let cam = camera();
        for (tilt, yaw, t) in [
            (0.0, 0.0, Vector3::new(0.0, 0.0, 3.0)),
            (25.0, 30.0, Vector3::new(0.3, -0.2, 2.5)),
            (45.0, -100.0, Vector3::new(-0.2, 0.4, 4.0)),
            (60.0, 170.0, Vector3::new(0.1, 0.1, 2.0)),
        ] {
            let rot = pose(tilt, yaw);
            let b = fit(&cam, &observe_all(&nested(), &rot, &t)).expect("a pose");
            assert_eq!(b.members, 3);
            assert!(b.joint);
            let best = &b.candidates[0];
            assert!(best.rotation.angle_to(&rot) < EXACT_TOL, "tilt {tilt}");
            assert!((best.translation_m - t).norm() < EXACT_TOL, "tilt {tilt}");
            assert!(best.reprojection_rms_px < EXACT_TOL);
            assert!(best.reprojection_rms_px <= b.candidates[1].reprojection_rms_px);
            if tilt >= 25.0 {
                let sep = b.candidates[1].rotation.angle_to(&best.rotation);
                assert!(sep > MIN_CANDIDATE_SEPARATION_RAD, "tilt {tilt}: {sep}");
            }
        }
    }

    #[test]
    fn noisy_nested_pad_is_pinned_by_the_outer_member() {
        let cam = camera();
        let mut rng = StdRng::seed_from_u64(11);
        let rot = pose(40.0, 15.0);
        let t = Vector3::new(0.2, 0.1, 2.5);
        for _ in 0..50 {
            let members: Vec<_> = nested()
                .iter()
                .map(|s| observe(s, &rot, &t, &cam, Some(&mut rng)))
                .collect();
            let b = fit(&cam, &members).expect("a pose");
            let err = b.candidates[0].rotation.angle_to(&rot).to_degrees();
            assert!(err < NOISY_TOL_DEG, "{err} deg");
        }
    }

    #[test]
    fn member_with_inconsistent_size_is_dropped() {
        let cam = camera();
        let rot = pose(30.0, 45.0);
        let t = Vector3::new(0.0, 0.2, 3.0);
        let mut members = observe_all(&nested(), &rot, &t);
        // The middle member's image is 1.5x too large for its configured size: a misprint or a
        // false decode at another place; its pose would be wrong by a factor in depth.
        let configured = members[1].size_m;
        members[1] = BundleMember {
            size_m: configured,
            ..observe(&(1, 1.5 * configured, (0.0, 0.0)), &rot, &t, &cam, None)
        };
        let b = fit(&cam, &members).expect("a pose");
        assert_eq!(b.members, 2);
        assert!(b.candidates[0].rotation.angle_to(&rot) < EXACT_TOL);
        assert!((b.candidates[0].translation_m - t).norm() < EXACT_TOL);
        // Within tolerance, a member stays: a 10 % size error is accepted.
        members[1] = BundleMember {
            size_m: configured,
            ..observe(&(1, 1.1 * configured, (0.0, 0.0)), &rot, &t, &cam, None)
        };
        assert_eq!(fit(&cam, &members).expect("a pose").members, 3);
    }

    #[test]
    fn single_member_gives_its_own_pair() {
        let cam = camera();
        let rot = pose(35.0, -20.0);
        let t = Vector3::new(0.1, 0.0, 1.0);
        let members = observe_all(&nested()[..1], &rot, &t);
        let b = fit(&cam, &members).expect("a pose");
        assert_eq!(b.members, 1);
        assert!(!b.joint);
        assert_eq!(b.candidates, members[0].candidates);
        assert!(fit(&cam, &[]).is_none());
    }

    #[test]
    fn offsets_place_the_pad_origin() {
        let cam = camera();
        let specs = [(0, 0.2, (-0.3, 0.0)), (1, 0.2, (0.3, 0.1))];
        let rot = pose(40.0, 10.0);
        let t = Vector3::new(0.0, 0.1, 2.0);
        let members = observe_all(&specs, &rot, &t);
        let b = fit(&cam, &members).expect("a pose");
        assert_eq!(b.members, 2);
        assert!((b.candidates[0].translation_m - t).norm() < EXACT_TOL);
        // One member alone still reports the pad origin, not its own centre.
        let one = fit(&cam, &members[1..]).expect("a pose");
        assert!((one.candidates[0].translation_m - t).norm() < EXACT_TOL);
    }
}
