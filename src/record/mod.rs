//! Records of a run: one [`FrameRecord`] per control tick, with or without a new camera frame,
//! saved as CSV ([`csv`]), summarised into run metrics ([`metrics`]) and drawn as the paper's
//! figures ([`plots`]).
//!
//! This module owns the record's columns (their names carry their units) and the file formats.
//! The phase names are not its own: a record holds a [`Phase`], whose table lives in
//! `control::phase`. It refuses to compute anything the records cannot show: the number of pad
//! losses, for example, is counted by the controller, and the landing outcome is decided by the
//! experiment from the simulator's geometry.
//!
//! The design decision a reader would question: the plots read records, never live pipeline
//! state, so a saved CSV can be plotted again exactly as the run that wrote it. The records are
//! therefore flat SI scalars with `Option` for "not measured on this tick" (an empty CSV cell):
//! a tick without a new frame still records the phase, the command, the telemetry and the
//! predicted target, and leaves the frame's columns empty.

pub mod build;
pub mod csv;
pub mod metrics;
mod plot_text;
pub mod plots;
pub mod terminal;

use crate::control::phase::Phase;

pub use self::csv::{columns, read_records, CsvRecorder, RecordError};
pub use self::metrics::{mean, median, percentile, std_dev, RunSummary};
pub use self::plots::{
    control_outputs_png, discontinuities_png, touchdown_distribution_png, trajectory_png, uv_png,
    PlotError,
};

/// One control tick: the phase, the command sent and the telemetry; the new camera frame, if one
/// arrived, with what was detected in it and what the pose stage and the filter made of it; the
/// filtered target the controller steered on; and (in the simulator) the truth.
///
/// Positions are in the level frame (east = right, north = forward, up; turned with the drone's
/// heading), from the camera to the pad centre. `None` means "not measured on this tick" (no new
/// frame, nothing detected, or no truth) and is written as an empty CSV cell. Column names are
/// the field names.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameRecord {
    /// When the tick ran, on the run clock (s since the run started).
    pub time_s: f64,
    /// The new frame's sequence number from its source; `None` on a tick without a new frame.
    pub frame_seq: Option<u64>,
    /// When the new frame was captured, on the run clock (s); `None` without a new frame.
    pub capture_time_s: Option<f64>,
    /// The controller's phase after this tick; written as its name (`yaw_align`).
    pub phase: Phase,
    /// Whether the pad was detected in the new frame (false without a new frame).
    pub detected: bool,
    /// How many of the pad's markers were detected in the new frame (0 without one).
    pub markers: u32,
    /// Measured position target (camera to pad), level frame east (m).
    pub target_east_m: Option<f64>,
    /// Measured position target, level frame north (m).
    pub target_north_m: Option<f64>,
    /// Measured position target, level frame up; the pad below gives < 0 (m).
    pub target_up_m: Option<f64>,
    /// Position target predicted to this tick by the pad filter (what the controller used),
    /// east (m); present on ticks without a frame too, while the pad is tracked.
    pub filtered_east_m: Option<f64>,
    /// Position target predicted to this tick, north (m).
    pub filtered_north_m: Option<f64>,
    /// Position target predicted to this tick, up (m).
    pub filtered_up_m: Option<f64>,
    /// Norm of the pad filter's position innovation for this frame's observation: measured
    /// minus estimated pad position, odometry frame (m). `None` when the filter had no estimate
    /// to compare with (its first observation) or there was no observation.
    pub innovation_m: Option<f64>,
    /// That innovation in standard deviations of its predicted spread (dimensionless).
    pub innovation_sigma: Option<f64>,
    /// The filter rejected this frame's observation (outside its gate); `None` without an
    /// observation.
    pub gated: Option<bool>,
    /// The pad centre's image position, normalised to [-1, 1], 0 at the centre, + right.
    pub u: Option<f64>,
    /// The pad centre's image position, normalised to [-1, 1], 0 at the centre, + down.
    pub v: Option<f64>,
    /// The pad's measured yaw relative to the drone's heading, + clockwise from above (rad).
    pub yaw_rad: Option<f64>,
    /// Simulator truth at the frame's capture, east (m); `None` on real vehicles and without a
    /// frame.
    pub true_east_m: Option<f64>,
    /// Simulator truth at the frame's capture, north (m).
    pub true_north_m: Option<f64>,
    /// Simulator truth at the frame's capture, up (m).
    pub true_up_m: Option<f64>,
    /// Simulator truth at the frame's capture, pad yaw relative to heading, + clockwise (rad).
    pub true_yaw_rad: Option<f64>,
    /// Which pose candidate (0 or 1, in detector order) the pose stage chose.
    pub chosen_candidate: Option<u8>,
    /// Simulator only: the chosen orientation is more than 20 deg from the truth while the other
    /// candidate is closer.
    pub candidate_wrong: Option<bool>,
    /// The pad normal jumped by more than 20 deg since the previous detection (in the level frame
    /// where the vehicle reports the camera attitude, so the gimbal's own tilt does not count).
    /// The runner leaves it `None` on the first detection of a run, which has no previous one.
    pub normal_jump: Option<bool>,
    /// How far the chosen pad normal turned since the previous detection, in the same frame as
    /// `normal_jump` (deg); `None` where that is.
    pub normal_turn_deg: Option<f64>,
    /// RMS reprojection error of the chosen candidate (px).
    pub reprojection_rms_px: Option<f64>,
    /// RMS reprojection error of the other candidate (px).
    pub other_rms_px: Option<f64>,
    /// The angle between the two candidates' pad normals (deg): a flip between them turns the
    /// normal by this much, so where it is below the 20 deg threshold a flip is no jump.
    pub candidates_apart_deg: Option<f64>,
    /// Commanded forward velocity sent on this tick, body frame (m/s).
    pub cmd_forward_mps: f64,
    /// Commanded rightward velocity, body frame (m/s).
    pub cmd_right_mps: f64,
    /// Commanded upward velocity, + up (m/s).
    pub cmd_up_mps: f64,
    /// Commanded yaw rate, + clockwise seen from above (deg/s).
    pub cmd_yaw_rate_dps: f64,
    /// Commanded gimbal tilt rate, + tilts up (deg/s).
    pub cmd_gimbal_tilt_rate_dps: f64,
    /// The vehicle's height above the takeoff point at this tick (m).
    pub height_m: f64,
    /// The vehicle's heading, 0 = north, + clockwise seen from above (deg).
    pub heading_deg: f64,
    /// The gimbal's tilt relative to the horizon, 0 = forward, negative = down (deg); `None` when not reported.
    pub gimbal_tilt_deg: Option<f64>,
    /// Wall time the detector spent on the new frame (ms); `None` without a new frame.
    pub detect_ms: Option<f64>,
    /// Time from the new frame's capture to the command computed from it (s); `None` without a
    /// new frame.
    pub latency_s: Option<f64>,
}

/// A maximal run of consecutive records in one phase: `[start_s, end_s)` on the run clock.
///
/// A span starts at the first record of the phase and ends where the next span starts (the last
/// span ends at the last record), so the spans tile the run without gaps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseSpan {
    /// The phase.
    pub phase: Phase,
    /// Time of the first record in this phase (s).
    pub start_s: f64,
    /// Time of the first record of the next phase, or of the last record (s).
    pub end_s: f64,
}

/// The phase spans of `records`, in time order. Records are taken in the order given.
pub fn phase_spans(records: &[FrameRecord]) -> Vec<PhaseSpan> {
    let mut spans: Vec<PhaseSpan> = Vec::new();
    for r in records {
        match spans.last_mut() {
            Some(last) if last.phase == r.phase => last.end_s = r.time_s,
            Some(last) => {
                last.end_s = r.time_s;
                spans.push(PhaseSpan {
                    phase: r.phase,
                    start_s: r.time_s,
                    end_s: r.time_s,
                });
            }
            None => spans.push(PhaseSpan {
                phase: r.phase,
                start_s: r.time_s,
                end_s: r.time_s,
            }),
        }
    }
    spans
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(time_s: f64, phase: Phase) -> FrameRecord {
        FrameRecord {
            time_s,
            phase,
            ..FrameRecord::default()
        }
    }

    #[test]
    fn phase_spans_tile_the_run() {
        let recs = [
            at(0.0, Phase::Takeoff),
            at(1.0, Phase::Takeoff),
            at(2.0, Phase::Search),
            at(3.0, Phase::Search),
            at(4.0, Phase::Approach),
            at(5.0, Phase::Search),
        ];
        let spans = phase_spans(&recs);
        let want = [
            (Phase::Takeoff, 0.0, 2.0),
            (Phase::Search, 2.0, 4.0),
            (Phase::Approach, 4.0, 5.0),
            (Phase::Search, 5.0, 5.0),
        ];
        assert_eq!(spans.len(), want.len());
        for (s, (p, a, b)) in spans.iter().zip(want) {
            assert_eq!((s.phase, s.start_s, s.end_s), (p, a, b));
        }
        assert!(phase_spans(&[]).is_empty());
    }
}
