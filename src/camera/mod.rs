//! Cameras: where frames come from, and the pinhole + plumb-bob model that maps rays to pixels.
//!
//! Pixel coordinates follow OpenCV: the centre of pixel (column i, row j) is at (i, j). Detection
//! runs on the distorted image; only feature points are undistorted (fiducials.md §0).

pub mod calib;
pub mod files;
#[cfg(feature = "opencv")]
pub mod opencv;
pub mod spec;
pub mod webp;

use nalgebra::{Point2, Vector3};
use thiserror::Error;

use crate::types::{Frame, Timestamp};

/// Opens the real camera `spec` names (not `synthetic`, which renders from a vehicle's telemetry
/// and is built by the backend). Frames are stamped on `clock`, the run's clock.
///
/// # Errors
/// A source that cannot be opened, or a kind this build lacks (naming the feature to enable).
pub fn open(
    spec: &spec::CameraSpec,
    model: CameraModel,
    clock: crate::clock::MonotonicClock,
) -> Result<Box<dyn FrameSource>, CameraError> {
    use spec::CameraSpec;
    match spec {
        CameraSpec::Synthetic => Err(CameraError::Open {
            source_name: "synthetic".into(),
            reason: "the synthetic camera is built by the backend, not opened".into(),
        }),
        CameraSpec::Images { pattern, fps } => Ok(Box::new(files::ImageSequence::open(
            pattern, *fps, model, clock,
        )?)),
        #[cfg(feature = "opencv")]
        other => opencv::open(other, model, clock),
        #[cfg(not(feature = "opencv"))]
        other => Err(CameraError::Open {
            source_name: other.to_string(),
            reason: "this build has no OpenCV capture: rebuild with `cargo build --release --features opencv` (needs libopencv-dev, clang, libclang-dev)".into(),
        }),
    }
}

/// A stream of timestamped frames. Capture times are on the run's clock (the one the loop and
/// the vehicle are given), so the loop can tell how old a frame is.
pub trait FrameSource {
    /// The model of the camera that takes the frames.
    fn camera(&self) -> &CameraModel;
    /// Waits until a frame arrives or the run clock reaches `deadline`, whichever comes first.
    /// A frame is the newest one; older queued frames are dropped. A source whose deadline has
    /// already passed answers at once.
    ///
    /// # Errors
    /// When the source is gone or a frame cannot be read.
    fn next_frame(&mut self, deadline: Timestamp) -> Result<FramePoll, CameraError>;
    /// Gives a processed frame's buffer back for reuse; sources that cannot reuse drop it.
    fn recycle(&mut self, _frame: Frame) {}
}

/// What a frame source had by the deadline.
#[derive(Debug)]
pub enum FramePoll {
    /// A new frame.
    Frame(Frame),
    /// No new frame yet; the stream goes on.
    NotYet,
    /// The stream has ended; no frame will come.
    Ended,
}

/// Why a frame source failed.
#[derive(Debug, Error)]
pub enum CameraError {
    /// A frame's data could not be decoded; the source may still deliver later frames.
    #[error("frame {seq}: {reason}")]
    Malformed {
        /// Sequence number of the bad frame.
        seq: u64,
        /// What was wrong with it.
        reason: String,
    },
    /// The source cannot be opened, or this build cannot read it (a missing feature).
    #[error("{source_name}: {reason}")]
    Open {
        /// The device, file, pipeline or address.
        source_name: String,
        /// What is wrong, and what to do about it.
        reason: String,
    },
    /// The source itself failed (device gone, file unreadable).
    #[error("{source_name}: cannot read")]
    Io {
        /// The device, file or peer.
        source_name: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// Plumb-bob distortion coefficients (k1, k2, p1, p2, k3), as OpenCV and ROS define them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    /// Radial, r^2 term.
    pub k1: f64,
    /// Radial, r^4 term.
    pub k2: f64,
    /// Tangential.
    pub p1: f64,
    /// Tangential.
    pub p2: f64,
    /// Radial, r^6 term.
    pub k3: f64,
}

impl Distortion {
    /// True when every coefficient is zero.
    pub fn is_zero(&self) -> bool {
        *self == Distortion::default()
    }

    /// Distorts a normalised point.
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let (tx, ty) = self.tangential(x, y, r2);
        (x * radial + tx, y * radial + ty)
    }

    fn tangential(&self, x: f64, y: f64, r2: f64) -> (f64, f64) {
        (
            2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// Inverts [`Distortion::apply`] by fixed-point iteration from the distorted point; stops when
    /// the step is below 1e-10 or after 20 iterations (fiducials.md §0).
    pub fn remove(&self, xd: f64, yd: f64) -> (f64, f64) {
        if self.is_zero() {
            return (xd, yd);
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let r2 = x * x + y * y;
            let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            let (tx, ty) = self.tangential(x, y, r2);
            let (nx, ny) = ((xd - tx) / radial, (yd - ty) / radial);
            let step = (nx - x).abs().max((ny - y).abs());
            (x, y) = (nx, ny);
            if step < 1e-10 {
                break;
            }
        }
        (x, y)
    }
}

/// A pinhole camera with plumb-bob distortion.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (OpenCV convention).
    pub cx: f64,
    /// Principal point y, pixels (OpenCV convention).
    pub cy: f64,
    /// Lens distortion.
    pub distortion: Distortion,
}

/// Largest image side a calibration or a WebP frame may claim, pixels: above 8K video's 7680,
/// and a 8192 x 8192 grey frame is 64 MiB, which the renderer's and detectors' buffers sized
/// from it can afford. A larger claim is refused before anything is allocated.
pub const MAX_IMAGE_SIDE_PX: u32 = 8192;

/// The simulated DJI Spark-like camera's resolution.
pub const SPARK_RESOLUTION: (u32, u32) = (960, 720);
/// The DJI Spark's horizontal field of view, degrees (about 82 deg; DJI's published 81.9).
pub const SPARK_HFOV_DEG: f64 = 81.9;

impl CameraModel {
    /// An undistorted camera with square pixels and the principal point at the image centre.
    pub fn from_hfov(width: u32, height: u32, hfov_deg: f64) -> Self {
        let f = (width as f64 / 2.0) / (hfov_deg.to_radians() / 2.0).tan();
        CameraModel {
            width,
            height,
            fx: f,
            fy: f,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
            distortion: Distortion::default(),
        }
    }

    /// The built-in simulated camera: DJI Spark-like, 960x720, about 82 deg horizontal.
    pub fn spark() -> Self {
        Self::from_hfov(SPARK_RESOLUTION.0, SPARK_RESOLUTION.1, SPARK_HFOV_DEG)
    }

    /// The same camera seen through an image scaled to `width` x `height` (a resized preview):
    /// pixel centres map to pixel centres, distortion is unchanged (it acts on normalised
    /// coordinates).
    pub fn scaled(&self, width: u32, height: u32) -> Self {
        let (sx, sy) = (
            width as f64 / self.width as f64,
            height as f64 / self.height as f64,
        );
        CameraModel {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            distortion: self.distortion,
        }
    }

    /// Projects a point in the optical frame to distorted pixels; `None` behind the camera.
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Point2<f64>> {
        if p_cam.z <= 1e-9 {
            return None;
        }
        let (xd, yd) = self.distortion.apply(p_cam.x / p_cam.z, p_cam.y / p_cam.z);
        Some(Point2::new(self.fx * xd + self.cx, self.fy * yd + self.cy))
    }

    /// Undistorted normalised coordinates (x̂, ŷ) of a distorted pixel.
    pub fn normalise(&self, px: &Point2<f64>) -> Point2<f64> {
        let (x, y) = self
            .distortion
            .remove((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy);
        Point2::new(x, y)
    }

    /// The pad position normalised to the image: [-1, 1] on both axes, (0, 0) at the centre.
    pub fn normalised_image_position(&self, px: &Point2<f64>) -> (f64, f64) {
        let (w, h) = (self.width as f64, self.height as f64);
        ((px.x - w / 2.0) / (w / 2.0), (px.y - h / 2.0) / (h / 2.0))
    }

    /// Mean of fx and fy: converts a normalised error to pixels.
    pub fn focal_px(&self) -> f64 {
        0.5 * (self.fx + self.fy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistort_inverts_distort() {
        let d = Distortion {
            k1: -0.28,
            k2: 0.07,
            p1: 1e-3,
            p2: -5e-4,
            k3: 0.0,
        };
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.6, 0.45), (0.7, 0.5)] {
            let (xd, yd) = d.apply(x, y);
            let (ux, uy) = d.remove(xd, yd);
            assert!(
                (ux - x).abs() < 1e-8 && (uy - y).abs() < 1e-8,
                "{x},{y} -> {ux},{uy}"
            );
        }
    }

    #[test]
    fn spark_camera_matches_its_field_of_view() {
        let cam = CameraModel::spark();
        let edge = cam.project(&Vector3::new(
            (SPARK_HFOV_DEG.to_radians() / 2.0).tan(),
            0.0,
            1.0,
        ));
        let edge = edge.expect("in front of the camera");
        assert!(
            (edge.x - (cam.width as f64 - 0.5)).abs() < 0.6,
            "{}",
            edge.x
        );
    }

    #[test]
    fn centred_point_is_uv_zero() {
        let cam = CameraModel::spark();
        let px = Point2::new(cam.width as f64 / 2.0, cam.height as f64 / 2.0);
        assert_eq!(cam.normalised_image_position(&px), (0.0, 0.0));
    }
}
