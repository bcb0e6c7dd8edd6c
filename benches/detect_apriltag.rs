//! AprilTag detection speed through the C library at the Spark's 960x720, on rendered frames of
//! the flying pads over the textured floor.
//!
//! Whole frames, no region of interest: ids `detect/<kind>/960x720/seen` (the pad 1.7 m away at
//! about 45 deg of tilt), `.../close` (0.3 m above a nested pad, looking down) and `.../empty`
//! (floor only); `.../empty-coarse` is the empty frame searched at `search_decimate`, as while
//! nothing is tracked, and `.../empty-tile` one tile of the full-resolution sweep of it (the
//! tile nearest the frame's centre), as every other frame while nothing is tracked.
//!
//! Tracking: `detect/<kind>/960x720/roi-<N>px`, the window search around a nested pad whose
//! outer tag is about N px wide, looking down on it (inner tags in the window too). The refresh
//! search is off there (it is a full frame, measured above).

mod scene;

use criterion::{criterion_group, criterion_main, Criterion};
use fiducial_lander::camera::CameraModel;
use fiducial_lander::fiducial::apriltag::roi::{sweep, RoiConfig, Search};
use fiducial_lander::fiducial::apriltag::{AprilTagConfig, AprilTagDetector};
use fiducial_lander::fiducial::{Detector, Kind};
use fiducial_lander::pad::{Pad, PadConfig};
use fiducial_lander::sim::render::{RenderOptions, Renderer};
use fiducial_lander::types::Frame;
use nalgebra::Point3;
use scene::frame_of;

/// Outer-tag widths of the tracking cases, pixels.
const ROI_TAG_PX: [f64; 3] = [40.0, 80.0, 150.0];

fn detector(kind: Kind, camera: &CameraModel, pad: &Pad, roi: RoiConfig) -> AprilTagDetector {
    let config = AprilTagConfig {
        roi,
        ..AprilTagConfig::default()
    };
    AprilTagDetector::with_config(kind, camera, pad.markers(), config).expect("builds")
}

fn whole_frames() -> RoiConfig {
    RoiConfig {
        enabled: false,
        ..RoiConfig::default()
    }
}

fn bench_one(c: &mut Criterion, id: &str, det: &mut AprilTagDetector, frame: &Frame) {
    let mut out = Vec::with_capacity(8);
    c.bench_function(id, |b| {
        b.iter(|| {
            out.clear();
            det.detect(frame, &mut out).expect("right size");
        })
    });
}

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
        let mut det = detector(kind, &camera, &pad, whole_frames());
        let mut out = Vec::with_capacity(8);
        for (name, eye, target, at_least) in scenes {
            let frame = frame_of(&mut renderer, &pad, eye, target);
            out.clear();
            det.detect(&frame, &mut out).expect("right size");
            assert!(
                out.len() >= at_least,
                "{kind} {name}: the bench scene must be detected"
            );
            bench_one(c, &format!("detect/{kind}/{size}/{name}"), &mut det, &frame);
            if name == "empty" {
                let coarse = RoiConfig {
                    search_full_res_every: u32::MAX,
                    ..RoiConfig::default()
                };
                let mut det = detector(kind, &camera, &pad, coarse);
                det.detect(&frame, &mut out).expect("right size");
                det.detect(&frame, &mut out).expect("right size");
                assert!(matches!(det.last_search(), Search::Coarse { .. }));
                let id = format!("detect/{kind}/{size}/empty-coarse");
                bench_one(c, &id, &mut det, &frame);
                tile_case(c, kind, &camera, &pad, &frame);
            }
        }
        roi_cases(c, kind, &camera, &pad, &mut renderer);
    }
}

/// One sweep tile of `frame` at full resolution, searched through the library as the detector
/// searches it.
fn tile_case(c: &mut Criterion, kind: Kind, camera: &CameraModel, pad: &Pad, frame: &Frame) {
    let cfg = RoiConfig::default();
    let (w, h) = (camera.width, camera.height);
    let s = sweep(&cfg, w, h, 1.0);
    let tile = s.tile(s.nearest(0.5 * f64::from(w), 0.5 * f64::from(h), 0));
    // Tracking off, the library sees exactly the tile: the frame cropped to it.
    let cropped = Frame {
        image: image::imageops::crop_imm(&frame.image, tile.x, tile.y, tile.w, tile.h).to_image(),
        ..frame.clone()
    };
    let tile_camera = CameraModel::from_hfov(tile.w, tile.h, 60.0);
    let mut det = detector(kind, &tile_camera, pad, whole_frames());
    eprintln!("{kind} empty-tile: {tile:?}");
    let id = format!(
        "detect/{kind}/{}x{}/empty-tile",
        camera.width, camera.height
    );
    bench_one(c, &id, &mut det, &cropped);
}

/// The window searches around the pad, looking down on it from where its outer tag is
/// `ROI_TAG_PX` wide.
fn roi_cases(c: &mut Criterion, kind: Kind, camera: &CameraModel, pad: &Pad, r: &mut Renderer) {
    let size = format!("{}x{}", camera.width, camera.height);
    let outer_m = pad.markers()[0].size_m;
    let tracking = RoiConfig {
        max_window_frames: u32::MAX,
        ..RoiConfig::default()
    };
    for tag_px in ROI_TAG_PX {
        let height_m = camera.focal_px() * outer_m / tag_px;
        let frame = frame_of(
            r,
            pad,
            Point3::new(0.02, -0.001, height_m),
            Point3::new(0.0, 0.0, 0.0),
        );
        let mut det = detector(kind, camera, pad, tracking);
        let mut out = Vec::with_capacity(8);
        // Found by the coarse search or a tile of the sweep, whichever comes first.
        for _ in 0..64 {
            out.clear();
            det.detect(&frame, &mut out).expect("right size");
            if !out.is_empty() {
                break;
            }
        }
        assert!(
            !out.is_empty(),
            "{kind} {tag_px} px: the bench scene is detected"
        );
        det.detect(&frame, &mut out).expect("right size");
        let Search::Window { window, decimate } = det.last_search() else {
            panic!("{kind} {tag_px} px: {:?}", det.last_search());
        };
        eprintln!("{kind} roi-{tag_px}px: {window:?} decimate {decimate}");
        let id = format!("detect/{kind}/{size}/roi-{tag_px}px");
        bench_one(c, &id, &mut det, &frame);
    }
}

criterion_group!(benches, detect);
criterion_main!(benches);
