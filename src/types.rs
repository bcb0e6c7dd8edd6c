//! Values that cross module boundaries: owned structs of SI values, stamped with a capture time.
//!
//! Everything here is plain data. Frames and conventions are defined in [`crate::pose::frames`];
//! the level frame is east = right, north = forward, up, turned with the drone's heading.

use std::ops::{Add, Sub};
use std::time::Duration;

use nalgebra::{UnitQuaternion, Vector3};

/// An instant on the run's clock (simulated or wall), as time since the run started.
///
/// Only `runner.rs` reads a clock; everything below it receives a `Timestamp`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Timestamp(Duration);

impl Timestamp {
    /// The run's start.
    pub const ZERO: Timestamp = Timestamp(Duration::ZERO);

    /// An instant `secs` seconds after the start; negative or NaN values clamp to the start.
    pub fn from_secs_f64(secs: f64) -> Self {
        if secs.is_finite() && secs > 0.0 {
            Timestamp(Duration::from_secs_f64(secs))
        } else {
            Timestamp::ZERO
        }
    }

    /// Seconds since the start.
    pub fn as_secs_f64(self) -> f64 {
        self.0.as_secs_f64()
    }

    /// Time since the start.
    pub fn since_start(self) -> Duration {
        self.0
    }

    /// `self - earlier`, or zero when `earlier` is later.
    pub fn saturating_since(self, earlier: Timestamp) -> Duration {
        self.0.saturating_sub(earlier.0)
    }
}

impl Add<Duration> for Timestamp {
    type Output = Timestamp;
    fn add(self, rhs: Duration) -> Timestamp {
        Timestamp(self.0 + rhs)
    }
}

impl Sub<Duration> for Timestamp {
    type Output = Timestamp;
    fn sub(self, rhs: Duration) -> Timestamp {
        Timestamp(self.0.saturating_sub(rhs))
    }
}

/// One grey camera image, as captured (distorted; detection runs on it as it is).
#[derive(Debug, Clone)]
pub struct Frame {
    /// Sequence number from the source, strictly increasing.
    pub seq: u64,
    /// When the image was taken, not when it arrived.
    pub capture_time: Timestamp,
    /// 8-bit grey pixels, row-major.
    pub image: image::GrayImage,
}

/// One of the two poses of the pad that fit its image, in the camera's optical frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PadPoseCandidate {
    /// Rotation of `cam_from_pad` (pad frame: x right of the print, y down the print, z into it).
    pub rotation: UnitQuaternion<f64>,
    /// Pad centre in the optical frame (x right, y down, z forward), metres.
    pub translation_m: Vector3<f64>,
    /// RMS reprojection error over the points it was fitted to, pixels.
    pub reprojection_rms_px: f64,
}

/// What the pose stage hands the controller: where the pad is, as method.md §1 defines it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PadObservation {
    /// When the frame it came from was taken.
    pub capture_time: Timestamp,
    /// The pad relative to the drone (camera) in the level frame: east = right, north = forward,
    /// up; metres. The pad below the drone gives `up < 0`.
    pub position_target: Vector3<f64>,
    /// The pad centre's image position, normalised to [-1, 1], 0 at the centre, + right.
    pub u: f64,
    /// The pad centre's image position, normalised to [-1, 1], 0 at the centre, + down.
    pub v: f64,
    /// The pad's yaw relative to the drone's heading, radians in (-pi, pi], + clockwise from above:
    /// turning the drone clockwise by `yaw_rad` aligns it with the pad's top edge.
    pub yaw_rad: f64,
    /// The chosen candidate first, the other second.
    pub candidates: [PadPoseCandidate; 2],
    /// How many markers of the pad contributed.
    pub members: u32,
}

/// A control output in physical units. Backends convert it to their own units at their edge.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// Forward velocity, m/s, + forward along the heading.
    pub forward_mps: f64,
    /// Right velocity, m/s, + right of the heading.
    pub right_mps: f64,
    /// Up velocity, m/s, + up.
    pub up_mps: f64,
    /// Yaw rate, deg/s, + clockwise seen from above.
    pub yaw_rate_dps: f64,
    /// Gimbal tilt rate, deg/s, + tilts up.
    pub gimbal_tilt_rate_dps: f64,
}

impl Command {
    /// All channels zero: hover in place, gimbal still.
    pub const NEUTRAL: Command = Command {
        forward_mps: 0.0,
        right_mps: 0.0,
        up_mps: 0.0,
        yaw_rate_dps: 0.0,
        gimbal_tilt_rate_dps: 0.0,
    };

    /// True when every channel is exactly zero.
    pub fn is_neutral(&self) -> bool {
        *self == Command::NEUTRAL
    }

    /// True when every channel is a finite number.
    pub fn is_finite(&self) -> bool {
        [
            self.forward_mps,
            self.right_mps,
            self.up_mps,
            self.yaw_rate_dps,
            self.gimbal_tilt_rate_dps,
        ]
        .iter()
        .all(|c| c.is_finite())
    }
}

/// Where the vehicle is in its own flight sequence, as the backend reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FlightStatus {
    /// On the ground, motors off.
    #[default]
    OnGround,
    /// Running its own automatic takeoff.
    TakingOff,
    /// Airborne and accepting velocity commands from us.
    Flying,
    /// Running its own automatic landing.
    Landing,
    /// Touched down after a landing, motors off.
    Landed,
}

/// One telemetry sample, stamped on the run clock. Backends validate it at their edge; the loop
/// checks again and skips a sample with a non-finite number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleState {
    /// When this telemetry was current.
    pub time: Timestamp,
    /// The vehicle's flight sequence.
    pub status: FlightStatus,
    /// Height above the takeoff point, metres.
    pub height_m: f64,
    /// Velocity in the local world frame (east, north, up), m/s.
    pub velocity_enu_mps: Vector3<f64>,
    /// Heading, radians, 0 = north, + clockwise seen from above.
    pub heading_rad: f64,
    /// Gimbal tilt relative to the horizon, radians, 0 = forward, negative = down; `None` when
    /// the backend cannot read it.
    pub gimbal_tilt_rad: Option<f64>,
    /// The camera's attitude relative to the level frame (`level_from_cam`, optical frame to
    /// east/north/up turned with the heading); `None` when unknown.
    pub level_from_cam: Option<UnitQuaternion<f64>>,
}

impl VehicleState {
    /// True when every number in it is finite (the loop skips a sample that is not).
    pub fn is_finite(&self) -> bool {
        let attitude_ok = self
            .level_from_cam
            .is_none_or(|q| q.coords.iter().all(|c| c.is_finite()));
        self.height_m.is_finite()
            && self.velocity_enu_mps.iter().all(|v| v.is_finite())
            && self.heading_rad.is_finite()
            && self.gimbal_tilt_rad.is_none_or(f64::is_finite)
            && attitude_ok
    }
}
