//! Choosing between a planar marker's two pose candidates (fiducials.md §10.3, method.md §6.1).
//!
//! A confident reprojection difference decides first. Otherwise gravity decides when the camera's
//! attitude is known: a pad lies flat, so the candidate whose normal is nearer vertical is right.
//! Without attitude, temporal consistency decides (the candidate nearer the previous choice), or,
//! under the `detector` rule, the detector's own ordering stands (the paper's behaviour).

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::types::PadPoseCandidate;

/// How ambiguous views are resolved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, Default)]
#[serde(rename_all = "kebab-case")]
pub enum AmbiguityRule {
    /// Gravity when the camera attitude is known, else temporal consistency (this project's).
    #[default]
    Auto,
    /// Keep the detector's own choice (the paper's pipeline).
    Detector,
}

/// What decided a choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChoiceReason {
    /// The other candidate's reprojection error is at least the ratio threshold larger.
    Reprojection,
    /// The chosen normal is nearer vertical.
    Gravity,
    /// The chosen rotation is nearer the previous choice.
    Temporal,
    /// The detector's order was kept.
    Detector,
}

/// Picks index 0 or 1 of `candidates` (in the detector's order).
///
/// `ratio_threshold` is τ_amb of fiducials.md §10.3 (default 4.0). `previous` is the last chosen
/// `cam_from_pad` rotation, for temporal consistency.
pub fn choose(
    candidates: &[PadPoseCandidate; 2],
    level_from_cam: Option<&UnitQuaternion<f64>>,
    previous: Option<&UnitQuaternion<f64>>,
    rule: AmbiguityRule,
    ratio_threshold: f64,
) -> (usize, ChoiceReason) {
    let (e0, e1) = (
        candidates[0].reprojection_rms_px,
        candidates[1].reprojection_rms_px,
    );
    let lower = if e1 < e0 { 1 } else { 0 };
    let (lo, hi) = (e0.min(e1), e0.max(e1));
    if hi >= ratio_threshold * lo.max(1e-6) && hi > 0.0 {
        return (lower, ChoiceReason::Reprojection);
    }
    if rule == AmbiguityRule::Detector {
        return (0, ChoiceReason::Detector);
    }
    if let Some(level_from_cam) = level_from_cam {
        let down = Vector3::new(0.0, 0.0, -1.0);
        let tilt = |c: &PadPoseCandidate| (level_from_cam * c.rotation * Vector3::z()).dot(&down);
        let pick = if tilt(&candidates[1]) > tilt(&candidates[0]) {
            1
        } else {
            0
        };
        return (pick, ChoiceReason::Gravity);
    }
    if let Some(prev) = previous {
        let d = |c: &PadPoseCandidate| c.rotation.angle_to(prev);
        let pick = if d(&candidates[1]) < d(&candidates[0]) {
            1
        } else {
            0
        };
        return (pick, ChoiceReason::Temporal);
    }
    (0, ChoiceReason::Detector)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::frames::level_from_cam_for_tilt;

    fn cand(rotation: UnitQuaternion<f64>, err: f64) -> PadPoseCandidate {
        PadPoseCandidate {
            rotation,
            translation_m: Vector3::new(0.0, 0.0, 2.0),
            reprojection_rms_px: err,
        }
    }

    /// A camera tilted 45 deg down sees a level pad (true) and its mirror, tilted 40 deg.
    fn true_and_mirror() -> (
        UnitQuaternion<f64>,
        UnitQuaternion<f64>,
        UnitQuaternion<f64>,
    ) {
        let level_from_cam = level_from_cam_for_tilt(-std::f64::consts::FRAC_PI_4);
        let level_from_pad =
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let truth = level_from_cam.inverse() * level_from_pad;
        let mirror = truth * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.7);
        (level_from_cam, truth, mirror)
    }

    #[test]
    fn choice_table() {
        let (att, truth, mirror) = true_and_mirror();
        // (candidates, attitude known, previous, rule, expected index, expected reason)
        let cases = [
            (
                [cand(mirror, 0.5), cand(truth, 5.0)],
                true,
                None,
                AmbiguityRule::Auto,
                0,
                ChoiceReason::Reprojection,
            ),
            (
                [cand(mirror, 0.5), cand(truth, 0.6)],
                true,
                None,
                AmbiguityRule::Auto,
                1,
                ChoiceReason::Gravity,
            ),
            (
                [cand(mirror, 0.5), cand(truth, 0.6)],
                false,
                Some(truth),
                AmbiguityRule::Auto,
                1,
                ChoiceReason::Temporal,
            ),
            (
                [cand(mirror, 0.5), cand(truth, 0.6)],
                false,
                Some(mirror),
                AmbiguityRule::Auto,
                0,
                ChoiceReason::Temporal,
            ),
            (
                [cand(mirror, 0.5), cand(truth, 0.6)],
                true,
                None,
                AmbiguityRule::Detector,
                0,
                ChoiceReason::Detector,
            ),
            (
                [cand(mirror, 0.5), cand(truth, 0.6)],
                false,
                None,
                AmbiguityRule::Auto,
                0,
                ChoiceReason::Detector,
            ),
        ];
        for (i, (c, known, prev, rule, want, why)) in cases.iter().enumerate() {
            let got = choose(c, known.then_some(&att), prev.as_ref(), *rule, 4.0);
            assert_eq!(got, (*want, *why), "case {i}");
        }
    }
}
