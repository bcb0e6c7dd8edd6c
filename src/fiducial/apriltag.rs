//! AprilTag detection through the C library (placeholder until the detector lands).

use super::{DetectError, Detector, Kind, MarkerObservation, MarkerSpec};
use crate::camera::CameraModel;
use crate::types::Frame;

/// Detects AprilTags of one family with the C library.
pub struct AprilTagDetector {
    kind: Kind,
}

impl AprilTagDetector {
    /// Builds a detector for `kind`'s family.
    ///
    /// # Errors
    /// When the library cannot be set up.
    pub fn new(
        kind: Kind,
        _camera: &CameraModel,
        _markers: &[MarkerSpec],
    ) -> Result<Self, DetectError> {
        Err(DetectError::Library {
            kind,
            reason: "not implemented yet".into(),
        })
    }
}

impl Detector for AprilTagDetector {
    fn kind(&self) -> Kind {
        self.kind
    }
    fn detect(
        &mut self,
        _frame: &Frame,
        _out: &mut Vec<MarkerObservation>,
    ) -> Result<(), DetectError> {
        Ok(())
    }
}
