//! The whole bridge against the pymavlink vehicle double (sitl/vehicle_double.py), through the
//! SITL harness (sitl/land.py): a landing on the virtual pad, a pilot's mode change, heartbeat
//! loss, a refused arm and a hung camera. The double implements what the bridge relies on of
//! ArduCopter 4.5, checked against a real SITL (docs/backends/mavlink-ardupilot.md); the bridge
//! is the real binary and the bytes are real MAVLink over loopback TCP.

use std::ffi::OsStr;
use std::path::PathBuf;

use serde_json::Value;

use crate::python::sitl_output;

struct Flight {
    code: Option<i32>,
    summary: Value,
    stderr: String,
    dir: PathBuf,
}

fn fly(name: &str, extra: &[&str]) -> Flight {
    let _turn = crate::one_realtime_flight_at_a_time();
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("double-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("out dir");
    let bridge = PathBuf::from(env!("CARGO_BIN_EXE_fiducial-lander"));
    let mut args: Vec<&OsStr> = vec![
        OsStr::new("--autopilot"),
        OsStr::new("double"),
        OsStr::new("--bridge"),
        bridge.as_os_str(),
        OsStr::new("--out"),
        dir.as_os_str(),
        OsStr::new("--timeout"),
        OsStr::new("240"),
    ];
    args.extend(extra.iter().map(OsStr::new));
    let out = sitl_output("land.py", &args);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let summary = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("land.py printed no JSON summary ({e}): {stdout}\n{stderr}"));
    Flight {
        code: out.status.code(),
        summary,
        stderr,
        dir,
    }
}

/// A bridge settings file with `toml` in the flight's directory, for `--bridge-config`.
fn bridge_config(name: &str, toml: &str) -> String {
    let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("double-{name}.toml"));
    std::fs::write(&path, toml).expect("write the bridge config");
    path.display().to_string()
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {v}"))
}

#[test]
fn the_harness_lands_on_the_virtual_pad_against_the_double() {
    let f = fly("land", &[]);
    let s = &f.summary;
    assert_eq!(f.code, Some(0), "{s}\n{}", f.stderr);
    assert_eq!(s["landed"], Value::Bool(true), "{s}");
    assert!(num(s, "touchdown_error_m") <= 0.10, "{s}");
    assert_eq!(s["bridge_exit_code"], 0, "{s}");
    assert_eq!(s["bridge_report"]["stop"], "landed", "{s}");
    // The session's tlog, read back by pymavlink: both directions, the streams we rely on.
    let counts = read_tlog(&f.dir.join("bridge.tlog"));
    let ours = |t: &str| counts["sent"][t].as_u64().unwrap_or(0);
    let theirs = |t: &str| counts["received"][t].as_u64().unwrap_or(0);
    assert!(
        ours("HEARTBEAT") >= 5 && theirs("HEARTBEAT") >= 5,
        "{counts}"
    );
    assert!(ours("SET_POSITION_TARGET_LOCAL_NED") >= 100, "{counts}");
    assert!(ours("LANDING_TARGET") >= 20, "{counts}");
    assert!(theirs("ATTITUDE") >= 100, "{counts}");
    // The way out after the landing: the last setpoint (before the commit) was zero, and the
    // gimbal was stopped.
    assert_ends_neutral(&counts, 1);
}

/// The tlog's summary by pymavlink (sitl/check_tlog.py), which must have read it cleanly.
fn read_tlog(tlog: &std::path::Path) -> Value {
    let out = sitl_output("check_tlog.py", &[tlog.as_os_str()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("check_tlog.py prints JSON")
}

/// What the bridge last commanded: at least `zeros` zero setpoints in a row, and gimbal rate 0.
fn assert_ends_neutral(counts: &Value, zeros: u64) {
    let trailing = counts["trailing_zero_setpoints"].as_u64().unwrap_or(0);
    assert!(trailing >= zeros, "{counts}");
    assert_eq!(counts["last_gimbal_rate"]["pitch_rate"], 0.0, "{counts}");
}

#[test]
fn a_pilot_switching_to_loiter_mid_approach_ends_every_command() {
    let f = fly(
        "loiter",
        &["--pilot-mode", "LOITER", "--pilot-mode-at-distance", "0.8"],
    );
    let s = &f.summary;
    assert_eq!(s["bridge_exit_code"], 5, "{s}\n{}", f.stderr);
    assert_eq!(s["setpoints_after_pilot_mode"], 0, "{s}");
    // At most the one gimbal stop of mavlink.md §11.
    assert!(
        s["gimbal_commands_after_pilot_mode"].as_u64().unwrap_or(99) <= 1,
        "{s}"
    );
    assert_eq!(f.code, Some(0), "{s}");
}

#[test]
fn heartbeat_loss_stops_the_bridge_with_a_lost_link() {
    // Telemetry may stay away longer than the heartbeat, so the backend's own 3 s heartbeat
    // watchdog is what ends the run, not the loop's stale-telemetry rule.
    let config = bridge_config("silent", "[loop]\ntelemetry_fail_s = 10.0\n");
    let f = fly(
        "silent",
        &["--heartbeat-stop-after", "14", "--bridge-config", &config],
    );
    let s = &f.summary;
    assert_eq!(s["bridge_exit_code"], 4, "{s}\n{}", f.stderr);
    let bridge_log = std::fs::read_to_string(f.dir.join("bridge.stderr.log")).unwrap_or_default();
    assert!(bridge_log.contains("no heartbeat"), "{bridge_log}");
    assert_eq!(f.code, Some(0), "{s}");
}

#[test]
fn a_refused_arm_is_an_error_with_the_autopilots_reason() {
    // A camera offset unlike the double's PLND_CAM_POS (0) is warned of before the arm.
    let config = bridge_config(
        "refuse-arm",
        "[mavlink]\nready_timeout_s = 5.0\n[control]\ncamera_forward_m = 0.04\n",
    );
    let f = fly("refuse-arm", &["--refuse-arm", "--bridge-config", &config]);
    let s = &f.summary;
    assert_eq!(s["bridge_exit_code"], 3, "{s}\n{}", f.stderr);
    let bridge_log = std::fs::read_to_string(f.dir.join("bridge.stderr.log")).unwrap_or_default();
    assert!(
        bridge_log.contains("arming") && bridge_log.contains("PreArm"),
        "{bridge_log}"
    );
    assert!(
        bridge_log.contains("PLND_CAM_POS_X/Y/Z are 0.000, 0.000, 0.000 m")
            && bridge_log.contains("are 0.040, 0.000, 0.000 m"),
        "{bridge_log}"
    );
    assert_eq!(f.code, Some(0), "{s}");
}

#[test]
fn a_hung_camera_zeroes_the_velocity_within_0_3_s() {
    let f = fly("hang", &["--hang-camera-after", "9"]);
    let s = &f.summary;
    let stall = num(s, "stall_to_zero_s");
    assert!(stall <= 0.3, "zero velocity after {stall} s: {s}");
    assert_eq!(s["all_later_setpoints_zero"], Value::Bool(true), "{s}");
    assert_eq!(f.code, Some(0), "{s}\n{}", f.stderr);
}

#[test]
fn the_synthetic_camera_is_refused_on_an_autopilot_that_is_not_a_simulator() {
    // The double without its SIM_ parameters stands for a real flight controller: flying it
    // towards a pad that exists only in the renderer must be refused before anything arms.
    let _turn = crate::one_realtime_flight_at_a_time();
    let (port, mut child) = start_double(&["--not-a-simulator", "--ready-after", "0.5"]);
    let address = format!("tcpout:127.0.0.1:{port}");
    let out = crate::binary()
        .args(["fly", "--backend", "mavlink", "--connect", &address])
        .args(["--camera", "synthetic", "--synthetic-pad", "2,1.5,30"])
        .output()
        .expect("runs");
    let _ = child.kill();
    let _ = child.wait();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{err}");
    assert!(
        err.contains("not a simulator") && err.contains("SIM_SPEEDUP"),
        "{err}"
    );
    assert!(!err.contains("Arming"), "{err}");
}

/// The double, started by hand: its bridge port and the child.
fn start_double(extra: &[&str]) -> (u16, std::process::Child) {
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut child = std::process::Command::new(crate::python::python())
        .arg(repo.join("sitl/vehicle_double.py"))
        .arg("--params")
        .arg(repo.join("firmware-params/ardupilot-copter.parm"))
        .args(["--port", "0", "--watch-port", "0"])
        .args(extra)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("the double starts");
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(child.stdout.take().expect("stdout")),
        &mut line,
    )
    .expect("the double prints its ports");
    let ports: Value = serde_json::from_str(&line).expect("JSON");
    let port = ports["port"].as_u64().expect("a port") as u16;
    (port, child)
}

#[test]
fn sigterm_in_flight_ends_with_zero_velocity_and_a_still_gimbal() {
    use std::io::BufRead;
    let _turn = crate::one_realtime_flight_at_a_time();
    let (port, mut double) = start_double(&["--ready-after", "1"]);
    let tlog = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("double-sigterm.tlog");
    let mut bridge = crate::binary()
        .args([
            "fly",
            "--backend",
            "mavlink",
            "--connect",
            &format!("tcpout:127.0.0.1:{port}"),
        ])
        .args([
            "--camera",
            "synthetic",
            "--synthetic-pad",
            "2,1.5,30",
            "--tlog",
        ])
        .arg(&tlog)
        .env("NO_COLOR", "1")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the bridge starts");
    // Wait until it flies on our setpoints, then stop it as a service manager would. The log
    // is read to its end on a thread, so the bridge never writes into a closed pipe.
    let (approach_tx, approach_rx) = std::sync::mpsc::channel();
    let stderr = bridge.stderr.take().expect("stderr");
    let reader = std::thread::spawn(move || {
        let mut log = String::new();
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            if line.contains("to=\"approach\"") {
                let _ = approach_tx.send(());
            }
            log.push_str(&line);
            log.push('\n');
        }
        log
    });
    let reached = approach_rx.recv_timeout(std::time::Duration::from_secs(120));
    std::thread::sleep(std::time::Duration::from_secs(2));
    let pid = bridge.id().to_string();
    let sent = std::process::Command::new("kill")
        .args(["-TERM", &pid])
        .status();
    assert!(sent.expect("kill runs").success());
    let status = bridge.wait().expect("the bridge exits");
    let _ = double.kill();
    let _ = double.wait();
    let log = reader.join().expect("the log");
    assert!(reached.is_ok(), "never reached the approach: {log}");
    assert_eq!(status.code(), Some(143), "{log}");
    assert_ends_neutral(&read_tlog(&tlog), 3);
}

#[test]
fn telemetry_that_stops_in_flight_ends_with_zero_velocity_and_a_still_gimbal() {
    // The autopilot goes silent but the link stays up: the loop's stale-telemetry rule (2 s)
    // ends the run with an error before the 3 s heartbeat watchdog, and stop() can still send.
    let f = fly("stale", &["--heartbeat-stop-after", "14"]);
    let s = &f.summary;
    assert_eq!(s["bridge_exit_code"], 4, "{s}\n{}", f.stderr);
    let bridge_log = std::fs::read_to_string(f.dir.join("bridge.stderr.log")).unwrap_or_default();
    assert!(bridge_log.contains("telemetry"), "{bridge_log}");
    assert_ends_neutral(&read_tlog(&f.dir.join("bridge.tlog")), 3);
}
