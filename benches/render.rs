//! Rendering speed: one simulated camera frame of the pad on the ground.

use criterion::{criterion_group, criterion_main, Criterion};
use fiducial_lander::camera::CameraModel;
use fiducial_lander::fiducial::Kind;
use fiducial_lander::pad::{Pad, PadConfig, PadPlacement};
use fiducial_lander::sim::render::{look_at, RenderOptions, Renderer};
use nalgebra::Point3;
use rand::rngs::StdRng;
use rand::SeedableRng;

fn render(c: &mut Criterion) {
    let camera = CameraModel::spark();
    let id = format!("render/pad/{}x{}", camera.width, camera.height);
    let mut renderer = Renderer::new(camera, RenderOptions::default(), 1);
    let pad = Pad::new(Kind::AprilTag48h12, &PadConfig::nested(0.36, 3)).expect("valid pad");
    let placement = PadPlacement {
        centre_en_m: [0.0, 0.0],
        yaw_rad: 0.3,
    };
    // The paper's start: 2.5 m from the pad, looking at it obliquely from 1.5 m up; ground fills
    // most of the frame, with the horizon haze at the top.
    let pose = look_at(&Point3::new(0.0, -2.5, 1.5), &Point3::new(0.0, 0.0, 0.0));
    let mut rng = StdRng::seed_from_u64(1);
    let mut out = image::GrayImage::new(1, 1);
    c.bench_function(&id, |b| {
        b.iter(|| renderer.render(&pose, &pad, &placement, &mut rng, &mut out))
    });
    // Close above the pad: the pad fills the frame, so every pixel is supersampled.
    let close = look_at(&Point3::new(0.0, 0.0, 0.35), &Point3::new(0.0, 0.0, 0.0));
    c.bench_function(&format!("{id}/close"), |b| {
        b.iter(|| renderer.render(&close, &pad, &placement, &mut rng, &mut out))
    });
}

criterion_group!(benches, render);
criterion_main!(benches);
