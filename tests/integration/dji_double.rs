//! `--backend dji` as a user runs it: the real binary, its link server on loopback, and the
//! phone double (src/sim/phone/, a double of the DJI app, not the app) flying the simulator's
//! drone through real TCP, WebP frames at the app's quality 10 and the app's delays.

use serde_json::Value;

use crate::binary;

fn fly_json(args: &[&str]) -> (Option<i32>, Value, String) {
    let _turn = crate::one_realtime_flight_at_a_time();
    let out = binary()
        .args(["fly", "--backend", "dji", "--json"])
        .args(args)
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let report = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("no JSON report ({e}):\n{stderr}"));
    (out.status.code(), report, stderr)
}

#[test]
fn the_phone_double_lands_on_the_pad_over_loopback_tcp() {
    let (code, r, err) = fly_json(&["--phone-double", "--seed", "2", "--pad-yaw", "74"]);
    let tail: String = err.lines().rev().take(30).collect::<Vec<_>>().join("\n");
    assert_eq!(code, Some(0), "{r}\n{tail}");
    assert_eq!(r["backend"], "dji");
    assert_eq!(r["stop"], "landed", "{r}\n{tail}");
    assert_eq!(r["on_pad"], true, "{r}");
    let error = r["touchdown_error_m"].as_f64().expect("a touchdown");
    assert!(error < 0.15, "{r}");
    // The frames came over the link: decoded WebP, detected.
    assert!(r["frames"].as_u64().unwrap_or(0) > 50, "{r}");
    assert!(r["detections"].as_u64().unwrap_or(0) > 20, "{r}");
}

fn refused(args: &[&str]) -> String {
    let out = binary().args(args).output().expect("runs");
    assert_eq!(out.status.code(), Some(2), "{args:?}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn a_real_phone_needs_a_calibration_of_the_apps_images() {
    let err = refused(&["fly", "--backend", "dji"]);
    assert!(err.contains("--camera-calibration"), "{err}");
}

#[test]
fn the_dji_flags_belong_to_the_dji_backend() {
    let err = refused(&["fly", "--listen", "0.0.0.0"]);
    assert!(err.contains("--backend dji"), "{err}");
    let err = refused(&[
        "fly",
        "--backend",
        "dji",
        "--phone-double",
        "--listen",
        "0.0.0.0",
    ]);
    assert!(err.contains("loopback"), "{err}");
}

#[test]
fn a_dji_link_setting_out_of_range_is_named() {
    let dir = std::env::temp_dir().join(format!("fl-dji-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("dji.toml");
    std::fs::write(&path, "[dji_link]\nline_rate_hz = 50\n").expect("write");
    let out = binary()
        .args(["fly", "--backend", "dji", "--phone-double", "--config"])
        .arg(&path)
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("dji_link.line_rate_hz = 50"), "{err}");
}
