//! The pose mathematics of planar markers (fiducials.md §1), one layer below both `fiducial` and
//! `pose`: a circle's two poses from its image ellipse, IPPE's two poses of a square, the
//! [`PoseCandidate`] they produce, and the bundle fits of a pad made of several markers.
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
