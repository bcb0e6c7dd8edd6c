//! The JSON line `detect` prints per frame: the detector's and the pose stage's results as they
//! are, in the optical frame (candidates) and the level frame (the pad), SI units but the yaw in
//! degrees. Field names are the contract the README documents; change them only with it.

use nalgebra::{Point2, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::fiducial::MarkerObservation;
use crate::geometry::{MarkerShape, PoseCandidate};
use crate::pose::level_pad::PadEstimate;
use crate::types::PadPoseCandidate;

/// One frame's line.
#[derive(Debug, Clone, Serialize)]
pub struct FrameReport {
    /// The input file, as found.
    pub file: String,
    /// The frame's index within its file: 0 for an image, 0, 1, ... for a video's frames.
    pub frame: u64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Wall time the detector took on this frame, milliseconds (this machine).
    pub detect_ms: f64,
    /// Every marker found, pad member or not.
    pub markers: Vec<MarkerReport>,
    /// The pad, when any of its markers was found; `null` otherwise.
    pub pad: Option<PadReport>,
}

/// One detected marker ([`MarkerObservation`]).
#[derive(Debug, Clone, Serialize)]
pub struct MarkerReport {
    /// The decoded id.
    pub id: u32,
    /// `square` (a tag) or `circle` (WhyCode).
    pub shape: &'static str,
    /// Distorted pixels (x right, y down). Square: the corners in IPPE_SQUARE order; circle: the
    /// ellipse centre, both ends of its major axis, one end of its minor axis.
    pub image_points: [[f64; 2]; 4],
    /// Tag size between detection corners, or a circle's outer diameter, metres.
    pub size_m: f64,
    /// Detection confidence, larger is better (AprilTag: the decision margin).
    pub quality: f64,
    /// The detector's chosen pose first, the other second (`cam_from_marker`).
    pub candidates: [CandidateReport; 2],
}

/// One pose candidate, `p_cam = rotation * p_marker + translation` (optical frame: x right,
/// y down, z forward).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct CandidateReport {
    /// The rotation as a unit quaternion (w, x, y, z).
    pub rotation_quat_wxyz: [f64; 4],
    /// The marker's (or pad's) centre in the optical frame, metres.
    pub translation_m: [f64; 3],
    /// RMS reprojection error over the points it was fitted to, pixels.
    pub reprojection_rms_px: f64,
    /// The score that ranked a marker's candidates (lower is better); absent for the pad's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
}

/// The pad ([`crate::types::PadObservation`]), from the markers without any camera attitude
/// (the level-pad rule).
#[derive(Debug, Clone, Serialize)]
pub struct PadReport {
    /// The pad centre relative to the camera in the level frame: east = right, north = forward,
    /// up, metres (below the camera: up < 0).
    pub position_target_m: [f64; 3],
    /// The pad centre's image position normalised to [-1, 1], + right.
    pub u: f64,
    /// The pad centre's image position normalised to [-1, 1], + down.
    pub v: f64,
    /// The pad's yaw relative to the camera's heading, degrees, + clockwise from above.
    pub yaw_deg: f64,
    /// How many of the pad's markers the fit used.
    pub members: u32,
    /// The chosen pad pose first, the other second (`cam_from_pad`).
    pub candidates: [CandidateReport; 2],
}

fn point(p: &Point2<f64>) -> [f64; 2] {
    [p.x, p.y]
}

fn quat(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

fn vec3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

impl From<&PoseCandidate> for CandidateReport {
    fn from(c: &PoseCandidate) -> Self {
        CandidateReport {
            rotation_quat_wxyz: quat(&c.rotation),
            translation_m: vec3(&c.translation_m),
            reprojection_rms_px: c.reprojection_rms_px,
            score: Some(c.score),
        }
    }
}

impl From<&PadPoseCandidate> for CandidateReport {
    fn from(c: &PadPoseCandidate) -> Self {
        CandidateReport {
            rotation_quat_wxyz: quat(&c.rotation),
            translation_m: vec3(&c.translation_m),
            reprojection_rms_px: c.reprojection_rms_px,
            score: None,
        }
    }
}

impl From<&MarkerObservation> for MarkerReport {
    fn from(o: &MarkerObservation) -> Self {
        MarkerReport {
            id: o.id,
            shape: match o.shape {
                MarkerShape::Square => "square",
                MarkerShape::Circle => "circle",
            },
            image_points: o.image_points.map(|p| point(&p)),
            size_m: o.size_m,
            quality: o.quality,
            candidates: o.pose_candidates.each_ref().map(CandidateReport::from),
        }
    }
}

impl From<&PadEstimate> for PadReport {
    fn from(e: &PadEstimate) -> Self {
        let o = &e.observation;
        PadReport {
            position_target_m: vec3(&o.position_target),
            u: o.u,
            v: o.v,
            yaw_deg: o.yaw_rad.to_degrees(),
            members: o.members,
            candidates: o.candidates.each_ref().map(CandidateReport::from),
        }
    }
}
