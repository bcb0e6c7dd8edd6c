//! `detect` through the real binary: rendered frames at known camera poses give back those poses,
//! and bad inputs are named without losing the good frames.

use std::path::{Path, PathBuf};

use fiducial_lander::camera::{CameraModel, Distortion};
use fiducial_lander::fiducial::Kind;
use fiducial_lander::pad::{Pad, PadConfig, PadPlacement};
use fiducial_lander::pose::frames::{level_from_world, wrap_pi};
use fiducial_lander::sim::render::{look_at, RenderOptions, Renderer};
use nalgebra::{Isometry3, Point3, Vector3};
use rand::rngs::StdRng;
use rand::SeedableRng;
use serde_json::Value;

use crate::binary;

/// The pose tests' pad position tolerance (src/pose/bundle.rs, five WhyCode members at 1.2 m),
/// here relative to distance: the views are 1.2 to 1.6 m away. Under the level-pad rule the level
/// axes come from the fitted orientation, so its error moves the position as well.
const POSITION_TOL_FRACTION: f64 = 0.02;
/// The pose tests' angle tolerance (src/pose/bundle.rs, `MULTI_ANGLE_TOL_RAD`): 2 deg.
const YAW_TOL_DEG: f64 = 2.0;

/// A small distorted camera (the fixture calibration's lens, scaled): quick to render, and a
/// model that only the calibration file can give the binary.
fn camera() -> CameraModel {
    CameraModel {
        width: 640,
        height: 480,
        fx: 460.0,
        fy: 461.0,
        cx: 321.5,
        cy: 238.0,
        distortion: Distortion {
            k1: -0.12,
            k2: 0.08,
            p1: 0.0009,
            p2: -0.0004,
            k3: -0.018,
        },
    }
}

/// The camera as a ROS calibration file.
fn calibration_yaml(c: &CameraModel) -> String {
    let d = &c.distortion;
    format!(
        "image_width: {}\nimage_height: {}\ncamera_name: render\n\
         camera_matrix:\n  rows: 3\n  cols: 3\n  data: [{}, 0, {}, 0, {}, {}, 0, 0, 1]\n\
         distortion_model: plumb_bob\n\
         distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [{}, {}, {}, {}, {}]\n",
        c.width, c.height, c.fx, c.cx, c.fy, c.cy, d.k1, d.k2, d.p1, d.p2, d.k3
    )
}

/// A scratch directory, emptied first.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fl-detect-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// What a frame's pad truly was: `FrameTruth`'s target and yaw, computed as the simulator does.
struct Truth {
    target_level_m: Vector3<f64>,
    pad_yaw_rad: f64,
}

/// The heading of a level camera: its view direction, or image up when looking straight down,
/// projected on the ground (the level-pad rule's forward).
fn heading_rad(world_from_cam: &Isometry3<f64>) -> f64 {
    let h = world_from_cam.rotation * (Vector3::z() - Vector3::y());
    h.x.atan2(h.y)
}

/// Camera eyes (east, north, up) and where they look, metres: straight down, and tilted from
/// the south and from the south-west.
const VIEWS: [([f64; 3], [f64; 3]); 3] = [
    ([0.10, -0.05, 1.3], [0.10, -0.05, 0.0]),
    ([0.0, -0.9, 1.2], [0.0, 0.0, 0.0]),
    ([-0.7, -0.5, 1.1], [0.05, 0.02, 0.0]),
];

/// Renders `VIEWS` of `kind`'s default pad, turned 30 deg, into `dir` as PNGs with the camera's
/// calibration beside them; the truth of each frame.
fn render_views(kind: Kind, dir: &Path) -> Vec<Truth> {
    let pad = Pad::new(kind, &PadConfig::default_for(kind)).expect("default pad");
    let placement = PadPlacement {
        centre_en_m: [0.0, 0.0],
        yaw_rad: 30f64.to_radians(),
    };
    let options = RenderOptions {
        noise_sd: 1.0,
        ..RenderOptions::default()
    };
    let mut renderer = Renderer::new(camera(), options, 5);
    let mut rng = StdRng::seed_from_u64(11);
    let mut img = image::GrayImage::new(1, 1);
    let mut truths = Vec::new();
    for (i, (eye, at)) in VIEWS.iter().enumerate() {
        let world_from_cam = look_at(&Point3::from(*eye), &Point3::from(*at));
        renderer.render(&world_from_cam, &pad, &placement, &mut rng, &mut img);
        img.save(dir.join(format!("view{i}.png"))).expect("png");
        let heading = heading_rad(&world_from_cam);
        let rel = placement.world_from_pad().translation.vector - world_from_cam.translation.vector;
        truths.push(Truth {
            target_level_m: level_from_world(heading, &rel),
            pad_yaw_rad: wrap_pi(placement.yaw_rad - heading),
        });
    }
    truths
}

/// Runs `detect` with `args`; (exit code, JSON lines, stderr).
fn detect(args: &[&str], inputs: &[&Path]) -> (Option<i32>, Vec<Value>, String) {
    let out = binary()
        .arg("detect")
        .args(args)
        .args(inputs)
        .output()
        .expect("runs");
    let lines = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    (
        out.status.code(),
        lines,
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn vec3(v: &Value) -> Vector3<f64> {
    let f = |i: usize| v[i].as_f64().expect("a number");
    Vector3::new(f(0), f(1), f(2))
}

/// Runs `detect` on the rendered views of `kind` and checks every pad against its truth; the
/// worst position (m) and yaw (deg) errors.
fn poses_come_back(kind: Kind) -> (f64, f64) {
    let dir = scratch(kind.name());
    let truths = render_views(kind, &dir);
    let calib = dir.join("render.yaml");
    std::fs::write(&calib, calibration_yaml(&camera())).expect("write");
    let calib = calib.display().to_string();
    let args = ["--marker", kind.name(), "--camera-calibration", &calib];
    let (code, lines, err) = detect(&args, &[&dir]);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(lines.len(), truths.len(), "{err}");
    let mut worst = (0.0_f64, 0.0_f64);
    for (i, (line, truth)) in lines.iter().zip(&truths).enumerate() {
        assert!(line["file"]
            .as_str()
            .expect("file")
            .ends_with(&format!("view{i}.png")));
        assert_eq!(
            (line["width"].as_u64(), line["height"].as_u64()),
            (Some(640), Some(480))
        );
        let pad = &line["pad"];
        assert!(pad.is_object(), "view {i}: no pad in {line}");
        let pos_err = (vec3(&pad["position_target_m"]) - truth.target_level_m).norm();
        let yaw = pad["yaw_deg"].as_f64().expect("yaw").to_radians();
        let yaw_err = wrap_pi(yaw - truth.pad_yaw_rad).abs().to_degrees();
        let dist = truth.target_level_m.norm();
        eprintln!(
            "{kind} view {i}: position error {pos_err:.4} m at {dist:.2} m, yaw {yaw_err:.3} deg"
        );
        assert!(
            pos_err < POSITION_TOL_FRACTION * dist,
            "view {i}: {pos_err} m"
        );
        assert!(yaw_err < YAW_TOL_DEG, "view {i}: {yaw_err} deg");
        worst = (worst.0.max(pos_err), worst.1.max(yaw_err));
    }
    let _ = std::fs::remove_dir_all(&dir);
    worst
}

#[test]
fn detect_gives_back_the_known_poses_of_rendered_apriltag_frames() {
    poses_come_back(Kind::AprilTag48h12);
}

#[test]
fn detect_gives_back_the_known_poses_of_rendered_whycode_frames() {
    poses_come_back(Kind::WhycodeOrig);
}

/// Two rendered AprilTag views and the calibration, in a fresh directory.
fn two_views(name: &str) -> (PathBuf, String) {
    let dir = scratch(name);
    render_views(Kind::AprilTag48h12, &dir);
    std::fs::remove_file(dir.join("view2.png")).expect("rendered");
    let calib = std::env::temp_dir().join(format!("fl-detect-{name}-{}.yaml", std::process::id()));
    std::fs::write(&calib, calibration_yaml(&camera())).expect("write");
    (dir, calib.display().to_string())
}

#[test]
fn an_undecodable_file_is_named_and_the_other_frames_still_print() {
    let (dir, calib) = two_views("broken");
    std::fs::write(dir.join("view1b.png"), b"\x89PNG\r\n\x1a\nnot an image").expect("write");
    let args = ["--marker", "apriltag-48h12", "--camera-calibration", &calib];
    let (code, lines, err) = detect(&args, &[&dir]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("view1b.png"), "{err}");
    let files: Vec<&str> = lines.iter().filter_map(|l| l["file"].as_str()).collect();
    assert_eq!(files.len(), 2, "{files:?}");
    assert!(files[0].ends_with("view0.png") && files[1].ends_with("view1.png"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_input_is_a_usage_error_naming_it() {
    let missing = std::env::temp_dir().join("fl-detect-nothing-here/frame.png");
    let (code, lines, err) = detect(&["--marker", "whycode"], &[&missing]);
    assert_eq!(code, Some(2), "{err}");
    assert!(lines.is_empty());
    assert!(err.contains(&missing.display().to_string()), "{err}");
}

#[test]
fn annotate_writes_one_png_per_frame_of_the_input_size() {
    let (dir, calib) = two_views("annotate");
    let out = dir.join("annotated");
    let out_arg = out.display().to_string();
    let args = [
        "--marker",
        "apriltag-48h12",
        "--camera-calibration",
        &calib,
        "--annotate",
        &out_arg,
    ];
    let (code, lines, err) = detect(&args, &[&dir.join("view0.png"), &dir.join("view1.png")]);
    assert_eq!((code, lines.len()), (Some(0), 2), "{err}");
    for name in ["view0.png", "view1.png"] {
        let img = image::open(out.join(name)).expect("annotated").into_rgb8();
        assert_eq!(img.dimensions(), (640, 480));
        // The outlines are drawn in colour on the grey frame.
        assert!(
            img.pixels().any(|p| p.0[0] != p.0[1]),
            "{name} has no drawing"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn without_a_calibration_a_warning_says_the_poses_are_guesses() {
    let (dir, _) = two_views("uncalibrated");
    let (code, lines, err) = detect(&["--marker", "apriltag-48h12"], &[&dir]);
    assert_eq!((code, lines.len()), (Some(0), 2), "{err}");
    assert!(err.contains("only as good as a calibration"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
