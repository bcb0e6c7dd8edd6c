//! The built-in simulator as a backend: the simulated drone's controls and telemetry as a
//! [`Vehicle`], and the rig that flies it (the simulated camera, clock and truth over one world).

use super::{BuildError, Inbox, Rig, RigOptions, Vehicle, VehicleError};
use crate::sim::devices::Sim;
use crate::types::{Command, FlightStatus};

/// The simulated vehicle: the world's drone, with noisy velocity telemetry.
pub struct SimVehicle {
    sim: Sim,
}

impl SimVehicle {
    /// The vehicle view of `sim`.
    pub fn new(sim: Sim) -> Self {
        SimVehicle { sim }
    }
}

fn refused(what: &'static str, status: FlightStatus) -> VehicleError {
    VehicleError::Refused {
        vehicle: "sim".into(),
        what,
        reason: format!("drone is {status:?}"),
    }
}

impl Vehicle for SimVehicle {
    fn name(&self) -> &str {
        "sim"
    }

    fn poll(&mut self, inbox: &mut Inbox) -> Result<(), VehicleError> {
        self.sim.drain_telemetry(&mut inbox.states);
        Ok(())
    }

    fn send(&mut self, cmd: &Command) -> Result<(), VehicleError> {
        if !cmd.is_finite() {
            return Err(VehicleError::InvalidCommand(*cmd));
        }
        self.sim.set_command(*cmd);
        Ok(())
    }

    fn takeoff(&mut self, height_m: f64) -> Result<(), VehicleError> {
        self.sim
            .start_takeoff(height_m)
            .map_err(|s| refused("takeoff", s))
    }

    fn commit_landing(&mut self) -> Result<(), VehicleError> {
        self.sim.start_landing().map_err(|s| refused("landing", s))
    }

    fn stop(&mut self) -> Result<(), VehicleError> {
        self.sim.set_command(Command::NEUTRAL);
        Ok(())
    }
}

/// The simulated world of `options.scenario`, seen through `options.camera`.
///
/// # Errors
/// When the scenario is invalid.
pub fn rig(options: &RigOptions) -> Result<Rig, BuildError> {
    let sim = Sim::new(&options.scenario, options.camera.clone()).map_err(BuildError::Sim)?;
    Ok(Rig {
        clock: Box::new(sim.clone()),
        source: Box::new(sim.frame_source()),
        vehicle: Box::new(SimVehicle::new(sim.clone())),
        truth: Some(Box::new(sim)),
    })
}
