//! Vehicles: the one narrow interface every backend implements (the simulator now; the DJI app
//! link and MAVLink autopilots plug in here without touching the controller), and the registry
//! that builds a backend's rig (clock, frames, vehicle) from its [`Kind`].
//!
//! Backends convert [`Command`]'s physical units to their own at their edge and validate
//! telemetry there: no protocol message leaves a backend. Telemetry and events are handed over
//! in batches, everything received since the last poll, so the loop sees every sample (a
//! MAVLink autopilot sends attitude at 50 Hz or more) and every late refusal.

pub mod dji_link;
mod dji_rig;
pub use dji_rig::DjiRigOptions;
pub mod mavlink;
mod mavlink_rig;
pub mod sim;

use thiserror::Error;

use crate::camera::{CameraModel, FrameSource};
use crate::clock::Clock;
use crate::sim::devices::TruthSource;
use crate::sim::scenario::Scenario;
use crate::sim::synthetic::{SyntheticOptions, SyntheticPad};
use crate::types::{Command, PadObservation, VehicleState};

/// A drone we can command. Every method returns at once; a backend that needs a reader thread
/// or an async runtime owns it privately and hands over snapshots.
pub trait Vehicle {
    /// The backend and its peer, for logs and errors ("sim", "mavlink udpin:0.0.0.0:14540").
    fn name(&self) -> &str;
    /// Appends everything received since the last poll to `inbox`: telemetry samples (stamped on
    /// the run clock, oldest first) and events.
    ///
    /// # Errors
    /// When the link is gone.
    fn poll(&mut self, inbox: &mut Inbox) -> Result<(), VehicleError>;
    /// Sends a velocity / rate command.
    ///
    /// # Errors
    /// When the link is gone or the vehicle refuses commands.
    fn send(&mut self, cmd: &Command) -> Result<(), VehicleError>;
    /// Reports the pad to the vehicle's own precision landing, where it has one.
    ///
    /// # Errors
    /// When the link is gone.
    fn report_target(&mut self, _obs: &PadObservation) -> Result<(), VehicleError> {
        Ok(())
    }
    /// Starts the vehicle's automatic takeoff to `height_m`; returns at once.
    ///
    /// # Errors
    /// When the vehicle refuses (not armable, wrong mode).
    fn takeoff(&mut self, height_m: f64) -> Result<(), VehicleError>;
    /// Hands over to the vehicle's own landing.
    ///
    /// # Errors
    /// When the vehicle refuses the landing mode.
    fn commit_landing(&mut self) -> Result<(), VehicleError>;
    /// Neutral outputs: hover, gimbal still. Safe to call at any time, repeatedly. A backend
    /// whose vehicle is no longer ours (a pilot switched modes) sends nothing.
    ///
    /// # Errors
    /// When the link is gone.
    fn stop(&mut self) -> Result<(), VehicleError>;
}

/// What a vehicle tells the loop besides telemetry.
#[derive(Debug, Clone, PartialEq)]
pub enum VehicleEvent {
    /// A pilot or a failsafe took control away from us (for example a mode change): command
    /// nothing more.
    ControlTaken {
        /// What happened, in the vehicle's words (the new mode).
        by: String,
    },
    /// An operation was refused after it was sent (a negative COMMAND_ACK).
    Refused {
        /// The operation.
        what: &'static str,
        /// What the vehicle reported.
        reason: String,
    },
    /// The link to the vehicle is gone.
    LinkLost {
        /// What happened.
        reason: String,
    },
    /// Something the vehicle said that a user should see (a STATUSTEXT); logged, not acted on.
    Notice(String),
}

/// Telemetry and events received since the last poll. The loop empties it every tick, so its
/// buffers are allocated once.
#[derive(Debug, Default)]
pub struct Inbox {
    /// Telemetry samples, oldest first.
    pub states: Vec<VehicleState>,
    /// Events, in the order they happened.
    pub events: Vec<VehicleEvent>,
}

impl Inbox {
    /// Empties both lists, keeping their buffers.
    pub fn clear(&mut self) {
        self.states.clear();
        self.events.clear();
    }
}

/// Why a vehicle operation failed.
#[derive(Debug, Error)]
pub enum VehicleError {
    /// The vehicle said no.
    #[error("{vehicle} refused {what}: {reason}")]
    Refused {
        /// Which backend.
        vehicle: String,
        /// The operation.
        what: &'static str,
        /// What the vehicle reported.
        reason: String,
    },
    /// A command that is not a finite number on every channel.
    #[error("command has a non-finite channel: {0:?}")]
    InvalidCommand(Command),
    /// The link is gone.
    #[error("link to {peer} lost: {reason}")]
    LinkLost {
        /// The peer address or device.
        peer: String,
        /// What happened.
        reason: String,
    },
}

/// Checks a backend setting `table.name = v` against [min, max] (NaN is out of range).
///
/// # Errors
/// The setting named, with its range.
pub fn check_setting(table: &str, name: &str, v: f64, min: f64, max: f64) -> Result<(), String> {
    crate::bounds::Bounds::new(min, max, "")
        .check(&format!("{table}.{name}"), v)
        .map(|_| ())
}

/// The vehicle backends. Also the CLI's `--backend` values.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// The built-in simulator (the embedded default).
    Sim,
    /// ArduPilot Copter or PX4 over MAVLink (`--connect`, `--autopilot`).
    Mavlink,
    /// A DJI drone through the author's Android app (`--camera-calibration`, `--listen`), or
    /// the app's double (`--phone-double`).
    Dji,
}

impl Kind {
    /// The CLI and JSON name.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Sim => "sim",
            Kind::Mavlink => "mavlink",
            Kind::Dji => "dji",
        }
    }
}

/// What a run flies with: one clock shared by the frames, the vehicle and the loop.
pub struct Rig {
    /// The run clock.
    pub clock: Box<dyn Clock>,
    /// Where frames come from.
    pub source: Box<dyn FrameSource>,
    /// What is commanded.
    pub vehicle: Box<dyn Vehicle>,
    /// The truth, where the backend knows it (the simulator).
    pub truth: Option<Box<dyn TruthSource>>,
}

/// Everything a backend may be built from; each backend reads its own part.
#[derive(Debug, Clone)]
pub struct RigOptions {
    /// The camera model (the calibration, or the simulated camera).
    pub camera: CameraModel,
    /// The simulated world (`--backend sim`); its marker and seed also serve the synthetic
    /// camera.
    pub scenario: Scenario,
    /// The autopilot link (`--backend mavlink`).
    pub mavlink: Option<mavlink::MavlinkOptions>,
    /// A camera rendering from the vehicle's own telemetry (`--camera synthetic`).
    pub synthetic: Option<(SyntheticPad, SyntheticOptions)>,
    /// A real camera for a MAVLink vehicle (`--camera` other than `synthetic`); `camera` is
    /// then its calibration.
    pub real_camera: Option<crate::camera::spec::CameraSpec>,
    /// The DJI app link (`--backend dji`).
    pub dji: Option<dji_rig::DjiRigOptions>,
}

/// Why a rig could not be built.
#[derive(Debug, Error)]
pub enum BuildError {
    /// The simulation's setup is invalid.
    #[error("building the simulation")]
    Sim(#[source] crate::sim::devices::SimError),
    /// The autopilot could not be reached, is not set up for us, or is not ready.
    #[error("MAVLink: {0}")]
    Mavlink(String),
    /// The flags do not make a rig (a backend without what it needs).
    #[error("{0}")]
    Usage(String),
}

/// Builds the rig of backend `kind`: the registry. A new backend is one module and one line.
///
/// # Errors
/// When the backend's options are invalid or its peer cannot be reached.
pub fn build(kind: Kind, options: &RigOptions) -> Result<Rig, BuildError> {
    match kind {
        Kind::Sim => sim::rig(options),
        Kind::Mavlink => mavlink_rig::rig(options),
        Kind::Dji => dji_rig::rig(options),
    }
}
