//! The one loop: FrameSource -> Detector -> pose -> tracker -> PhaseController -> Vehicle.
//!
//! Only this module reads a clock (the run clock it is given, and the wall clock to time the
//! detector). Shared safety lives here once: on any error the vehicle is stopped first, then the
//! error is reported; a pilot taking control ends the run with a stop; velocity commands are sent
//! only in the phases that fly on them.

use std::time::{Duration, Instant};

use anyhow::Context;
use nalgebra::Vector3;
use tracing::{info, warn};

use crate::camera::FrameSource;
use crate::control::controller::{Action, ControlCounters, ControlInput, PhaseController};
use crate::control::phase::Phase;
use crate::control::profile::ControlConfig;
use crate::fiducial::{Detector, MarkerSpec};
use crate::pose::filter::{MotionHistory, PadTracker, TrackerConfig};
use crate::pose::frames::angle_between;
use crate::pose::level_pad::{PadPoseStage, PoseConfig};
use crate::record::FrameRecord;
use crate::types::{Command, Timestamp};
use crate::vehicle::Vehicle;

/// A candidate or a jump counts as an orientation error beyond this angle (method.md §5).
pub const ORIENTATION_ERROR_RAD: f64 = 20.0 * std::f64::consts::PI / 180.0;

/// The run's clock.
pub trait Clock {
    /// Now.
    fn now(&self) -> Timestamp;
}

/// The truth about a frame, where a simulator knows it.
pub trait TruthSource {
    /// The truth at frame `seq`'s capture.
    fn frame_truth(&self, seq: u64) -> Option<crate::sim::devices::FrameTruth>;
}

/// Everything the loop is tuned by.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunConfig {
    /// The pose stage.
    pub pose: PoseConfig,
    /// The pad filter.
    pub tracker: TrackerConfig,
    /// The phase controller.
    pub control: ControlConfig,
}

/// Why the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The controller reached `Landed`.
    Landed,
    /// The frame source ended first.
    StreamEnded,
    /// The vehicle stopped accepting our commands (pilot or failsafe).
    ControlTakenAway,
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
    /// Each phase entered and when, in order.
    pub phase_entries: Vec<(Phase, Timestamp)>,
    /// When the run ended.
    pub end_time: Timestamp,
    /// One record per processed frame.
    pub records: Vec<FrameRecord>,
}

/// Runs the landing until it lands, the frames end, or control is taken away.
///
/// # Errors
/// A failing source, detector or vehicle; the vehicle has been told to stop first.
#[allow(clippy::too_many_arguments)]
pub fn run(
    source: &mut dyn FrameSource,
    detector: &mut dyn Detector,
    vehicle: &mut dyn Vehicle,
    clock: &dyn Clock,
    truth: Option<&dyn TruthSource>,
    markers: &[MarkerSpec],
    config: &RunConfig,
    progress: &mut dyn FnMut(&FrameRecord),
) -> anyhow::Result<RunOutcome> {
    let mut lp = Loop::new(source, markers, config);
    let result = lp.run(source, detector, vehicle, clock, truth, progress);
    if result.is_err() {
        if let Err(e) = vehicle.stop() {
            warn!(error = %e, "stop after an error failed too");
        }
    }
    result
}

struct Loop {
    stage: PadPoseStage,
    tracker: PadTracker,
    motion: MotionHistory,
    controller: PhaseController,
    observations: Vec<crate::fiducial::MarkerObservation>,
    records: Vec<FrameRecord>,
    phase_entries: Vec<(Phase, Timestamp)>,
    last_normal: Option<Vector3<f64>>,
    newest_capture: Timestamp,
}

impl Loop {
    fn new(source: &dyn FrameSource, markers: &[MarkerSpec], config: &RunConfig) -> Self {
        Loop {
            stage: PadPoseStage::new(config.pose, markers, source.camera()),
            tracker: PadTracker::new(config.tracker),
            motion: MotionHistory::new(Duration::from_secs(6)),
            controller: PhaseController::new(config.control),
            observations: Vec::with_capacity(32),
            records: Vec::with_capacity(4096),
            phase_entries: vec![(Phase::Takeoff, Timestamp::ZERO)],
            last_normal: None,
            newest_capture: Timestamp::ZERO,
        }
    }

    fn run(
        &mut self,
        source: &mut dyn FrameSource,
        detector: &mut dyn Detector,
        vehicle: &mut dyn Vehicle,
        clock: &dyn Clock,
        truth: Option<&dyn TruthSource>,
        progress: &mut dyn FnMut(&FrameRecord),
    ) -> anyhow::Result<RunOutcome> {
        let stop = loop {
            let Some(frame) = source.next_frame().context("camera")? else {
                break StopReason::StreamEnded;
            };
            let now = clock.now();
            let state = vehicle.state().context("vehicle telemetry")?;
            if !state.accepts_commands {
                warn!("the vehicle no longer accepts our commands: stopping");
                vehicle.stop().context("stop")?;
                break StopReason::ControlTakenAway;
            }
            self.motion.push(&state);
            self.observations.clear();
            let started = Instant::now();
            detector
                .detect(&frame, &mut self.observations)
                .with_context(|| format!("detecting in frame {}", frame.seq))?;
            let detect_ms = started.elapsed().as_secs_f64() * 1e3;
            let attitude = self
                .motion
                .at(frame.capture_time)
                .and_then(|m| m.level_from_cam);
            let estimate =
                self.stage
                    .update(frame.capture_time, &self.observations, attitude.as_ref());
            if let Some(e) = &estimate {
                self.tracker.update(&e.observation, &self.motion);
                vehicle
                    .report_target(&e.observation)
                    .context("reporting the target")?;
            }
            self.newest_capture = self.newest_capture.max(frame.capture_time);
            let tracked = self.tracker.predict(now, &self.motion);
            let before = self.controller.phase();
            let out = self.controller.step(&ControlInput {
                now,
                state: &state,
                pad: tracked.as_ref(),
                newest_capture: self.newest_capture,
                detected: estimate.is_some(),
            });
            match out.action {
                Some(Action::Takeoff(h)) => vehicle.takeoff(h).context("takeoff")?,
                Some(Action::CommitLanding) => {
                    vehicle.commit_landing().context("landing commit")?
                }
                None => {}
            }
            let flies_on_commands = matches!(
                out.phase,
                Phase::Search | Phase::Approach | Phase::YawAlign | Phase::Descent
            );
            let sent = if flies_on_commands {
                vehicle.send(&out.command).context("sending a command")?;
                out.command
            } else {
                Command::NEUTRAL
            };
            if out.phase != before {
                self.phase_entries.push((out.phase, now));
                if out.phase == Phase::Search {
                    // Searching again: the old track and choice history no longer apply.
                    self.tracker.reset();
                    self.stage.reset();
                }
            }

            let mut rec = FrameRecord {
                time_s: now.as_secs_f64(),
                seq: frame.seq,
                capture_time_s: frame.capture_time.as_secs_f64(),
                phase: out.phase.name(),
                detected: estimate.is_some(),
                markers: estimate.map_or(0, |e| e.observation.members),
                cmd_forward_mps: sent.forward_mps,
                cmd_right_mps: sent.right_mps,
                cmd_up_mps: sent.up_mps,
                cmd_yaw_rate_dps: sent.yaw_rate_dps,
                cmd_gimbal_tilt_rate_dps: sent.gimbal_tilt_rate_dps,
                height_m: state.height_m,
                heading_deg: state.heading_rad.to_degrees(),
                gimbal_tilt_deg: state.gimbal_tilt_rad.map(f64::to_degrees),
                detect_ms,
                latency_s: now.saturating_since(frame.capture_time).as_secs_f64(),
                ..FrameRecord::default()
            };
            if let Some(t) = tracked {
                (rec.filtered_east_m, rec.filtered_north_m, rec.filtered_up_m) = (
                    Some(t.target_level_m.x),
                    Some(t.target_level_m.y),
                    Some(t.target_level_m.z),
                );
            }
            let frame_truth = truth.and_then(|t| t.frame_truth(frame.seq));
            if let Some(t) = frame_truth {
                (
                    rec.true_east_m,
                    rec.true_north_m,
                    rec.true_up_m,
                    rec.true_yaw_rad,
                ) = (
                    Some(t.target_level_m.x),
                    Some(t.target_level_m.y),
                    Some(t.target_level_m.z),
                    Some(t.pad_yaw_rad),
                );
            }
            if let Some(e) = &estimate {
                let o = &e.observation;
                (rec.target_east_m, rec.target_north_m, rec.target_up_m) = (
                    Some(o.position_target.x),
                    Some(o.position_target.y),
                    Some(o.position_target.z),
                );
                (rec.u, rec.v, rec.yaw_rad) = (Some(o.u), Some(o.v), Some(o.yaw_rad));
                rec.chosen_candidate = Some(e.chosen_index as u8);
                rec.reprojection_rms_px = Some(o.candidates[0].reprojection_rms_px);
                rec.other_rms_px = Some(o.candidates[1].reprojection_rms_px);
                rec.normal_jump = self
                    .last_normal
                    .map(|n| angle_between(&n, &e.normal_cam) > ORIENTATION_ERROR_RAD);
                self.last_normal = Some(e.normal_cam);
                rec.candidate_wrong = frame_truth.map(|t| {
                    crate::geometry::candidate_is_wrong(
                        &(o.candidates[0].rotation * Vector3::z()),
                        &(o.candidates[1].rotation * Vector3::z()),
                        &(t.cam_from_pad * Vector3::z()),
                    )
                });
            }
            progress(&rec);
            self.records.push(rec);
            source.recycle(frame);
            if out.phase == Phase::Landed {
                info!(t_s = now.as_secs_f64(), "landed");
                break StopReason::Landed;
            }
        };
        Ok(RunOutcome {
            stop,
            final_phase: self.controller.phase(),
            counters: self.controller.counters(),
            phase_entries: std::mem::take(&mut self.phase_entries),
            end_time: clock.now(),
            records: std::mem::take(&mut self.records),
        })
    }
}

impl RunOutcome {
    /// Seconds spent in each phase entered, keyed by phase name, in phase order.
    pub fn phase_durations_s(&self) -> Vec<(&'static str, f64)> {
        let mut out: Vec<(Phase, f64)> = Vec::new();
        for (i, (phase, start)) in self.phase_entries.iter().enumerate() {
            let end = self
                .phase_entries
                .get(i + 1)
                .map_or(self.end_time, |(_, t)| *t);
            let d = end.saturating_since(*start).as_secs_f64();
            match out.iter_mut().find(|(p, _)| p == phase) {
                Some((_, acc)) => *acc += d,
                None => out.push((*phase, d)),
            }
        }
        out.sort_by_key(|(p, _)| *p);
        out.into_iter().map(|(p, d)| (p.name(), d)).collect()
    }
}
