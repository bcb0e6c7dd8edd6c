//! One pose for a pad made of several markers, from every visible member's image points, and
//! each member's candidate re-picked against it (fiducials.md §1.4 "ours" for square tags, §6.3
//! "ours" for circles; W1).
//!
//! It owns the member type both fits take, the choice of fit by the members' shape, the re-pick
//! and the fits' scratch buffers. It refuses to match observations to the pad layout (the pose
//! stage does, by id) and to choose between the pad's two candidates (`pose::ambiguity`).
//!
//! Design decision: one bundle design for every fiducial system, with the fit chosen by shape,
//! not by system. A square's four corners pin its pose, so every member's IPPE rotation is a
//! candidate for the pad's and only the translation is re-solved over all corners ([`square`]);
//! a circle's image gives its normal only up to the two-fold ambiguity and no in-plane rotation,
//! so the pad rotation comes from the plane through the members and their layout ([`circle`]).
//! The re-pick writes into the caller's members (`solve` takes them `&mut`), so the corrected
//! choices cannot be lost on a copy as in the original (W1). A [`NormalPrior`] (the level pad's
//! normal, known when the camera attitude is) weighs the circle fit's pad pose towards it: a
//! few far circles' sizes can tilt the plane through them by tens of degrees, while square
//! members' corners pin their rotations, so the square fit takes no prior.

pub mod circle;
pub mod square;

use nalgebra::{Point2, Vector2, Vector3};

use super::{MarkerShape, PoseCandidate};
use crate::camera::CameraModel;

/// Most members a bundle uses; further members (by order) are ignored. Pads have 2-5.
pub const MAX_MEMBERS: usize = 12;

/// One detected member of a pad, as the fits need it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BundleMember {
    /// The marker's id (for the caller; the fits do not use it).
    pub id: u32,
    /// The member's centre on the pad (pad frame: x right of the print, y down it), metres.
    pub offset_m: Vector2<f64>,
    /// Tag size `s` between detection corners, or a circle's outer diameter, metres.
    pub size_m: f64,
    /// The member's image points as [`MarkerShape`] describes them, distorted pixels.
    pub image_points: [Point2<f64>; 4],
    /// Both `cam_from_marker` candidates, the member's current choice first (the detector's, or
    /// after [`BundleSolver::solve`] the one closer to the pad normal).
    pub candidates: [PoseCandidate; 2],
    /// Detection confidence, larger is better (ties in the square fit's size check).
    pub quality: f64,
}

/// What the pad normal is believed to be before the image is seen: under the level-pad
/// assumption with the camera attitude known (method.md §1, §6.1), the level pad's normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalPrior {
    /// The pad normal (pad +z, pointing away from the camera), optical frame, unit length.
    pub normal: Vector3<f64>,
    /// Its standard deviation (attitude error and pad slope together), radians; must be > 0.
    pub sd_rad: f64,
}

/// The pad's pose from its members.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BundlePose {
    /// `cam_from_pad` candidates (origin at the layout's origin), the lower reprojection error
    /// first; errors are over every member's image points, pixels.
    pub candidates: [PoseCandidate; 2],
    /// How many members contributed.
    pub members: u32,
    /// True when several members were fitted jointly (squares: at least two of consistent size;
    /// circles: the plane fit); false when one member's own pair was moved to the pad origin.
    pub joint: bool,
}

/// The bundle fits with their scratch, sized once for the pad.
#[derive(Debug, Clone)]
pub struct BundleSolver {
    max_members: usize,
    circle: circle::CircleSolver,
}

impl BundleSolver {
    /// Buffers for up to `max_members` members (at most [`MAX_MEMBERS`]).
    pub fn new(max_members: usize) -> Self {
        let max_members = max_members.clamp(1, MAX_MEMBERS);
        BundleSolver {
            max_members,
            circle: circle::CircleSolver::new(max_members),
        }
    }

    /// Fits the pad to `members` of one `shape` (beyond the solver's size, members are ignored)
    /// and, after a joint fit, re-picks each member's candidates in place so that the one whose
    /// normal is closer to the pad's comes first, scored by that angle. `None` when nothing can be
    /// fitted (no members, or the circle fit's checks fail). `prior` weighs the circle fit's
    /// first candidate towards it ([`circle::CircleSolver::fit`]); the square fit ignores it.
    pub fn solve(
        &mut self,
        shape: MarkerShape,
        camera: &CameraModel,
        members: &mut [BundleMember],
        prior: Option<&NormalPrior>,
    ) -> Option<BundlePose> {
        let n = members.len().min(self.max_members);
        let members = &mut members[..n];
        let pose = match shape {
            MarkerShape::Square => square::fit(camera, members),
            MarkerShape::Circle => self.circle.fit(camera, members, prior),
        }?;
        if pose.joint {
            repick(members, &pose.candidates[0].normal());
        }
        Some(pose)
    }
}

/// Puts first each member's candidate whose normal is closer to `pad_normal` (§6.3 "ours" step
/// 4), with each candidate's score set to its angle from the pad normal, radians.
pub fn repick(members: &mut [BundleMember], pad_normal: &Vector3<f64>) {
    for m in members {
        for c in &mut m.candidates {
            c.score = c.normal().angle(pad_normal);
        }
        if m.candidates[1].score < m.candidates[0].score {
            m.candidates.swap(0, 1);
        }
    }
}

/// A member's candidate, moved from its own centre to the pad origin.
fn to_pad_frame(c: &PoseCandidate, offset_m: &Vector2<f64>) -> PoseCandidate {
    PoseCandidate {
        translation_m: c.translation_m - c.rotation * Vector3::new(offset_m.x, offset_m.y, 0.0),
        ..*c
    }
}
