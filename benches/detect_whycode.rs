//! WhyCode detection speed at the Spark's 960x720: a full-frame search (the detector forgets the
//! marker before every frame) and tracking (the search starts at the marker's last position),
//! per variant. Ids `detect/<kind>/960x720/full` and `.../track`, plus `.../empty` for a full
//! search of a frame with no pad in view.

use criterion::{criterion_group, criterion_main, Criterion};
use fiducial_lander::camera::CameraModel;
use fiducial_lander::fiducial::whycode::{WhycodeDetector, BUNDLE_ID};
use fiducial_lander::fiducial::{Detector, Kind};
use fiducial_lander::pad::{Pad, PadConfig, PadPlacement};
use fiducial_lander::sim::render::{look_at, RenderOptions, Renderer};
use fiducial_lander::types::{Frame, Timestamp};
use nalgebra::Point3;
use rand::rngs::StdRng;
use rand::SeedableRng;

fn frame_of(renderer: &mut Renderer, pad: &Pad, eye: Point3<f64>, target: Point3<f64>) -> Frame {
    let mut rng = StdRng::seed_from_u64(1);
    let mut image = image::GrayImage::new(1, 1);
    let pose = look_at(&eye, &target);
    renderer.render(&pose, pad, &PadPlacement::default(), &mut rng, &mut image);
    Frame {
        seq: 1,
        capture_time: Timestamp::ZERO,
        image,
    }
}

fn detect(c: &mut Criterion) {
    let camera = CameraModel::spark();
    let size = format!("{}x{}", camera.width, camera.height);
    let mut renderer = Renderer::new(camera.clone(), RenderOptions::default(), 1);
    for kind in [Kind::WhycodeOrig, Kind::WhycodeEllipse, Kind::WhycodeMulti] {
        let pad = Pad::new(kind, &PadConfig::default()).expect("valid pad");
        // 1.2 m back and 1.2 m up, looking at the pad: about 45 deg of tilt, 1.7 m away, with
        // the textured ground around it.
        let seen = frame_of(
            &mut renderer,
            &pad,
            Point3::new(0.1, -1.2, 1.2),
            Point3::new(0.0, 0.0, 0.0),
        );
        // Looking away from the pad, at the ground only.
        let empty = frame_of(
            &mut renderer,
            &pad,
            Point3::new(0.0, 4.0, 1.2),
            Point3::new(0.0, 8.0, 0.0),
        );
        let mut det = WhycodeDetector::new(kind, &camera, pad.markers()).expect("builds");
        let mut out = Vec::with_capacity(8);
        det.detect(&seen, &mut out).expect("right size");
        let members = out.iter().filter(|o| o.id != BUNDLE_ID).count();
        assert_eq!(
            members,
            pad.markers().len(),
            "{kind}: the bench scene must be detected"
        );
        let id = format!("detect/{kind}/{size}");
        c.bench_function(&format!("{id}/full"), |b| {
            b.iter(|| {
                det.reset();
                out.clear();
                det.detect(&seen, &mut out).expect("right size");
            })
        });
        c.bench_function(&format!("{id}/track"), |b| {
            b.iter(|| {
                out.clear();
                det.detect(&seen, &mut out).expect("right size");
            })
        });
        c.bench_function(&format!("{id}/empty"), |b| {
            b.iter(|| {
                out.clear();
                det.detect(&empty, &mut out).expect("right size");
            })
        });
    }
}

criterion_group!(benches, detect);
criterion_main!(benches);
