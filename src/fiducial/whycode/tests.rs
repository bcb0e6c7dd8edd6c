//! Detector tests on rendered frames (fiducials.md §13).

use nalgebra::{UnitQuaternion, Vector2, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use super::*;
use crate::camera::CameraModel;
use crate::geometry::candidate_is_wrong;
use crate::pad::whycode_art::{WhycodeArt, WhycodeBundleLayout};
use crate::pad::{Pad, PadConfig};
use crate::test_support::views::{
    frame_of, marker_pose, random_views, render_view, spark_renderer, SeededView,
};
use crate::types::Frame;

/// The single-marker pad of `id` at the default width.
fn single_pad(kind: Kind, id: u32) -> Pad {
    let config = PadConfig {
        member_ids: vec![id],
        ..PadConfig::default()
    };
    Pad::new(kind, &config).expect("valid pad")
}

fn bundle_pad() -> Pad {
    Pad::new(Kind::WhycodeMulti, &PadConfig::default()).expect("valid pad")
}

/// In-plane angle of `est` relative to `truth` about the true normal, radians.
fn yaw_error(truth: &UnitQuaternion<f64>, est: &UnitQuaternion<f64>) -> f64 {
    let (xt, n) = (truth * Vector3::x(), truth * Vector3::z());
    let xe = est * Vector3::x();
    xt.cross(&xe).dot(&n).atan2(xt.dot(&xe))
}

fn normal_error(truth: &UnitQuaternion<f64>, est: &UnitQuaternion<f64>) -> f64 {
    let (a, b) = (truth * Vector3::z(), est * Vector3::z());
    a.dot(&b).clamp(-1.0, 1.0).acos()
}

fn spec_for(art: &WhycodeArt) -> MarkerSpec {
    art.spec(Vector2::zeros())
}

/// The single pad's marker diameter, metres (a 0.36 m pad).
fn pad_diameter_m() -> f64 {
    WhycodeArt::single_for_pad_width(0.36)
        .expect("valid width")
        .diameter_m()
}

/// The decoded in-plane angle is quantised by the 720 ring samples (0.5°) and the phase
/// truncation (up to one more sample), plus the affine approximation of perspective at close
/// range and steep tilt.
const YAW_TOL_RAD: f64 = 1.5 * std::f64::consts::PI / 180.0;
/// At tilts of at least [`NORMAL_CHECK_MIN_TILT_DEG`], a candidate's normal is within this of
/// the truth (§13.1: 2°): the moments of an anti-aliased disc of tens of pixels give its axes to
/// a fraction of a pixel. Nearer fronto-parallel the normal is ill-conditioned (a 0.2 px axis
/// error at 30 px is 8° of tilt), so it is not checked there.
const NORMAL_TOL_RAD: f64 = 2.0 * std::f64::consts::PI / 180.0;
/// Tilt from which the normal is checked, degrees (§13.1).
const NORMAL_CHECK_MIN_TILT_DEG: f64 = 25.0;
/// The candidate's centre is within this fraction of the distance of the truth.
const POSITION_TOL_FRACTION: f64 = 0.02;
/// Renders whose image minor axis (outer diameter) is below this are too small to decode 16
/// half-cells on the ring (about 1.5 px per half-cell on the minor axis) and are not expected to
/// decode.
const MIN_DECODABLE_MINOR_PX: f64 = 24.0;
/// Grey noise of the render-round-trip frames, grey levels (a clean sensor).
const ROUND_TRIP_NOISE: f32 = 2.0;

#[test]
fn render_round_trips_decode_id_yaw_and_pose() {
    let camera = CameraModel::spark();
    let d = pad_diameter_m();
    let mut rng = StdRng::seed_from_u64(7);
    let mut ren = spark_renderer(ROUND_TRIP_NOISE);
    let ids = [1u32, 5, 17, 30];
    let distances: [f64; 5] = [0.5, 1.0, 2.0, 3.5, 5.0];
    let tilts_deg: [f64; 5] = [0.0, 15.0, 30.0, 45.0, 60.0];
    let mut checked = 0;
    let mut failures = Vec::new();
    for (k, &id) in ids.iter().enumerate() {
        let art = WhycodeArt::new(id, 8, d).expect("valid id");
        let pad = single_pad(Kind::WhycodeOrig, id);
        let mut det =
            WhycodeDetector::new(Kind::WhycodeOrig, &camera, &[spec_for(&art)]).expect("builds");
        for (i, &dist) in distances.iter().enumerate() {
            for (j, &tilt_deg) in tilts_deg.iter().enumerate() {
                let phi = ((k * 37 + i * 71 + j * 113) % 360) as f64;
                let axis = ((k * 53 + i * 29 + j * 97) % 180) as f64;
                let off = 0.15 * dist * ((i + j) as f64 * 0.7).sin();
                let t = Vector3::new(off, -0.5 * off, dist);
                let truth = marker_pose(
                    t,
                    tilt_deg.to_radians(),
                    axis.to_radians(),
                    phi.to_radians(),
                );
                let minor_px = camera.fx * d / dist * tilt_deg.to_radians().cos();
                let f = render_view(&mut ren, &pad, &truth, &mut rng);
                let mut out = Vec::new();
                det.reset();
                det.detect(&f, &mut out).expect("right size");
                if minor_px < MIN_DECODABLE_MINOR_PX {
                    // Not expected to decode; if anything is reported it must be right.
                    assert!(out.iter().all(|o| o.id == id));
                    continue;
                }
                checked += 1;
                let case = format!("id {id} d {dist} tilt {tilt_deg} phi {phi} axis {axis}");
                let Some(obs) = out.first() else {
                    failures.push(format!("{case}: not detected"));
                    continue;
                };
                if obs.id != id || out.len() != 1 {
                    failures.push(format!(
                        "{case}: ids {:?}",
                        out.iter().map(|o| o.id).collect::<Vec<_>>()
                    ));
                    continue;
                }
                let best = obs
                    .pose_candidates
                    .iter()
                    .map(|c| normal_error(&truth.rotation, &c.rotation))
                    .fold(f64::INFINITY, f64::min);
                let yaw = yaw_error(&truth.rotation, &obs.pose_candidates[0].rotation);
                let pos = obs
                    .pose_candidates
                    .iter()
                    .map(|c| (c.translation_m - t).norm())
                    .fold(f64::INFINITY, f64::min);
                if (tilt_deg >= NORMAL_CHECK_MIN_TILT_DEG && best > NORMAL_TOL_RAD)
                    || yaw.abs() > YAW_TOL_RAD
                    || pos > POSITION_TOL_FRACTION * dist
                {
                    failures.push(format!(
                        "{case}: normal {:.2} deg, yaw {:.2} deg, position {:.4} m",
                        best.to_degrees(),
                        yaw.to_degrees(),
                        pos
                    ));
                }
            }
        }
    }
    assert!(checked >= 80, "only {checked} decodable views");
    assert!(
        failures.is_empty(),
        "{} of {checked} failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// An upright fronto-parallel marker with α = 0 at 1 m (155 px across) gives R ≈ I to within
/// the yaw quantisation and the near-fronto-parallel normal's conditioning.
const IDENTITY_TOL_RAD: f64 = 2.0 * std::f64::consts::PI / 180.0;

#[test]
fn upright_fronto_parallel_marker_gives_identity() {
    let camera = CameraModel::spark();
    let art = WhycodeArt::new(17, 8, pad_diameter_m()).expect("valid id");
    let mut rng = StdRng::seed_from_u64(1);
    let truth = marker_pose(Vector3::new(0.0, 0.0, 1.0), 0.0, 0.0, 0.0);
    let f = render_view(
        &mut spark_renderer(0.0),
        &single_pad(Kind::WhycodeOrig, 17),
        &truth,
        &mut rng,
    );
    for kind in [Kind::WhycodeOrig, Kind::WhycodeEllipse] {
        let mut det = WhycodeDetector::new(kind, &camera, &[spec_for(&art)]).expect("builds");
        let mut out = Vec::new();
        det.detect(&f, &mut out).expect("right size");
        assert_eq!(out.len(), 1, "{kind}");
        for c in &out[0].pose_candidates {
            assert!(
                c.rotation.angle() < IDENTITY_TOL_RAD,
                "{kind}: {}",
                c.rotation.angle()
            );
        }
        // The ellipse centre is at the principal point, and the points are the disc's axes.
        let p = out[0].image_points;
        assert!((p[0] - nalgebra::Point2::new(camera.cx, camera.cy)).norm() < 0.5);
        let r_px = camera.fx * art.diameter_m() / 2.0;
        assert!(((p[1] - p[2]).norm() / 2.0 - r_px).abs() < 1.0);
        assert!(((p[3] - p[0]).norm() - r_px).abs() < 1.0);
        assert!((out[0].size_m - art.diameter_m()).abs() < 1e-12);
        assert!(out[0].quality > 0.7, "{}", out[0].quality);
    }
}

/// Grey noise of the ambiguity suite's frames, grey levels (a small camera's sensor noise).
const AMBIGUITY_NOISE: f32 = 4.0;
/// Wrong picks (method.md §5, [`candidate_is_wrong`]) per variant over the seeded views:
/// (wrong, detected).
fn wrong_picks(
    kind: Kind,
    views: &[SeededView],
    frames: &[Frame],
    specs: &[MarkerSpec],
) -> (usize, usize) {
    let camera = CameraModel::spark();
    let mut det = WhycodeDetector::new(kind, &camera, specs).expect("builds");
    let (mut wrong, mut detected) = (0, 0);
    let mut out = Vec::new();
    for (v, f) in views.iter().zip(frames) {
        det.reset();
        out.clear();
        det.detect(f, &mut out).expect("right size");
        let Some(obs) = out.first() else { continue };
        detected += 1;
        let [chosen, other] = obs.pose_candidates.map(|c| c.normal());
        if candidate_is_wrong(&chosen, &other, &(v.truth.rotation * Vector3::z())) {
            wrong += 1;
        }
    }
    (wrong, detected)
}

/// Views in the single-marker ambiguity suite.
const SINGLE_VIEWS: usize = 100;
/// Pinned wrong-pick rates (wrong picks per detected view) over the suite, as measured with this
/// code: orig 0 of 99, Ellipse 1 of 99. A change that makes a rule pick wrong more often fails
/// here. The paper's flight discontinuity rates were 0.056 (orig) and 0.014 (Ellipse).
const PINNED_WRONG_RATE_ORIG: f64 = 0.0;
const PINNED_WRONG_RATE_ELLIPSE: f64 = 1.0 / 99.0;
/// Slack for comparing rates computed from integer counts.
const RATE_EPS: f64 = 1e-9;
/// Most views must be detected: the suite is at 1–6 m (26–155 px across) and 10–60° tilt.
const MIN_DETECTED_FRACTION: f64 = 0.95;

#[test]
fn ambiguity_rates_of_the_single_marker_rules() {
    let art = WhycodeArt::new(17, 8, pad_diameter_m()).expect("valid id");
    let views = random_views(SINGLE_VIEWS, 42, (1.0, 6.0), (10.0, 60.0));
    let (mut ren, pad) = (
        spark_renderer(AMBIGUITY_NOISE),
        single_pad(Kind::WhycodeOrig, 17),
    );
    let frames: Vec<Frame> = views
        .iter()
        .map(|v| render_view(&mut ren, &pad, &v.truth, &mut StdRng::seed_from_u64(v.seed)))
        .collect();
    let specs = [spec_for(&art)];
    let orig = wrong_picks(Kind::WhycodeOrig, &views, &frames, &specs);
    let ellipse = wrong_picks(Kind::WhycodeEllipse, &views, &frames, &specs);
    eprintln!("ambiguity single: orig {orig:?}, ellipse {ellipse:?} of {SINGLE_VIEWS}");
    for (name, (wrong, det), pinned) in [
        ("orig", orig, PINNED_WRONG_RATE_ORIG),
        ("ellipse", ellipse, PINNED_WRONG_RATE_ELLIPSE),
    ] {
        assert!(
            det as f64 >= MIN_DETECTED_FRACTION * SINGLE_VIEWS as f64,
            "{name}: {det}"
        );
        let rate = wrong as f64 / det as f64;
        assert!(
            rate <= pinned + RATE_EPS,
            "{name}: {wrong} wrong picks of {det}, pinned {pinned}"
        );
    }
}

#[test]
fn multi_reports_only_its_members() {
    // The pad pose is the pose stage's (pose::bundle); the detector reports real markers only,
    // each with its own arclength choice, as WhyCode Orig would.
    let camera = CameraModel::spark();
    let layout = WhycodeBundleLayout::bundle_for_pad_width(0.36).expect("valid");
    let specs = layout.markers();
    let mut multi = WhycodeDetector::new(Kind::WhycodeMulti, &camera, &specs).expect("builds");
    let mut orig = WhycodeDetector::new(Kind::WhycodeOrig, &camera, &specs).expect("builds");
    let mut rng = StdRng::seed_from_u64(3);
    let truth = marker_pose(Vector3::new(0.1, 0.05, 1.2), 35f64.to_radians(), 0.4, 1.1);
    let f = render_view(&mut spark_renderer(2.0), &bundle_pad(), &truth, &mut rng);
    let (mut out, mut out_orig) = (Vec::new(), Vec::new());
    multi.detect(&f, &mut out).expect("right size");
    orig.detect(&f, &mut out_orig).expect("right size");
    let mut ids: Vec<u32> = out.iter().map(|o| o.id).collect();
    ids.sort_unstable();
    assert_eq!(ids, [1, 2, 5, 6, 7]);
    assert_eq!(out, out_orig, "Multi's members are Orig's observations");
    for m in &out {
        assert_eq!(m.shape, MarkerShape::Circle);
        let spec = specs.iter().find(|s| s.id == m.id).expect("pad member");
        assert_eq!(m.size_m, spec.size_m);
    }
    // Tracking: the same frame again is found from the last positions.
    out.clear();
    multi.detect(&f, &mut out).expect("right size");
    assert_eq!(out.len(), 5);
}

fn all_kinds() -> [Kind; 3] {
    [Kind::WhycodeOrig, Kind::WhycodeEllipse, Kind::WhycodeMulti]
}

/// Runs every variant on `f` for a pad of the single marker id 17 (orig, Ellipse) or the bundle
/// (Multi), checking that the frame is untouched; returns the observations per variant.
fn detect_all(f: &Frame, single: &WhycodeArt) -> Vec<(Kind, Vec<MarkerObservation>)> {
    let camera = CameraModel::spark();
    let bundle = WhycodeBundleLayout::bundle_for_pad_width(0.36)
        .expect("valid")
        .markers();
    let before = f.image.as_raw().clone();
    let mut res = Vec::new();
    for kind in all_kinds() {
        let specs = if kind == Kind::WhycodeMulti {
            bundle.clone()
        } else {
            vec![spec_for(single)]
        };
        let mut det = WhycodeDetector::new(kind, &camera, &specs).expect("builds");
        let mut out = Vec::new();
        // Twice: a full search, then tracking (or a search again).
        det.detect(f, &mut out).expect("right size");
        det.detect(f, &mut out).expect("right size");
        assert_eq!(f.image.as_raw(), &before, "{kind} wrote into the frame");
        res.push((kind, out));
    }
    res
}

#[test]
fn negative_cases_give_no_false_detection() {
    let camera = CameraModel::spark();
    let art = WhycodeArt::new(17, 8, pad_diameter_m()).expect("valid id");
    let mut rng = StdRng::seed_from_u64(11);
    // Blank paper with noise.
    let mut blank = image::GrayImage::from_pixel(camera.width, camera.height, image::Luma([200]));
    for p in blank.pixels_mut() {
        p.0[0] = 200u8.saturating_add(rng.random_range(0..20));
    }
    // A plain black disc on paper, drawn in the image with a one-pixel soft edge.
    let mut disc = image::GrayImage::from_pixel(camera.width, camera.height, image::Luma([215]));
    for (x, y, p) in disc.enumerate_pixels_mut() {
        let r = ((x as f64 - 400.0).powi(2) + (y as f64 - 300.0).powi(2)).sqrt();
        let ink = (80.0 - r + 0.5).clamp(0.0, 1.0);
        p.0[0] = (215.0 - ink * 200.0 + rng.random_range(-3.0..3.0)) as u8;
    }
    let disc = frame_of(disc, 1);
    for (name, f) in [("blank", frame_of(blank, 1)), ("black disc", disc)] {
        for (kind, out) in detect_all(&f, &art) {
            assert!(out.is_empty(), "{name}, {kind}: {out:?}");
        }
    }
    // A marker of another id (in neither pad): not reported.
    let truth = marker_pose(Vector3::new(0.1, 0.0, 1.5), 0.4, 0.2, 0.3);
    let f = render_view(
        &mut spark_renderer(2.0),
        &single_pad(Kind::WhycodeOrig, 12),
        &truth,
        &mut rng,
    );
    for (kind, out) in detect_all(&f, &art) {
        assert!(out.is_empty(), "foreign, {kind}: {out:?}");
    }
}

#[test]
fn occluded_and_border_cut_markers_do_not_panic_or_lie() {
    let camera = CameraModel::spark();
    let art = WhycodeArt::new(17, 8, pad_diameter_m()).expect("valid id");
    let mut rng = StdRng::seed_from_u64(12);
    let truth = marker_pose(Vector3::new(0.0, 0.0, 1.2), 0.5, 1.0, 0.7);
    let (mut ren, pad) = (spark_renderer(2.0), single_pad(Kind::WhycodeOrig, 17));
    let mut occluded = render_view(&mut ren, &pad, &truth, &mut rng);
    // A dark bar over a third of the marker.
    let c = camera.project(&truth.translation.vector).expect("in front");
    for y in 0..camera.height {
        for x in (c.x as u32).saturating_sub(20)..(c.x as u32 + 60).min(camera.width) {
            occluded.image.put_pixel(x, y, image::Luma([30]));
        }
    }
    let mut cases = vec![("occluded", occluded, truth)];
    // Markers cut by each border, by a little and by half.
    let half_w = (camera.width as f64 / 2.0) / camera.fx * 1.2;
    let half_h = (camera.height as f64 / 2.0) / camera.fy * 1.2;
    for &(sx, sy) in &[(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (1.0, 1.0)] {
        for &inset in &[0.0, 0.08] {
            let t = Vector3::new(sx * (half_w - inset), sy * (half_h - inset), 1.2);
            let truth = marker_pose(t, 0.4, 0.3, 0.2);
            let f = render_view(&mut ren, &pad, &truth, &mut rng);
            cases.push(("border", f, truth));
        }
    }
    let mut reported = 0;
    for (name, f, truth) in &cases {
        for (kind, out) in detect_all(f, &art) {
            for o in &out {
                if kind == Kind::WhycodeMulti {
                    // The bundle's members are other ids: nothing of id 17 is on that pad.
                    panic!("{name}, {kind}: {o:?}");
                }
                assert_eq!(o.id, 17, "{name}, {kind}");
                let err = (o.pose_candidates[0].translation_m - truth.translation.vector).norm();
                assert!(err < PARTIAL_POSITION_TOL_M, "{name}, {kind}: {err} m off");
                reported += 1;
            }
        }
    }
    eprintln!(
        "partial markers: {reported} observations reported over {} cases",
        cases.len()
    );
}

/// A partly visible marker that still passes every test must be where the marker is: the
/// circularity test (2 %) bounds how far a cut disc's moments can move.
const PARTIAL_POSITION_TOL_M: f64 = 0.05;

#[test]
fn wrong_frame_size_and_bad_pads_are_errors() {
    let camera = CameraModel::spark();
    let art = WhycodeArt::new(17, 8, pad_diameter_m()).expect("valid id");
    let mut det = WhycodeDetector::new(Kind::WhycodeOrig, &camera, &[spec_for(&art)]).expect("ok");
    let small = frame_of(image::GrayImage::new(640, 480), 9);
    let mut out = Vec::new();
    let e = det.detect(&small, &mut out).expect_err("wrong size");
    assert!(
        matches!(
            e,
            DetectError::FrameSize {
                seq: 9,
                got_w: 640,
                ..
            }
        ),
        "{e}"
    );
    let spec = |id, size_m| MarkerSpec {
        id,
        size_m,
        offset_m: Vector2::zeros(),
    };
    let bad: [(Kind, Vec<MarkerSpec>); 6] = [
        (Kind::WhycodeOrig, vec![]),
        (Kind::WhycodeOrig, vec![spec(31, 0.1)]),
        (Kind::WhycodeOrig, vec![spec(0, 0.1)]),
        (Kind::WhycodeOrig, vec![spec(3, 0.1), spec(3, 0.1)]),
        (Kind::WhycodeEllipse, vec![spec(3, -0.1)]),
        (Kind::WhycodeMulti, vec![spec(1, 0.1), spec(2, 0.1)]),
    ];
    for (kind, specs) in bad {
        assert!(
            WhycodeDetector::new(kind, &camera, &specs).is_err(),
            "{kind} {specs:?}"
        );
    }
    let cfg = WhycodeConfig {
        id_samples: 360,
        ..WhycodeConfig::default()
    };
    let e = WhycodeDetector::with_config(Kind::WhycodeOrig, &camera, &[spec(1, 0.1)], cfg);
    assert!(e.is_err());
    assert!(WhycodeDetector::new(Kind::AprilTag48h12, &camera, &[spec(1, 0.1)]).is_err());
    // The registry builds all three.
    for kind in all_kinds() {
        let specs = WhycodeBundleLayout::bundle_for_pad_width(0.36)
            .expect("valid")
            .markers();
        let d = crate::fiducial::build(kind, &camera, &specs).expect("builds");
        assert_eq!(d.kind(), kind);
    }
}

#[test]
fn tracking_follows_a_moving_marker() {
    let camera = CameraModel::spark();
    let art = WhycodeArt::new(30, 8, pad_diameter_m()).expect("valid id");
    let mut det =
        WhycodeDetector::new(Kind::WhycodeEllipse, &camera, &[spec_for(&art)]).expect("ok");
    let mut rng = StdRng::seed_from_u64(5);
    let (mut ren, pad) = (spark_renderer(2.0), single_pad(Kind::WhycodeEllipse, 30));
    let mut out = Vec::new();
    for step in 0..8 {
        let s = step as f64;
        let truth = marker_pose(
            Vector3::new(-0.2 + 0.05 * s, 0.1 - 0.02 * s, 1.5),
            0.5,
            0.8,
            0.1 * s,
        );
        let f = render_view(&mut ren, &pad, &truth, &mut rng);
        out.clear();
        det.detect(&f, &mut out).expect("right size");
        assert_eq!(out.len(), 1, "step {step}");
        let err = (out[0].pose_candidates[0].translation_m - truth.translation.vector).norm();
        assert!(err < POSITION_TOL_FRACTION * 1.5, "step {step}: {err}");
        assert!(det.slots[0].valid, "tracked after step {step}");
    }
}

/// The simulator's darkest and brightest floors (`sim::pipeline::FLOOR_GAIN_RANGE`) and the
/// default one.
const FLOOR_GAINS: [f32; 3] = [0.6, 1.0, 1.4];

/// Issue 13: the first full search of a frame starts at its histogram's threshold, below the
/// floor's grey whether the floor is dark or bright, and finds the marker there (one detect
/// call after a reset makes a single search for a single-marker pad: a miss would end it).
#[test]
fn issue_13_histogram_threshold_finds_the_marker_on_dark_and_bright_floors() {
    use crate::sim::ground::GROUND_MEAN_REFLECTANCE;
    use crate::sim::render::{RenderOptions, Renderer};
    let camera = CameraModel::spark();
    let art = WhycodeArt::new(17, 8, pad_diameter_m()).expect("valid id");
    let pad = single_pad(Kind::WhycodeOrig, 17);
    let mut rng = StdRng::seed_from_u64(13);
    for floor_gain in FLOOR_GAINS {
        let options = RenderOptions {
            floor_gain,
            ..RenderOptions::default()
        };
        let floor_grey = options.exposure * GROUND_MEAN_REFLECTANCE * floor_gain;
        let mut ren = Renderer::new(camera.clone(), options, 17);
        let mut det =
            WhycodeDetector::new(Kind::WhycodeOrig, &camera, &[spec_for(&art)]).expect("builds");
        for (dist, tilt_deg) in [(1.0, 10.0), (2.0, 40.0), (3.5, 20.0)] {
            let t = Vector3::new(0.1 * dist, -0.05 * dist, dist);
            let truth = marker_pose(t, f64::to_radians(tilt_deg), 0.7, 0.3);
            let f = render_view(&mut ren, &pad, &truth, &mut rng);
            let case = format!("floor gain {floor_gain}, {dist} m, {tilt_deg} deg");
            det.reset();
            let mut out = Vec::new();
            det.detect(&f, &mut out).expect("right size");
            assert_eq!(
                out.len(),
                1,
                "{case}: not found at the histogram's threshold"
            );
            assert_eq!(out[0].id, 17, "{case}");
            let pos = out[0].pose_candidates[0].translation_m - t;
            assert!(pos.norm() < POSITION_TOL_FRACTION * dist, "{case}: {pos}");
            // It was the histogram's threshold, and it lay below the floor's grey.
            let start = det.frame_start_threshold.expect("a full search ran");
            assert!(
                (start as f32) < floor_grey - 15.0,
                "{case}: threshold {start} vs floor {floor_grey}"
            );
        }
    }
}

/// Issue 13: a flooded frame (the marker lost over a floor of one dark grey) leaves its labels
/// behind in the segmenter; the next frames' detections must equal a fresh detector's.
#[test]
fn issue_13_labels_do_not_leak_between_frames() {
    let camera = CameraModel::spark();
    let art = WhycodeArt::new(5, 8, pad_diameter_m()).expect("valid id");
    let pad = single_pad(Kind::WhycodeOrig, 5);
    let mut rng = StdRng::seed_from_u64(31);
    let mut ren = spark_renderer(2.0);
    let truth = marker_pose(Vector3::new(0.05, 0.02, 1.2), 0.4, 0.2, 0.9);
    let seen = render_view(&mut ren, &pad, &truth, &mut rng);
    let grey_floor = frame_of(
        image::GrayImage::from_pixel(camera.width, camera.height, image::Luma([40])),
        2,
    );
    let fresh_obs = |f: &Frame| {
        let mut det =
            WhycodeDetector::new(Kind::WhycodeOrig, &camera, &[spec_for(&art)]).expect("builds");
        let mut out = Vec::new();
        det.detect(f, &mut out).expect("right size");
        out
    };
    let expected = fresh_obs(&seen);
    assert_eq!(expected.len(), 1);
    let mut det =
        WhycodeDetector::new(Kind::WhycodeOrig, &camera, &[spec_for(&art)]).expect("builds");
    for round in 0..3 {
        let mut out = Vec::new();
        // Lost: the grey frame floods at every threshold above 40.
        for _ in 0..3 {
            out.clear();
            det.detect(&grey_floor, &mut out).expect("right size");
            assert!(out.is_empty());
        }
        det.reset();
        out.clear();
        det.detect(&seen, &mut out).expect("right size");
        assert_eq!(out.len(), 1, "round {round}");
        assert_eq!(
            out[0].image_points, expected[0].image_points,
            "round {round}"
        );
        assert_eq!(out[0].id, expected[0].id);
    }
}
