//! The phases (method.md §2) and their transition guards, each a named pure function.
//!
//! [`Phase`] is the one table of phases: its order ([`Phase::ALL`]) is the landing's order, and
//! its names ([`Phase::name`], and the same snake_case names through serde) are the ones records,
//! logs and JSON use. The records and plots take phases from here rather than keeping their own
//! strings.

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::types::{FlightStatus, Timestamp, VehicleState};

/// The landing sequence's phases, in order.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// The backend's own automatic takeoff; outputs neutral. A run starts here.
    #[default]
    Takeoff,
    /// Spin in place while the gimbal sweeps its tilt.
    Search,
    /// Close the planar distance at constant altitude, pad centred.
    Approach,
    /// Spin in place to match the pad's yaw.
    YawAlign,
    /// Descend over the pad while correcting position.
    Descent,
    /// The backend lands by itself.
    LandingCommit,
    /// Touched down, motors off.
    Landed,
}

impl Phase {
    /// Every phase, in order.
    pub const ALL: [Phase; 7] = [
        Phase::Takeoff,
        Phase::Search,
        Phase::Approach,
        Phase::YawAlign,
        Phase::Descent,
        Phase::LandingCommit,
        Phase::Landed,
    ];

    /// The position of this phase in [`Phase::ALL`] (the landing's order).
    pub fn index(self) -> usize {
        // The variants are declared in `ALL`'s order; a test holds the two together.
        self as usize
    }

    /// The phases that steer by the tracked pad.
    pub fn is_tracking(self) -> bool {
        matches!(self, Phase::Approach | Phase::YawAlign | Phase::Descent)
    }

    /// The name used in records, logs and JSON: the same as serde's (a test holds them equal).
    pub fn name(self) -> &'static str {
        match self {
            Phase::Takeoff => "takeoff",
            Phase::Search => "search",
            Phase::Approach => "approach",
            Phase::YawAlign => "yaw_align",
            Phase::Descent => "descent",
            Phase::LandingCommit => "landing_commit",
            Phase::Landed => "landed",
        }
    }
}

/// Takeoff is done when the backend reports it flying within `tolerance_m` of the height.
pub fn takeoff_complete(state: &VehicleState, height_m: f64, tolerance_m: f64) -> bool {
    state.status == FlightStatus::Flying && state.height_m >= height_m - tolerance_m
}

/// The pad counts as lost when the newest processed frame was captured more than `lost_after`
/// after the last frame that showed it. Capture times, not arrival times, so latency alone never
/// looks like a loss.
pub fn pad_lost(
    newest_capture: Timestamp,
    last_seen_capture: Timestamp,
    lost_after: Duration,
) -> bool {
    newest_capture.saturating_since(last_seen_capture) > lost_after
}

/// Planar distance inside the alignment radius.
pub fn within_radius(planar_m: f64, radius_m: f64) -> bool {
    planar_m <= radius_m
}

/// Yaw error within tolerance.
pub fn yaw_aligned(yaw_error_rad: f64, tolerance_rad: f64) -> bool {
    yaw_error_rad.abs() <= tolerance_rad
}

/// Height above the pad at or below the marker's commit height.
pub fn at_commit_height(height_above_pad_m: f64, commit_height_m: f64) -> bool {
    height_above_pad_m <= commit_height_m
}

/// Ready to hand over to the backend's landing: at or below the commit height, with the planar
/// error within the commit radius (the blind descent keeps roughly the error it starts with).
pub fn ready_to_commit(
    height_above_pad_m: f64,
    planar_m: f64,
    commit_height_m: f64,
    commit_radius_m: f64,
) -> bool {
    at_commit_height(height_above_pad_m, commit_height_m)
        && within_radius(planar_m, commit_radius_m)
}

/// The share of the full descent speed at a planar error of `planar_m`: 1 within `full_m`,
/// falling linearly to 0 at `stop_m` and beyond.
pub fn descent_share(planar_m: f64, full_m: f64, stop_m: f64) -> f64 {
    if planar_m <= full_m {
        1.0
    } else if planar_m >= stop_m {
        0.0
    } else {
        (stop_m - planar_m) / (stop_m - full_m)
    }
}

/// The descent's full-speed and stop radii (`descent_share`'s) at `above_commit_m` above the
/// commit height. An error e shrinks as e·exp(-gain·t) under the planar loop, so one that is
/// still t = above_commit / full descent speed away from the commit height will have shrunk by
/// exp(gain·t) there: the radii grow by that factor, up to the alignment radius (full) and twice
/// it (stop, where the descent returns to the approach), and are the base radii at the commit
/// height, where the touchdown is decided.
pub fn descent_radii(
    above_commit_m: f64,
    planar_gain_per_s: f64,
    descent_mps: f64,
    base_m: (f64, f64),
    alignment_radius_m: f64,
) -> (f64, f64) {
    let t = above_commit_m.max(0.0) / descent_mps;
    let grow = (planar_gain_per_s * t).exp();
    let (full, stop) = base_m;
    (
        (full * grow).min(alignment_radius_m.max(full)),
        (stop * grow).min((2.0 * alignment_radius_m).max(stop)),
    )
}

/// The backend reports touchdown with motors off.
pub fn touched_down(state: &VehicleState) -> bool {
    state.status == FlightStatus::Landed
}

/// A condition that must hold continuously for a while.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Dwell {
    since: Option<Timestamp>,
}

impl Dwell {
    /// Feeds the condition at `now`; true once it has held for `needed`.
    pub fn hold(&mut self, now: Timestamp, condition: bool, needed: Duration) -> bool {
        if !condition {
            self.since = None;
            return false;
        }
        let since = *self.since.get_or_insert(now);
        now.saturating_since(since) >= needed
    }

    /// Forgets any progress.
    pub fn reset(&mut self) {
        self.since = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(status: FlightStatus, height_m: f64) -> VehicleState {
        crate::test_support::vehicle_state(status, height_m)
    }

    #[test]
    fn the_phase_table_is_in_order_and_names_match_serde() {
        let names: Vec<&str> = Phase::ALL.iter().map(|p| p.name()).collect();
        assert_eq!(
            names,
            [
                "takeoff",
                "search",
                "approach",
                "yaw_align",
                "descent",
                "landing_commit",
                "landed"
            ]
        );
        for (i, p) in Phase::ALL.iter().enumerate() {
            assert_eq!(p.index(), i, "{p:?}");
            let json = serde_json::to_value(p).expect("serialises");
            assert_eq!(json, p.name(), "{p:?}");
            let back: Phase = serde_json::from_value(json).expect("deserialises");
            assert_eq!(back, *p);
        }
        assert!(serde_json::from_str::<Phase>("\"Search\"").is_err());
        assert_eq!(Phase::default(), Phase::Takeoff);
    }

    #[test]
    fn takeoff_table() {
        let cases = [
            (FlightStatus::OnGround, 0.0, false),
            (FlightStatus::TakingOff, 1.19, false),
            (FlightStatus::Flying, 1.0, false),
            (FlightStatus::Flying, 1.16, true),
            (FlightStatus::Flying, 1.5, true),
        ];
        for (status, h, want) in cases {
            assert_eq!(
                takeoff_complete(&state(status, h), 1.2, 0.05),
                want,
                "{status:?} {h}"
            );
        }
    }

    #[test]
    fn lost_table() {
        let t = Timestamp::from_secs_f64;
        let lost = Duration::from_millis(500);
        let cases = [
            (10.0, 10.0, false),
            (10.5, 10.0, false),
            (10.51, 10.0, true),
            (9.0, 10.0, false),
        ];
        for (newest, seen, want) in cases {
            assert_eq!(pad_lost(t(newest), t(seen), lost), want, "{newest} {seen}");
        }
    }

    #[test]
    fn simple_guard_table() {
        assert!(within_radius(0.1, 0.1) && !within_radius(0.11, 0.1));
        assert!(yaw_aligned(-0.05, 0.087) && !yaw_aligned(0.1, 0.087));
        assert!(at_commit_height(0.4, 0.4) && !at_commit_height(0.41, 0.4));
        assert!(touched_down(&state(FlightStatus::Landed, 0.0)));
        assert!(ready_to_commit(0.4, 0.03, 0.4, 0.03));
        assert!(!ready_to_commit(0.41, 0.0, 0.4, 0.03), "too high");
        assert!(!ready_to_commit(0.3, 0.031, 0.4, 0.03), "too far off");
        assert!(!touched_down(&state(FlightStatus::Landing, 0.1)));
    }

    #[test]
    fn descent_share_table() {
        let cases = [
            (0.0, 1.0),
            (0.06, 1.0),
            (0.07, 0.75),
            (0.08, 0.5),
            (0.10, 0.0),
            (0.3, 0.0),
        ];
        for (planar, want) in cases {
            let got = descent_share(planar, 0.06, 0.10);
            assert!((got - want).abs() < 1e-12, "{planar}: {got}");
        }
        assert_eq!(descent_share(0.06, 0.06, 0.06), 1.0, "no taper");
        assert_eq!(descent_share(0.0601, 0.06, 0.06), 0.0, "no taper");
    }

    #[test]
    fn descent_radii_grow_with_the_time_left_above_the_commit() {
        let radii = |above| descent_radii(above, 0.5, 0.2, (0.06, 0.10), 0.10);
        assert_eq!(
            radii(0.0),
            (0.06, 0.10),
            "the base radii at the commit height"
        );
        assert_eq!(radii(-0.05), (0.06, 0.10), "and below it");
        // 0.14 m above: 0.7 s at 0.2 m/s, grown by exp(0.35).
        let (full, stop) = radii(0.14);
        let grow = 0.35f64.exp();
        assert!((full - 0.06 * grow).abs() < 1e-12, "{full}");
        assert!((stop - 0.10 * grow).abs() < 1e-12, "{stop}");
        assert_eq!(
            radii(0.9),
            (0.10, 0.20),
            "capped: alignment radius, twice it"
        );
        assert_eq!(
            descent_radii(0.9, 0.5, 0.2, (0.15, 0.25), 0.10),
            (0.15, 0.25),
            "never below the configured radii"
        );
    }

    #[test]
    fn dwell_needs_continuity() {
        let t = Timestamp::from_secs_f64;
        let need = Duration::from_secs(1);
        let mut d = Dwell::default();
        assert!(!d.hold(t(0.0), true, need));
        assert!(!d.hold(t(0.9), true, need));
        assert!(!d.hold(t(1.0), false, need));
        assert!(!d.hold(t(1.5), true, need));
        assert!(d.hold(t(2.5), true, need));
    }
}
