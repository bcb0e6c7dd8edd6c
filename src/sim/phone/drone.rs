//! The aircraft and its live video, as the app sees them through the DJI SDK: the simulator on a
//! thread of its own, stepped to the wall clock, rendering the preview and encoding it to WebP.
//!
//! Why a thread of its own: rendering and encoding a 1000 × 750 frame takes tens of
//! milliseconds optimised and about half a second in a debug build, and the app's timers (the
//! 50 ms tick, the 100 ms actuation, the keep-alive) must not wait for it. When rendering cannot
//! keep up, the simulator advances at most [`MAX_STEP_S`] per pass, so simulated time falls
//! behind the wall clock instead of the stepping stalling; optimised it keeps up.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender, SyncSender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tracing::warn;

use super::{lock, PhoneFaults, Shared};
use crate::camera::{CameraModel, FramePoll, FrameSource};
use crate::sim::devices::{Sim, SimCamera, TruthSource};
use crate::sim::scenario::Scenario;
use crate::types::{Command, Frame, Timestamp, VehicleState};

/// The most simulated time one pass advances, seconds.
const MAX_STEP_S: f64 = 0.05;
/// The pause between passes once the simulator has caught up with the wall clock.
const IDLE: Duration = Duration::from_millis(5);

/// What the app asks of the aircraft (the SDK calls it makes).
#[derive(Debug, Clone, Copy)]
pub enum Order {
    /// Virtual-stick and gimbal speed data, in physical units.
    Command(Command),
    /// `startTakeoff`, to this height, metres.
    Takeoff(f64),
    /// `startLanding`.
    Land,
}

/// The app's handle on the aircraft thread.
pub struct Drone {
    orders: Sender<Order>,
    /// The newest encoded preview frame not yet taken by the app ("pending image").
    pending: Arc<Mutex<Option<Vec<u8>>>>,
    /// Why the simulated run ended, once it has.
    ended: Arc<Mutex<Option<String>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// What the aircraft thread needs.
pub struct DroneSetup {
    /// The flight.
    pub scenario: Scenario,
    /// The preview camera.
    pub camera: CameraModel,
    /// WebP quality, 0..=100.
    pub webp_quality: f32,
    /// The image faults (freezing).
    pub faults: PhoneFaults,
    /// Time zero of the double, shared with the app.
    pub start: Instant,
}

impl Drone {
    /// Starts the thread, builds the simulator there and waits for it.
    ///
    /// # Errors
    /// The scenario's error, or a refused thread.
    pub fn start(setup: DroneSetup, shared: Arc<Mutex<Shared>>) -> Result<Drone, String> {
        let (orders, orders_rx) = mpsc::channel();
        let pending = Arc::new(Mutex::new(None));
        let ended = Arc::new(Mutex::new(None));
        let stop = Arc::new(AtomicBool::new(false));
        let (built_tx, built_rx) = mpsc::sync_channel(1);
        let worker = Worker {
            setup,
            shared,
            orders: orders_rx,
            pending: pending.clone(),
            ended: ended.clone(),
            stop: stop.clone(),
        };
        let thread = std::thread::Builder::new()
            .name("phone-drone".into())
            .spawn(move || worker.run(built_tx))
            .map_err(|e| format!("phone double: cannot start the aircraft thread: {e}"))?;
        let drone = Drone {
            orders,
            pending,
            ended,
            stop,
            thread: Some(thread),
        };
        match built_rx.recv() {
            Ok(Ok(())) => Ok(drone),
            Ok(Err(reason)) => Err(reason),
            Err(_) => Err("phone double: the aircraft thread ended at start".into()),
        }
    }

    /// Sends an SDK call; a thread already gone has nothing left to fly.
    pub fn order(&self, order: Order) {
        let _ = self.orders.send(order);
    }

    /// Takes the pending image, if there is one.
    pub fn take_pending(&self) -> Option<Vec<u8>> {
        lock_slot(&self.pending).take()
    }

    /// Why the simulated run ended, once it has.
    pub fn ended(&self) -> Option<String> {
        lock_slot(&self.ended).clone()
    }
}

impl Drop for Drone {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            if thread.join().is_err() {
                *lock_slot(&self.ended) = Some("the aircraft thread panicked".into());
            }
        }
    }
}

fn lock_slot<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A slot is replaced whole: a panic elsewhere leaves nothing half-made.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

struct Worker {
    setup: DroneSetup,
    shared: Arc<Mutex<Shared>>,
    orders: Receiver<Order>,
    pending: Arc<Mutex<Option<Vec<u8>>>>,
    ended: Arc<Mutex<Option<String>>>,
    stop: Arc<AtomicBool>,
}

impl Worker {
    fn run(self, built: SyncSender<Result<(), String>>) {
        // The camera renders the preview's size and this double is the app: the scaling and
        // the WebP are its own stages, not the simulated camera's.
        let mut scenario = self.setup.scenario.clone();
        scenario.pipeline.output_size = None;
        scenario.pipeline.webp_quality = None;
        let sim = match Sim::new(&scenario, self.setup.camera.clone()) {
            Ok(sim) => sim,
            Err(e) => {
                let _ = built.send(Err(format!("phone double: {e}")));
                return;
            }
        };
        let _ = built.send(Ok(()));
        let mut camera = sim.frame_source();
        let mut telemetry = Vec::with_capacity(64);
        while !self.stop.load(Ordering::Relaxed) {
            self.apply_orders(&sim);
            let wall_s = self.setup.start.elapsed().as_secs_f64();
            let sim_s = sim.now().as_secs_f64();
            let target = wall_s.min(sim_s + MAX_STEP_S);
            match camera.next_frame(Timestamp::from_secs_f64(target)) {
                Ok(FramePoll::Frame(frame)) => self.on_frame(&mut camera, frame),
                Ok(FramePoll::NotYet) => {}
                Ok(FramePoll::Ended) => return self.end(end_reason(&sim, &self.setup)),
                Err(e) => return self.end(format!("simulated camera: {e}")),
            }
            self.report(&sim, &mut telemetry);
            if target >= wall_s {
                std::thread::sleep(IDLE);
            }
        }
    }

    fn apply_orders(&self, sim: &Sim) {
        while let Ok(order) = self.orders.try_recv() {
            let refused = match order {
                Order::Command(cmd) => {
                    sim.set_command(cmd);
                    None
                }
                Order::Takeoff(height_m) => {
                    sim.start_takeoff(height_m).err().map(|s| ("Takeoff", s))
                }
                Order::Land => sim.start_landing().err().map(|s| ("Landing", s)),
            };
            if let Some((what, status)) = refused {
                warn!(what, ?status, "phone double: the aircraft refused");
                let t = self.setup.start.elapsed().as_secs_f64();
                let text = format!("{what} failed: the drone is {status:?}");
                lock(&self.shared).log.toasts.push((t, text));
            }
        }
    }

    /// A preview frame becomes the pending image unless one is still waiting (§2.3).
    fn on_frame(&self, camera: &mut SimCamera, frame: Frame) {
        let now_s = self.setup.start.elapsed().as_secs_f64();
        let frozen = self
            .setup
            .faults
            .freeze_frames_after_s
            .is_some_and(|t| now_s >= t);
        if !frozen && lock_slot(&self.pending).is_none() {
            let payload = encode_grey(&frame.image, self.setup.webp_quality);
            *lock_slot(&self.pending) = Some(payload);
        }
        camera.recycle(frame);
    }

    fn report(&self, sim: &Sim, telemetry: &mut Vec<VehicleState>) {
        sim.drain_telemetry(telemetry);
        let status = telemetry.last().map(|t| t.status);
        telemetry.clear();
        let touchdown = sim.touchdown();
        let mut s = lock(&self.shared);
        if let Some(status) = status {
            s.log.status = status;
        }
        s.touchdown = s.touchdown.or(touchdown);
    }

    fn end(&self, reason: String) {
        *lock_slot(&self.ended) = Some(reason);
    }
}

fn end_reason(sim: &Sim, setup: &DroneSetup) -> String {
    match sim.touchdown() {
        Some(t) => format!(
            "the simulated run ended: landed at {:.1} s, {:.3} m from the pad centre",
            t.time_s, t.error_m
        ),
        None => format!(
            "the simulated run ended: max_time_s {} s reached",
            setup.scenario.max_time_s
        ),
    }
}

/// The app's frame ([`crate::sim::app_webp::encode_grey`]). An encoder failure gives the empty
/// payload, as the app sends when it cannot encode (§2.2 rule 1).
pub fn encode_grey(image: &image::GrayImage, quality: f32) -> Vec<u8> {
    crate::sim::app_webp::encode_grey(image, quality).unwrap_or_else(|e| {
        warn!(error = %e, "phone double: WebP encoding failed; sending an empty frame");
        Vec::new()
    })
}
