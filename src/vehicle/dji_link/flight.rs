//! What the board knows of the flight without telemetry (dji-app-link.md §5 G8): the flight
//! sequence from the app's event words, and position, heading and height dead-reckoned from the
//! command the app is executing, which is the last command line we sent (the app repeats it
//! every 100 ms). Nothing on the wire confirms any of it.

use std::time::Instant;

use nalgebra::Vector3;

use super::frames::Word;
use crate::types::{Command, FlightStatus};
use crate::vehicle::VehicleEvent;

/// The flight as the event words tell it, and the dead-reckoned motion.
#[derive(Debug, Clone)]
pub struct Flight {
    /// The sequence.
    pub status: FlightStatus,
    /// When the operator's takeoff word came (the takeoff timeout runs from it).
    pub takeoff_at: Option<Instant>,
    /// We sent the landing word.
    pub committed: bool,
    /// Height above the takeoff point, metres (dead-reckoned).
    pub height_m: f64,
    /// Heading since `precision_hover`, radians, + clockwise (dead-reckoned; its zero is the
    /// heading at takeoff, which the pad's pose never needs).
    pub heading_rad: f64,
    /// What the app executes now, physical units.
    pub executing: Command,
    /// When `executing` was last integrated.
    pub integrated_at: Option<Instant>,
}

impl Default for Flight {
    fn default() -> Self {
        Flight {
            status: FlightStatus::OnGround,
            takeoff_at: None,
            committed: false,
            height_m: 0.0,
            heading_rad: 0.0,
            executing: Command::NEUTRAL,
            integrated_at: None,
        }
    }
}

impl Flight {
    /// An event word from the app; returns the event for the runner, if it needs one.
    pub fn on_word(
        &mut self,
        w: Word,
        now: Instant,
        takeoff_height_m: f64,
    ) -> Option<VehicleEvent> {
        use FlightStatus::*;
        match (w, self.status) {
            (Word::Takeoff, OnGround) => {
                self.status = TakingOff;
                self.takeoff_at = Some(now);
            }
            (Word::PrecisionHover, OnGround | TakingOff) => {
                self.status = Flying;
                self.height_m = takeoff_height_m;
                self.heading_rad = 0.0;
                self.integrated_at = Some(now);
            }
            (Word::Landing, Flying | TakingOff) => {
                self.status = Landing;
                if !self.committed {
                    // Not our commit: the operator pressed Land.
                    return Some(VehicleEvent::ControlTaken {
                        by: "the operator's Land button in the app".into(),
                    });
                }
            }
            (Word::Landed, Landing | Flying | TakingOff) => {
                self.status = Landed;
                self.height_m = 0.0;
            }
            _ => {}
        }
        None
    }

    /// The takeoff failed when `precision_hover` has not come in time: back to the ground.
    pub fn check_takeoff(&mut self, now: Instant, timeout_s: f64) -> Option<VehicleEvent> {
        let late = self
            .takeoff_at
            .is_some_and(|t| now.duration_since(t).as_secs_f64() > timeout_s);
        if self.status == FlightStatus::TakingOff && late {
            self.status = FlightStatus::OnGround;
            self.takeoff_at = None;
            return Some(VehicleEvent::Refused {
                what: "takeoff",
                reason: format!(
                    "the app sent no precision_hover within {timeout_s:.0} s of the operator's takeoff"
                ),
            });
        }
        None
    }

    /// Moves the dead reckoning to `now` on the command being executed, then makes `next` the
    /// executed one.
    pub fn integrate(&mut self, now: Instant, next: Command) {
        if let (Some(at), FlightStatus::Flying) = (self.integrated_at, self.status) {
            let dt = now.saturating_duration_since(at).as_secs_f64();
            let c = self.executing;
            self.height_m = (self.height_m + c.up_mps * dt).max(0.0);
            self.heading_rad =
                crate::pose::frames::wrap_pi(self.heading_rad + c.yaw_rate_dps.to_radians() * dt);
        }
        self.integrated_at = Some(now);
        self.executing = next;
    }

    /// The executed velocity in the local east/north/up frame of the dead-reckoned heading.
    pub fn velocity_enu(&self) -> Vector3<f64> {
        if self.status != FlightStatus::Flying {
            return Vector3::zeros();
        }
        let (s, c) = self.heading_rad.sin_cos();
        let f = self.executing.forward_mps;
        let r = self.executing.right_mps;
        Vector3::new(f * s + r * c, f * c - r * s, self.executing.up_mps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn the_words_walk_the_sequence_and_repeats_are_harmless() {
        let t0 = Instant::now();
        let mut f = Flight::default();
        assert_eq!(f.on_word(Word::Landed, t0, 1.2), None);
        assert_eq!(f.status, FlightStatus::OnGround);
        f.on_word(Word::Takeoff, t0, 1.2);
        assert_eq!(f.status, FlightStatus::TakingOff);
        f.on_word(Word::PrecisionHover, t0, 1.2);
        assert_eq!((f.status, f.height_m), (FlightStatus::Flying, 1.2));
        f.committed = true;
        assert_eq!(f.on_word(Word::Landing, t0, 1.2), None);
        f.on_word(Word::Landed, t0, 1.2);
        f.on_word(Word::Landed, t0, 1.2);
        assert_eq!(f.status, FlightStatus::Landed);
    }

    #[test]
    fn the_operators_land_takes_control_and_a_silent_takeoff_fails() {
        let t0 = Instant::now();
        let mut f = Flight::default();
        f.on_word(Word::Takeoff, t0, 1.2);
        f.on_word(Word::PrecisionHover, t0, 1.2);
        assert!(matches!(
            f.on_word(Word::Landing, t0, 1.2),
            Some(VehicleEvent::ControlTaken { .. })
        ));
        let mut g = Flight::default();
        g.on_word(Word::Takeoff, t0, 1.2);
        assert_eq!(g.check_takeoff(t0 + Duration::from_secs(5), 33.0), None);
        assert!(matches!(
            g.check_takeoff(t0 + Duration::from_secs(40), 33.0),
            Some(VehicleEvent::Refused {
                what: "takeoff",
                ..
            })
        ));
        assert_eq!(g.status, FlightStatus::OnGround);
    }

    #[test]
    fn dead_reckoning_integrates_what_the_app_executes() {
        let t0 = Instant::now();
        let mut f = Flight::default();
        f.on_word(Word::Takeoff, t0, 1.2);
        f.on_word(Word::PrecisionHover, t0, 1.2);
        let down_and_turn = Command {
            up_mps: -0.2,
            yaw_rate_dps: 9.0,
            forward_mps: 0.1,
            ..Command::NEUTRAL
        };
        f.integrate(t0, down_and_turn);
        f.integrate(t0 + Duration::from_secs(2), Command::NEUTRAL);
        assert!((f.height_m - 0.8).abs() < 1e-9);
        assert!((f.heading_rad - 18f64.to_radians()).abs() < 1e-9);
        f.integrate(t0 + Duration::from_secs(20), down_and_turn);
        let v = f.velocity_enu();
        let h = 18f64.to_radians();
        assert!((v - Vector3::new(0.1 * h.sin(), 0.1 * h.cos(), -0.2)).norm() < 1e-9);
    }
}
