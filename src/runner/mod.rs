//! The one loop: FrameSource -> Detector -> pose -> tracker -> PhaseController -> Vehicle.
//!
//! It ticks at the control rate, with or without a new frame: each tick waits for the next frame
//! or the tick's deadline, whichever comes first, so every frame is used at once and a stalled
//! camera never freezes the commands. A tick without a frame steps the controller on the pad
//! filter's prediction. Shared safety lives here once, for every backend:
//! - the stale-input rules ([`freshness`]): neutral motion while frames or telemetry are late,
//!   a failure when they stay away;
//! - vehicle events: a pilot taking control, a late refusal, a lost link stop the run;
//! - a signal (Ctrl-C, SIGTERM) stops the run;
//! - velocity commands only in the phases that fly on them;
//! - **every way out** (landed, stream ended, control taken, error, signal) ends with
//!   `vehicle.stop()`, neutral outputs, before `run` returns.
//!
//! The loop reads only the clock it is given (the detector, and each frame's way from arrival to
//! command, are timed with the wall clock for the records alone), so a simulated run is
//! deterministic.

pub mod freshness;

use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::Context;
use nalgebra::UnitQuaternion;
use tracing::{info, warn};

pub use self::freshness::{Freshness, Hold, LoopConfig, StaleError};
use crate::camera::{CameraError, FramePoll, FrameSource};
use crate::clock::Clock;
use crate::control::controller::{Action, ControlCounters, ControlInput, PhaseController};
use crate::control::phase::Phase;
use crate::control::profile::ControlConfig;
use crate::fiducial::{Detector, MarkerObservation, MarkerSpec};
use crate::pose::filter::{MotionHistory, PadTracker, TrackedPad, TrackerConfig, TrackerUpdate};
use crate::pose::level_pad::{PadEstimate, PadPoseStage, PoseConfig};
use crate::record::build::{FrameFacts, RecordBuilder, TickFacts};
use crate::record::FrameRecord;
use crate::sim::devices::TruthSource;
use crate::types::{Command, Frame, Timestamp, VehicleState};
use crate::vehicle::{Inbox, Vehicle, VehicleError, VehicleEvent};

/// Everything the loop is tuned by.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunConfig {
    /// The pose stage.
    pub pose: PoseConfig,
    /// The pad filter.
    pub tracker: TrackerConfig,
    /// The phase controller.
    pub control: ControlConfig,
    /// Tick rate and stale-input rules.
    pub timing: LoopConfig,
}

/// Why the loop ended without an error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The controller reached `Landed`.
    Landed,
    /// The frame source ended first.
    StreamEnded,
    /// A pilot or failsafe took control away from us.
    ControlTakenAway,
    /// A signal (its number) asked the run to stop.
    Interrupted(i32),
}

/// What a run flies with. The clock is the one the source and the vehicle stamp with.
pub struct Parts<'a> {
    /// The run clock.
    pub clock: &'a dyn Clock,
    /// Where frames come from.
    pub source: &'a mut dyn FrameSource,
    /// The marker detector.
    pub detector: &'a mut dyn Detector,
    /// What is commanded.
    pub vehicle: &'a mut dyn Vehicle,
    /// The truth, for the records (the simulator).
    pub truth: Option<&'a dyn TruthSource>,
}

/// How the outside world reaches into a run.
pub struct Hooks<'a> {
    /// A signal handler stores the signal's number here; the loop stops at the next tick.
    pub interrupt: Option<&'a AtomicUsize>,
    /// Called with each tick's record.
    pub progress: &'a mut dyn FnMut(&FrameRecord),
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// Why it ended.
    pub stop: StopReason,
    /// The last phase.
    pub final_phase: Phase,
    /// Searches and pad losses.
    pub counters: ControlCounters,
    /// When the run ended.
    pub end_time: Timestamp,
    /// One record per tick.
    pub records: Vec<FrameRecord>,
    /// Wall time from each frame's arrival to the command sent on it (detect, pose, filter,
    /// controller, command out), milliseconds, one per frame in order; the frame's rendering or
    /// reception is before its arrival and not counted.
    pub frame_to_command_ms: Vec<f64>,
}

/// A failure the loop itself detects (the others come from the source, detector or vehicle).
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// Frames or telemetry stayed away.
    #[error(transparent)]
    Stale(#[from] StaleError),
    /// A telemetry sample older than one already received: the backend's clock is broken.
    #[error("{vehicle}: telemetry went back in time, from {newest_s:.3} s to {sample_s:.3} s")]
    TelemetryBackwards {
        /// The vehicle.
        vehicle: String,
        /// The newest sample so far, run seconds.
        newest_s: f64,
        /// The sample that came after it, run seconds.
        sample_s: f64,
    },
}

/// Runs the landing until it lands, the frames end, control is taken away or a signal comes.
/// Whatever the way out, the vehicle has been told to stop (neutral outputs) when this returns.
///
/// # Errors
/// A failing source, detector or vehicle, a vehicle event that ends the run (a refusal, a lost
/// link), or inputs that stayed stale ([`LoopError`]).
pub fn run(
    parts: Parts,
    markers: &[MarkerSpec],
    config: &RunConfig,
    hooks: Hooks,
) -> anyhow::Result<RunOutcome> {
    let Parts {
        clock,
        source,
        detector,
        vehicle,
        truth,
    } = parts;
    let mut lp = Loop::new(source, markers, config, clock.now());
    let mut io = Io {
        clock,
        source,
        detector,
        vehicle,
        truth,
    };
    let result = lp.fly(&mut io, hooks);
    let stopped = io.vehicle.stop();
    match (result, stopped) {
        (Ok(stop), Ok(())) => Ok(lp.outcome(stop, clock.now())),
        (Ok(_), Err(e)) => Err(e).context("stopping the vehicle"),
        (Err(e), Ok(())) => Err(e),
        (Err(e), Err(stop_error)) => {
            warn!(error = %stop_error, "stop after an error failed too");
            Err(e)
        }
    }
}

/// The loop's borrowed devices.
struct Io<'a> {
    clock: &'a dyn Clock,
    source: &'a mut dyn FrameSource,
    detector: &'a mut dyn Detector,
    vehicle: &'a mut dyn Vehicle,
    truth: Option<&'a dyn TruthSource>,
}

/// The pipeline's state between ticks.
struct Loop {
    timing: LoopConfig,
    stage: PadPoseStage,
    tracker: PadTracker,
    motion: MotionHistory,
    controller: PhaseController,
    fresh: Freshness,
    inbox: Inbox,
    observations: Vec<MarkerObservation>,
    records: RecordBuilder,
    latest: Option<VehicleState>,
    newest_capture: Timestamp,
    newest_detected: bool,
    started: bool,
    hold: Option<Hold>,
    skipped_samples: u64,
    skipped_frames: u64,
    last_sent: Command,
    tracked: Option<TrackedPad>,
    frame_to_command_ms: Vec<f64>,
}

/// What a frame gave in one tick.
struct Seen {
    frame: Frame,
    level_from_cam: Option<UnitQuaternion<f64>>,
    detect_ms: f64,
    estimate: Option<PadEstimate>,
    update: Option<TrackerUpdate>,
}

impl Loop {
    fn new(
        source: &dyn FrameSource,
        markers: &[MarkerSpec],
        config: &RunConfig,
        start: Timestamp,
    ) -> Self {
        Loop {
            timing: config.timing,
            stage: PadPoseStage::new(config.pose, markers, source.camera()),
            tracker: PadTracker::new(config.tracker),
            motion: MotionHistory::new(std::time::Duration::from_secs(6)),
            controller: PhaseController::new(config.control),
            fresh: Freshness::new(config.timing, start),
            inbox: Inbox::default(),
            observations: Vec::with_capacity(32),
            records: RecordBuilder::new(),
            latest: None,
            newest_capture: Timestamp::ZERO,
            newest_detected: false,
            started: false,
            hold: None,
            skipped_samples: 0,
            skipped_frames: 0,
            last_sent: Command::NEUTRAL,
            tracked: None,
            frame_to_command_ms: Vec::with_capacity(4096),
        }
    }

    fn fly(&mut self, io: &mut Io, hooks: Hooks) -> anyhow::Result<StopReason> {
        let mut deadline = io.clock.now() + self.timing.tick();
        loop {
            if let Some(signal) = hooks.interrupt.map(|i| i.load(Ordering::Relaxed)) {
                if signal != 0 {
                    warn!(signal, "interrupted: stopping");
                    return Ok(StopReason::Interrupted(signal as i32));
                }
            }
            let poll = match io.source.next_frame(deadline) {
                // One bad frame is not a dead camera: skip it, as a late frame would be.
                Err(CameraError::Malformed { seq, reason }) => {
                    self.skipped_frames += 1;
                    if self.skipped_frames.is_power_of_two() {
                        warn!(seq, %reason, skipped = self.skipped_frames, "frame skipped");
                    }
                    FramePoll::NotYet
                }
                other => other.context("camera")?,
            };
            let arrived = std::time::Instant::now();
            let seen = match poll {
                FramePoll::Ended => return Ok(StopReason::StreamEnded),
                FramePoll::NotYet => None,
                FramePoll::Frame(frame) => Some(self.see(io, frame)?),
            };
            let now = io.clock.now();
            if let Some(stop) = self.take_inbox(io.vehicle, now)? {
                return Ok(stop);
            }
            if seen.is_some() {
                self.fresh.frame_arrived(now);
            }
            let phase = self.tick(io, now)?;
            if seen.is_some() {
                let ms = arrived.elapsed().as_secs_f64() * 1e3;
                self.frame_to_command_ms.push(ms);
            }
            let record = self.record(io, now, phase, seen.as_ref());
            (hooks.progress)(record);
            if let Some(s) = seen {
                io.source.recycle(s.frame);
            }
            if phase == Phase::Landed {
                info!(t_s = now.as_secs_f64(), "landed");
                return Ok(StopReason::Landed);
            }
            deadline = now + self.timing.tick();
        }
    }

    /// Detects the pad in `frame` and feeds the filter and the vehicle's precision landing.
    fn see(&mut self, io: &mut Io, frame: Frame) -> anyhow::Result<Seen> {
        self.observations.clear();
        let started = std::time::Instant::now();
        io.detector
            .detect(&frame, &mut self.observations)
            .with_context(|| format!("detecting in frame {}", frame.seq))?;
        let detect_ms = started.elapsed().as_secs_f64() * 1e3;
        let attitude = self
            .motion
            .at(frame.capture_time)
            .and_then(|m| m.level_from_cam);
        let estimate = self
            .stage
            .update(frame.capture_time, &self.observations, attitude.as_ref());
        let mut update = None;
        if let Some(e) = &estimate {
            update = Some(self.tracker.update(&e.observation, &self.motion));
            io.vehicle
                .report_target(&e.observation)
                .context("reporting the target")?;
        }
        self.newest_capture = self.newest_capture.max(frame.capture_time);
        self.newest_detected = estimate.is_some();
        Ok(Seen {
            frame,
            level_from_cam: attitude,
            detect_ms,
            estimate,
            update,
        })
    }

    /// Takes the telemetry and events that arrived since the last tick. The inbox's buffers are
    /// kept from tick to tick, so polling allocates nothing once warm.
    fn take_inbox(
        &mut self,
        vehicle: &mut dyn Vehicle,
        now: Timestamp,
    ) -> anyhow::Result<Option<StopReason>> {
        self.inbox.clear();
        vehicle.poll(&mut self.inbox).context("vehicle telemetry")?;
        let states = std::mem::take(&mut self.inbox.states);
        for state in &states {
            self.accept(vehicle.name(), *state)?;
        }
        self.inbox.states = states;
        for event in self.inbox.events.drain(..) {
            let name = vehicle.name();
            match event {
                VehicleEvent::ControlTaken { by } => {
                    warn!(vehicle = name, %by, t_s = now.as_secs_f64(), "control taken away: stopping");
                    return Ok(Some(StopReason::ControlTakenAway));
                }
                VehicleEvent::Refused { what, reason } => {
                    let vehicle = name.to_string();
                    return Err(VehicleError::Refused {
                        vehicle,
                        what,
                        reason,
                    }
                    .into());
                }
                VehicleEvent::LinkLost { reason } => {
                    let peer = name.to_string();
                    return Err(VehicleError::LinkLost { peer, reason }.into());
                }
                VehicleEvent::Notice(text) => info!(vehicle = name, %text, "vehicle says"),
            }
        }
        Ok(None)
    }

    /// One telemetry sample: skipped when not finite, an error when it goes back in time.
    fn accept(&mut self, vehicle: &str, state: VehicleState) -> Result<(), LoopError> {
        if !state.is_finite() {
            self.skipped_samples += 1;
            if self.skipped_samples.is_power_of_two() {
                warn!(
                    vehicle,
                    skipped = self.skipped_samples,
                    "non-finite telemetry skipped"
                );
            }
            return Ok(());
        }
        if let Some(newest) = &self.latest {
            if state.time < newest.time {
                return Err(LoopError::TelemetryBackwards {
                    vehicle: vehicle.to_string(),
                    newest_s: newest.time.as_secs_f64(),
                    sample_s: state.time.as_secs_f64(),
                });
            }
        }
        self.motion.push(&state);
        self.fresh.telemetry(state.time);
        self.latest = Some(state);
        Ok(())
    }

    /// Steps the controller (unless inputs are stale) and carries out what it asks; returns the
    /// phase after the tick.
    fn tick(&mut self, io: &mut Io, now: Timestamp) -> anyhow::Result<Phase> {
        let phase = self.controller.phase();
        let hold = self
            .fresh
            .judge(now, self.started, flies_on_commands(phase))
            .map_err(LoopError::from)?;
        self.note_hold(hold, now);
        self.tracked = self.tracker.predict(now, &self.motion);
        self.last_sent = Command::NEUTRAL;
        let (Some(state), None) = (self.latest, hold) else {
            self.controller.skipped_step();
            if flies_on_commands(phase) {
                io.vehicle
                    .send(&Command::NEUTRAL)
                    .context("sending neutral")?;
            }
            return Ok(phase);
        };
        self.started = true;
        let out = self.controller.step(&ControlInput {
            now,
            state: &state,
            pad: self.tracked.as_ref(),
            newest_capture: self.newest_capture,
            detected: self.newest_detected,
        });
        match out.action {
            Some(Action::Takeoff(h)) => io.vehicle.takeoff(h).context("takeoff")?,
            Some(Action::CommitLanding) => {
                // The autopilot's landing starts from hold, never from our last descent command.
                io.vehicle
                    .send(&Command::NEUTRAL)
                    .context("sending neutral")?;
                io.vehicle.commit_landing().context("landing commit")?
            }
            None => {}
        }
        if flies_on_commands(out.phase) {
            io.vehicle.send(&out.command).context("sending a command")?;
        }
        if out.phase != phase && out.phase == Phase::Search {
            // Searching again: the old track and choice history no longer apply.
            self.tracker.reset();
            self.stage.reset();
            self.records.search_restarted();
        }
        if flies_on_commands(out.phase) {
            self.last_sent = out.command;
        }
        Ok(out.phase)
    }

    /// Logs a change of the hold state once, not every tick.
    fn note_hold(&mut self, hold: Option<Hold>, now: Timestamp) {
        if hold == self.hold {
            return;
        }
        let t_s = now.as_secs_f64();
        match hold {
            Some(h) if h != Hold::Starting => warn!(reason = h.name(), t_s, "holding still"),
            Some(_) => {}
            None if self.hold.is_some_and(|h| h != Hold::Starting) => {
                info!(t_s, "inputs fresh again: resuming")
            }
            None => {}
        }
        self.hold = hold;
    }

    fn record(
        &mut self,
        io: &Io,
        now: Timestamp,
        phase: Phase,
        seen: Option<&Seen>,
    ) -> &FrameRecord {
        let frame = seen.map(|s| FrameFacts {
            frame: &s.frame,
            detect_ms: s.detect_ms,
            estimate: s.estimate.as_ref(),
            update: s.update,
            truth: io.truth.and_then(|t| t.frame_truth(s.frame.seq)),
            level_from_cam: s.level_from_cam,
        });
        self.records.push(&TickFacts {
            now,
            phase,
            sent: self.last_sent,
            state: self.latest.as_ref(),
            frame,
            tracked: self.tracked.as_ref(),
        })
    }

    fn outcome(&mut self, stop: StopReason, end_time: Timestamp) -> RunOutcome {
        RunOutcome {
            stop,
            final_phase: self.controller.phase(),
            counters: self.controller.counters(),
            end_time,
            records: std::mem::take(&mut self.records).into_records(),
            frame_to_command_ms: std::mem::take(&mut self.frame_to_command_ms),
        }
    }
}

/// The phases that fly on our velocity commands; takeoff and landing are the vehicle's own.
pub fn flies_on_commands(phase: Phase) -> bool {
    matches!(
        phase,
        Phase::Search | Phase::Approach | Phase::YawAlign | Phase::Descent
    )
}
