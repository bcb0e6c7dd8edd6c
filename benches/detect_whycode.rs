//! WhyCode detection speed at the Spark's 960x720: a full-frame search (the detector forgets the
//! marker before every frame) and tracking (the search starts at the marker's last position),
//! per variant. Ids `detect/<kind>/960x720/full` and `.../track`, plus `.../empty` for a full
//! search of a frame with no pad in view.
//!
//! `detect/whycode/960x720/frames24/{full,track}`: the mean per frame over 24 frames of the
//! single-marker pad (8 views of a landing, each on a dark, the default and a bright floor: the
//! simulator's floor gains 0.6, 1.0 and 1.4). These are the frames `benches/whycode_vs_original.sh`
//! gives the original C++ too: with `WHYCODE_FRAMES_DIR=DIR` set, the bench first writes them
//! there as `frame_NN.pgm`.
//!
//! `segment/<frame>/{speckle,flooded}`: one failed full search of a frame of floor only, at the
//! grey below which 40 % of its pixels lie (the floor's texture split into thousands of
//! segments, the costliest threshold of the sweep on a raw frame) and 99 % (the floor filled as
//! one segment). `<frame>` is `raw-960x720` (the renderer's frame) or `paper-1000x750` (the same
//! frame through the DJI app's pipeline: scaled, WebP quality 10).

mod scene;

use std::path::Path;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use fiducial_lander::camera::CameraModel;
use fiducial_lander::fiducial::whycode::segment::{SegmentParams, Segmenter};
use fiducial_lander::fiducial::whycode::WhycodeDetector;
use fiducial_lander::fiducial::{Detector, Kind};
use fiducial_lander::pad::{Pad, PadConfig};
use fiducial_lander::sim::link::LatencyProfile;
use fiducial_lander::sim::pipeline::{Pipeline, PipelineParams};
use fiducial_lander::sim::render::{RenderOptions, Renderer};
use fiducial_lander::types::Frame;
use nalgebra::Point3;
use scene::frame_of;

/// The simulator's floor gains: its darkest, the default and its brightest floor
/// (`sim::pipeline::FLOOR_GAIN_RANGE`).
const FLOOR_GAINS: [f32; 3] = [0.6, 1.0, 1.4];

/// Eye positions (east, north, up, metres) looking at the pad's centre, from the approach to the
/// last metre of the descent.
const LANDING_EYES: [[f64; 3]; 8] = [
    [0.1, -1.2, 1.2],
    [0.0, -2.5, 2.0],
    [0.3, -0.6, 3.0],
    [0.05, -0.1, 1.5],
    [0.0, -0.3, 0.8],
    [-0.5, -1.0, 2.5],
    [0.2, -3.0, 2.5],
    [0.02, -0.1, 0.6],
];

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
    frames24(c, &camera, &size);
    floods(c, &camera, &mut renderer);
}

/// Failed full searches of the floor at its costliest thresholds, raw and through the app.
fn floods(c: &mut Criterion, camera: &CameraModel, renderer: &mut Renderer) {
    let pad = Pad::new(Kind::WhycodeOrig, &PadConfig::default()).expect("valid pad");
    let raw = frame_of(
        renderer,
        &pad,
        Point3::new(0.0, 4.0, 1.2),
        Point3::new(0.0, 8.0, 0.0),
    )
    .image;
    let params = PipelineParams::for_profile(LatencyProfile::Paper);
    let mut paper = image::GrayImage::new(1, 1);
    Pipeline::new(params, camera.clone())
        .deliver(&raw, &mut paper)
        .expect("the app's pipeline takes the frame");
    for (name, img) in [("raw", &raw), ("paper", &paper)] {
        let (w, h) = img.dimensions();
        let mut seg = Segmenter::new(w, h);
        let seg_params = SegmentParams::default();
        for (case, fraction) in [("speckle", 0.40), ("flooded", 0.99)] {
            let threshold = grey_below(img.as_raw(), fraction);
            let id = format!("segment/{name}-{w}x{h}/{case}");
            c.bench_function(&id, |b| {
                b.iter(|| {
                    let found = seg.search(img.as_raw(), None, threshold, None, &seg_params);
                    assert!(found.blob.is_none(), "{id}: the floor holds no marker");
                })
            });
        }
    }
}

/// The smallest threshold below which at least `fraction` of the pixels lie.
fn grey_below(grey: &[u8], fraction: f64) -> u16 {
    let mut counts = [0usize; 256];
    grey.iter().for_each(|&g| counts[g as usize] += 1);
    let wanted = (grey.len() as f64 * fraction) as usize;
    let mut below = 0;
    for (g, &n) in counts.iter().enumerate() {
        below += n;
        if below >= wanted {
            return g as u16 + 1;
        }
    }
    256
}

/// The 24 landing frames of the single-marker pad, dark floor first.
fn landing_frames(camera: &CameraModel, pad: &Pad) -> Vec<Frame> {
    let mut frames = Vec::with_capacity(FLOOR_GAINS.len() * LANDING_EYES.len());
    for floor_gain in FLOOR_GAINS {
        let options = RenderOptions {
            floor_gain,
            ..RenderOptions::default()
        };
        let mut renderer = Renderer::new(camera.clone(), options, 1);
        for [e, n, u] in LANDING_EYES {
            let eye = Point3::new(e, n, u);
            frames.push(frame_of(&mut renderer, pad, eye, Point3::origin()));
        }
    }
    frames
}

/// Writes the frames as binary PGM (`P5`) and, in `scene.txt`, what a driver of another
/// implementation needs: the marker's diameter in metres and the pinhole `fx fy cx cy` in pixels.
fn write_frames(dir: &Path, frames: &[Frame], camera: &CameraModel, pad: &Pad) {
    std::fs::create_dir_all(dir).expect("WHYCODE_FRAMES_DIR can be created");
    for (i, f) in frames.iter().enumerate() {
        let mut pgm = format!("P5\n{} {}\n255\n", f.image.width(), f.image.height()).into_bytes();
        pgm.extend_from_slice(f.image.as_raw());
        std::fs::write(dir.join(format!("frame_{i:02}.pgm")), pgm).expect("frame written");
    }
    let scene = format!(
        "{} {} {} {} {}\n",
        pad.markers()[0].size_m,
        camera.fx,
        camera.fy,
        camera.cx,
        camera.cy
    );
    std::fs::write(dir.join("scene.txt"), scene).expect("scene.txt written");
}

/// Mean time per frame over the 24 frames.
fn frames24(c: &mut Criterion, camera: &CameraModel, size: &str) {
    let kind = Kind::WhycodeOrig;
    let pad = Pad::new(kind, &PadConfig::default()).expect("valid pad");
    let frames = landing_frames(camera, &pad);
    if let Some(dir) = std::env::var_os("WHYCODE_FRAMES_DIR") {
        write_frames(Path::new(&dir), &frames, camera, &pad);
    }
    let mut out = Vec::with_capacity(8);
    let mut det = WhycodeDetector::new(kind, camera, pad.markers()).expect("builds");
    for (i, f) in frames.iter().enumerate() {
        det.reset();
        out.clear();
        det.detect(f, &mut out).expect("right size");
        assert_eq!(out.len(), 1, "landing frame {i} must be detected");
        out.clear();
        det.detect(f, &mut out).expect("right size");
        assert_eq!(out.len(), 1, "landing frame {i} must be tracked");
    }
    let id = format!("detect/{kind}/{size}/frames24");
    // Frame by frame, as a driver of the original measures it: each frame's searches back to back.
    c.bench_function(&format!("{id}/full"), |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for f in &frames {
                let started = Instant::now();
                for _ in 0..iters {
                    det.reset();
                    out.clear();
                    det.detect(f, &mut out).expect("right size");
                }
                total += started.elapsed();
            }
            total / frames.len() as u32
        })
    });
    c.bench_function(&format!("{id}/track"), |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for f in &frames {
                det.reset();
                out.clear();
                det.detect(f, &mut out).expect("right size");
                let started = Instant::now();
                for _ in 0..iters {
                    out.clear();
                    det.detect(f, &mut out).expect("right size");
                }
                total += started.elapsed();
            }
            total / frames.len() as u32
        })
    });
}

criterion_group!(benches, detect);
criterion_main!(benches);
