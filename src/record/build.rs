//! Building one [`FrameRecord`] per control tick from what the loop did in it.
//!
//! Owns the per-run state the records need: the previous pad normal, for the
//! orientation-discontinuity flag (method.md §5). A search that starts again forgets it, so a jump
//! across the gap of a lost pad is not counted as a discontinuity.
//!
//! The normals are compared in the level frame, turned by the camera attitude the vehicle reported
//! for each capture, so a gimbal tilting between two detections (up to 16 deg across a short loss
//! at 7 Hz) is not counted as the estimate's jump; a pad lies level, so its normal there is the
//! same whatever the camera does. Without a reported attitude the camera frame is all there is
//! (the precursor study's case: consecutive frames of a 30 Hz video, between which a camera turns
//! by a fraction of a degree). docs/benchmarks.md, "What a discontinuity counts".

use nalgebra::{UnitQuaternion, Vector3};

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
    /// The camera attitude the vehicle reported for its capture, where it reports one.
    pub level_from_cam: Option<UnitQuaternion<f64>>,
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
    last_normal: Option<Compared>,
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
        let normals = o.candidates.map(|c| c.rotation * Vector3::z());
        rec.candidates_apart_deg = Some(angle_between(&normals[0], &normals[1]).to_degrees());
        let normal = Compared::of(f.level_from_cam.as_ref(), &e.normal_cam);
        let turn = self.last_normal.and_then(|n| n.turn_to(&normal));
        rec.normal_turn_deg = turn.map(f64::to_degrees);
        rec.normal_jump = turn.map(is_discontinuity);
        self.last_normal = Some(normal);
        rec.candidate_wrong = f.truth.map(|t| {
            candidate_is_wrong(&normals[0], &normals[1], &(t.cam_from_pad * Vector3::z()))
        });
    }

    /// The records, in tick order.
    pub fn into_records(self) -> Vec<FrameRecord> {
        self.records
    }
}

/// A chosen pad normal as the discontinuity flag compares it: in the level frame where the
/// camera attitude is known, else in the camera's.
#[derive(Debug, Clone, Copy)]
struct Compared {
    normal: Vector3<f64>,
    levelled: bool,
}

impl Compared {
    fn of(level_from_cam: Option<&UnitQuaternion<f64>>, normal_cam: &Vector3<f64>) -> Self {
        match level_from_cam {
            Some(r) => Compared {
                normal: r * normal_cam,
                levelled: true,
            },
            None => Compared {
                normal: *normal_cam,
                levelled: false,
            },
        }
    }

    /// How far the normal turned to `next`, radians; `None` when the two are in different
    /// frames (the attitude came or went), which cannot be compared.
    fn turn_to(&self, next: &Compared) -> Option<f64> {
        (self.levelled == next.levelled).then(|| angle_between(&self.normal, &next.normal))
    }

    /// Whether `next` turned beyond the threshold (`None` as for `turn_to`).
    #[cfg(test)]
    fn jumped_to(&self, next: &Compared) -> Option<bool> {
        self.turn_to(next).map(is_discontinuity)
    }
}

/// A turn of the pad normal between two detections that counts as a discontinuity.
fn is_discontinuity(turn_rad: f64) -> bool {
    turn_rad > DISCONTINUITY_RAD
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The exact normal of a level pad seen by a camera tilted `tilt_deg` below the horizon.
    fn seen_at(tilt_deg: f64) -> (UnitQuaternion<f64>, Vector3<f64>) {
        let level_from_cam = UnitQuaternion::from_euler_angles(tilt_deg.to_radians(), 0.0, 0.0);
        let level_normal = Vector3::new(0.0, 0.0, -1.0);
        (level_from_cam, level_from_cam.inverse() * level_normal)
    }

    #[test]
    fn a_tilting_camera_is_not_a_jump_but_a_turning_estimate_is() {
        let (r0, n0) = seen_at(-20.0);
        let (r1, n1) = seen_at(-50.0);
        let a = Compared::of(Some(&r0), &n0);
        assert_eq!(a.jumped_to(&Compared::of(Some(&r1), &n1)), Some(false));
        // Without the attitude the same two exact estimates differ by the camera's 30 deg.
        let blind = Compared::of(None, &n0).jumped_to(&Compared::of(None, &n1));
        assert_eq!(blind, Some(true));
        // A camera at rest whose estimate turns by 25 deg is a jump with or without it.
        let flip = UnitQuaternion::from_euler_angles(25f64.to_radians(), 0.0, 0.0) * n0;
        assert_eq!(a.jumped_to(&Compared::of(Some(&r0), &flip)), Some(true));
        let blind_flip = Compared::of(None, &n0).jumped_to(&Compared::of(None, &flip));
        assert_eq!(blind_flip, Some(true));
        // An attitude that comes or goes leaves nothing to compare with.
        assert_eq!(a.jumped_to(&Compared::of(None, &n1)), None);
    }

    /// The record of one detection of the pad with the normal `normal_cam`, the camera at
    /// `level_from_cam`.
    fn detection(
        b: &mut RecordBuilder,
        seq: u64,
        level_from_cam: UnitQuaternion<f64>,
        normal_cam: Vector3<f64>,
    ) -> FrameRecord {
        let frame = Frame {
            seq,
            capture_time: Timestamp::from_secs_f64(seq as f64 * 0.1),
            image: image::GrayImage::new(1, 1),
        };
        let candidate = crate::types::PadPoseCandidate {
            rotation: UnitQuaternion::identity(),
            translation_m: Vector3::new(0.0, 0.0, 1.0),
            reprojection_rms_px: 0.1,
        };
        let estimate = PadEstimate {
            observation: crate::types::PadObservation {
                capture_time: frame.capture_time,
                position_target: Vector3::new(0.0, 1.0, -1.0),
                u: 0.0,
                v: 0.0,
                yaw_rad: 0.0,
                candidates: [candidate; 2],
                members: 1,
            },
            chosen_index: 0,
            normal_cam,
        };
        let facts = FrameFacts {
            frame: &frame,
            detect_ms: 1.0,
            estimate: Some(&estimate),
            update: None,
            truth: None,
            level_from_cam: Some(level_from_cam),
        };
        b.push(&TickFacts {
            now: frame.capture_time,
            phase: Phase::Approach,
            sent: Command::NEUTRAL,
            state: None,
            frame: Some(facts),
            tracked: None,
        })
        .clone()
    }

    #[test]
    fn the_records_flag_the_estimate_turning_not_the_gimbal() {
        let mut b = RecordBuilder::new();
        let (r0, n0) = seen_at(-20.0);
        let (r1, n1) = seen_at(-50.0);
        let first = detection(&mut b, 1, r0, n0);
        assert_eq!(
            (first.normal_jump, first.normal_turn_deg),
            (None, None),
            "nothing before"
        );
        let tilted = detection(&mut b, 2, r1, n1);
        assert_eq!(tilted.normal_jump, Some(false), "the gimbal tilted");
        assert!(tilted.normal_turn_deg.expect("compared") < 1e-6);
        let flip = UnitQuaternion::from_euler_angles(25f64.to_radians(), 0.0, 0.0) * n1;
        let flipped = detection(&mut b, 3, r1, flip);
        assert_eq!(flipped.normal_jump, Some(true), "the estimate flipped");
        let turn = flipped.normal_turn_deg.expect("compared");
        assert!((turn - 25.0).abs() < 1e-9, "{turn}");
        // Both candidates are the identity here: no angle between them.
        assert_eq!(flipped.candidates_apart_deg, Some(0.0));
        b.search_restarted();
        assert_eq!(
            detection(&mut b, 4, r0, n0).normal_jump,
            None,
            "a new search"
        );
    }
}
