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

/// Rendered views of a pad through the simulator's renderer, for detector and pose tests.
pub mod views {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    use crate::camera::CameraModel;
    use crate::pad::{Pad, PadPlacement};
    use crate::sim::render::{RenderOptions, Renderer};
    use crate::types::{Frame, Timestamp};

    /// Samples per pixel along each axis in the test renders (anti-aliasing).
    const SUPERSAMPLE: u32 = 3;

    /// The simulator's renderer for the Spark camera with `noise_sd` grey levels of sensor noise.
    pub fn spark_renderer(noise_sd: f32) -> Renderer {
        let options = RenderOptions {
            supersample: SUPERSAMPLE,
            noise_sd,
            ..RenderOptions::default()
        };
        Renderer::new(CameraModel::spark(), options, 17)
    }

    /// A frame of `img` captured at time zero.
    pub fn frame_of(img: image::GrayImage, seq: u64) -> Frame {
        Frame {
            seq,
            capture_time: Timestamp::ZERO,
            image: img,
        }
    }

    /// Renders `pad` lying on the ground as seen by a camera at `cam_from_pad`.
    pub fn render_view(
        renderer: &mut Renderer,
        pad: &Pad,
        cam_from_pad: &Isometry3<f64>,
        rng: &mut StdRng,
    ) -> Frame {
        let placement = PadPlacement::default();
        let world_from_cam = placement.world_from_pad() * cam_from_pad.inverse();
        let mut img = image::GrayImage::new(1, 1);
        renderer.render(&world_from_cam, pad, &placement, rng, &mut img);
        frame_of(img, 1)
    }

    /// `cam_from_marker` of a marker at `t`, tilted by `tilt_rad` about an image-plane axis at
    /// `tilt_axis_rad`, and turned in its plane by `phi_rad` counter-clockwise on the page.
    pub fn marker_pose(
        t: Vector3<f64>,
        tilt_rad: f64,
        tilt_axis_rad: f64,
        phi_rad: f64,
    ) -> Isometry3<f64> {
        let axis = nalgebra::Unit::new_normalize(Vector3::new(
            tilt_axis_rad.cos(),
            tilt_axis_rad.sin(),
            0.0,
        ));
        let r = UnitQuaternion::from_axis_angle(&axis, tilt_rad)
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -phi_rad);
        Isometry3::from_parts(Translation3::from(t), r)
    }

    /// One seeded view of an ambiguity suite.
    pub struct SeededView {
        /// `cam_from_pad`.
        pub truth: Isometry3<f64>,
        /// The render's noise seed.
        pub seed: u64,
    }

    /// `n` views at distances in `dist_range` (metres) and tilts in `tilt_deg`, the pad anywhere
    /// in the central part of the image, turned anyhow.
    pub fn random_views(
        n: usize,
        seed: u64,
        dist_range: (f64, f64),
        tilt_deg: (f64, f64),
    ) -> Vec<SeededView> {
        let mut rng = StdRng::seed_from_u64(seed);
        (0..n)
            .map(|i| {
                let dist = rng.random_range(dist_range.0..dist_range.1);
                let tilt = rng.random_range(tilt_deg.0..tilt_deg.1).to_radians();
                let axis = rng.random_range(0.0..std::f64::consts::PI);
                let phi = rng.random_range(0.0..2.0 * std::f64::consts::PI);
                let t = Vector3::new(
                    rng.random_range(-0.25..0.25) * dist,
                    rng.random_range(-0.18..0.18) * dist,
                    dist,
                );
                SeededView {
                    truth: marker_pose(t, tilt, axis, phi),
                    seed: seed * 1000 + i as u64,
                }
            })
            .collect()
    }
}
