//! OpenCV capture (feature `opencv`): being written (issue 10); until it lands this build says so.

use super::spec::CameraSpec;
use super::{CameraError, CameraModel, FrameSource};
use crate::clock::MonotonicClock;

/// Opens an OpenCV capture.
///
/// # Errors
/// Always, for now: the capture is not written yet.
pub fn open(
    spec: &CameraSpec,
    _model: CameraModel,
    _clock: MonotonicClock,
) -> Result<Box<dyn FrameSource>, CameraError> {
    Err(CameraError::Open {
        source_name: spec.to_string(),
        reason: "OpenCV capture is not written yet".into(),
    })
}
