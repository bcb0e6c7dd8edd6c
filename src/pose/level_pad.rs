//! The pad pose stage: the detected markers of one frame -> one [`PadObservation`].
//!
//! It keeps only markers that belong to the pad, forms the pad's two candidates from every visible
//! member ([`PadBundle`]: the fit for the members' shape; one member: its own pair, moved to the
//! pad origin), chooses between them ([`super::ambiguity`]) and expresses the result in the level
//! frame ([`super::frames`]).

use nalgebra::{Point2, UnitQuaternion, Vector3};

use super::ambiguity::{self, AmbiguityRule};
use super::bundle::PadBundle;
use super::frames::{self, LevelPad};
use crate::camera::CameraModel;
use crate::fiducial::{MarkerObservation, MarkerSpec};
use crate::geometry::bundle::{BundleMember, NormalPrior};
use crate::geometry::PoseCandidate;
use crate::types::{PadObservation, PadPoseCandidate, Timestamp};

/// Default of [`PoseConfig::level_prior_sd_deg`]: a few degrees of attitude error, while a
/// bundle tilted by far members' sizes is tens of degrees off (docs/benchmarks.md).
pub const DEFAULT_LEVEL_PRIOR_SD_DEG: f64 = 3.0;

/// Configuration of the pose stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseConfig {
    /// How ambiguous views are resolved.
    pub ambiguity: AmbiguityRule,
    /// Reprojection-error ratio above which the lower-error candidate wins outright (τ_amb).
    pub ambiguity_ratio: f64,
    /// Use the camera attitude from telemetry when the vehicle reports it.
    pub use_camera_attitude: bool,
    /// With the camera attitude in use, the circle bundle's pad normal is weighed towards the
    /// level pad's with this standard deviation, degrees (attitude error and pad slope
    /// together), and a joint fit still beyond 4 of them gives way to the largest member's own
    /// pair; `None` fits the bundle on the image alone. See docs/frames.md.
    pub level_prior_sd_deg: Option<f64>,
}

impl Default for PoseConfig {
    fn default() -> Self {
        PoseConfig {
            ambiguity: AmbiguityRule::Auto,
            ambiguity_ratio: 4.0,
            use_camera_attitude: true,
            level_prior_sd_deg: Some(DEFAULT_LEVEL_PRIOR_SD_DEG),
        }
    }
}

/// The pose stage's result for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PadEstimate {
    /// What goes to the controller.
    pub observation: PadObservation,
    /// Which candidate (in the fit's order) was chosen.
    pub chosen_index: usize,
    /// The chosen pad normal in the optical frame.
    pub normal_cam: Vector3<f64>,
}

/// Turns each frame's markers into a pad observation. One per run; keeps the previous choice.
pub struct PadPoseStage {
    config: PoseConfig,
    bundle: PadBundle,
    camera: CameraModel,
    previous: Option<UnitQuaternion<f64>>,
}

fn pad_candidate(c: &PoseCandidate) -> PadPoseCandidate {
    PadPoseCandidate {
        rotation: c.rotation,
        translation_m: c.translation_m,
        reprojection_rms_px: c.reprojection_rms_px,
    }
}

/// The level pad's normal (pad +z points down, as in [`ambiguity::choose`]'s gravity rule) in
/// the optical frame, with `sd_deg` as its standard deviation.
fn level_prior((level_from_cam, sd_deg): (&UnitQuaternion<f64>, f64)) -> NormalPrior {
    NormalPrior {
        normal: level_from_cam.inverse() * Vector3::new(0.0, 0.0, -1.0),
        sd_rad: sd_deg.to_radians(),
    }
}

impl PadPoseStage {
    /// A stage for a pad made of `markers`, seen by `camera`.
    pub fn new(config: PoseConfig, markers: &[MarkerSpec], camera: &CameraModel) -> Self {
        PadPoseStage {
            config,
            bundle: PadBundle::new(markers),
            camera: camera.clone(),
            previous: None,
        }
    }

    /// This frame's pad members as the fit used them, each re-picked against the pad (W1).
    pub fn members(&self) -> &[BundleMember] {
        self.bundle.members()
    }

    /// Forgets the previous choice (after the pad was lost).
    pub fn reset(&mut self) {
        self.previous = None;
    }

    /// The pad in this frame, or `None` when none of its markers was seen.
    ///
    /// `level_from_cam` is the camera attitude at capture time, when known.
    pub fn update(
        &mut self,
        capture_time: Timestamp,
        observations: &[MarkerObservation],
        level_from_cam: Option<&UnitQuaternion<f64>>,
    ) -> Option<PadEstimate> {
        let attitude = level_from_cam.filter(|_| self.config.use_camera_attitude);
        let prior = attitude
            .zip(self.config.level_prior_sd_deg)
            .map(level_prior);
        let pad = self
            .bundle
            .fit(observations, &self.camera, prior.as_ref())?;
        let candidates = pad.candidates.map(|c| pad_candidate(&c));
        let (index, _) = ambiguity::choose(
            &candidates,
            attitude,
            self.previous.as_ref(),
            self.config.ambiguity,
            self.config.ambiguity_ratio,
        );
        let chosen = candidates[index];
        self.previous = Some(chosen.rotation);
        let lp: LevelPad = match attitude {
            Some(att) => {
                frames::level_pad_from_attitude(att, &chosen.rotation, &chosen.translation_m)
            }
            None => frames::level_pad_from_marker(&chosen.rotation, &chosen.translation_m),
        };
        let centre_px = self
            .camera
            .project(&chosen.translation_m)
            .unwrap_or(Point2::new(
                self.camera.width as f64 / 2.0,
                self.camera.height as f64 / 2.0,
            ));
        let (u, v) = self.camera.normalised_image_position(&centre_px);
        Some(PadEstimate {
            observation: PadObservation {
                capture_time,
                position_target: lp.target_level_m,
                u,
                v,
                yaw_rad: lp.yaw_rad,
                candidates: [chosen, candidates[1 - index]],
                members: pad.members,
            },
            chosen_index: index,
            normal_cam: chosen.rotation * Vector3::z(),
        })
    }
}
