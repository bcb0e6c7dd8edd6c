//! The rig of `--backend dji`: the app link, its frames, and the run's wall clock. With
//! `--phone-double` the app is the built-in double ([`crate::sim::phone`]) flying the
//! simulator's drone over loopback TCP, and the simulator's truth judges the touchdown.

use std::net::{IpAddr, Ipv4Addr};
use std::time::Duration;

use super::dji_link::{self, DjiLinkOptions};
use super::{BuildError, Rig, RigOptions};
use crate::clock::MonotonicClock;

/// What `--backend dji` is built from.
#[derive(Debug, Clone)]
pub struct DjiRigOptions {
    /// Where the link listens, and its settings.
    pub link: DjiLinkOptions,
    /// `--camera-calibration` was given (`RigOptions::camera` is then the phone's calibration).
    pub calibrated: bool,
    /// Fly the phone double instead of waiting for a real phone.
    pub phone_double: bool,
}

/// Starts the link and waits for the phone (or starts the double).
///
/// # Errors
/// A missing calibration for a real phone, a port in use, or no phone within the timeout.
pub fn rig(options: &RigOptions) -> Result<Rig, BuildError> {
    let dji = options
        .dji
        .as_ref()
        .ok_or_else(|| BuildError::Usage("--backend dji has no link settings".into()))?;
    if !dji.calibrated && !dji.phone_double {
        return Err(BuildError::Usage(
            "--backend dji needs --camera-calibration FILE: the app's preview images have no \
             published calibration; calibrate on the images as the app sends them (docs/backends/dji.md)"
                .into(),
        ));
    }
    let mut link = dji.link.clone();
    if dji.phone_double {
        // The double runs in this process: loopback, and free ports.
        link.listen = IpAddr::V4(Ipv4Addr::LOCALHOST);
        link.config.image_port = 0;
        link.config.command_port = 0;
    }
    let camera = if dji.calibrated || !dji.phone_double {
        options.camera.clone()
    } else {
        crate::sim::phone::preview_camera()
    };
    let clock = MonotonicClock::start();
    let (vehicle, frames) =
        dji_link::start(&link, camera.clone(), clock).map_err(BuildError::Usage)?;
    let double = if dji.phone_double {
        let (image_port, command_port) = vehicle.ports();
        let mut phone = crate::sim::phone::PhoneOptions::new(
            link.listen,
            image_port,
            command_port,
            options.scenario.clone(),
        );
        phone.camera = camera;
        let d = crate::sim::phone::PhoneDouble::start(phone)
            .map_err(|e| BuildError::Usage(format!("starting the phone double: {e}")))?;
        Some(PhoneTruth(Some(d)))
    } else {
        None
    };
    let within = Duration::from_secs_f64(link.config.connect_timeout_s);
    vehicle.wait_for_phone(within).map_err(BuildError::Usage)?;
    Ok(Rig {
        clock: Box::new(clock),
        source: Box::new(frames),
        vehicle: Box::new(vehicle),
        truth: double.map(|d| Box::new(d) as Box<dyn crate::sim::devices::TruthSource>),
    })
}

/// The double's simulator judges the touchdown; the double stops with the rig.
struct PhoneTruth(Option<crate::sim::phone::PhoneDouble>);

impl crate::sim::devices::TruthSource for PhoneTruth {
    fn frame_truth(&self, _seq: u64) -> Option<crate::sim::devices::FrameTruth> {
        // The board's frame numbers are not the simulator's.
        None
    }
    fn touchdown(&self) -> Option<crate::sim::devices::Touchdown> {
        self.0.as_ref().and_then(|d| d.touchdown())
    }
}

impl Drop for PhoneTruth {
    fn drop(&mut self) {
        if let Some(d) = self.0.take() {
            let log = d.stop();
            tracing::info!(sessions = log.sessions, frames = log.frames_sent, ended = ?log.ended, "phone double stopped");
        }
    }
}
