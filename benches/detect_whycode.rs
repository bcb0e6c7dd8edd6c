//! WhyCode detection speed at the Spark's 960x720: a full-frame search (the detector forgets the
//! marker before every frame) and tracking (the search starts at the marker's last position),
//! per variant. Ids `detect/<kind>/960x720/full` and `.../track`, plus `.../empty` for a full
//! search of a frame with no pad in view.

mod scene;

use criterion::{criterion_group, criterion_main, Criterion};
use fiducial_lander::camera::CameraModel;
use fiducial_lander::fiducial::whycode::WhycodeDetector;
use fiducial_lander::fiducial::{Detector, Kind};
use fiducial_lander::pad::{Pad, PadConfig};
use fiducial_lander::sim::render::{RenderOptions, Renderer};
use nalgebra::Point3;
use scene::frame_of;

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
        assert_eq!(
            out.len(),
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
