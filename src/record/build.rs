//! Building one [`FrameRecord`] per control tick from what the loop did in it.
//!
//! Owns the per-run state the records need: the previous pad normal, for the
//! orientation-discontinuity flag (method.md §5). A search that starts again forgets it, so a jump
//! across the gap of a lost pad is not counted as a discontinuity.

use nalgebra::Vector3;

use super::FrameRecord;
use crate::control::phase::Phase;
use crate::geometry::{candidate_is_wrong, WRONG_CANDIDATE_RAD};
use crate::pose::filter::{TrackedPad, TrackerUpdate};
use crate::pose::frames::angle_between;
use crate::pose::level_pad::PadEstimate;
use crate::sim::devices::FrameTruth;
use crate::types::{Command, Frame, Timestamp, VehicleState};

/// A pad normal that turns further than this between two detections is a discontinuity
/// (method.md §5: the same 20 deg as a wrong candidate).
pub const DISCONTINUITY_RAD: f64 = WRONG_CANDIDATE_RAD;

/// The frame processed in a tick, and what became of it.
#[derive(Debug, Clone, Copy)]
pub struct FrameFacts<'a> {
    /// The frame.
    pub frame: &'a Frame,
    /// Wall time the detector spent on it, milliseconds.
    pub detect_ms: f64,
    /// The pad in it, when detected.
    pub estimate: Option<&'a PadEstimate>,
    /// What the pad filter did with the estimate's observation.
    pub update: Option<TrackerUpdate>,
    /// The truth at its capture, where known.
    pub truth: Option<FrameTruth>,
}

/// What one tick did.
#[derive(Debug, Clone, Copy)]
pub struct TickFacts<'a> {
    /// When the tick's command went out.
    pub now: Timestamp,
    /// The phase after the tick.
    pub phase: Phase,
    /// The command that reached the vehicle (neutral when none was sent).
    pub sent: Command,
    /// The newest telemetry.
    pub state: Option<&'a VehicleState>,
    /// The frame of this tick, if one arrived.
    pub frame: Option<FrameFacts<'a>>,
    /// The pad predicted to `now`.
    pub tracked: Option<&'a TrackedPad>,
}

/// Collects a run's records.
#[derive(Debug, Default)]
pub struct RecordBuilder {
    records: Vec<FrameRecord>,
    last_normal: Option<Vector3<f64>>,
}

impl RecordBuilder {
    /// An empty run, with room for a long flight's ticks.
    pub fn new() -> Self {
        RecordBuilder {
            records: Vec::with_capacity(8192),
            last_normal: None,
        }
    }

    /// A new search began: the next detection has no previous one to jump from.
    pub fn search_restarted(&mut self) {
        self.last_normal = None;
    }

    /// Records one tick and returns the record.
    pub fn push(&mut self, t: &TickFacts) -> &FrameRecord {
        let mut rec = FrameRecord {
            time_s: t.now.as_secs_f64(),
            phase: t.phase,
            cmd_forward_mps: t.sent.forward_mps,
            cmd_right_mps: t.sent.right_mps,
            cmd_up_mps: t.sent.up_mps,
            cmd_yaw_rate_dps: t.sent.yaw_rate_dps,
            cmd_gimbal_tilt_rate_dps: t.sent.gimbal_tilt_rate_dps,
            ..FrameRecord::default()
        };
        if let Some(s) = t.state {
            rec.height_m = s.height_m;
            rec.heading_deg = s.heading_rad.to_degrees();
            rec.gimbal_tilt_deg = s.gimbal_tilt_rad.map(f64::to_degrees);
        }
        if let Some(p) = t.tracked {
            (rec.filtered_east_m, rec.filtered_north_m, rec.filtered_up_m) = (
                Some(p.target_level_m.x),
                Some(p.target_level_m.y),
                Some(p.target_level_m.z),
            );
        }
        if let Some(f) = &t.frame {
            self.frame_columns(&mut rec, t.now, f);
        }
        self.records.push(rec);
        self.records.last().expect("just pushed")
    }

    fn frame_columns(&mut self, rec: &mut FrameRecord, now: Timestamp, f: &FrameFacts) {
        rec.frame_seq = Some(f.frame.seq);
        rec.capture_time_s = Some(f.frame.capture_time.as_secs_f64());
        rec.detect_ms = Some(f.detect_ms);
        rec.latency_s = Some(now.saturating_since(f.frame.capture_time).as_secs_f64());
        rec.detected = f.estimate.is_some();
        if let Some(u) = f.update {
            rec.gated = u.gated();
            rec.innovation_m = u.innovation.map(|i| i.position_m);
            rec.innovation_sigma = u.innovation.map(|i| i.position_sigma);
        }
        if let Some(t) = f.truth {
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
        let Some(e) = f.estimate else { return };
        let o = &e.observation;
        rec.markers = o.members;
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
            .map(|n| angle_between(&n, &e.normal_cam) > DISCONTINUITY_RAD);
        self.last_normal = Some(e.normal_cam);
        rec.candidate_wrong = f.truth.map(|t| {
            candidate_is_wrong(
                &(o.candidates[0].rotation * Vector3::z()),
                &(o.candidates[1].rotation * Vector3::z()),
                &(t.cam_from_pad * Vector3::z()),
            )
        });
    }

    /// The records, in tick order.
    pub fn into_records(self) -> Vec<FrameRecord> {
        self.records
    }
}
