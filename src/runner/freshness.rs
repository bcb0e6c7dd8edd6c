//! The stale-input rules, once for every backend (docs/phases.md, "Stale input"): how old the
//! newest frame and the newest telemetry may be before the loop stops commanding motion, and
//! before it gives up.
//!
//! Frames are judged by when they *arrived*, not when they were captured: the paper's link
//! delivers 2 s old frames as a matter of course, and that latency is the pad filter's business.
//! A stalled link is the absence of arrivals. Telemetry is judged by its own stamp.

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::types::Timestamp;

/// Timing and stale-input limits of the loop; the `[loop]` table of the settings file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopConfig {
    /// The controller steps at least this often, with or without a new frame, Hz.
    pub control_rate_hz: f64,
    /// No frame has arrived for this long: neutral motion until one does, seconds.
    pub frame_timeout_s: f64,
    /// No frame has arrived for this long while flying on our commands: the run fails, seconds.
    pub frame_fail_s: f64,
    /// The newest telemetry is this old: neutral motion until fresh telemetry comes, seconds.
    pub telemetry_timeout_s: f64,
    /// The newest telemetry is this old: the run fails, seconds.
    pub telemetry_fail_s: f64,
    /// Without a first frame and fresh telemetry by then, the run never takes off, seconds.
    pub start_timeout_s: f64,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            control_rate_hz: 20.0,
            frame_timeout_s: 0.5,
            frame_fail_s: 10.0,
            telemetry_timeout_s: 0.5,
            telemetry_fail_s: 2.0,
            start_timeout_s: 10.0,
        }
    }
}

impl LoopConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// The first field that is out of range, named, with its range.
    pub fn validate(&self) -> Result<(), String> {
        let positive = |name: &str, v: f64, max: f64| {
            crate::bounds::Bounds::above(0.0, max, "")
                .check(&format!("loop.{name}"), v)
                .map(|_| ())
        };
        positive("control_rate_hz", self.control_rate_hz, 200.0)?;
        positive("frame_timeout_s", self.frame_timeout_s, 5.0)?;
        positive("frame_fail_s", self.frame_fail_s, 120.0)?;
        positive("telemetry_timeout_s", self.telemetry_timeout_s, 5.0)?;
        positive("telemetry_fail_s", self.telemetry_fail_s, 60.0)?;
        positive("start_timeout_s", self.start_timeout_s, 600.0)?;
        if self.frame_fail_s < self.frame_timeout_s {
            return Err("loop.frame_fail_s must not be below loop.frame_timeout_s".into());
        }
        if self.telemetry_fail_s < self.telemetry_timeout_s {
            return Err("loop.telemetry_fail_s must not be below loop.telemetry_timeout_s".into());
        }
        Ok(())
    }

    /// The longest time between two controller steps.
    pub fn tick(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.control_rate_hz)
    }
}

/// Why the loop holds still this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Hold {
    /// No frame has arrived for longer than the frame timeout.
    NoFrames,
    /// The newest telemetry is older than the telemetry timeout.
    NoTelemetry,
    /// Waiting for the first frame and telemetry before taking off.
    Starting,
}

impl Hold {
    /// The name used in records and logs.
    pub fn name(self) -> &'static str {
        match self {
            Hold::NoFrames => "no_frames",
            Hold::NoTelemetry => "no_telemetry",
            Hold::Starting => "starting",
        }
    }
}

/// Inputs too old to go on with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StaleError {
    /// Telemetry stopped.
    #[error("no telemetry from the vehicle for {silent_s:.2} s (limit {limit_s} s)")]
    Telemetry {
        /// How long the vehicle has been silent, seconds.
        silent_s: f64,
        /// The limit, seconds.
        limit_s: f64,
    },
    /// Frames stopped while flying on our commands.
    #[error("no camera frame for {silent_s:.2} s (limit {limit_s} s)")]
    Frames {
        /// How long the camera has been silent, seconds.
        silent_s: f64,
        /// The limit, seconds.
        limit_s: f64,
    },
    /// The run could not start.
    #[error("no {missing} within {limit_s} s of the start: not taking off")]
    NoStart {
        /// "camera frame" or "telemetry".
        missing: &'static str,
        /// The limit, seconds.
        limit_s: f64,
    },
}

/// What the loop has seen of its inputs, and the rules applied to it.
#[derive(Debug, Clone, Copy)]
pub struct Freshness {
    config: LoopConfig,
    start: Timestamp,
    last_frame_arrival: Option<Timestamp>,
    last_telemetry: Option<Timestamp>,
}

impl Freshness {
    /// Nothing seen yet; the run started at `start`.
    pub fn new(config: LoopConfig, start: Timestamp) -> Self {
        Freshness {
            config,
            start,
            last_frame_arrival: None,
            last_telemetry: None,
        }
    }

    /// A frame arrived at `now`.
    pub fn frame_arrived(&mut self, now: Timestamp) {
        self.last_frame_arrival = Some(now);
    }

    /// A telemetry sample stamped `time` was accepted.
    pub fn telemetry(&mut self, time: Timestamp) {
        self.last_telemetry = Some(time);
    }

    /// The rules at `now`: `Ok(None)` to go on, `Ok(Some(hold))` to hold still this tick.
    /// `started` says whether the controller has taken off yet; `needs_frames` whether the phase
    /// flies on our commands (the vehicle's own takeoff and landing need no frames).
    ///
    /// # Errors
    /// When an input has been silent for longer than its failure limit.
    pub fn judge(
        &self,
        now: Timestamp,
        started: bool,
        needs_frames: bool,
    ) -> Result<Option<Hold>, StaleError> {
        let c = &self.config;
        let age = |t: Option<Timestamp>| now.saturating_since(t.unwrap_or(self.start));
        let telemetry_age = age(self.last_telemetry).as_secs_f64();
        let frame_age = age(self.last_frame_arrival).as_secs_f64();
        if !started {
            let waited = now.saturating_since(self.start).as_secs_f64();
            let ready = self.last_frame_arrival.is_some() && telemetry_age <= c.telemetry_timeout_s;
            if ready {
                return Ok(None);
            }
            if waited > c.start_timeout_s {
                let missing = if self.last_frame_arrival.is_none() {
                    "camera frame"
                } else {
                    "telemetry"
                };
                return Err(StaleError::NoStart {
                    missing,
                    limit_s: c.start_timeout_s,
                });
            }
            return Ok(Some(Hold::Starting));
        }
        if telemetry_age > c.telemetry_fail_s {
            return Err(StaleError::Telemetry {
                silent_s: telemetry_age,
                limit_s: c.telemetry_fail_s,
            });
        }
        if needs_frames && frame_age > c.frame_fail_s {
            return Err(StaleError::Frames {
                silent_s: frame_age,
                limit_s: c.frame_fail_s,
            });
        }
        Ok(if telemetry_age > c.telemetry_timeout_s {
            Some(Hold::NoTelemetry)
        } else if needs_frames && frame_age > c.frame_timeout_s {
            Some(Hold::NoFrames)
        } else {
            None
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(s: f64) -> Timestamp {
        Timestamp::from_secs_f64(s)
    }

    fn seen(frame: Option<f64>, telemetry: Option<f64>) -> Freshness {
        let mut f = Freshness::new(LoopConfig::default(), t(0.0));
        if let Some(a) = frame {
            f.frame_arrived(t(a));
        }
        if let Some(a) = telemetry {
            f.telemetry(t(a));
        }
        f
    }

    #[test]
    fn flying_table() {
        // (last frame, last telemetry, now, needs frames) -> hold or failure kind.
        type Want = Result<Option<Hold>, &'static str>;
        let cases: [(f64, f64, f64, bool, Want); 8] = [
            (10.0, 10.0, 10.2, true, Ok(None)),
            (10.0, 10.0, 10.5, true, Ok(None)),
            (10.0, 10.0, 10.51, true, Ok(Some(Hold::NoTelemetry))),
            (10.0, 10.4, 10.51, true, Ok(Some(Hold::NoFrames))),
            (10.0, 19.9, 20.01, true, Err("frames")),
            (10.0, 19.9, 20.01, false, Ok(None)),
            (10.0, 9.0, 10.6, true, Ok(Some(Hold::NoTelemetry))),
            (10.0, 8.0, 10.01, true, Err("telemetry")),
        ];
        for (frame, telemetry, now, needs, want) in cases {
            let f = seen(Some(frame), Some(telemetry));
            let got = f.judge(t(now), true, needs);
            let got = got.map_err(|e| match e {
                StaleError::Telemetry { .. } => "telemetry",
                StaleError::Frames { .. } => "frames",
                StaleError::NoStart { .. } => "start",
            });
            assert_eq!(got, want, "frame {frame} telemetry {telemetry} now {now}");
        }
    }

    #[test]
    fn start_waits_for_a_frame_and_telemetry_then_gives_up() {
        assert_eq!(
            seen(None, Some(1.0)).judge(t(1.1), false, false),
            Ok(Some(Hold::Starting))
        );
        assert_eq!(
            seen(Some(1.0), Some(1.0)).judge(t(1.1), false, false),
            Ok(None)
        );
        assert_eq!(
            seen(Some(1.0), None).judge(t(2.0), false, false),
            Ok(Some(Hold::Starting))
        );
        assert!(matches!(
            seen(None, Some(10.0)).judge(t(10.1), false, false),
            Err(StaleError::NoStart {
                missing: "camera frame",
                ..
            })
        ));
        assert!(matches!(
            seen(Some(1.0), None).judge(t(10.1), false, false),
            Err(StaleError::NoStart {
                missing: "telemetry",
                ..
            })
        ));
    }

    #[test]
    fn validation_names_the_field() {
        let bad = LoopConfig {
            frame_timeout_s: f64::NAN,
            ..LoopConfig::default()
        };
        assert!(bad.validate().unwrap_err().contains("loop.frame_timeout_s"));
        let inverted = LoopConfig {
            telemetry_fail_s: 0.1,
            ..LoopConfig::default()
        };
        assert!(inverted.validate().is_err());
        assert!(LoopConfig::default().validate().is_ok());
    }
}
