//! The command line as a user meets it: refusals with the valid choices, bad config files.

use crate::{binary, fly_mavlink_connecting, temp_file};

#[test]
fn unknown_marker_is_refused_with_the_valid_list() {
    let out = binary()
        .args(["fly", "--marker", "qr-code"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("qr-code") && err.contains("apriltag-48h12"),
        "{err}"
    );
}

#[test]
fn unknown_backend_is_refused_with_the_valid_list() {
    let out = binary()
        .args(["fly", "--backend", "px5"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("px5") && err.contains("sim"), "{err}");
}

#[test]
fn a_typo_in_the_config_file_is_an_error_naming_it() {
    let path = temp_file("cfg", "control.toml", "[control]\nplanar_gain_pers = 0.3\n");
    let out = binary()
        .args(["fly", "--config"])
        .arg(&path)
        .output()
        .expect("runs");
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("planar_gain_pers") && err.contains("control.toml"),
        "{err}"
    );
}

#[test]
fn an_out_of_range_setting_is_a_usage_error() {
    let out = binary()
        .args(["fly", "--commit-height-m", "-1"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    // Refused as the flag's value, with its range (issue 12), not as a settings-file field.
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--commit-height-m") && err.contains("above 0 and up to 2 m"),
        "{err}"
    );
}

#[test]
fn a_broken_calibration_file_is_named() {
    let dir = std::env::temp_dir().join(format!("fl-cal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("cam.yaml");
    std::fs::write(&path, "image_width: 960\n").expect("write");
    let out = binary()
        .args(["fly", "--camera-calibration"])
        .arg(&path)
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cam.yaml"));
}

#[test]
fn sigterm_in_flight_stops_the_run_with_exit_143() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let mut child = binary()
        .args(["fly", "--json"])
        .stderr(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("runs");
    let stderr = child.stderr.take().expect("piped");
    let mut lines = BufReader::new(stderr).lines();
    // Wait for the search (the drone is flying on our commands), then ask it to stop.
    let mut seen = Vec::new();
    for line in lines.by_ref() {
        let line = line.expect("utf-8 log line");
        let searching = line.contains("phase change") && line.contains("search");
        seen.push(line);
        if searching {
            break;
        }
    }
    assert!(
        seen.last().is_some_and(|l| l.contains("search")),
        "never searched: {seen:?}"
    );
    let status = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(status.success());
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    let code = child.wait().expect("exits").code();
    assert_eq!(code, Some(143), "{rest:?}");
    assert!(
        rest.iter().any(|l| l.contains("interrupted")),
        "the log says why: {rest:?}"
    );
}

#[test]
fn a_loop_limit_out_of_range_is_refused_naming_the_field() {
    let dir = std::env::temp_dir().join(format!("fl-loop-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("loop.toml");
    std::fs::write(&path, "[loop]\nframe_timeout_s = -1.0\n").expect("write");
    let out = binary()
        .args(["fly", "--config"])
        .arg(&path)
        .output()
        .expect("runs");
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("loop.frame_timeout_s"), "{err}");
}

#[test]
fn a_real_camera_is_for_a_vehicle_and_needs_its_calibration() {
    let refused = |args: &[&str]| {
        let out = binary().args(args).output().expect("runs");
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let err = refused(&["fly", "--camera", "webcam"]);
    assert!(err.contains("webcam") && err.contains("v4l2:"), "{err}");
    let err = refused(&["fly", "--camera", "images:frames"]);
    assert!(err.contains("--backend mavlink"), "{err}");
    let connect = [
        "fly",
        "--backend",
        "mavlink",
        "--connect",
        "tcpout:127.0.0.1:9",
    ];
    let err = refused(&[&connect[..], &["--camera", "images:frames"]].concat());
    assert!(err.contains("--camera-calibration"), "{err}");
    let dir = std::env::temp_dir().join(format!("fl-nocam-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let calib = dir.join("cam.yaml");
    std::fs::write(&calib, CALIBRATION).expect("write");
    let calib = calib.to_str().expect("utf-8");
    let empty = dir.to_str().expect("utf-8");
    let err = refused(
        &[
            &connect[..],
            &[
                "--camera",
                &format!("images:{empty}"),
                "--camera-calibration",
                calib,
            ],
        ]
        .concat(),
    );
    assert!(err.contains("no images found"), "{err}");
    if !cfg!(feature = "opencv") {
        let err = refused(
            &[
                &connect[..],
                &[
                    "--camera",
                    "v4l2:/dev/video0",
                    "--camera-calibration",
                    calib,
                ],
            ]
            .concat(),
        );
        assert!(err.contains("--features opencv"), "{err}");
    }
}

const CALIBRATION: &str = "image_width: 640
image_height: 480
camera_name: test
camera_matrix:
  rows: 3
  cols: 3
  data: [500.0, 0.0, 319.5, 0.0, 500.0, 239.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
";

#[test]
fn airframe_gimbal_angles_are_refused_for_ardupilot() {
    let path = temp_file(
        "gimbal",
        "servo.toml",
        "[mavlink]\ngimbal_angles = \"airframe\"\n",
    );
    // No camera is given either, so a run that got past the setting would stop on that: the
    // message says which check refused it. Nothing listens on the port, and nothing connects.
    let refusal = |autopilot: &str| {
        let out = fly_mavlink_connecting("tcpout:127.0.0.1:9")
            .args(["--autopilot", autopilot, "--config"])
            .arg(&path)
            .output()
            .expect("runs");
        assert_eq!(out.status.code(), Some(2));
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let ardupilot = refusal("ardupilot");
    assert!(
        ardupilot.contains("gimbal_angles") && ardupilot.contains("ArduPilot"),
        "{ardupilot}"
    );
    // PX4's AUX output is what the setting is for: only the missing camera stops it.
    let px4 = refusal("px4");
    assert!(!px4.contains("gimbal_angles"), "{px4}");
}
