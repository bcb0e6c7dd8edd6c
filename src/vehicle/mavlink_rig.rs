//! The rig of `--backend mavlink`: the autopilot, the run's wall clock, and the camera: a real
//! one (`--camera SPEC` with its calibration), or the synthetic one, rendering from the
//! vehicle's own telemetry with the pad at a place in its local frame, so the whole loop runs
//! against an autopilot SITL.

use std::sync::{Arc, Mutex};

use super::mavlink::MavlinkVehicle;
use super::{BuildError, Rig, RigOptions, Vehicle};
use crate::clock::{Clock, MonotonicClock};
use crate::sim::devices::{FrameTruth, Touchdown, TruthSource};
use crate::sim::synthetic::{SyntheticCamera, SyntheticTruth};
use crate::types::FlightStatus;

/// Connects to the autopilot (waiting until it is ready to fly) and builds the camera.
///
/// # Errors
/// A missing `--connect` or camera, or what the connection failed with.
pub fn rig(options: &RigOptions) -> Result<Rig, BuildError> {
    let link = options
        .mavlink
        .as_ref()
        .ok_or_else(|| BuildError::Usage("--backend mavlink needs --connect ADDRESS".into()))?;
    if let Some(spec) = &options.real_camera {
        return with_camera(options, link, spec);
    }
    let Some((pad, synthetic)) = options.synthetic.clone() else {
        return Err(BuildError::Usage(
            "--backend mavlink needs a camera: --camera SPEC --camera-calibration FILE \
             (docs/camera.md), or --camera synthetic --synthetic-pad N,E,YAW against a SITL"
                .into(),
        ));
    };
    let vehicle =
        MavlinkVehicle::connect(link, MonotonicClock::start()).map_err(BuildError::Mavlink)?;
    // Run time 0 is the start of the flight, after the wait for the autopilot.
    let clock = MonotonicClock::start();
    vehicle.restart_clock(clock);
    let landed = Arc::new(Mutex::new(false));
    let camera = SyntheticCamera::new(
        options.camera.clone(),
        options.scenario.marker,
        pad,
        vehicle.pose_feed(),
        clock,
        synthetic,
    )
    .map_err(|e| BuildError::Usage(format!("--camera synthetic: {e}")))?;
    let truth = LandingTruth {
        synthetic: camera.truth(),
        footprint_m: options.scenario.drone.footprint_m,
        landed: landed.clone(),
        clock,
    };
    Ok(Rig {
        clock: Box::new(clock),
        source: Box::new(camera),
        vehicle: Box::new(WatchLanding {
            inner: vehicle,
            landed,
        }),
        truth: Some(Box::new(truth)),
    })
}

/// The vehicle, noting when it reports the landing so the truth can judge the touchdown.
struct WatchLanding {
    inner: MavlinkVehicle,
    landed: Arc<Mutex<bool>>,
}

impl Vehicle for WatchLanding {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn poll(&mut self, inbox: &mut super::Inbox) -> Result<(), super::VehicleError> {
        let first = inbox.states.len();
        self.inner.poll(inbox)?;
        if inbox.states[first..]
            .iter()
            .any(|s| s.status == FlightStatus::Landed)
        {
            *self.landed.lock().unwrap_or_else(|p| p.into_inner()) = true;
        }
        Ok(())
    }
    fn send(&mut self, cmd: &crate::types::Command) -> Result<(), super::VehicleError> {
        self.inner.send(cmd)
    }
    fn report_target(
        &mut self,
        obs: &crate::types::PadObservation,
    ) -> Result<(), super::VehicleError> {
        self.inner.report_target(obs)
    }
    fn takeoff(&mut self, height_m: f64) -> Result<(), super::VehicleError> {
        self.inner.takeoff(height_m)
    }
    fn commit_landing(&mut self) -> Result<(), super::VehicleError> {
        self.inner.commit_landing()
    }
    fn stop(&mut self) -> Result<(), super::VehicleError> {
        self.inner.stop()
    }
}

/// The synthetic camera's truth, with the touchdown judged from the last pose once the
/// autopilot reported the landing (its own estimate of where it is: a SITL's truth).
struct LandingTruth {
    synthetic: SyntheticTruth,
    footprint_m: f64,
    landed: Arc<Mutex<bool>>,
    clock: MonotonicClock,
}

impl TruthSource for LandingTruth {
    fn frame_truth(&self, seq: u64) -> Option<FrameTruth> {
        self.synthetic.frame_truth(seq)
    }
    fn touchdown(&self) -> Option<Touchdown> {
        let landed = *self.landed.lock().unwrap_or_else(|p| p.into_inner());
        landed
            .then(|| {
                self.synthetic
                    .mark_touchdown(self.clock.now(), self.footprint_m)
            })
            .flatten()
    }
}

/// A real camera: the vehicle as it is (nothing here knows where the pad truly is). The camera
/// opens after the autopilot is ready, on the run's clock; a camera that cannot open stops the
/// run before anything was commanded.
fn with_camera(
    options: &RigOptions,
    link: &super::mavlink::MavlinkOptions,
    spec: &crate::camera::spec::CameraSpec,
) -> Result<Rig, BuildError> {
    let vehicle =
        MavlinkVehicle::connect(link, MonotonicClock::start()).map_err(BuildError::Mavlink)?;
    let clock = MonotonicClock::start();
    vehicle.restart_clock(clock);
    let source = crate::camera::open(spec, options.camera.clone(), clock)
        .map_err(|e| BuildError::Usage(format!("--camera: {e}")))?;
    Ok(Rig {
        clock: Box::new(clock),
        source,
        vehicle: Box::new(vehicle),
        truth: None,
    })
}
