//! The link against raw loopback TCP clients that play the app's part byte by byte: the
//! session rules, the keep-alive, the watchdogs, shutdown, and every bad input of the issue.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use super::config::DjiLinkConfig;
use super::lines::NEUTRAL;
use super::*;
use crate::camera::CameraModel;

fn start_link(config: DjiLinkConfig) -> (DjiLinkVehicle, DjiFrames) {
    let options = DjiLinkOptions {
        listen: IpAddr::V4(Ipv4Addr::LOCALHOST),
        config: DjiLinkConfig {
            image_port: 0,
            command_port: 0,
            ..config
        },
        save_frames: None,
    };
    start(
        &options,
        CameraModel::from_hfov(64, 48, 80.0),
        MonotonicClock::start(),
    )
    .unwrap()
}

/// The app's two sockets, as the test drives them.
struct Phone {
    image: TcpStream,
    lines: BufReader<TcpStream>,
}

impl Phone {
    fn connect(v: &DjiLinkVehicle) -> Phone {
        Self::connect_from(v, Ipv4Addr::LOCALHOST)
    }

    fn connect_from(v: &DjiLinkVehicle, from: Ipv4Addr) -> Phone {
        let (ip, cp) = v.ports();
        let image = connect(from, ip);
        let command = connect(from, cp);
        command
            .set_read_timeout(Some(Duration::from_secs(3)))
            .unwrap();
        Phone {
            image,
            lines: BufReader::new(command),
        }
    }

    fn frame(&mut self, payload: &[u8]) {
        let mut v = (payload.len() as u32).to_be_bytes().to_vec();
        v.extend_from_slice(payload);
        self.image.write_all(&v).unwrap();
    }

    fn line(&mut self) -> String {
        let mut l = String::new();
        self.lines.read_line(&mut l).expect("a line within 3 s");
        l
    }

    /// Reads lines until one satisfies `f`, at most `n`.
    fn line_until(&mut self, n: usize, f: impl Fn(&str) -> bool) -> String {
        for _ in 0..n {
            let l = self.line();
            if f(&l) {
                return l;
            }
        }
        panic!("no such line in {n}");
    }

    /// True when the board closed the image socket (a read sees its end).
    fn image_closed(&mut self) -> bool {
        self.image
            .set_read_timeout(Some(Duration::from_secs(3)))
            .unwrap();
        let mut b = [0u8; 1];
        matches!(self.image.read(&mut b), Ok(0) | Err(_))
    }
}

fn connect(from: Ipv4Addr, port: u16) -> TcpStream {
    let s = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::STREAM, None).unwrap();
    s.bind(&SocketAddr::new(IpAddr::V4(from), 0).into())
        .unwrap();
    s.connect(&SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), port).into())
        .unwrap();
    s.into()
}

fn webp(w: u32, h: u32) -> Vec<u8> {
    let rgb: Vec<u8> = (0..w * h).flat_map(|i| [(i % 251) as u8; 3]).collect();
    webp::Encoder::from_rgb(&rgb, w, h).encode(10.0).to_vec()
}

fn until(within: Duration, mut f: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + within;
    while Instant::now() < end {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    f()
}

/// A phone whose drone is airborne and streaming, with the board flying on `cmd`.
fn flying(v: &mut DjiLinkVehicle, cmd: &Command) -> Phone {
    let mut p = Phone::connect(v);
    assert_eq!(p.line(), NEUTRAL);
    p.frame(b"takeoff");
    p.frame(b"precision_hover");
    p.frame(&webp(64, 48));
    assert!(until(Duration::from_secs(3), || v.counters().images >= 1));
    v.send(cmd).unwrap();
    p
}

const FORWARD: Command = Command {
    forward_mps: 0.1,
    right_mps: 0.0,
    up_mps: 0.0,
    yaw_rate_dps: 0.0,
    gimbal_tilt_rate_dps: 20.0,
};

#[test]
fn a_session_starts_with_the_neutral_line_and_lines_never_pause() {
    let (v, _f) = start_link(DjiLinkConfig::default());
    let mut p = Phone::connect(&v);
    let t0 = Instant::now();
    assert_eq!(p.line(), NEUTRAL);
    assert!(t0.elapsed() < Duration::from_secs(1));
    // The keep-alive: idle, every line neutral (or the one toast), none more than 1 s apart
    // (the app drops the session after 1.5 s; the sender's rate is 10 Hz).
    let mut last = Instant::now();
    let mut worst = Duration::ZERO;
    for _ in 0..20 {
        let l = p.line();
        worst = worst.max(last.elapsed());
        last = Instant::now();
        assert!(l == NEUTRAL || l.starts_with('+'), "{l:?}");
    }
    assert!(worst < Duration::from_secs(1), "{worst:?}");
}

#[test]
fn a_fresh_command_goes_out_byte_exact_and_stale_images_bring_neutral_in_half_a_second() {
    let (mut v, _f) = start_link(DjiLinkConfig::default());
    let mut p = flying(&mut v, &FORWARD);
    let want = "0.0000,0.1000,0.0000,0.0000,0.2000\n";
    p.line_until(20, |l| l == want);
    let last_image = Instant::now();
    // The runner keeps commanding, but no image comes: within frame_stale_s (0.5 s) plus a
    // line period, the lines turn neutral.
    let mut first_neutral = None;
    for _ in 0..30 {
        v.send(&FORWARD).unwrap();
        if p.line() == NEUTRAL {
            first_neutral = Some(last_image.elapsed());
            break;
        }
    }
    let after = first_neutral.expect("neutral once images stopped");
    assert!(after <= Duration::from_millis(900), "{after:?}");
    // And once neutral, it stays neutral while images stay away.
    for _ in 0..5 {
        v.send(&FORWARD).unwrap();
        assert_eq!(p.line(), NEUTRAL);
    }
}

#[test]
fn a_runner_that_stops_commanding_gets_neutral_lines() {
    let (mut v, _f) = start_link(DjiLinkConfig::default());
    let mut p = flying(&mut v, &FORWARD);
    p.line_until(20, |l| l != NEUTRAL && !l.starts_with('+'));
    let quiet = Instant::now();
    // Images keep coming; commands do not.
    let l = loop {
        p.frame(&webp(64, 48));
        let l = p.line();
        if l == NEUTRAL {
            break l;
        }
        assert!(quiet.elapsed() < Duration::from_secs(2), "still {l:?}");
    };
    assert_eq!(l, NEUTRAL);
    assert!(
        quiet.elapsed() <= Duration::from_millis(700),
        "{:?}",
        quiet.elapsed()
    );
}

#[test]
fn shutdown_ends_with_three_neutral_lines_then_the_close() {
    let (mut v, f) = start_link(DjiLinkConfig::default());
    let mut p = flying(&mut v, &FORWARD);
    p.line_until(20, |l| l != NEUTRAL && !l.starts_with('+'));
    drop(v);
    drop(f);
    let mut rest = Vec::new();
    loop {
        let mut l = String::new();
        match p.lines.read_line(&mut l) {
            Ok(0) | Err(_) => break,
            Ok(_) => rest.push(l),
        }
    }
    assert!(rest.len() >= 3, "{rest:?}");
    assert!(
        rest[rest.len() - 3..].iter().all(|l| l == NEUTRAL),
        "{rest:?}"
    );
}

#[test]
fn stop_sends_neutral_and_the_commit_sends_hold_then_the_landing_word() {
    let (mut v, _f) = start_link(DjiLinkConfig::default());
    let mut p = flying(&mut v, &FORWARD);
    p.line_until(20, |l| l != NEUTRAL && !l.starts_with('+'));
    v.commit_landing().unwrap();
    let l = p.line_until(5, |l| l == "landing\n" || l == NEUTRAL);
    assert_eq!(l, NEUTRAL, "hold comes before the word");
    p.line_until(5, |l| l == "landing\n");
    // Neutral from then on, whatever the runner sends.
    v.send(&FORWARD).unwrap();
    for _ in 0..5 {
        assert_eq!(p.line(), NEUTRAL);
    }
    p.frame(b"landing");
    p.frame(b"landed");
    p.frame(b"landed");
    let mut inbox = Inbox::default();
    assert!(until(Duration::from_secs(3), || {
        v.poll(&mut inbox).unwrap();
        inbox
            .states
            .last()
            .is_some_and(|s| s.status == FlightStatus::Landed)
    }));
    assert!(inbox.events.is_empty(), "{:?}", inbox.events);
}

#[test]
fn a_huge_length_prefix_resets_the_image_connection_with_neutral_and_serving_goes_on() {
    let (mut v, _f) = start_link(DjiLinkConfig::default());
    let mut p = flying(&mut v, &FORWARD);
    p.line_until(20, |l| l != NEUTRAL && !l.starts_with('+'));
    p.image.write_all(&[0x80, 0, 0, 0]).unwrap(); // 2 GiB
    p.line_until(3, |l| l == NEUTRAL);
    assert!(p.image_closed());
    assert!(until(Duration::from_secs(3), || v
        .counters()
        .invalid_frames
        == 1));
    let mut again = Phone::connect(&v);
    assert_eq!(again.line(), NEUTRAL);
}

#[test]
fn a_payload_that_is_neither_webp_nor_a_word_resets_and_a_broken_webp_too() {
    let (v, _f) = start_link(DjiLinkConfig::default());
    for (i, bad) in [
        b"\x89PNG\r\n".to_vec(),
        b"RIFF\0\0\0\0WEBPjunkjunk".to_vec(),
    ]
    .into_iter()
    .enumerate()
    {
        let mut p = Phone::connect(&v);
        assert_eq!(p.line(), NEUTRAL);
        p.frame(&bad);
        assert!(p.image_closed(), "case {i}");
        let n = i as u64 + 1;
        assert!(until(Duration::from_secs(3), || v
            .counters()
            .invalid_frames
            == n));
    }
    // An unknown lowercase word is only logged; an empty frame only a tick.
    let mut p = Phone::connect(&v);
    assert_eq!(p.line(), NEUTRAL);
    p.frame(b"some_new_word");
    p.frame(b"");
    p.frame(b"search");
    // Frames are read in order: once this image is in, the three before it were handled.
    p.frame(&webp(64, 48));
    assert!(until(Duration::from_secs(3), || v.counters().images == 1));
    assert_eq!(v.counters().invalid_frames, 2);
    assert!(v.running.link.lock().image.is_some());
}

#[test]
fn a_phone_that_vanishes_mid_frame_ends_the_session_and_may_come_back() {
    let (mut v, _f) = start_link(DjiLinkConfig::default());
    let mut p = flying(&mut v, &FORWARD);
    p.line_until(20, |l| l != NEUTRAL && !l.starts_with('+'));
    p.image.write_all(&[0, 0, 0, 100, 1, 2, 3]).unwrap();
    drop(p);
    assert!(until(Duration::from_secs(3), || !v
        .running
        .link
        .lock()
        .in_session()));
    let mut back = Phone::connect(&v);
    assert_eq!(back.line(), NEUTRAL);
    assert_eq!(v.counters().sessions, 2);
}

#[test]
fn a_phone_that_connects_and_never_sends_gets_neutral_keep_alive() {
    let (mut v, _f) = start_link(DjiLinkConfig::default());
    let mut p = Phone::connect(&v);
    v.send(&FORWARD).unwrap(); // on the ground, no images: nothing may move
    for _ in 0..15 {
        let l = p.line();
        assert!(l == NEUTRAL || l.starts_with('+'), "{l:?}");
    }
    assert!(v.running.link.lock().in_session());
}

#[test]
fn a_second_phone_is_refused_while_the_first_holds_the_session() {
    let (v, _f) = start_link(DjiLinkConfig::default());
    let mut first = Phone::connect(&v);
    assert_eq!(first.line(), NEUTRAL);
    let mut second = Phone::connect_from(&v, Ipv4Addr::new(127, 0, 0, 2));
    assert!(second.image_closed());
    assert!(until(Duration::from_secs(3), || v.counters().refused == 2));
    // The first phone's session goes on.
    assert_eq!(first.line_until(5, |l| l == NEUTRAL), NEUTRAL);
    assert_eq!(v.counters().sessions, 1);
}

#[test]
fn a_reconnect_supersedes_the_old_pair_and_starts_neutral_again() {
    let (v, _f) = start_link(DjiLinkConfig::default());
    let mut a = Phone::connect(&v);
    assert_eq!(a.line(), NEUTRAL);
    // The app reconnects without the board seeing the old pair close first.
    let mut b = Phone::connect(&v);
    assert_eq!(b.line(), NEUTRAL);
    assert_eq!(v.counters().sessions, 2);
    assert!(a.image_closed());
}

#[test]
fn images_are_frames_stamped_before_their_arrival_and_a_wrong_size_is_named() {
    let (mut v, mut f) = start_link(DjiLinkConfig::default());
    let mut p = flying(&mut v, &FORWARD);
    let now = v.running.link.clock.now();
    match f.next_frame(now + Duration::from_secs(1)).unwrap() {
        FramePoll::Frame(fr) => {
            assert_eq!(fr.image.dimensions(), (64, 48));
            // The configured 1 s latency.
            assert!(fr.capture_time < now);
        }
        other => panic!("{other:?}"),
    }
    p.frame(&webp(100, 75));
    let e = loop {
        match f.next_frame(now + Duration::from_secs(5)) {
            Err(e) => break e,
            Ok(FramePoll::NotYet) => panic!("no frame"),
            Ok(_) => {}
        }
    };
    assert!(e.to_string().contains("100x75"), "{e}");
}

#[test]
fn save_frames_writes_each_image_as_it_came() {
    let dir = std::env::temp_dir().join(format!("fl-dji-save-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let options = DjiLinkOptions {
        listen: IpAddr::V4(Ipv4Addr::LOCALHOST),
        config: DjiLinkConfig {
            image_port: 0,
            command_port: 0,
            ..DjiLinkConfig::default()
        },
        save_frames: Some(dir.clone()),
    };
    let camera = CameraModel::from_hfov(64, 48, 80.0);
    let (v, _f) = start(&options, camera, MonotonicClock::start()).unwrap();
    let mut p = Phone::connect(&v);
    assert_eq!(p.line(), NEUTRAL);
    let image = webp(64, 48);
    p.frame(&image);
    let saved = dir.join("frame-000001.webp");
    assert!(until(Duration::from_secs(3), || saved.exists()
        && v.counters().images == 1));
    assert!(until(Duration::from_secs(1), || std::fs::read(&saved).ok()
        == Some(image.clone())));
    let _ = std::fs::remove_dir_all(&dir);
}
