//! AprilTag detection speed through the C library at the Spark's 960x720, on rendered frames of
//! the flying pads over the textured floor: ids `detect/<kind>/960x720/seen` (the pad 1.7 m away
//! at about 45 deg of tilt), `.../close` (0.3 m above a nested pad, looking down) and `.../empty`
//! (floor only).

mod scene;

use criterion::{criterion_group, criterion_main, Criterion};
use fiducial_lander::camera::CameraModel;
use fiducial_lander::fiducial::{self, Kind};
use fiducial_lander::pad::{Pad, PadConfig};
use fiducial_lander::sim::render::{RenderOptions, Renderer};
use nalgebra::Point3;
use scene::frame_of;

fn detect(c: &mut Criterion) {
    let camera = CameraModel::spark();
    let size = format!("{}x{}", camera.width, camera.height);
    let mut renderer = Renderer::new(camera.clone(), RenderOptions::default(), 1);
    for kind in [
        Kind::AprilTag48h12,
        Kind::AprilTag24h10,
        Kind::AprilTag36h11,
    ] {
        let pad = Pad::new(kind, &PadConfig::default_for(kind)).expect("valid pad");
        let scenes = [
            (
                "seen",
                Point3::new(0.1, -1.2, 1.2),
                Point3::new(0.0, 0.0, 0.0),
                1,
            ),
            (
                "close",
                Point3::new(0.0, -0.001, 0.3),
                Point3::new(0.0, 0.0, 0.0),
                1,
            ),
            (
                "empty",
                Point3::new(0.0, 4.0, 1.2),
                Point3::new(0.0, 8.0, 0.0),
                0,
            ),
        ];
        let mut det = fiducial::build(kind, &camera, pad.markers()).expect("builds");
        let mut out = Vec::with_capacity(8);
        for (name, eye, target, at_least) in scenes {
            let frame = frame_of(&mut renderer, &pad, eye, target);
            out.clear();
            det.detect(&frame, &mut out).expect("right size");
            assert!(
                out.len() >= at_least,
                "{kind} {name}: the bench scene must be detected"
            );
            c.bench_function(&format!("detect/{kind}/{size}/{name}"), |b| {
                b.iter(|| {
                    out.clear();
                    det.detect(&frame, &mut out).expect("right size");
                })
            });
        }
    }
}

criterion_group!(benches, detect);
criterion_main!(benches);
