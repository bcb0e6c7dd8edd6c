//! The phone double's tests: the pure text handling, then the double against a tiny in-test board
//! on loopback (ports bound to :0), waiting on conditions with generous timeouts.

use std::io::{Read, Write};
use std::net::{Ipv4Addr, TcpListener, TcpStream};
use std::sync::mpsc::{self, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};

use super::wire::{apply_fields, classify, java_float, quantise, Line, ModeWord};
use super::*;
use crate::fiducial::Kind;
use crate::sim::render::RenderOptions;

/// Long enough for a debug build on a loaded two-core machine; tests wait on conditions.
const GENEROUS: Duration = Duration::from_secs(20);
/// The board's neutral line (§4.4).
const NEUTRAL: &str = "0.0000,0.0000,0.0000,0.0000,0.0000";
/// `f32` command variables widened to `f64`: equal to within this.
const F32_TOL: f64 = 1e-6;
/// Largest difference between the decoded channels of a grey frame: YUV 4:2:0 rounding only.
const GREY_SPREAD: u8 = 2;

#[test]
fn lines_are_classified_in_the_apps_order() {
    assert_eq!(classify(""), Line::Empty);
    assert_eq!(classify("+tracking pad 2"), Line::Toast("tracking pad 2"));
    assert_eq!(classify("+0.1,0,0,0,0"), Line::Toast("0.1,0,0,0,0"));
    assert_eq!(classify("landing"), Line::Mode(ModeWord::Landing));
    assert_eq!(classify("idle_inflight"), Line::IdleInflight);
    assert_eq!(classify("landing "), Line::Command("landing "));
    assert_eq!(classify(NEUTRAL), Line::Command(NEUTRAL));
}

#[test]
fn java_float_accepts_what_java_accepts() {
    for (s, v) in [
        ("0.1000", 0.1),
        (" +0.5 ", 0.5),
        ("-2e-1", -0.2),
        ("1E2", 100.0),
        ("5.", 5.0),
        (".5", 0.5),
        ("1f", 1.0),
        ("2.5D", 2.5),
        ("-Infinity", f32::NEG_INFINITY),
    ] {
        assert_eq!(java_float(s), Some(v), "{s:?}");
    }
    assert!(java_float("NaN").is_some_and(f32::is_nan));
    assert!(java_float("+NaN").is_some_and(f32::is_nan));
    for bad in [
        "", " ", ".", "inf", "nan", "infinity", "1e", "1.0.0", "0,1", "- 1", "NaNf",
    ] {
        assert_eq!(java_float(bad), None, "{bad:?}");
    }
}

#[test]
fn a_bad_field_leaves_it_and_the_rest_unchanged() {
    let mut vars = [9.0f32; 5];
    let n = apply_fields("0.1, 0.2 ,x,0.4,0.5", |i, v| vars[i] = v);
    assert_eq!(n, 2);
    assert_eq!(vars, [0.1, 0.2, 9.0, 9.0, 9.0]);
    let n = apply_fields("1,2,3,4,5,6,oops", |i, v| vars[i] = v);
    assert_eq!(n, 5, "fields after the fifth are ignored");
    assert_eq!(vars, [1.0, 2.0, 3.0, 4.0, 5.0]);
    assert_eq!(apply_fields("0.3", |i, v| vars[i] = v), 1);
    assert_eq!(vars, [0.3, 2.0, 3.0, 4.0, 5.0]);
}

#[test]
fn slider_grid_rounds_down_and_clamps() {
    assert_eq!(quantise(-0.001), -0.002);
    // In f32, (0.15 + 1) * 500 rounds to exactly 575, so 0.15 survives, and so does -0.15
    // (425): the spec's "-0.150 or -0.152" comes out -0.150 under Java's float arithmetic.
    assert_eq!(quantise(0.15), 0.15);
    assert_eq!(quantise(-0.15), -0.15);
    // Off the grid, both signs round down.
    assert_eq!(quantise(0.1234), 0.122);
    assert_eq!(quantise(-0.1234), -0.124);
    assert_eq!(quantise(0.2), 0.2);
    assert_eq!(quantise(0.0), 0.0);
    assert_eq!(quantise(1.7), 1.0);
    assert_eq!(quantise(-3.0), -1.0);
    assert_eq!(quantise(f32::INFINITY), 1.0);
    assert_eq!(quantise(f32::NAN), -1.0, "Java's (int) NaN is 0");
}

/// The test board: listeners on two ports of 127.0.0.1.
struct Board {
    image: TcpListener,
    command: TcpListener,
}

impl Board {
    fn bind() -> Board {
        let bind = || TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).expect("bind loopback");
        let (image, command) = (bind(), bind());
        image.set_nonblocking(true).expect("nonblocking");
        command.set_nonblocking(true).expect("nonblocking");
        Board { image, command }
    }

    /// Options for a quick run: a small camera unless the test needs the preview's size.
    fn options(&self, camera: CameraModel) -> PhoneOptions {
        let mut scenario = Scenario::paper(Kind::AprilTag48h12, 3);
        scenario.render = RenderOptions {
            supersample: 1,
            ..RenderOptions::default()
        };
        scenario.max_time_s = 60.0;
        let port = |l: &TcpListener| l.local_addr().expect("bound").port();
        let mut o = PhoneOptions::new(
            Ipv4Addr::LOCALHOST.into(),
            port(&self.image),
            port(&self.command),
            scenario,
        );
        o.camera = camera;
        o
    }

    /// The next session: (port A stream, a feeder of port B).
    fn accept(&self) -> (TcpStream, Feeder) {
        let image = accept_within(&self.image);
        let command = accept_within(&self.command);
        image
            .set_read_timeout(Some(GENEROUS))
            .expect("read timeout");
        (image, Feeder::start(command))
    }
}

fn small_camera() -> CameraModel {
    CameraModel::from_hfov(160, 120, crate::camera::SPARK_HFOV_DEG)
}

fn accept_within(listener: &TcpListener) -> TcpStream {
    let deadline = Instant::now() + GENEROUS;
    loop {
        match listener.accept() {
            Ok((s, _)) => {
                s.set_nonblocking(false).expect("blocking");
                return s;
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                assert!(Instant::now() < deadline, "the double did not connect");
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(e) => panic!("accept: {e}"),
        }
    }
}

/// What the test board's writer is told.
enum Feed {
    /// Send this line once.
    Once(String),
    /// Repeat this line every 100 ms from now on, as a board repeats its command.
    Hold(String),
}

/// Writes port B as a board does: one-off lines as asked, and the held line (at first the
/// neutral line) every 100 ms.
struct Feeder {
    tx: Sender<Feed>,
}

impl Feeder {
    fn start(mut stream: TcpStream) -> Feeder {
        let (tx, rx) = mpsc::channel::<Feed>();
        std::thread::spawn(move || {
            let mut held = NEUTRAL.to_string();
            loop {
                let line = match rx.recv_timeout(Duration::from_millis(100)) {
                    Ok(Feed::Once(line)) => line,
                    Ok(Feed::Hold(line)) => {
                        held = line;
                        held.clone()
                    }
                    Err(RecvTimeoutError::Timeout) => held.clone(),
                    Err(RecvTimeoutError::Disconnected) => return,
                };
                if stream.write_all(format!("{line}\n").as_bytes()).is_err() {
                    return;
                }
            }
        });
        Feeder { tx }
    }

    fn send(&self, line: &str) {
        self.tx
            .send(Feed::Once(line.to_string()))
            .expect("feeder running");
    }

    fn hold(&self, line: &str) {
        self.tx
            .send(Feed::Hold(line.to_string()))
            .expect("feeder running");
    }
}

/// One frame from port A: the validated length prefix, then the payload.
fn read_frame(s: &mut TcpStream) -> Vec<u8> {
    let mut prefix = [0u8; 4];
    s.read_exact(&mut prefix).expect("a frame prefix");
    let n = u32::from_be_bytes(prefix) as usize;
    assert!(n <= 4 << 20, "frame of {n} bytes");
    let mut payload = vec![0; n];
    s.read_exact(&mut payload).expect("the frame payload");
    payload
}

fn is_webp(p: &[u8]) -> bool {
    p.len() >= 12 && &p[0..4] == b"RIFF" && &p[8..12] == b"WEBP"
}

/// The next event word on port A, skipping images.
fn next_word(s: &mut TcpStream) -> String {
    loop {
        let p = read_frame(s);
        if !is_webp(&p) {
            return String::from_utf8(p).expect("an ASCII word");
        }
    }
}

/// Polls the double's log until `ok` holds for it, and returns that log.
fn wait_for(double: &PhoneDouble, what: &str, ok: impl Fn(&PhoneLog) -> bool) -> PhoneLog {
    let deadline = Instant::now() + GENEROUS;
    loop {
        let log = double.log();
        if ok(&log) {
            return log;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}: sessions {}, last lines {:?}, last executed {:?}, \
             words {:?}, toasts {:?}, ended {:?}",
            log.sessions,
            &log.lines[log.lines.len().saturating_sub(3)..],
            &log.executed[log.executed.len().saturating_sub(3)..],
            log.words_sent,
            log.toasts,
            log.ended
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn first_image_is_a_webp_of_the_preview() {
    let board = Board::bind();
    let mut o = board.options(preview_camera());
    o.takeoff_after_s = 1000.0;
    let double = PhoneDouble::start(o).expect("start");
    let (mut image, _feeder) = board.accept();
    let payload = loop {
        let p = read_frame(&mut image);
        if is_webp(&p) {
            break p;
        }
    };
    let riff_size = u32::from_le_bytes([payload[4], payload[5], payload[6], payload[7]]);
    assert_eq!(riff_size as usize, payload.len() - 8, "RIFF size is N - 8");
    let decoded =
        image::load_from_memory_with_format(&payload, image::ImageFormat::WebP).expect("decodes");
    assert_eq!((decoded.width(), decoded.height()), (1000, 750));
    let rgb = decoded.to_rgb8();
    // Grey in, grey out: the chroma planes of a grey picture are flat, up to YUV rounding.
    let spread = rgb
        .pixels()
        .map(|p| p.0.iter().max().unwrap_or(&0) - p.0.iter().min().unwrap_or(&0))
        .max();
    assert!(spread <= Some(GREY_SPREAD), "channels differ by {spread:?}");
    let log = double.stop();
    assert_eq!(log.sessions, 1);
    assert!(log.frames_sent >= 1);
}

#[test]
fn a_command_line_becomes_forward_speed_and_gimbal_rate() {
    let board = Board::bind();
    let double = PhoneDouble::start(board.options(small_camera())).expect("start");
    let (_image, feeder) = board.accept();
    feeder.hold("0.0000,0.1000,0.0000,0.0000,0.2000");
    let log = wait_for(&double, "the command executed", |l| {
        l.executed.iter().any(|(_, c)| c.forward_mps > 0.0)
    });
    let (_, cmd) = log
        .executed
        .iter()
        .find(|(_, c)| c.forward_mps > 0.0)
        .expect("found above");
    assert!((cmd.forward_mps - 0.1).abs() < F32_TOL, "{cmd:?}");
    assert!((cmd.gimbal_tilt_rate_dps - 20.0).abs() < 1e-4, "{cmd:?}");
    assert_eq!(
        (cmd.right_mps, cmd.up_mps, cmd.yaw_rate_dps),
        (0.0, 0.0, 0.0)
    );
    assert!(log
        .lines
        .iter()
        .any(|(_, l)| l.starts_with("0.0000,0.1000")));
}

#[test]
fn without_virtual_sticks_only_the_gimbal_moves() {
    let board = Board::bind();
    let mut o = board.options(small_camera());
    o.virtual_sticks = false;
    let double = PhoneDouble::start(o).expect("start");
    let (_image, feeder) = board.accept();
    feeder.hold("0.1000,0.1000,0.1000,0.1000,-0.1000");
    let log = wait_for(&double, "the gimbal command", |l| {
        l.executed.iter().any(|(_, c)| c.gimbal_tilt_rate_dps < 0.0)
    });
    for (_, c) in &log.executed {
        assert_eq!(
            (c.forward_mps, c.right_mps, c.up_mps, c.yaw_rate_dps),
            (0.0, 0.0, 0.0, 0.0)
        );
    }
}

#[test]
fn an_empty_line_reconnects_and_the_last_command_goes_on() {
    let board = Board::bind();
    let double = PhoneDouble::start(board.options(small_camera())).expect("start");
    let (_image, feeder) = board.accept();
    feeder.hold("0.0000,0.1000,0.0000,0.0000,0.0000");
    wait_for(&double, "the command", |l| {
        l.executed.iter().any(|(_, c)| c.forward_mps > 0.0)
    });
    feeder.send("");
    // The second session: port B is left silent until the double has actuated in it (G1).
    let image2 = accept_within(&board.image);
    let command2 = accept_within(&board.command);
    let second_open = |l: &PhoneLog| {
        let mut opens = l.toasts.iter().filter(|(_, t)| t.starts_with("Connecting"));
        opens.nth(1).map(|(t, _)| *t)
    };
    let log = wait_for(&double, "an actuation in session 2", |l| {
        second_open(l).is_some_and(|t0| l.executed.iter().any(|(t, _)| *t > t0))
    });
    assert!(log.sessions >= 2);
    let t0 = second_open(&log).expect("waited for it");
    let (_, after) = log
        .executed
        .iter()
        .find(|(t, _)| *t > t0)
        .expect("waited for it");
    assert!((after.forward_mps - 0.1).abs() < F32_TOL, "{after:?}");
    assert!(log.lines.iter().any(|(t, l)| l.is_empty() && *t < t0));
    drop((image2, command2));
}

#[test]
fn landing_is_echoed_then_the_drone_lands_and_landed_comes() {
    let board = Board::bind();
    let mut o = board.options(small_camera());
    o.takeoff_after_s = 0.0;
    // A brisk autopilot keeps the test short; the app's behaviour does not depend on it.
    o.scenario.drone.takeoff_climb_mps = 3.0;
    o.scenario.drone.autoland_descent_mps = 2.0;
    let double = PhoneDouble::start(o).expect("start");
    let (mut image, feeder) = board.accept();
    assert_eq!(next_word(&mut image), "takeoff");
    assert_eq!(next_word(&mut image), "precision_hover");
    feeder.send("landing");
    assert_eq!(next_word(&mut image), "landing");
    assert_eq!(next_word(&mut image), "landed");
    let log = wait_for(&double, "the end", |l| l.ended.is_some());
    let td = double.touchdown().expect("touched down");
    assert!(td.time_s > 0.0);
    let landed = log.words_sent.iter().filter(|(_, w)| w == "landed").count();
    assert!((1..=2).contains(&landed), "{:?}", log.words_sent);
    assert_eq!(log.status, FlightStatus::Landed);
}

#[test]
fn vanishing_mid_frame_sends_half_a_frame_and_closes() {
    let board = Board::bind();
    let mut o = board.options(small_camera());
    o.takeoff_after_s = 1000.0;
    o.faults.vanish_mid_frame_after_s = Some(0.0);
    let double = PhoneDouble::start(o).expect("start");
    let (mut image, _feeder) = board.accept();
    let mut prefix = [0u8; 4];
    image.read_exact(&mut prefix).expect("a prefix");
    let n = u32::from_be_bytes(prefix) as usize;
    let mut rest = Vec::new();
    image
        .read_to_end(&mut rest)
        .expect("then the end of stream");
    assert_eq!(rest.len(), n / 2);
    let log = wait_for(&double, "the end", |l| l.ended.is_some());
    assert_eq!(log.frames_sent, 0);
    assert!(log.ended.is_some_and(|e| e.contains("vanished")));
}

#[test]
fn bad_options_are_refused_at_start() {
    let board = Board::bind();
    let mut o = board.options(small_camera());
    o.webp_quality = 200.0;
    let err = PhoneDouble::start(o).err().expect("refused");
    assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput);
}
