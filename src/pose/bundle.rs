//! One pose for a pad made of several square markers (a nested AprilTag pad), from every corner
//! of every member seen (fiducials.md §1.4 "ours", §11 processing).
//!
//! It owns the members' size-consistency check and the joint evaluation of all members'
//! candidate rotations; it refuses to choose between the final two candidates (§10.3 belongs to
//! the candidate stage) and to run a non-linear fit: every candidate rotation comes from some
//! member's IPPE pair, and only the translation is re-solved over all corners.
//!
//! Design decision: the pad is assumed rigid and planar with every member in the pad plane at
//! `MarkerSpec::offset_m`, unrotated; the member rotations are therefore candidates for the pad
//! rotation as they are, and a small member's noisy rotation is judged by how well it explains
//! the big member's corners. At most [`MAX_MEMBERS`] members are used, in fixed-size buffers, so
//! the per-frame path does not allocate.

use nalgebra::{Point2, UnitQuaternion, Vector3};

use super::ippe::{reprojection_rms, solve_translation, square_object_points};
use crate::camera::CameraModel;
use crate::fiducial::{MarkerObservation, MarkerSpec, PoseCandidate};

/// Members' image sizes must match their configured size ratio within this fraction (§11).
pub const SIZE_RATIO_TOLERANCE: f64 = 0.20;

/// The two kept rotations must differ by more than this, radians (§1.4: 5 deg).
pub const MIN_CANDIDATE_SEPARATION_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// Most members a bundle uses; further observations (by order) are ignored. Nested pads have 2-4.
pub const MAX_MEMBERS: usize = 12;

/// The pad's pose from its members.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BundlePose {
    /// The best candidate first, then the best one more than 5 deg away from it (or, when no
    /// rotation is that far, the next best). `rotation` is `cam_from_pad`, `translation_m` the pad
    /// origin in the optical frame; errors are over all members' corners, pixels.
    pub candidates: [PoseCandidate; 2],
    /// How many members contributed.
    pub members: u32,
}

/// One member: its observation, its spec, its normalised corners and image side length.
#[derive(Clone, Copy)]
struct Member<'a> {
    obs: &'a MarkerObservation,
    spec: &'a MarkerSpec,
    corners_norm: [Point2<f64>; 4],
    side_norm: f64,
}

/// The pad pose from the observations of its members (`specs`, matched by id; observations of
/// other ids are ignored), seen by `camera`. Members whose image size disagrees with the others
/// are dropped (§11 step 2). `None` when no member is left.
pub fn bundle_pose(
    observations: &[MarkerObservation],
    specs: &[MarkerSpec],
    camera: &CameraModel,
) -> Option<BundlePose> {
    let mut slots: [Option<Member>; MAX_MEMBERS] = [None; MAX_MEMBERS];
    let mut n = 0;
    for obs in observations {
        if n == MAX_MEMBERS {
            break;
        }
        let Some(spec) = specs.iter().find(|s| s.id == obs.id) else {
            continue;
        };
        let corners_norm = obs.image_points.map(|p| camera.normalise(&p));
        let side_norm = (0..4)
            .map(|k| (corners_norm[(k + 1) % 4] - corners_norm[k]).norm())
            .sum::<f64>()
            / 4.0;
        if !(side_norm.is_finite() && side_norm > 0.0 && spec.size_m > 0.0) {
            continue;
        }
        slots[n] = Some(Member {
            obs,
            spec,
            corners_norm,
            side_norm,
        });
        n += 1;
    }
    let found = slots;
    let keep = consistent_subset(&found[..n]);
    let mut members: [Option<Member>; MAX_MEMBERS] = [None; MAX_MEMBERS];
    let mut m = 0;
    for (i, member) in found[..n].iter().enumerate() {
        if keep & (1 << i) != 0 {
            members[m] = *member;
            m += 1;
        }
    }
    let members = &members[..m];
    let focal_px = camera.focal_px();
    match members {
        [] => None,
        [Some(only)] => Some(BundlePose {
            candidates: only.obs.pose_candidates.map(|c| to_pad_frame(c, only.spec)),
            members: 1,
        }),
        _ => Some(joint_pose(members, focal_px)),
    }
}

/// A member's candidate, moved from its own centre to the pad origin.
fn to_pad_frame(c: PoseCandidate, spec: &MarkerSpec) -> PoseCandidate {
    let offset = Vector3::new(spec.offset_m.x, spec.offset_m.y, 0.0);
    PoseCandidate {
        translation_m: c.translation_m - c.rotation * offset,
        ..c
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
        let configured = a.spec.size_m / b.spec.size_m;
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
            .filter_map(|i| found[i].as_ref().map(|m| m.obs.quality))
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
        let offset = Vector3::new(m.spec.offset_m.x, m.spec.offset_m.y, 0.0);
        for (p, q) in square_object_points(m.spec.size_m)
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
        for c in &m.obs.pose_candidates {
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
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::ippe::ippe_square;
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

    fn spec(id: u32, size_m: f64, offset: (f64, f64)) -> MarkerSpec {
        MarkerSpec {
            id,
            size_m,
            offset_m: Vector2::new(offset.0, offset.1),
        }
    }

    fn nested() -> [MarkerSpec; 3] {
        [
            spec(2, OUTER_M, (0.0, 0.0)),
            spec(1, OUTER_M / 5.0, (0.0, 0.0)),
            spec(0, OUTER_M / 25.0, (0.0, 0.0)),
        ]
    }

    fn pose(tilt_deg: f64, yaw_deg: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt_deg.to_radians())
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians())
    }

    /// What the detector would report for `spec` on a pad at (`rot`, `t`): corners in pixels
    /// (optionally noisy) and the member's own IPPE pair.
    fn observe(
        spec: &MarkerSpec,
        rot: &UnitQuaternion<f64>,
        t: &Vector3<f64>,
        cam: &CameraModel,
        noise: Option<&mut StdRng>,
    ) -> MarkerObservation {
        let offset = Vector3::new(spec.offset_m.x, spec.offset_m.y, 0.0);
        let mut px = square_object_points(spec.size_m)
            .map(|p| cam.project(&(rot * (p + offset) + t)).expect("in front"));
        if let Some(rng) = noise {
            for p in &mut px {
                p.x += rng.random_range(-NOISE_PX..NOISE_PX);
                p.y += rng.random_range(-NOISE_PX..NOISE_PX);
            }
        }
        let norm = px.map(|p| cam.normalise(&p));
        let poses = ippe_square(&norm, spec.size_m).expect("valid quad");
        let f = cam.focal_px();
        MarkerObservation {
            id: spec.id,
            image_points: px,
            size_m: spec.size_m,
            pose_candidates: poses.map(|p| PoseCandidate {
                rotation: p.rotation,
                translation_m: p.translation_m,
                reprojection_rms_px: p.rms_norm * f,
                score: p.rms_norm * f,
            }),
            quality: 50.0,
        }
    }

    #[test]
    fn nested_pad_recovers_the_truth() {
        let cam = camera();
        let specs = nested();
        for (tilt, yaw, t) in [
            (0.0, 0.0, Vector3::new(0.0, 0.0, 3.0)),
            (25.0, 30.0, Vector3::new(0.3, -0.2, 2.5)),
            (45.0, -100.0, Vector3::new(-0.2, 0.4, 4.0)),
            (60.0, 170.0, Vector3::new(0.1, 0.1, 2.0)),
        ] {
            let rot = pose(tilt, yaw);
            let obs: Vec<_> = specs
                .iter()
                .map(|s| observe(s, &rot, &t, &cam, None))
                .collect();
            let b = bundle_pose(&obs, &specs, &cam).expect("a pose");
            assert_eq!(b.members, 3);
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
        let specs = nested();
        let mut rng = StdRng::seed_from_u64(11);
        let rot = pose(40.0, 15.0);
        let t = Vector3::new(0.2, 0.1, 2.5);
        for _ in 0..50 {
            let obs: Vec<_> = specs
                .iter()
                .map(|s| observe(s, &rot, &t, &cam, Some(&mut rng)))
                .collect();
            let b = bundle_pose(&obs, &specs, &cam).expect("a pose");
            let err = b.candidates[0].rotation.angle_to(&rot).to_degrees();
            assert!(err < NOISY_TOL_DEG, "{err} deg");
        }
    }

    #[test]
    fn member_with_inconsistent_size_is_dropped() {
        let cam = camera();
        let specs = nested();
        let rot = pose(30.0, 45.0);
        let t = Vector3::new(0.0, 0.2, 3.0);
        let mut obs: Vec<_> = specs
            .iter()
            .map(|s| observe(s, &rot, &t, &cam, None))
            .collect();
        // The middle member's image is 1.5x too large for its configured size: a misprint or a
        // false decode at another place; its pose would be wrong by a factor in depth.
        let wrong = spec(1, 1.5 * OUTER_M / 5.0, (0.0, 0.0));
        obs[1] = observe(&wrong, &rot, &t, &cam, None);
        let b = bundle_pose(&obs, &specs, &cam).expect("a pose");
        assert_eq!(b.members, 2);
        assert!(b.candidates[0].rotation.angle_to(&rot) < EXACT_TOL);
        assert!((b.candidates[0].translation_m - t).norm() < EXACT_TOL);
        // Within tolerance, a member stays: a 10 % size error is accepted.
        let near = spec(1, 1.1 * OUTER_M / 5.0, (0.0, 0.0));
        obs[1] = observe(&near, &rot, &t, &cam, None);
        assert_eq!(bundle_pose(&obs, &specs, &cam).expect("a pose").members, 3);
    }

    #[test]
    fn single_member_gives_its_own_pair() {
        let cam = camera();
        let specs = nested();
        let rot = pose(35.0, -20.0);
        let t = Vector3::new(0.1, 0.0, 1.0);
        let obs = [observe(&specs[2], &rot, &t, &cam, None)];
        let b = bundle_pose(&obs, &specs, &cam).expect("a pose");
        assert_eq!(b.members, 1);
        assert_eq!(b.candidates, obs[0].pose_candidates);
        // Unknown ids only: no pose.
        let stranger = observe(&spec(9, 0.1, (0.0, 0.0)), &rot, &t, &cam, None);
        assert!(bundle_pose(&[stranger], &specs, &cam).is_none());
        assert!(bundle_pose(&[], &specs, &cam).is_none());
    }

    #[test]
    fn offsets_place_the_pad_origin() {
        let cam = camera();
        let specs = [spec(0, 0.2, (-0.3, 0.0)), spec(1, 0.2, (0.3, 0.1))];
        let rot = pose(40.0, 10.0);
        let t = Vector3::new(0.0, 0.1, 2.0);
        let obs: Vec<_> = specs
            .iter()
            .map(|s| observe(s, &rot, &t, &cam, None))
            .collect();
        let b = bundle_pose(&obs, &specs, &cam).expect("a pose");
        assert_eq!(b.members, 2);
        assert!((b.candidates[0].translation_m - t).norm() < EXACT_TOL);
        // One member alone still reports the pad origin, not its own centre.
        let one = bundle_pose(&obs[1..], &specs, &cam).expect("a pose");
        assert!((one.candidates[0].translation_m - t).norm() < EXACT_TOL);
    }
}
