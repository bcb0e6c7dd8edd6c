//! The phone double: a test double of the author's Android app for dialect T of the DJI app link
//! (dji-app-link.md §1–§5, §8), flying the built-in simulator's drone in real time.
//!
//! **This is not the app.** The app (`uzgit/Android-VideoStreamDecodingSample` at `859be35`)
//! cannot run here; this double follows the spec's [src] behaviour instead: the 50 ms app timer
//! that connects port A then port B, sends the pending image and takes at most one line; the
//! dispatch order of §3.2; Java `Float.valueOf` applied field by field; the 100 ms actuation with
//! the slider's 0.002 grid; the landing latch; the once-a-second flight-state poll; the last
//! command repeated across reconnects (gap G1). It is a TCP client of the board's two ports.
//!
//! Owns: its thread, the simulated world (built on that thread, because `Sim` is `Rc`), the
//! sockets, and a log the tests read. Refuses: anything the operator does besides pressing
//! Takeoff once (no sliders, no Land button), and dialect U.
//!
//! The design decision a reader would question: the app's timers and the aircraft run on two
//! threads (plus one line reader per session), so a slow render or WebP encode never delays a
//! tick; the simulator is stepped to the wall clock, and falls behind it, rather than stall the
//! timers, when a debug build renders too slowly to keep up (see `drone`).

mod app;
mod drone;
mod session;
pub mod wire;

#[cfg(test)]
mod tests;

use std::net::IpAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;

use crate::camera::{CameraModel, SPARK_HFOV_DEG};
use crate::sim::devices::Touchdown;
use crate::sim::scenario::Scenario;
use crate::types::{Command, FlightStatus};

/// The app's default image/event port (§1).
pub const DEFAULT_IMAGE_PORT: u16 = 14555;
/// The app's default command port (§1).
pub const DEFAULT_COMMAND_PORT: u16 = 14556;
/// Entries kept in [`PhoneLog::lines`] and [`PhoneLog::executed`]; older ones are dropped.
pub const LOG_CAP: usize = 20_000;

/// The app's preview as the board receives it: 500 × 375 dp at density 2.0, so 1000 × 750, with
/// the Spark's field of view (§2.3). The board calibrates with this model when flying the double.
pub fn preview_camera() -> CameraModel {
    CameraModel::from_hfov(1000, 750, SPARK_HFOV_DEG)
}

/// How the double is set up.
#[derive(Debug, Clone)]
pub struct PhoneOptions {
    /// The board's address (the app's address field); 127.0.0.1 in tests.
    pub board: IpAddr,
    /// The board's image/event port (port A, 14555 on the app).
    pub image_port: u16,
    /// The board's command port (port B, 14556 on the app).
    pub command_port: u16,
    /// The simulated flight; its `max_time_s` also ends the double.
    pub scenario: Scenario,
    /// The preview camera the frames are rendered with ([`preview_camera`] by default).
    pub camera: CameraModel,
    /// Seconds after the first session opens at which the operator presses Takeoff (1.0).
    pub takeoff_after_s: f64,
    /// The app's virtual-stick toggle (on): off, the aircraft gets no commands, only the gimbal.
    pub virtual_sticks: bool,
    /// Lossy WebP quality, 0..=100 (10, as the app's source).
    pub webp_quality: f32,
    /// Faults to inject (none by default).
    pub faults: PhoneFaults,
}

impl PhoneOptions {
    /// The defaults, against `board` on the given ports, flying `scenario`.
    pub fn new(board: IpAddr, image_port: u16, command_port: u16, scenario: Scenario) -> Self {
        PhoneOptions {
            board,
            image_port,
            command_port,
            scenario,
            camera: preview_camera(),
            takeoff_after_s: 1.0,
            virtual_sticks: true,
            webp_quality: 10.0,
            faults: PhoneFaults::default(),
        }
    }
}

/// Faults the double can inject, each at a time since its start.
#[derive(Default, Clone, Debug)]
pub struct PhoneFaults {
    /// From then on no image is sent; the session stays open, like a frozen preview (R6).
    pub freeze_frames_after_s: Option<f64>,
    /// At the next image after then: the prefix and half the payload, then both sockets close
    /// and the double stops for good, like a phone that vanished.
    pub vanish_mid_frame_after_s: Option<f64>,
}

/// What the double did, for the tests. Times are seconds since the double's start (its
/// simulated clock follows the wall clock from there).
#[derive(Clone, Debug, Default)]
pub struct PhoneLog {
    /// Session pairs opened.
    pub sessions: u32,
    /// Every line taken from port B, without its terminator (the newest [`LOG_CAP`]).
    pub lines: Vec<(f64, String)>,
    /// What each 100 ms actuation tick sent, in physical units: the gimbal always, the aircraft's
    /// channels 0 while virtual sticks are off (the newest [`LOG_CAP`]).
    pub executed: Vec<(f64, Command)>,
    /// Event words written to port A: takeoff, precision_hover, echoes, landed.
    pub words_sent: Vec<(f64, String)>,
    /// Toasts the app showed (including "Connecting to CB...").
    pub toasts: Vec<(f64, String)>,
    /// Image frames written whole to port A.
    pub frames_sent: u64,
    /// The simulated drone's newest status.
    pub status: FlightStatus,
    /// Why the double stopped, once it has.
    pub ended: Option<String>,
}

/// What the double's thread and its handle share.
#[derive(Debug, Default)]
struct Shared {
    log: PhoneLog,
    touchdown: Option<Touchdown>,
}

fn lock(shared: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    // Plain data, consistent after every statement: a panic elsewhere leaves nothing half-made.
    shared.lock().unwrap_or_else(|p| p.into_inner())
}

/// Appends to a capped log, dropping the oldest tenth when full (amortised: no shift per push).
fn push_capped<T>(v: &mut Vec<T>, item: T) {
    if v.len() >= LOG_CAP {
        v.drain(..LOG_CAP / 10);
    }
    v.push(item);
}

/// A running double; dropping it stops it too.
pub struct PhoneDouble {
    thread: Option<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    shared: Arc<Mutex<Shared>>,
}

impl PhoneDouble {
    /// Starts the double's threads. The simulator is built on its own thread, and this returns
    /// once that is done (well under a second); the double then connects to the board on its own.
    ///
    /// # Errors
    /// `InvalidInput` for a bad option or scenario, or the error of a refused thread.
    pub fn start(options: PhoneOptions) -> std::io::Result<PhoneDouble> {
        check(&options)?;
        let stop = Arc::new(AtomicBool::new(false));
        let shared = Arc::new(Mutex::new(Shared::default()));
        let (built_tx, built_rx) = std::sync::mpsc::sync_channel(1);
        let (thread_stop, thread_shared) = (stop.clone(), shared.clone());
        let thread = std::thread::Builder::new()
            .name("phone-double".into())
            .spawn(move || app::run(options, thread_stop, thread_shared, built_tx))?;
        let double = PhoneDouble {
            thread: Some(thread),
            stop,
            shared,
        };
        match built_rx.recv() {
            Ok(Ok(())) => Ok(double),
            Ok(Err(reason)) => Err(invalid(reason)),
            Err(_) => Err(std::io::Error::other("phone double: thread ended at start")),
        }
    }

    /// A snapshot of the log.
    pub fn log(&self) -> PhoneLog {
        lock(&self.shared).log.clone()
    }

    /// The simulated touchdown, once it happened.
    pub fn touchdown(&self) -> Option<Touchdown> {
        lock(&self.shared).touchdown
    }

    /// Stops the double, waits for its thread, and returns the final log.
    pub fn stop(mut self) -> PhoneLog {
        self.halt();
        self.log()
    }

    fn halt(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            if thread.join().is_err() {
                let mut s = lock(&self.shared);
                s.log
                    .ended
                    .get_or_insert_with(|| "the thread panicked".into());
            }
        }
    }
}

impl Drop for PhoneDouble {
    fn drop(&mut self) {
        self.halt();
    }
}

fn invalid(reason: String) -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::InvalidInput, reason)
}

/// The options the double cannot run with.
fn check(o: &PhoneOptions) -> std::io::Result<()> {
    if !(o.takeoff_after_s.is_finite() && o.takeoff_after_s >= 0.0) {
        return Err(invalid(format!(
            "phone double: takeoff_after_s is {}, expected a non-negative number of seconds",
            o.takeoff_after_s
        )));
    }
    if !(0.0..=100.0).contains(&o.webp_quality) {
        return Err(invalid(format!(
            "phone double: webp_quality is {}, expected 0..=100",
            o.webp_quality
        )));
    }
    if o.camera.width == 0 || o.camera.height == 0 {
        return Err(invalid("phone double: the camera has no pixels".into()));
    }
    Ok(())
}
