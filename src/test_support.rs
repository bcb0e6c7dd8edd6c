//! Helpers shared by the unit tests (compiled only for tests).

use std::path::PathBuf;

use nalgebra::Vector3;

use crate::types::{FlightStatus, Timestamp, VehicleState};

/// A scratch directory under the system temp dir, unique per process and name, removed on drop.
pub struct TempDir(PathBuf);

impl TempDir {
    /// Creates `fiducial-lander-<name>-<pid>`.
    pub fn new(name: &str) -> TempDir {
        let dir =
            std::env::temp_dir().join(format!("fiducial-lander-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir is writable");
        TempDir(dir)
    }

    /// A path inside the directory.
    pub fn file(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }

    /// The directory.
    pub fn path(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Telemetry of a vehicle at rest at `height_m`, facing north, accepting commands, no gimbal or
/// attitude feedback; tests set the fields they care about.
pub fn vehicle_state(status: FlightStatus, height_m: f64) -> VehicleState {
    VehicleState {
        time: Timestamp::ZERO,
        status,
        height_m,
        velocity_enu_mps: Vector3::zeros(),
        heading_rad: 0.0,
        gimbal_tilt_rad: None,
        level_from_cam: None,
    }
}
