//! The benches' one way to make a frame: the pad at the origin rendered from `eye` looking at
//! `target`, with seeded noise.

use fiducial_lander::pad::{Pad, PadPlacement};
use fiducial_lander::sim::render::{look_at, Renderer};
use fiducial_lander::types::{Frame, Timestamp};
use nalgebra::Point3;
use rand::rngs::StdRng;
use rand::SeedableRng;

/// A frame of `pad` seen from `eye`, looking at `target` (world east, north, up, metres).
pub fn frame_of(
    renderer: &mut Renderer,
    pad: &Pad,
    eye: Point3<f64>,
    target: Point3<f64>,
) -> Frame {
    let mut rng = StdRng::seed_from_u64(1);
    let mut image = image::GrayImage::new(1, 1);
    renderer.render(
        &look_at(&eye, &target),
        pad,
        &PadPlacement::default(),
        &mut rng,
        &mut image,
    );
    Frame {
        seq: 1,
        capture_time: Timestamp::ZERO,
        image,
    }
}
