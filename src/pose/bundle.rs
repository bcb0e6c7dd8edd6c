//! The pad's members in one frame, and the pad pose fitted from all of them: the pose stage's side
//! of [`crate::geometry::bundle`], for every fiducial system.
//!
//! It owns matching the detector's observations to the pad layout (by id; other ids are
//! ignored) and the buffer of this frame's members; it refuses the fit maths (`geometry`) and the
//! choice between the pad's two candidates (`pose::ambiguity`).
//!
//! Design decision: the pose stage, not the detector, fits the pad. Detectors report only the
//! markers they saw, each with its image points and both candidates, so square tags and circles
//! share one bundle design and the fit is chosen by the members' shape. The members' re-pick
//! against the fitted pad (fiducials.md §6.3 step 4, W1) is written into the buffer kept here
//! ([`PadBundle::members`]), the members as the pose stage used them. The buffer and the fits'
//! scratch are sized when the stage is built, so the per-frame path does not allocate.

use crate::camera::CameraModel;
use crate::fiducial::{MarkerObservation, MarkerSpec};
use crate::geometry::bundle::{BundleMember, BundlePose, BundleSolver, NormalPrior, MAX_MEMBERS};

/// The pad's layout, this frame's members and the fit's scratch.
#[derive(Debug, Clone)]
pub struct PadBundle {
    specs: Vec<MarkerSpec>,
    members: Vec<BundleMember>,
    solver: BundleSolver,
}

impl PadBundle {
    /// A bundle for a pad made of `specs` (at most [`MAX_MEMBERS`] of them are used per frame).
    pub fn new(specs: &[MarkerSpec]) -> Self {
        let capacity = specs.len().clamp(1, MAX_MEMBERS);
        PadBundle {
            specs: specs.to_vec(),
            members: Vec::with_capacity(capacity),
            solver: BundleSolver::new(capacity),
        }
    }

    /// The pad pose from every observation of one of its members, `None` when none was seen (or
    /// the fit refused them). Members of a shape other than the first member's are ignored: one
    /// pad is one fiducial system. `prior` is the pad normal expected before the image is seen
    /// ([`BundleSolver::solve`]).
    pub fn fit(
        &mut self,
        observations: &[MarkerObservation],
        camera: &CameraModel,
        prior: Option<&NormalPrior>,
    ) -> Option<BundlePose> {
        self.members.clear();
        let mut shape = None;
        for obs in observations {
            if self.members.len() == self.members.capacity() {
                break;
            }
            let Some(spec) = self.specs.iter().find(|s| s.id == obs.id) else {
                continue;
            };
            if *shape.get_or_insert(obs.shape) == obs.shape {
                self.members.push(obs.bundle_member(spec));
            }
        }
        self.solver.solve(shape?, camera, &mut self.members, prior)
    }

    /// This frame's members as the last [`PadBundle::fit`] used them: after a joint fit, each
    /// with the candidate closer to the pad normal first (W1).
    pub fn members(&self) -> &[BundleMember] {
        &self.members
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{UnitQuaternion, Vector2, Vector3};
    use rand::rngs::StdRng;
    use rand::SeedableRng;

    use super::*;
    use crate::fiducial::whycode::WhycodeDetector;
    use crate::fiducial::{Detector, Kind};
    use crate::geometry::ippe::{ippe_square, square_object_points};
    use crate::geometry::{candidate_is_wrong, MarkerShape, PoseCandidate};
    use crate::pad::whycode_art::WhycodeBundleLayout;
    use crate::pad::{Pad, PadConfig};
    use crate::pose::level_pad::{PadPoseStage, PoseConfig};
    use crate::test_support::views::{marker_pose, random_views, render_view, spark_renderer};
    use crate::types::{Frame, Timestamp};

    /// Noise-free corners: the fit recovers the truth to rounding.
    const EXACT_TOL: f64 = 1e-6;
    /// The pad pose from five WhyCode members at 1.2 m: a few millimetres and about a degree.
    const MULTI_POSITION_TOL_M: f64 = 0.01;
    const MULTI_ANGLE_TOL_RAD: f64 = 2.0 * std::f64::consts::PI / 180.0;
    /// The pad centre's image within 2 px of the truth (of 960 px across: normalised 2/480).
    const MULTI_CENTRE_TOL_NORM: f64 = 2.0 / 480.0;
    /// Grey noise of the ambiguity suites' frames, grey levels (a small camera's sensor noise).
    const AMBIGUITY_NOISE: f32 = 4.0;
    /// Most views of the Multi suite must give a pad pose.
    const MIN_DETECTED_FRACTION: f64 = 0.95;

    fn spec(id: u32, size_m: f64) -> MarkerSpec {
        MarkerSpec {
            id,
            size_m,
            offset_m: Vector2::zeros(),
        }
    }

    /// What the AprilTag detector would report for a nested member `spec` at (`rot`, `t`).
    fn square_obs(
        spec: &MarkerSpec,
        rot: &UnitQuaternion<f64>,
        t: &Vector3<f64>,
        cam: &CameraModel,
    ) -> MarkerObservation {
        let px = square_object_points(spec.size_m)
            .map(|p| cam.project(&(rot * p + t)).expect("in front"));
        let poses = ippe_square(&px.map(|p| cam.normalise(&p)), spec.size_m).expect("a quad");
        let f = cam.focal_px();
        MarkerObservation {
            id: spec.id,
            shape: MarkerShape::Square,
            image_points: px,
            size_m: spec.size_m,
            pose_candidates: poses.map(|p| p.candidate(f)),
            quality: 50.0,
        }
    }

    #[test]
    fn fits_the_pad_members_only() {
        let cam = CameraModel::from_hfov(960, 720, 82.0);
        let specs = [spec(2, 0.5), spec(1, 0.1)];
        let rot = UnitQuaternion::from_euler_angles(0.6, 0.1, 0.4);
        let t = Vector3::new(0.1, -0.1, 2.0);
        let stranger = square_obs(&spec(9, 0.3), &rot, &t, &cam);
        let circle = MarkerObservation {
            shape: MarkerShape::Circle,
            ..square_obs(&specs[1], &rot, &t, &cam)
        };
        let obs = [
            stranger,
            square_obs(&specs[0], &rot, &t, &cam),
            circle,
            square_obs(&specs[1], &rot, &t, &cam),
        ];
        let mut bundle = PadBundle::new(&specs);
        let b = bundle.fit(&obs, &cam, None).expect("a pose");
        assert_eq!(b.members, 2);
        assert!(b.joint);
        let ids: Vec<u32> = bundle.members().iter().map(|m| m.id).collect();
        assert_eq!(
            ids,
            [2, 1],
            "the stranger and the other shape are not members"
        );
        assert!(b.candidates[0].rotation.angle_to(&rot) < EXACT_TOL);
        assert!((b.candidates[0].translation_m - t).norm() < EXACT_TOL);
        assert!(bundle.fit(&obs[..1], &cam, None).is_none());
        assert!(bundle.fit(&[], &cam, None).is_none());
        assert!(bundle.members().is_empty());
    }

    fn multi_pad() -> (Pad, Vec<MarkerSpec>) {
        let specs = WhycodeBundleLayout::bundle_for_pad_width(0.36)
            .expect("valid")
            .markers();
        let pad = Pad::new(Kind::WhycodeMulti, &PadConfig::default()).expect("valid pad");
        (pad, specs)
    }

    #[test]
    fn multi_pad_pose_from_every_member_with_members_repicked() {
        let camera = CameraModel::spark();
        let (pad, specs) = multi_pad();
        let mut det = WhycodeDetector::new(Kind::WhycodeMulti, &camera, &specs).expect("builds");
        let mut rng = StdRng::seed_from_u64(3);
        let truth = marker_pose(Vector3::new(0.1, 0.05, 1.2), 35f64.to_radians(), 0.4, 1.1);
        let f = render_view(&mut spark_renderer(2.0), &pad, &truth, &mut rng);
        let mut out = Vec::new();
        det.detect(&f, &mut out).expect("right size");
        let mut stage = PadPoseStage::new(PoseConfig::default(), &specs, &camera);
        let e = stage.update(Timestamp::ZERO, &out, None).expect("a pad");
        assert_eq!(e.observation.members, 5);
        let c = &e.observation.candidates[0];
        assert!((c.translation_m - truth.translation.vector).norm() < MULTI_POSITION_TOL_M);
        assert!(c.rotation.angle_to(&truth.rotation) < MULTI_ANGLE_TOL_RAD);
        // W2: u, v are the image of the pad origin.
        let origin_px = camera.project(&truth.translation.vector).expect("in front");
        let (u, v) = camera.normalised_image_position(&origin_px);
        let (du, dv) = (e.observation.u - u, e.observation.v - v);
        assert!(du.abs().max(dv.abs()) < MULTI_CENTRE_TOL_NORM, "{du} {dv}");
        // W1: the members the stage used each have the candidate closer to the pad normal first.
        let pad_normal = c.rotation * Vector3::z();
        assert_eq!(stage.members().len(), 5);
        for m in stage.members() {
            let [a, b] = m.candidates.map(|p| p.normal().angle(&pad_normal));
            assert!(
                a <= b,
                "member {} kept the candidate farther from the pad",
                m.id
            );
            assert_eq!([a, b], m.candidates.map(|p| p.score));
        }
    }

    #[test]
    fn multi_repick_overrides_a_wrong_member_choice() {
        // Over views where some member's own arclength choice is wrong (method.md §5), the
        // re-pick must fix it in the members the pose stage keeps (the original lost it on a
        // copy, W1).
        let camera = CameraModel::spark();
        let (pad, specs) = multi_pad();
        let mut det = WhycodeDetector::new(Kind::WhycodeMulti, &camera, &specs).expect("builds");
        let mut bundle = PadBundle::new(&specs);
        let views = random_views(30, 9, (1.0, 2.5), (15.0, 45.0));
        let mut ren = spark_renderer(AMBIGUITY_NOISE);
        let (mut fixed, mut own_wrong, mut members_checked) = (0, 0, 0);
        let mut out = Vec::new();
        for v in &views {
            let mut rng = StdRng::seed_from_u64(v.seed);
            let f = render_view(&mut ren, &pad, &v.truth, &mut rng);
            det.reset();
            out.clear();
            det.detect(&f, &mut out).expect("right size");
            if bundle.fit(&out, &camera, None).is_none() {
                continue;
            }
            let truth = v.truth.rotation * Vector3::z();
            let wrong =
                |c: &[PoseCandidate; 2]| candidate_is_wrong(&c[0].normal(), &c[1].normal(), &truth);
            for m in bundle.members() {
                let o = out
                    .iter()
                    .find(|o| o.id == m.id)
                    .expect("a member is an observation");
                members_checked += 1;
                if wrong(&o.pose_candidates) {
                    own_wrong += 1;
                    if !wrong(&m.candidates) {
                        fixed += 1;
                    }
                }
            }
        }
        eprintln!(
            "re-pick fixed {fixed} of {own_wrong} wrong choices in {members_checked} members"
        );
        assert!(members_checked >= 100, "{members_checked}");
        assert!(fixed > 0, "no member's own choice was corrected");
    }

    /// Views in the Multi ambiguity suite.
    const MULTI_VIEWS: usize = 40;
    /// Pinned wrong-pick rate (method.md §5) of the pad pose over the Multi suite, as measured: 0
    /// of 40 (the paper's flight discontinuity rate for Multi was 0.064).
    const PINNED_WRONG_RATE_MULTI: f64 = 0.0;
    /// Slack for comparing rates computed from integer counts.
    const RATE_EPS: f64 = 1e-9;

    #[test]
    fn ambiguity_rate_of_the_multi_bundle() {
        let camera = CameraModel::spark();
        let (pad, specs) = multi_pad();
        let mut det = WhycodeDetector::new(Kind::WhycodeMulti, &camera, &specs).expect("builds");
        let mut bundle = PadBundle::new(&specs);
        let views = random_views(MULTI_VIEWS, 43, (0.8, 2.5), (10.0, 60.0));
        let mut ren = spark_renderer(AMBIGUITY_NOISE);
        let (mut wrong, mut detected) = (0, 0);
        let mut out = Vec::new();
        for v in &views {
            let f: Frame =
                render_view(&mut ren, &pad, &v.truth, &mut StdRng::seed_from_u64(v.seed));
            det.reset();
            out.clear();
            det.detect(&f, &mut out).expect("right size");
            let Some(b) = bundle.fit(&out, &camera, None) else {
                continue;
            };
            detected += 1;
            let [chosen, other] = b.candidates.map(|c| c.normal());
            if candidate_is_wrong(&chosen, &other, &(v.truth.rotation * Vector3::z())) {
                wrong += 1;
            }
        }
        eprintln!("ambiguity multi: ({wrong}, {detected}) of {MULTI_VIEWS}");
        assert!(
            detected as f64 >= MIN_DETECTED_FRACTION * MULTI_VIEWS as f64,
            "{detected}"
        );
        let rate = wrong as f64 / detected as f64;
        assert!(
            rate <= PINNED_WRONG_RATE_MULTI + RATE_EPS,
            "{wrong} wrong of {detected}"
        );
    }
}
