//! Detector tests on rendered frames (fiducials.md §13).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use super::*;
use crate::camera::CameraModel;
use crate::fiducial::PoseCandidate;
use crate::pad::whycode_art::{WhycodeArt, WhycodeBundleLayout};
use crate::pad::{Pad, PadConfig, PadPlacement};
use crate::sim::render::{RenderOptions, Renderer};
use crate::types::{Frame, Timestamp};

/// Samples per pixel along each axis in the test renders (anti-aliasing).
const SUPERSAMPLE: u32 = 3;

/// The simulator's renderer for the Spark camera with `noise_sd` grey levels of sensor noise.
fn renderer(noise_sd: f32) -> Renderer {
    let options = RenderOptions {
        supersample: SUPERSAMPLE,
        noise_sd,
        ..RenderOptions::default()
    };
    Renderer::new(CameraModel::spark(), options, 17)
}

/// Renders `pad` lying on the ground as seen by a camera at `cam_from_pad`.
fn view(
    renderer: &mut Renderer,
    pad: &Pad,
    cam_from_pad: &Isometry3<f64>,
    rng: &mut StdRng,
) -> Frame {
    let placement = PadPlacement::default();
    let world_from_cam = placement.world_from_pad() * cam_from_pad.inverse();
    let mut img = image::GrayImage::new(1, 1);
    renderer.render(&world_from_cam, pad, &placement, rng, &mut img);
    frame(img, 1)
}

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

fn frame(img: image::GrayImage, seq: u64) -> Frame {
    Frame {
        seq,
        capture_time: Timestamp::ZERO,
        image: img,
    }
}

/// `cam_from_marker` of a marker at `t`, tilted by `tilt_rad` about an image-plane axis at
/// `tilt_axis_rad`, and turned in its plane by `phi_rad` counter-clockwise on the page.
fn pose(t: Vector3<f64>, tilt_rad: f64, tilt_axis_rad: f64, phi_rad: f64) -> Isometry3<f64> {
    let axis =
        nalgebra::Unit::new_normalize(Vector3::new(tilt_axis_rad.cos(), tilt_axis_rad.sin(), 0.0));
    let r = UnitQuaternion::from_axis_angle(&axis, tilt_rad)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -phi_rad);
    Isometry3::from_parts(Translation3::from(t), r)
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
    let mut ren = renderer(ROUND_TRIP_NOISE);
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
                let truth = pose(
                    t,
                    tilt_deg.to_radians(),
                    axis.to_radians(),
                    phi.to_radians(),
                );
                let minor_px = camera.fx * d / dist * tilt_deg.to_radians().cos();
                let f = view(&mut ren, &pad, &truth, &mut rng);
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
    let truth = pose(Vector3::new(0.0, 0.0, 1.0), 0.0, 0.0, 0.0);
    let f = view(
        &mut renderer(0.0),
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

/// One seeded view of the ambiguity suite.
struct View {
    truth: Isometry3<f64>,
    seed: u64,
}

fn random_views(n: usize, seed: u64, dist_range: (f64, f64), tilt_deg: (f64, f64)) -> Vec<View> {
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
            View {
                truth: pose(t, tilt, axis, phi),
                seed: seed * 1000 + i as u64,
            }
        })
        .collect()
}

/// Grey noise of the ambiguity suite's frames, grey levels (a small camera's sensor noise).
const AMBIGUITY_NOISE: f32 = 4.0;
/// A chosen orientation this far from the truth, with the other candidate closer, is a wrong
/// pick (the task's definition).
const WRONG_PICK_RAD: f64 = 20.0 * std::f64::consts::PI / 180.0;

/// Wrong picks per variant over the seeded views: (wrong, detected).
fn wrong_picks(
    kind: Kind,
    views: &[View],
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
        let obs = if kind == Kind::WhycodeMulti {
            out.iter().find(|o| o.id == BUNDLE_ID)
        } else {
            out.first()
        };
        let Some(obs) = obs else { continue };
        detected += 1;
        let e = obs
            .pose_candidates
            .map(|c| c.rotation.angle_to(&v.truth.rotation));
        if e[0] > WRONG_PICK_RAD && e[1] < e[0] {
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
    let (mut ren, pad) = (renderer(AMBIGUITY_NOISE), single_pad(Kind::WhycodeOrig, 17));
    let frames: Vec<Frame> = views
        .iter()
        .map(|v| view(&mut ren, &pad, &v.truth, &mut StdRng::seed_from_u64(v.seed)))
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

/// The pad pose from five members at 1.2 m: a few millimetres and about a degree.
const BUNDLE_POSITION_TOL_M: f64 = 0.01;
const BUNDLE_ANGLE_TOL_RAD: f64 = 2.0 * std::f64::consts::PI / 180.0;

#[test]
fn multi_reports_members_repicked_and_the_pad_pose() {
    let camera = CameraModel::spark();
    let layout = WhycodeBundleLayout::bundle_for_pad_width(0.36).expect("valid");
    let specs = layout.markers();
    let mut det = WhycodeDetector::new(Kind::WhycodeMulti, &camera, &specs).expect("builds");
    let mut rng = StdRng::seed_from_u64(3);
    let truth = pose(Vector3::new(0.1, 0.05, 1.2), 35f64.to_radians(), 0.4, 1.1);
    let f = view(&mut renderer(2.0), &bundle_pad(), &truth, &mut rng);
    let mut out = Vec::new();
    det.detect(&f, &mut out).expect("right size");
    let mut ids: Vec<u32> = out.iter().map(|o| o.id).collect();
    assert_eq!(ids.pop(), Some(BUNDLE_ID), "the pad observation comes last");
    ids.sort_unstable();
    assert_eq!(ids, [1, 2, 5, 6, 7]);
    let pad = out.last().expect("pad observation");
    assert_eq!(pad.quality, 5.0);
    let c = &pad.pose_candidates[0];
    assert!((c.translation_m - truth.translation.vector).norm() < BUNDLE_POSITION_TOL_M);
    assert!(c.rotation.angle_to(&truth.rotation) < BUNDLE_ANGLE_TOL_RAD);
    let origin_px = camera.project(&truth.translation.vector).expect("in front");
    assert!((pad.image_points[0] - origin_px).norm() < 2.0);
    // W1: every member's first candidate is the one whose normal is closer to the pad's.
    let pad_normal = c.rotation * Vector3::z();
    for m in &out[..5] {
        let [a, b] = m
            .pose_candidates
            .map(|p| (p.rotation * Vector3::z()).dot(&pad_normal));
        assert!(
            a >= b,
            "member {} kept the candidate farther from the pad normal",
            m.id
        );
        assert!(m.pose_candidates[0].score <= m.pose_candidates[1].score);
        let spec = specs.iter().find(|s| s.id == m.id).expect("pad member");
        assert_eq!(m.size_m, spec.size_m);
    }
    // Tracking: the same frame again is found from the last positions.
    out.clear();
    det.detect(&f, &mut out).expect("right size");
    assert_eq!(out.len(), 6);
}

#[test]
fn multi_repick_overrides_a_wrong_member_choice() {
    // Over views where some member's own arclength choice is wrong, the re-pick must fix it in
    // the published member observation (the original lost it on a copy, W1).
    let camera = CameraModel::spark();
    let layout = WhycodeBundleLayout::bundle_for_pad_width(0.36).expect("valid");
    let specs = layout.markers();
    let mut multi = WhycodeDetector::new(Kind::WhycodeMulti, &camera, &specs).expect("builds");
    let mut orig = WhycodeDetector::new(Kind::WhycodeOrig, &camera, &specs).expect("builds");
    let views = random_views(30, 9, (1.0, 2.5), (15.0, 45.0));
    let (mut ren, pad) = (renderer(AMBIGUITY_NOISE), bundle_pad());
    let (mut fixed, mut members_checked) = (0, 0);
    let (mut out_m, mut out_o) = (Vec::new(), Vec::new());
    for v in &views {
        let mut rng = StdRng::seed_from_u64(v.seed);
        let f = view(&mut ren, &pad, &v.truth, &mut rng);
        multi.reset();
        orig.reset();
        out_m.clear();
        out_o.clear();
        multi.detect(&f, &mut out_m).expect("right size");
        orig.detect(&f, &mut out_o).expect("right size");
        for m in out_m.iter().filter(|o| o.id != BUNDLE_ID) {
            let Some(o) = out_o.iter().find(|o| o.id == m.id) else {
                continue;
            };
            members_checked += 1;
            let err = |c: &PoseCandidate| c.rotation.angle_to(&v.truth.rotation);
            let own_wrong = err(&o.pose_candidates[0]) > err(&o.pose_candidates[1]);
            let multi_right = err(&m.pose_candidates[0]) <= err(&m.pose_candidates[1]);
            if own_wrong && multi_right {
                fixed += 1;
            }
        }
    }
    eprintln!("multi re-pick fixed {fixed} of {members_checked} member observations");
    assert!(members_checked >= 100, "{members_checked}");
    assert!(fixed > 0, "no member's own choice was corrected");
}

/// Views in the Multi ambiguity suite.
const MULTI_VIEWS: usize = 40;
/// Pinned wrong-pick rate of the pad pose over the Multi suite, as measured: 0 of 40 (the
/// paper's flight discontinuity rate for Multi was 0.064).
const PINNED_WRONG_RATE_MULTI: f64 = 0.0;

#[test]
fn ambiguity_rate_of_the_bundle() {
    let layout = WhycodeBundleLayout::bundle_for_pad_width(0.36).expect("valid");
    let specs = layout.markers();
    let views = random_views(MULTI_VIEWS, 43, (0.8, 2.5), (10.0, 60.0));
    let (mut ren, pad) = (renderer(AMBIGUITY_NOISE), bundle_pad());
    let frames: Vec<Frame> = views
        .iter()
        .map(|v| view(&mut ren, &pad, &v.truth, &mut StdRng::seed_from_u64(v.seed)))
        .collect();
    let (wrong, det) = wrong_picks(Kind::WhycodeMulti, &views, &frames, &specs);
    eprintln!("ambiguity multi: ({wrong}, {det}) of {MULTI_VIEWS}");
    assert!(
        det as f64 >= MIN_DETECTED_FRACTION * MULTI_VIEWS as f64,
        "{det}"
    );
    let rate = wrong as f64 / det as f64;
    assert!(
        rate <= PINNED_WRONG_RATE_MULTI + RATE_EPS,
        "{wrong} wrong of {det}"
    );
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
    let disc = frame(disc, 1);
    for (name, f) in [("blank", frame(blank, 1)), ("black disc", disc)] {
        for (kind, out) in detect_all(&f, &art) {
            assert!(out.is_empty(), "{name}, {kind}: {out:?}");
        }
    }
    // A marker of another id (in neither pad): not reported.
    let truth = pose(Vector3::new(0.1, 0.0, 1.5), 0.4, 0.2, 0.3);
    let f = view(
        &mut renderer(2.0),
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
    let truth = pose(Vector3::new(0.0, 0.0, 1.2), 0.5, 1.0, 0.7);
    let (mut ren, pad) = (renderer(2.0), single_pad(Kind::WhycodeOrig, 17));
    let mut occluded = view(&mut ren, &pad, &truth, &mut rng);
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
            let truth = pose(t, 0.4, 0.3, 0.2);
            let f = view(&mut ren, &pad, &truth, &mut rng);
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
    let small = frame(image::GrayImage::new(640, 480), 9);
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
    let (mut ren, pad) = (renderer(2.0), single_pad(Kind::WhycodeEllipse, 30));
    let mut out = Vec::new();
    for step in 0..8 {
        let s = step as f64;
        let truth = pose(
            Vector3::new(-0.2 + 0.05 * s, 0.1 - 0.02 * s, 1.5),
            0.5,
            0.8,
            0.1 * s,
        );
        let f = view(&mut ren, &pad, &truth, &mut rng);
        out.clear();
        det.detect(&f, &mut out).expect("right size");
        assert_eq!(out.len(), 1, "step {step}");
        let err = (out[0].pose_candidates[0].translation_m - truth.translation.vector).norm();
        assert!(err < POSITION_TOL_FRACTION * 1.5, "step {step}: {err}");
        assert!(det.slots[0].valid, "tracked after step {step}");
    }
}
