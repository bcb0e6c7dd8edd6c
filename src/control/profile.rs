//! Gains, limits and phase parameters: every open value of method.md §2 is a field here with its
//! default, and docs/phases.md explains each choice.

use serde::{Deserialize, Serialize};

use crate::bounds::Bounds;
use crate::types::Command;

/// Output limits. The defaults are the paper's, chosen for a small DJI Spark with up to 2 s of
/// latency (method.md §1): +-0.2 m/s planar, descent only, +-10 deg/s yaw, +-20 deg/s gimbal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest forward or backward speed, m/s.
    pub forward_mps: f64,
    /// Largest right or left speed, m/s.
    pub right_mps: f64,
    /// Largest descent speed, m/s (the up channel stays in [-descent_mps, 0]).
    pub descent_mps: f64,
    /// Largest yaw rate, deg/s.
    pub yaw_rate_dps: f64,
    /// Largest gimbal tilt rate, deg/s.
    pub gimbal_rate_dps: f64,
    /// Climb speed used only to regain search height after losing the pad low, m/s.
    pub recovery_climb_mps: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            forward_mps: 0.2,
            right_mps: 0.2,
            descent_mps: 0.2,
            yaw_rate_dps: 10.0,
            gimbal_rate_dps: 20.0,
            recovery_climb_mps: 0.2,
        }
    }
}

impl Limits {
    /// Clamps every channel; NaN becomes 0. The up channel may be positive only when
    /// `recovery_climb` is set.
    pub fn clamp(&self, cmd: &Command, recovery_climb: bool) -> Command {
        let c = |v: f64, lo: f64, hi: f64| if v.is_finite() { v.clamp(lo, hi) } else { 0.0 };
        let climb = if recovery_climb {
            self.recovery_climb_mps
        } else {
            0.0
        };
        // Planar velocity is scaled as a vector so its direction survives the clamp.
        let (f, r) = (
            c(cmd.forward_mps, f64::MIN, f64::MAX),
            c(cmd.right_mps, f64::MIN, f64::MAX),
        );
        let scale = [f.abs() / self.forward_mps, r.abs() / self.right_mps, 1.0]
            .into_iter()
            .filter(|s| s.is_finite())
            .fold(1.0f64, f64::max);
        Command {
            forward_mps: c(f / scale, -self.forward_mps, self.forward_mps),
            right_mps: c(r / scale, -self.right_mps, self.right_mps),
            up_mps: c(cmd.up_mps, -self.descent_mps, climb),
            yaw_rate_dps: c(cmd.yaw_rate_dps, -self.yaw_rate_dps, self.yaw_rate_dps),
            gimbal_tilt_rate_dps: c(
                cmd.gimbal_tilt_rate_dps,
                -self.gimbal_rate_dps,
                self.gimbal_rate_dps,
            ),
        }
    }
}

/// Everything the phase controller is tuned by.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Output limits.
    pub limits: Limits,
    /// Takeoff (and search) height, metres (the paper: 1.2).
    pub takeoff_height_m: f64,
    /// Planar speed per metre of planar distance, 1/s.
    pub planar_gain_per_s: f64,
    /// Inside this planar radius of the pad planar velocity is zero, metres.
    pub deadzone_radius_m: f64,
    /// Planar speed per metre-second of integrated planar error while tracking, 1/s^2 (0: off).
    /// The default, planar_gain_per_s^2 / 4, makes the position loop (P plus I around the
    /// vehicle's velocity loop, an integrator) critically damped: a steady drift is removed in
    /// a few 1/gain times without overshoot.
    pub drift_gain_per_s2: f64,
    /// Largest planar speed the integral adds, m/s: half the planar limit, so the proportional
    /// term always keeps authority; a larger steady offset is not drift but a wrong estimate.
    pub drift_bound_mps: f64,
    /// Yaw rate per radian of bearing or yaw error, deg/s per rad.
    pub yaw_gain_dps_per_rad: f64,
    /// Gimbal tilt rate per degree of pointing error, 1/s (with gimbal feedback).
    pub tilt_gain_per_s: f64,
    /// Gimbal tilt rate per unit of `v`, deg/s (without gimbal feedback; the paper's rule).
    pub tilt_gain_dps_per_v: f64,
    /// The approach ends when the pad has stayed this close, metres.
    pub alignment_radius_m: f64,
    /// ... for this long, seconds.
    pub alignment_dwell_s: f64,
    /// The yaw alignment ends when the yaw error has stayed within this, degrees.
    pub yaw_tolerance_deg: f64,
    /// ... for this long, seconds.
    pub yaw_dwell_s: f64,
    /// Symmetry of the pad and footprint: 4 aligns to the nearest quarter turn (a square pad
    /// under a square drone), 1 to the pad's top edge (the paper).
    pub yaw_symmetry: u32,
    /// Descend at full speed while the planar error is below this, metres.
    pub descent_radius_m: f64,
    /// Beyond `descent_radius_m` the descent slows linearly, to a stop at this planar error,
    /// metres: a gust's transient slows the descent instead of halting it. 0.10 keeps every
    /// descent above a point where the Spark's footprint still lands wholly on the pad (0.108 m
    /// of room when centred).
    pub descent_stop_radius_m: f64,
    /// The backend's landing is committed only with the planar error within this, metres; above
    /// it the descent holds at the commit height and waits. Below the 0.05 m touchdown target,
    /// leaving room for the blind descent's drift.
    pub commit_radius_m: f64,
    /// Descent speed per metre of height above the commit height, 1/s (then clamped).
    pub descent_gain_per_s: f64,
    /// Height above the pad at which the backend's own landing takes over, metres.
    pub commit_height_m: f64,
    /// Yaw rate while searching, deg/s, + clockwise (the paper: counterclockwise, 0.15 app units).
    pub search_yaw_rate_dps: f64,
    /// Gimbal sweep rate while searching, deg/s.
    pub search_tilt_rate_dps: f64,
    /// Without gimbal feedback the sweep flips direction this often, seconds (the author's 5 s).
    pub search_flip_s: f64,
    /// Gimbal tilt limits, degrees (DJI Spark: -85 to 0).
    pub gimbal_min_deg: f64,
    /// Gimbal tilt limits, degrees.
    pub gimbal_max_deg: f64,
    /// The pad is lost after this long without a detection, in capture time, seconds.
    pub lost_after_s: f64,
    /// After holding this long with the pad lost, search again, seconds.
    pub re_search_after_s: f64,
    /// A loss below this height climbs back to the takeoff height before searching, metres.
    pub min_search_height_m: f64,
    /// The camera's position ahead of the airframe's centre, metres (the DJI Spark's gimbal:
    /// 0.04). Non-zero, the controller brings the airframe's centre over the pad instead of the
    /// camera, which centres the footprint; 0 (the default) is the paper's camera over the pad,
    /// whose touchdown error is the camera's distance from the centre (method.md §3). The
    /// MAVLink backend adds it to PX4's LANDING_TARGET too (mavlink.md §8.4).
    pub camera_forward_m: f64,
    /// The camera's position right of the airframe's centre, metres.
    pub camera_right_m: f64,
    /// The camera's position below the airframe's centre, metres. The controller's heights are
    /// the camera's, so only the vehicle's attitude makes this matter: PX4's LANDING_TARGET adds
    /// it with the other two (mavlink.md §8.4), as `--camera synthetic` places its camera.
    pub camera_down_m: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            limits: Limits::default(),
            takeoff_height_m: 1.2,
            planar_gain_per_s: 0.5,
            deadzone_radius_m: 0.02,
            drift_gain_per_s2: 0.0625,
            drift_bound_mps: 0.1,
            yaw_gain_dps_per_rad: 30.0,
            tilt_gain_per_s: 1.5,
            tilt_gain_dps_per_v: 20.0,
            alignment_radius_m: 0.10,
            alignment_dwell_s: 1.0,
            yaw_tolerance_deg: 5.0,
            yaw_dwell_s: 1.0,
            yaw_symmetry: 4,
            descent_radius_m: 0.06,
            descent_stop_radius_m: 0.10,
            commit_radius_m: 0.03,
            descent_gain_per_s: 0.5,
            commit_height_m: 0.4,
            search_yaw_rate_dps: -7.5,
            search_tilt_rate_dps: 15.0,
            search_flip_s: 5.0,
            gimbal_min_deg: -85.0,
            gimbal_max_deg: 0.0,
            lost_after_s: 0.5,
            re_search_after_s: 3.0,
            min_search_height_m: 0.8,
            camera_forward_m: 0.0,
            camera_right_m: 0.0,
            camera_down_m: 0.0,
        }
    }
}

/// Fastest planar, descent or climb speed a configuration may allow, m/s: the DJI app's own
/// range for each velocity channel (dji-app-link.md §4.2, ±1 m/s), the vehicle profile the
/// defaults come from. A wider limit would be clamped by the app, not by us.
pub const MAX_SPEED_MPS: f64 = 1.0;
/// Fastest yaw rate a configuration may allow, deg/s: the app's ±50 deg/s (dji-app-link.md §4.2).
pub const MAX_YAW_RATE_DPS: f64 = 50.0;
/// Fastest gimbal tilt rate a configuration may allow, deg/s: the app's ±100 deg/s
/// (dji-app-link.md §4.2).
pub const MAX_GIMBAL_RATE_DPS: f64 = 100.0;
/// The gimbal's mechanical tilt range, degrees: the DJI Spark's 0 (forward) to -85 (down)
/// (method.md §2, the search row).
pub const GIMBAL_RANGE_DEG: Bounds<f64> = Bounds::new(-85.0, 0.0, "deg");
/// Takeoff (search) height, m: the Spark's automatic takeoff is 1.2 m (dji-app-link.md, the
/// `precision_hover` event); above 10 m the 0.36 m pad spans under 20 px in its 960 px view,
/// too small to search for.
pub const TAKEOFF_HEIGHT_M: Bounds<f64> = Bounds::above(0.0, 10.0, "m");
/// The camera's offset from the airframe's centre, m, along each axis: a metre is larger than a
/// companion drone's arm, so a larger value is a mistake of units.
pub const CAMERA_OFFSET_M: Bounds<f64> = Bounds::new(-1.0, 1.0, "m");
/// Landing-commit height, m: four times the highest per-marker default (0.5 m); from higher the
/// vehicle's own blind landing is no longer a precision landing.
pub const COMMIT_HEIGHT_M: Bounds<f64> = Bounds::above(0.0, 2.0, "m");

impl ControlConfig {
    /// Checks every value's range; the limits no wider than the vehicle profile's hardware.
    ///
    /// # Errors
    /// The first field out of range, named with its value and the allowed range.
    pub fn validate(&self) -> Result<(), String> {
        let l = &self.limits;
        let speed = Bounds::above(0.0, MAX_SPEED_MPS, "m/s");
        let yaw = Bounds::above(0.0, MAX_YAW_RATE_DPS, "deg/s");
        let tilt = Bounds::above(0.0, MAX_GIMBAL_RATE_DPS, "deg/s");
        let bounded = [
            ("limits.forward_mps", l.forward_mps, speed),
            ("limits.right_mps", l.right_mps, speed),
            ("limits.descent_mps", l.descent_mps, speed),
            ("limits.yaw_rate_dps", l.yaw_rate_dps, yaw),
            ("limits.gimbal_rate_dps", l.gimbal_rate_dps, tilt),
            (
                "limits.recovery_climb_mps",
                l.recovery_climb_mps,
                Bounds::new(0.0, MAX_SPEED_MPS, "m/s"),
            ),
            ("takeoff_height_m", self.takeoff_height_m, TAKEOFF_HEIGHT_M),
            ("commit_height_m", self.commit_height_m, COMMIT_HEIGHT_M),
            (
                "min_search_height_m",
                self.min_search_height_m,
                Bounds::new(0.0, TAKEOFF_HEIGHT_M.max, "m"),
            ),
            ("search_tilt_rate_dps", self.search_tilt_rate_dps, tilt),
            ("gimbal_min_deg", self.gimbal_min_deg, GIMBAL_RANGE_DEG),
            ("gimbal_max_deg", self.gimbal_max_deg, GIMBAL_RANGE_DEG),
            ("camera_forward_m", self.camera_forward_m, CAMERA_OFFSET_M),
            ("camera_right_m", self.camera_right_m, CAMERA_OFFSET_M),
            ("camera_down_m", self.camera_down_m, CAMERA_OFFSET_M),
        ];
        for (name, v, bounds) in bounded {
            bounds.check(name, v)?;
        }
        // Gains, radii and times have no hardware bound: the output limits clamp what they ask.
        let positive = [
            ("planar_gain_per_s", self.planar_gain_per_s),
            ("yaw_gain_dps_per_rad", self.yaw_gain_dps_per_rad),
            ("tilt_gain_per_s", self.tilt_gain_per_s),
            ("alignment_radius_m", self.alignment_radius_m),
            ("yaw_tolerance_deg", self.yaw_tolerance_deg),
            ("descent_radius_m", self.descent_radius_m),
            ("descent_stop_radius_m", self.descent_stop_radius_m),
            ("commit_radius_m", self.commit_radius_m),
            ("descent_gain_per_s", self.descent_gain_per_s),
            ("search_flip_s", self.search_flip_s),
            ("lost_after_s", self.lost_after_s),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v}, must be a positive number"));
            }
        }
        let non_negative = [
            ("deadzone_radius_m", self.deadzone_radius_m),
            ("drift_gain_per_s2", self.drift_gain_per_s2),
            ("drift_bound_mps", self.drift_bound_mps),
            ("tilt_gain_dps_per_v", self.tilt_gain_dps_per_v),
            ("alignment_dwell_s", self.alignment_dwell_s),
            ("yaw_dwell_s", self.yaw_dwell_s),
            ("re_search_after_s", self.re_search_after_s),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} = {v}, must be zero or more"));
            }
        }
        if !(self.search_yaw_rate_dps.is_finite()
            && self.search_yaw_rate_dps != 0.0
            && self.search_yaw_rate_dps.abs() <= MAX_YAW_RATE_DPS)
        {
            return Err(format!(
                "search_yaw_rate_dps = {}, expected a non-zero rate from -{MAX_YAW_RATE_DPS} to {MAX_YAW_RATE_DPS} deg/s",
                self.search_yaw_rate_dps
            ));
        }
        if self.gimbal_min_deg >= self.gimbal_max_deg {
            return Err(format!(
                "gimbal_min_deg = {} must be below gimbal_max_deg = {}",
                self.gimbal_min_deg, self.gimbal_max_deg
            ));
        }
        if !(1..=4).contains(&self.yaw_symmetry) || self.yaw_symmetry == 3 {
            return Err(format!(
                "yaw_symmetry = {}, must be 1, 2 or 4",
                self.yaw_symmetry
            ));
        }
        if self.deadzone_radius_m >= self.alignment_radius_m {
            return Err(format!(
                "deadzone_radius_m = {} must be below alignment_radius_m = {}",
                self.deadzone_radius_m, self.alignment_radius_m
            ));
        }
        if self.descent_stop_radius_m < self.descent_radius_m {
            return Err(format!(
                "descent_stop_radius_m = {} must not be below descent_radius_m = {}",
                self.descent_stop_radius_m, self.descent_radius_m
            ));
        }
        if self.commit_height_m >= self.takeoff_height_m {
            return Err(format!(
                "commit_height_m = {} must be below takeoff_height_m = {}",
                self.commit_height_m, self.takeoff_height_m
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn clamped_commands_respect_every_limit(f in -1e3f64..1e3, r in -1e3f64..1e3, u in -1e3f64..1e3,
                                                y in -1e3f64..1e3, g in -1e3f64..1e3, climb: bool) {
            let l = Limits::default();
            let c = l.clamp(&Command { forward_mps: f, right_mps: r, up_mps: u, yaw_rate_dps: y, gimbal_tilt_rate_dps: g }, climb);
            prop_assert!(c.forward_mps.abs() <= l.forward_mps + 1e-12);
            prop_assert!(c.right_mps.abs() <= l.right_mps + 1e-12);
            let top = if climb { l.recovery_climb_mps } else { 0.0 };
            prop_assert!(c.up_mps >= -l.descent_mps && c.up_mps <= top);
            prop_assert!(c.yaw_rate_dps.abs() <= l.yaw_rate_dps);
            prop_assert!(c.gimbal_tilt_rate_dps.abs() <= l.gimbal_rate_dps);
        }
    }

    #[test]
    fn nan_becomes_zero_and_direction_survives() {
        let l = Limits::default();
        let c = l.clamp(
            &Command {
                forward_mps: f64::NAN,
                up_mps: f64::INFINITY,
                ..Command::NEUTRAL
            },
            false,
        );
        assert!(c.is_neutral());
        let c = l.clamp(
            &Command {
                forward_mps: 1.0,
                right_mps: 0.5,
                ..Command::NEUTRAL
            },
            false,
        );
        assert!((c.forward_mps - 0.2).abs() < 1e-12 && (c.right_mps - 0.1).abs() < 1e-12);
    }
}
