//! The MAVLink backend at its edges, without an autopilot: flags that do not make a link, and
//! peers that never answer or answer with garbage. Every case must end with a clear error
//! naming what was wrong, never a hang.

use std::io::Write;
use std::net::TcpListener;
use std::time::{Duration, Instant};

use crate::{binary, fly_mavlink_connecting};

const PAD: &str = "2.0,1.5,30";

fn fly_mavlink(extra: &[&str]) -> std::process::Output {
    binary()
        .args([
            "fly",
            "--backend",
            "mavlink",
            "--camera",
            "synthetic",
            "--synthetic-pad",
            PAD,
        ])
        .args(extra)
        .output()
        .expect("runs")
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn flags_of_the_other_backend_are_refused() {
    let out = fly_mavlink(&[]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--connect"), "{}", stderr(&out));

    let out = binary()
        .args(["fly", "--connect", "udpin:0.0.0.0:14540"])
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("--backend mavlink"),
        "{}",
        stderr(&out)
    );

    let out = fly_mavlink_connecting("tcpout:127.0.0.1:5760")
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("--camera synthetic"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn a_mistyped_address_is_refused_with_the_valid_forms() {
    let out = fly_mavlink(&["--connect", "tcp:127.0.0.1:5760"]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(
        err.contains("tcp:127.0.0.1:5760") && err.contains("tcpout:HOST:PORT"),
        "{err}"
    );
}

/// A settings file with short MAVLink timeouts, so a silent peer fails fast.
fn short_timeouts(dir: &std::path::Path) -> std::path::PathBuf {
    let path = dir.join("short.toml");
    std::fs::write(&path, "[mavlink]\nconnect_timeout_s = 1.5\n").expect("write");
    path
}

#[test]
fn an_autopilot_that_never_speaks_is_an_error_naming_the_address() {
    let dir = tempdir("silent");
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind loopback");
    let port = listener.local_addr().expect("addr").port();
    // Accept and hold the connection without a byte, as a dead autopilot would.
    let hold = std::thread::spawn(move || listener.accept().map(|(s, _)| s));
    let address = format!("tcpout:127.0.0.1:{port}");
    let config = short_timeouts(&dir);
    let started = Instant::now();
    let out = fly_mavlink(&["--connect", &address, "--config", config.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(4), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(
        err.contains("no heartbeat") && err.contains(&address),
        "{err}"
    );
    assert!(
        started.elapsed() < Duration::from_secs(20),
        "gave up in time"
    );
    drop(hold.join());
}

#[test]
fn garbage_and_other_peoples_heartbeats_are_not_an_autopilot() {
    let dir = tempdir("garbage");
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind loopback");
    let port = listener.local_addr().expect("addr").port();
    let feeder = std::thread::spawn(move || {
        let (mut s, _) = listener.accept().expect("accept");
        // Noise, a truncated frame, a v1 GCS heartbeat (type 6, autopilot 8): none is ours.
        let gcs_v1: [u8; 17] = [0xFE, 9, 0, 255, 190, 0, 0, 0, 0, 0, 6, 8, 0, 0, 3, 0, 0];
        for _ in 0..80 {
            if s.write_all(&[0xFD, 0x09, 0x00, 0x00, 0x01, 0x42]).is_err()
                || s.write_all(&gcs_v1).is_err()
                || s.write_all(&[0x13; 64]).is_err()
            {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    });
    let address = format!("tcpout:127.0.0.1:{port}");
    let config = short_timeouts(&dir);
    let out = fly_mavlink(&["--connect", &address, "--config", config.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(4), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("no heartbeat from an ardupilot autopilot"),
        "{}",
        stderr(&out)
    );
    drop(feeder.join());
}

#[test]
fn nobody_listening_is_an_error_naming_the_address() {
    // Bind and drop to find a port that is (almost surely) closed.
    let port = TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("bind")
        .port();
    let address = format!("tcpout:127.0.0.1:{port}");
    let out = fly_mavlink(&["--connect", &address]);
    assert_eq!(out.status.code(), Some(4), "{}", stderr(&out));
    assert!(stderr(&out).contains(&address), "{}", stderr(&out));
}

fn tempdir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("fl-mav-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

#[test]
fn a_serial_port_that_vanishes_is_a_lost_link_naming_the_device() {
    use std::io::BufRead;
    let python = crate::python::python();
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("sitl/pty_serial_peer.py");
    let mut peer = std::process::Command::new(python)
        .arg(script)
        .args(["--vanish-after", "2"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("the pty peer starts");
    let mut line = String::new();
    std::io::BufReader::new(peer.stdout.take().expect("stdout"))
        .read_line(&mut line)
        .expect("the pty peer names its device");
    let device: serde_json::Value = serde_json::from_str(&line).expect("JSON");
    let address = format!(
        "serial:{}:57600",
        device["device"].as_str().expect("a path")
    );
    let started = Instant::now();
    let out = fly_mavlink(&["--connect", &address]);
    let _ = peer.wait();
    assert_eq!(out.status.code(), Some(4), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(
        err.contains("link to the autopilot is gone") && err.contains(&address),
        "{err}"
    );
    assert!(
        started.elapsed() < Duration::from_secs(30),
        "gave up in time"
    );
}
