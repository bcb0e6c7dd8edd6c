//! The pose mathematics of planar markers (fiducials.md §1), one layer below both `fiducial` and
//! `pose`: a circle's two poses from its image ellipse, IPPE's two poses of a square, the
//! [`PoseCandidate`] they produce, the bundle fits of a pad made of several markers, and the one
//! definition of a wrong candidate (method.md §5).
//!
//! It owns maths on poses in the optical frame and on image points; it refuses to find markers in
//! pixels or decode them (`fiducial`), to choose between a pad's two candidates and to express
//! anything in the level frame (`pose`). It imports only `camera`.
//!
//! Design decision: this layer exists so that `fiducial` never imports `pose`. Detectors need
//! the per-marker poses and their tests need the bundle fits; the pose stage needs the same fits
//! to turn every visible member into one pad pose. Keeping the maths here lets `pose` import
//! `fiducial` (for `MarkerObservation`) while the detectors import only what lies below both.

pub mod bundle;
pub mod circle_pose;
pub mod ippe;

use std::f64::consts::PI;

use nalgebra::{UnitQuaternion, Vector3};

/// One pose of a marker that fits its image: `p_cam = rotation * p_marker + translation`.
///
/// Marker frame (fiducials.md §0): origin at the marker centre, x right of the printed page, y
/// toward its bottom edge, z into the page.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseCandidate {
    /// Rotation of `cam_from_marker`.
    pub rotation: UnitQuaternion<f64>,
    /// Marker centre in the optical frame, metres.
    pub translation_m: Vector3<f64>,
    /// RMS reprojection error over the marker's image points, pixels.
    pub reprojection_rms_px: f64,
    /// The score that ranked it (lower is better): the detector's rule, the RMS error for IPPE
    /// and bundles, or, after a bundle re-pick, the angle to the pad normal in radians.
    pub score: f64,
}

impl PoseCandidate {
    /// The marker's z axis (its normal, into the page) in the optical frame.
    pub fn normal(&self) -> Vector3<f64> {
        self.rotation * Vector3::z()
    }
}

/// What a marker's four image points are, and so which bundle fit applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MarkerShape {
    /// A square tag: its corners in IPPE_SQUARE order (fiducials.md §1.2).
    Square,
    /// A circle: the ellipse centre, both ends of its major axis, one end of its minor axis.
    Circle,
}

/// A chosen orientation further than this from the truth is wrong when the other candidate is
/// closer (method.md §5: 20 deg).
pub const WRONG_CANDIDATE_RAD: f64 = 20.0 * PI / 180.0;

/// Method.md §5's wrong candidate: the chosen pad normal is further than
/// [`WRONG_CANDIDATE_RAD`] from the true normal while the other candidate's normal is closer.
///
/// The three normals are in one frame; they need not be unit length.
pub fn candidate_is_wrong(
    chosen_normal: &Vector3<f64>,
    other_normal: &Vector3<f64>,
    true_normal: &Vector3<f64>,
) -> bool {
    let chosen = chosen_normal.angle(true_normal);
    chosen > WRONG_CANDIDATE_RAD && other_normal.angle(true_normal) < chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tilted(deg: f64) -> Vector3<f64> {
        let a = deg.to_radians();
        Vector3::new(a.sin(), 0.0, a.cos())
    }

    #[test]
    fn wrong_needs_both_a_large_error_and_a_closer_other() {
        let truth = Vector3::z();
        // (chosen tilt, other tilt, wrong?)
        for (chosen, other, wrong) in [
            (25.0, 5.0, true),
            (25.0, -30.0, false),
            (15.0, 0.0, false),
            (20.5, 20.0, true),
            (60.0, 60.0, false),
        ] {
            assert_eq!(
                candidate_is_wrong(&tilted(chosen), &tilted(other), &truth),
                wrong,
                "chosen {chosen} other {other}"
            );
        }
        // Lengths do not matter.
        assert!(candidate_is_wrong(
            &(3.0 * tilted(40.0)),
            &(0.5 * tilted(1.0)),
            &(2.0 * truth)
        ));
    }
}
