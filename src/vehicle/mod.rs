//! Vehicles: the one narrow interface every backend implements (the simulator now; the DJI app
//! link and MAVLink autopilots plug in here without touching the controller).
//!
//! Backends convert [`Command`]'s physical units to their own at their edge and validate
//! telemetry there: no NaN and no protocol message leaves a backend.

use thiserror::Error;

use crate::types::{Command, PadObservation, VehicleState};

/// A drone we can command.
pub trait Vehicle {
    /// The latest telemetry; never blocks.
    ///
    /// # Errors
    /// When the link is gone or telemetry is invalid.
    fn state(&mut self) -> Result<VehicleState, VehicleError>;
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
    /// Neutral outputs: hover, gimbal still. Safe to call at any time, repeatedly.
    ///
    /// # Errors
    /// When the link is gone.
    fn stop(&mut self) -> Result<(), VehicleError>;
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

/// The vehicle backends. Also the CLI's `--backend` values.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// The built-in simulator (the embedded default).
    Sim,
}

impl Kind {
    /// The CLI and JSON name.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Sim => "sim",
        }
    }
}
