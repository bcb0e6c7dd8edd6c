//! Latency-aware tracking of the pad (method.md §6.1, §6.3).
//!
//! Each observation is as old as its frame. [`MotionHistory`] dead-reckons the drone from its own
//! telemetry (velocity and heading), so an observation captured at `t_c` is placed in a fixed
//! odometry frame with the drone's pose at `t_c`, filtered there, and predicted back to the
//! present with the drone's pose now. The pad is static, so the filter is a constant-position
//! Kalman filter with innovation gating: a candidate flip that slips through the ambiguity choice
//! is rejected instead of jerking the controls.
//!
//! The design decision a reader would question: odometry comes from integrating reported velocity
//! rather than a position fix, because every backend reports velocity (the DJI link reports no
//! position); its drift over the few seconds of latency is absorbed by the process noise.

use std::collections::VecDeque;
use std::time::Duration;

use nalgebra::{UnitQuaternion, Vector3};

use super::frames::{level_from_world, world_from_level, wrap_pi};
use crate::types::{PadObservation, Timestamp, VehicleState};

/// The drone's dead-reckoned pose at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionSample {
    /// When.
    pub time: Timestamp,
    /// Position in the odometry frame (east, north, up), metres.
    pub position_m: Vector3<f64>,
    /// Velocity (east, north, up), m/s.
    pub velocity_mps: Vector3<f64>,
    /// Heading, radians, + clockwise.
    pub heading_rad: f64,
    /// Camera attitude, when the vehicle reports it.
    pub level_from_cam: Option<UnitQuaternion<f64>>,
}

/// A bounded history of the drone's motion, fed from telemetry.
#[derive(Debug, Clone)]
pub struct MotionHistory {
    samples: VecDeque<MotionSample>,
    span: Duration,
}

impl MotionHistory {
    /// Keeps at least `span` of history (longer than the worst capture-to-processing latency).
    pub fn new(span: Duration) -> Self {
        MotionHistory {
            samples: VecDeque::with_capacity(512),
            span,
        }
    }

    /// Appends the latest telemetry; samples not newer than the last one are ignored.
    pub fn push(&mut self, state: &VehicleState) {
        let position_m = match self.samples.back() {
            Some(last) if state.time <= last.time => return,
            Some(last) => {
                let dt = state.time.saturating_since(last.time).as_secs_f64();
                last.position_m + 0.5 * (last.velocity_mps + state.velocity_enu_mps) * dt
            }
            None => Vector3::zeros(),
        };
        self.samples.push_back(MotionSample {
            time: state.time,
            position_m,
            velocity_mps: state.velocity_enu_mps,
            heading_rad: state.heading_rad,
            level_from_cam: state.level_from_cam,
        });
        while self.samples.len() > 2
            && state.time.saturating_since(self.samples[1].time) > self.span
        {
            self.samples.pop_front();
        }
    }

    /// The pose at `t`, interpolated between samples; extrapolated with the velocity past the
    /// newest one; clamped to the oldest. `None` before any telemetry.
    pub fn at(&self, t: Timestamp) -> Option<MotionSample> {
        let newest = self.samples.back()?;
        if t >= newest.time {
            let dt = t.saturating_since(newest.time).as_secs_f64();
            return Some(MotionSample {
                time: t,
                position_m: newest.position_m + newest.velocity_mps * dt,
                ..*newest
            });
        }
        let i = self.samples.partition_point(|s| s.time <= t);
        if i == 0 {
            return self.samples.front().copied();
        }
        let (a, b) = (&self.samples[i - 1], &self.samples[i]);
        let span = b.time.saturating_since(a.time).as_secs_f64();
        let w = if span > 0.0 {
            t.saturating_since(a.time).as_secs_f64() / span
        } else {
            0.0
        };
        let level_from_cam = match (a.level_from_cam, b.level_from_cam) {
            (Some(qa), Some(qb)) => Some(qa.slerp(&qb, w)),
            (qa, qb) => qa.or(qb),
        };
        Some(MotionSample {
            time: t,
            position_m: a.position_m.lerp(&b.position_m, w),
            velocity_mps: a.velocity_mps.lerp(&b.velocity_mps, w),
            heading_rad: a.heading_rad + w * wrap_pi(b.heading_rad - a.heading_rad),
            level_from_cam,
        })
    }
}

/// Tuning of the pad filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    /// Measurement standard deviation at zero range, metres.
    pub position_sd_m: f64,
    /// Growth of the measurement standard deviation per metre of range.
    pub position_sd_per_m: f64,
    /// Random-walk standard deviation of the pad's odometry-frame position, m per sqrt(s)
    /// (odometry drift and wind).
    pub process_sd_m: f64,
    /// Measurement standard deviation of the pad yaw, radians.
    pub yaw_sd_rad: f64,
    /// Innovations beyond this many standard deviations are rejected.
    pub gate_sigma: f64,
    /// After this many rejections in a row the filter restarts from the measurement.
    pub max_rejections: u32,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            position_sd_m: 0.01,
            position_sd_per_m: 0.02,
            process_sd_m: 0.03,
            yaw_sd_rad: 0.05,
            gate_sigma: 5.0,
            max_rejections: 3,
        }
    }
}

/// The tracked pad, predicted to the present.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackedPad {
    /// The pad relative to the drone now, level frame (east = right, north = forward, up), metres.
    pub target_level_m: Vector3<f64>,
    /// The pad's yaw relative to the heading now, radians, + clockwise.
    pub yaw_rad: f64,
    /// The latest accepted observation's `u`.
    pub u: f64,
    /// The latest accepted observation's `v`.
    pub v: f64,
    /// Capture time of the latest accepted observation.
    pub last_capture: Timestamp,
}

/// What the filter did with a measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpdateOutcome {
    /// First measurement, or a restart after rejections.
    Started,
    /// Merged into the estimate.
    Accepted,
    /// Outside the gate; ignored.
    Rejected,
    /// No motion history to place it with.
    NoMotion,
}

/// How far an observation was from the filter's estimate, when there was one to compare with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation {
    /// Norm of the position innovation: measured minus estimated pad position, odometry frame,
    /// metres.
    pub position_m: f64,
    /// `position_m` in standard deviations of its predicted spread (estimate and measurement);
    /// the gate compares this with [`TrackerConfig::gate_sigma`].
    pub position_sigma: f64,
}

/// What [`PadTracker::update`] did with an observation, and the innovation it judged it by.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerUpdate {
    /// What the filter did.
    pub outcome: UpdateOutcome,
    /// The innovation; `None` when there was no estimate to compare with (the first observation,
    /// or no motion history).
    pub innovation: Option<Innovation>,
}

impl TrackerUpdate {
    /// Whether the gate rejected the observation; `None` when the filter could not judge it
    /// (no motion history to place it with).
    pub fn gated(&self) -> Option<bool> {
        match self.outcome {
            UpdateOutcome::Rejected => Some(true),
            UpdateOutcome::Started | UpdateOutcome::Accepted => Some(false),
            UpdateOutcome::NoMotion => None,
        }
    }

    fn without_innovation(outcome: UpdateOutcome) -> Self {
        TrackerUpdate {
            outcome,
            innovation: None,
        }
    }
}

/// A constant-position Kalman filter on the pad's place in the odometry frame.
#[derive(Debug, Clone)]
pub struct PadTracker {
    config: TrackerConfig,
    state: Option<TrackState>,
    rejections: u32,
}

#[derive(Debug, Clone, Copy)]
struct TrackState {
    pad_m: Vector3<f64>,
    var_m2: f64,
    yaw_rad: f64,
    yaw_var: f64,
    time: Timestamp,
    last: PadObservation,
}

impl PadTracker {
    /// An empty tracker.
    pub fn new(config: TrackerConfig) -> Self {
        PadTracker {
            config,
            state: None,
            rejections: 0,
        }
    }

    /// Forgets the pad.
    pub fn reset(&mut self) {
        self.state = None;
        self.rejections = 0;
    }

    /// Merges an observation, placing it with the drone's pose at its capture time.
    pub fn update(&mut self, obs: &PadObservation, motion: &MotionHistory) -> TrackerUpdate {
        let Some(then) = motion.at(obs.capture_time) else {
            return TrackerUpdate::without_innovation(UpdateOutcome::NoMotion);
        };
        let pad_m = then.position_m + world_from_level(then.heading_rad, &obs.position_target);
        let yaw_rad = wrap_pi(then.heading_rad + obs.yaw_rad);
        let range = obs.position_target.norm();
        let meas_var = (self.config.position_sd_m + self.config.position_sd_per_m * range).powi(2);
        let yaw_meas_var = self.config.yaw_sd_rad.powi(2);
        let start = TrackState {
            pad_m,
            var_m2: meas_var,
            yaw_rad,
            yaw_var: yaw_meas_var,
            time: obs.capture_time,
            last: *obs,
        };
        let Some(s) = self.state.as_mut() else {
            self.state = Some(start);
            return TrackerUpdate::without_innovation(UpdateOutcome::Started);
        };
        let dt = obs.capture_time.saturating_since(s.time).as_secs_f64();
        let var = s.var_m2 + self.config.process_sd_m.powi(2) * dt;
        let innovation = pad_m - s.pad_m;
        let yaw_innovation = wrap_pi(yaw_rad - s.yaw_rad);
        let pos_sigma = innovation.norm() / (var + meas_var).sqrt();
        let yaw_var = s.yaw_var + (0.02f64).powi(2) * dt;
        let yaw_sigma = yaw_innovation.abs() / (yaw_var + yaw_meas_var).sqrt();
        let judged = |outcome| TrackerUpdate {
            outcome,
            innovation: Some(Innovation {
                position_m: innovation.norm(),
                position_sigma: pos_sigma,
            }),
        };
        if pos_sigma > self.config.gate_sigma || yaw_sigma > self.config.gate_sigma {
            self.rejections += 1;
            if self.rejections > self.config.max_rejections {
                self.state = Some(start);
                self.rejections = 0;
                return judged(UpdateOutcome::Started);
            }
            return judged(UpdateOutcome::Rejected);
        }
        self.rejections = 0;
        let k = var / (var + meas_var);
        s.pad_m += k * innovation;
        s.var_m2 = (1.0 - k) * var;
        let ky = yaw_var / (yaw_var + yaw_meas_var);
        s.yaw_rad = wrap_pi(s.yaw_rad + ky * yaw_innovation);
        s.yaw_var = (1.0 - ky) * yaw_var;
        s.time = s.time.max(obs.capture_time);
        s.last = *obs;
        judged(UpdateOutcome::Accepted)
    }

    /// The pad predicted to `now` with the drone's pose now; `None` when not tracking.
    pub fn predict(&self, now: Timestamp, motion: &MotionHistory) -> Option<TrackedPad> {
        let s = self.state.as_ref()?;
        let here = motion.at(now)?;
        Some(TrackedPad {
            target_level_m: level_from_world(here.heading_rad, &(s.pad_m - here.position_m)),
            yaw_rad: wrap_pi(s.yaw_rad - here.heading_rad),
            u: s.last.u,
            v: s.last.v,
            last_capture: s.last.capture_time,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{FlightStatus, PadPoseCandidate};

    fn state(t: f64, vel: Vector3<f64>, heading: f64) -> VehicleState {
        VehicleState {
            time: Timestamp::from_secs_f64(t),
            velocity_enu_mps: vel,
            heading_rad: heading,
            ..crate::test_support::vehicle_state(FlightStatus::Flying, 1.2)
        }
    }

    fn obs(t: f64, target: Vector3<f64>, yaw: f64) -> PadObservation {
        let c = PadPoseCandidate {
            rotation: UnitQuaternion::identity(),
            translation_m: target,
            reprojection_rms_px: 0.1,
        };
        PadObservation {
            capture_time: Timestamp::from_secs_f64(t),
            position_target: target,
            u: 0.0,
            v: 0.0,
            yaw_rad: yaw,
            candidates: [c, c],
            members: 1,
        }
    }

    #[test]
    fn prediction_removes_the_latency() {
        // The drone flies north at 0.2 m/s; the pad is 2 m ahead at t = 0. A frame captured at
        // t = 0 arrives at t = 1.5: the pad is then 1.7 m ahead.
        let mut motion = MotionHistory::new(Duration::from_secs(5));
        for i in 0..=30 {
            motion.push(&state(i as f64 * 0.05, Vector3::new(0.0, 0.2, 0.0), 0.0));
        }
        let mut tracker = PadTracker::new(TrackerConfig::default());
        assert_eq!(
            tracker.update(&obs(0.0, Vector3::new(0.0, 2.0, -1.2), 0.0), &motion),
            TrackerUpdate {
                outcome: UpdateOutcome::Started,
                innovation: None
            }
        );
        let now = tracker
            .predict(Timestamp::from_secs_f64(1.5), &motion)
            .expect("tracking");
        assert!(
            (now.target_level_m - Vector3::new(0.0, 1.7, -1.2)).norm() < 1e-9,
            "{:?}",
            now.target_level_m
        );
    }

    #[test]
    fn prediction_follows_the_heading() {
        // Spinning clockwise at 90 deg/s for 1 s turns a pad dead ahead to the left.
        let mut motion = MotionHistory::new(Duration::from_secs(5));
        for i in 0..=20 {
            let t = i as f64 * 0.05;
            motion.push(&state(t, Vector3::zeros(), t * std::f64::consts::FRAC_PI_2));
        }
        let mut tracker = PadTracker::new(TrackerConfig::default());
        tracker.update(&obs(0.0, Vector3::new(0.0, 2.0, -1.2), 0.3), &motion);
        let now = tracker
            .predict(Timestamp::from_secs_f64(1.0), &motion)
            .expect("tracking");
        assert!(
            (now.target_level_m - Vector3::new(-2.0, 0.0, -1.2)).norm() < 1e-6,
            "{:?}",
            now.target_level_m
        );
        assert!((now.yaw_rad - (0.3 - std::f64::consts::FRAC_PI_2)).abs() < 1e-6);
    }

    #[test]
    fn a_flipped_outlier_is_rejected_then_restarts_if_it_persists() {
        let mut motion = MotionHistory::new(Duration::from_secs(5));
        for i in 0..=100 {
            motion.push(&state(i as f64 * 0.05, Vector3::zeros(), 0.0));
        }
        let mut tracker = PadTracker::new(TrackerConfig::default());
        let good = Vector3::new(0.1, 1.0, -1.2);
        for i in 0..5 {
            tracker.update(&obs(i as f64 * 0.1, good, 0.0), &motion);
        }
        let bad = Vector3::new(0.8, 1.0, -1.2);
        let rejected = tracker.update(&obs(0.6, bad, 0.0), &motion);
        assert_eq!(rejected.outcome, UpdateOutcome::Rejected);
        assert_eq!(rejected.gated(), Some(true));
        let innovation = rejected.innovation.expect("judged against the estimate");
        // The estimate sits on `good`: the innovation is the 0.7 m step east, far outside the gate.
        assert!((innovation.position_m - 0.7).abs() < 1e-3, "{innovation:?}");
        assert!(innovation.position_sigma > TrackerConfig::default().gate_sigma);
        let est = tracker
            .predict(Timestamp::from_secs_f64(0.6), &motion)
            .expect("tracking");
        assert!((est.target_level_m - good).norm() < 1e-3);
        let cfg = TrackerConfig::default();
        let mut last = UpdateOutcome::Rejected;
        for i in 0..cfg.max_rejections {
            last = tracker
                .update(&obs(0.7 + i as f64 * 0.1, bad, 0.0), &motion)
                .outcome;
        }
        assert_eq!(
            last,
            UpdateOutcome::Started,
            "a pad that really moved is re-acquired"
        );
    }

    #[test]
    fn history_interpolates_and_clamps() {
        let mut motion = MotionHistory::new(Duration::from_secs(1));
        for i in 0..=40 {
            motion.push(&state(i as f64 * 0.1, Vector3::new(1.0, 0.0, 0.0), 0.0));
        }
        let mid = motion
            .at(Timestamp::from_secs_f64(3.55))
            .expect("has samples");
        assert!((mid.position_m.x - 3.55).abs() < 1e-9);
        let oldest = motion.at(Timestamp::ZERO).expect("has samples");
        assert!(
            oldest.time >= Timestamp::from_secs_f64(2.9),
            "old samples were dropped"
        );
    }
}
