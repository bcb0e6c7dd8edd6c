//! Fiducial detectors: find markers in a grey frame and return, per marker, its image points and
//! **both** pose candidates (a planar marker seen by one camera has two poses that fit).
//!
//! Choosing between the candidates is not the detector's last word: each detector orders them by
//! its own rule (fiducials.md §6, §10.3), and the pose stage may re-choose with gravity.
//!
//! Detectors report only markers they saw. A pad made of several markers (nested AprilTags,
//! WhyCode Multi) is fitted by the pose stage from its members' image points; the pose
//! mathematics both sides need (IPPE, circle pose, bundle fits) lives below both, in
//! [`crate::geometry`], so this module never imports `pose`.

pub mod apriltag;
pub mod families;
pub mod tag_family;
pub mod whycode;

use nalgebra::Point2;
use thiserror::Error;

use crate::camera::CameraModel;
use crate::geometry::bundle::BundleMember;
use crate::geometry::{MarkerShape, PoseCandidate};
use crate::types::Frame;

/// A marker detector. Implementations size their scratch buffers when built.
pub trait Detector: Send {
    /// Which fiducial system this is.
    fn kind(&self) -> Kind;
    /// Appends the markers found in `frame` to `out` (the caller clears it).
    ///
    /// # Errors
    /// When the frame does not fit the detector (wrong size) or the library fails.
    fn detect(
        &mut self,
        frame: &Frame,
        out: &mut Vec<MarkerObservation>,
    ) -> Result<(), DetectError>;
}

/// One detected marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerObservation {
    /// The decoded identity.
    pub id: u32,
    /// What the image points are (and which bundle fit the pose stage uses).
    pub shape: MarkerShape,
    /// Distorted pixel positions (OpenCV convention). Square tags: the corners in IPPE_SQUARE
    /// order, the images of (-s/2, +s/2), (+s/2, +s/2), (+s/2, -s/2), (-s/2, -s/2). Circles: the
    /// ellipse centre, the two ends of its major axis, one end of its minor axis.
    pub image_points: [Point2<f64>; 4],
    /// The marker's size as the pose used it, metres: the tag size `s` between detection corners
    /// (fiducials.md §8.5), or a circle's outer diameter.
    pub size_m: f64,
    /// The detector's chosen candidate first, the other second.
    pub pose_candidates: [PoseCandidate; 2],
    /// Detection confidence (AprilTag: decision margin), larger is better.
    pub quality: f64,
}

impl MarkerObservation {
    /// This marker as a member of its pad's bundle, at `spec`'s place and size.
    pub fn bundle_member(&self, spec: &MarkerSpec) -> BundleMember {
        BundleMember {
            id: self.id,
            offset_m: spec.offset_m,
            size_m: spec.size_m,
            image_points: self.image_points,
            candidates: self.pose_candidates,
            quality: self.quality,
        }
    }
}

/// The fiducial systems. Also the CLI's `--marker` values.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// tagCustom48h12, the paper's AprilTag system.
    #[value(name = "apriltag-48h12")]
    #[serde(rename = "apriltag-48h12")]
    AprilTag48h12,
    /// tagStandard41h12, the AprilTag 3 recommended family.
    #[value(name = "apriltag-41h12")]
    #[serde(rename = "apriltag-41h12")]
    AprilTag41h12,
    /// tag36h11, the classic family many users already print.
    #[value(name = "apriltag-36h11")]
    #[serde(rename = "apriltag-36h11")]
    AprilTag36h11,
    /// tagCustom24h10, the study's small nested family (compiled in, fiducials.md §8.3).
    #[value(name = "apriltag-24h10")]
    #[serde(rename = "apriltag-24h10")]
    AprilTag24h10,
    /// WhyCode with the original "arclength" choice rule (fiducials.md §6.1).
    #[value(name = "whycode", alias = "whycode-orig")]
    #[serde(rename = "whycode", alias = "whycode-orig")]
    WhycodeOrig,
    /// WhyCode with the radial edge-line choice rule (fiducials.md §6.2).
    #[value(name = "whycode-ellipse")]
    #[serde(rename = "whycode-ellipse")]
    WhycodeEllipse,
    /// Several coplanar WhyCode markers, the pad pose from their plane (fiducials.md §6.3).
    #[value(name = "whycode-multi")]
    #[serde(rename = "whycode-multi")]
    WhycodeMulti,
}

impl Kind {
    /// A WhyCode system (its pads carry rings, never nested tags).
    pub fn is_whycode(self) -> bool {
        matches!(
            self,
            Kind::WhycodeOrig | Kind::WhycodeEllipse | Kind::WhycodeMulti
        )
    }

    /// The CLI and JSON name.
    pub fn name(self) -> &'static str {
        match self {
            Kind::AprilTag48h12 => "apriltag-48h12",
            Kind::AprilTag41h12 => "apriltag-41h12",
            Kind::AprilTag36h11 => "apriltag-36h11",
            Kind::AprilTag24h10 => "apriltag-24h10",
            Kind::WhycodeOrig => "whycode",
            Kind::WhycodeEllipse => "whycode-ellipse",
            Kind::WhycodeMulti => "whycode-multi",
        }
    }
}

impl std::fmt::Display for Kind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why detection failed.
#[derive(Debug, Error)]
pub enum DetectError {
    /// The frame is not the size the detector was built for.
    #[error("frame {seq} is {got_w}x{got_h}, the detector was built for {want_w}x{want_h}")]
    FrameSize {
        /// Sequence number of the frame.
        seq: u64,
        /// Frame width, pixels.
        got_w: u32,
        /// Frame height, pixels.
        got_h: u32,
        /// Expected width, pixels.
        want_w: u32,
        /// Expected height, pixels.
        want_h: u32,
    },
    /// The detection library failed.
    #[error("{kind} detector: {reason}")]
    Library {
        /// The fiducial system.
        kind: Kind,
        /// What the library reported.
        reason: String,
    },
}

/// One marker of a pad as the detector needs to know it: its id, size and place on the pad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerSpec {
    /// The marker's id.
    pub id: u32,
    /// Tag size `s` between detection corners (fiducials.md §8.5), or a circle's outer
    /// diameter, metres.
    pub size_m: f64,
    /// The marker centre in the pad frame (x right of the print, y down the print), metres.
    pub offset_m: nalgebra::Vector2<f64>,
}

/// Builds the detector for `kind`, for frames from `camera`, for a pad made of `markers`.
///
/// # Errors
/// When the detector cannot be created (library failure, bad configuration).
pub fn build(
    kind: Kind,
    camera: &CameraModel,
    markers: &[MarkerSpec],
) -> Result<Box<dyn Detector>, DetectError> {
    build_with(kind, camera, markers, &apriltag::AprilTagConfig::default())
}

/// As [`build`], with the AprilTag detector's settings (`[apriltag]` of the settings file);
/// other systems ignore them.
///
/// # Errors
/// As [`build`].
pub fn build_with(
    kind: Kind,
    camera: &CameraModel,
    markers: &[MarkerSpec],
    apriltag: &apriltag::AprilTagConfig,
) -> Result<Box<dyn Detector>, DetectError> {
    match kind {
        Kind::AprilTag48h12 | Kind::AprilTag41h12 | Kind::AprilTag36h11 | Kind::AprilTag24h10 => {
            Ok(Box::new(apriltag::AprilTagDetector::with_config(
                kind, camera, markers, *apriltag,
            )?))
        }
        Kind::WhycodeOrig | Kind::WhycodeEllipse | Kind::WhycodeMulti => Ok(Box::new(
            whycode::WhycodeDetector::new(kind, camera, markers)?,
        )),
    }
}
