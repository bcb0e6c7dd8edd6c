//! The simulated drone and its gimbal: velocity setpoints followed by the flight controller's
//! velocity loop (horizontally a PI with anti-windup, vertically a first-order lag) under
//! acceleration and speed limits, air-relative drag, yaw-rate lag, tilt from the commanded
//! acceleration, ground contact, the backend's automatic takeoff and landing, optional wind.
//! Pure and deterministic: randomness (gusts) comes from the `StdRng` passed in.
//!
//! The design decisions a reader would question: the gimbal is a two-axis stabilised one (like
//! the DJI Spark's), so body pitch and roll do not reach the camera; only heading and tilt do.
//! The body tilt is still simulated, for the camera's lever arm and the records. Wind is a force
//! (drag on the air-relative velocity), not a velocity offset: the velocity loop's integral
//! rejects a steady wind over seconds, as real flight controllers do, and gusts leave transients.
//! The gusts are sized by the low-altitude Dryden model at the drone's height (`dryden`).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

use super::dryden;
use crate::pose::frames::{level_from_cam_for_tilt, world_from_level};
use crate::types::{Command, FlightStatus};

/// Standard gravity, m/s^2.
pub const GRAVITY_MPS2: f64 = 9.80665;

/// The automatic takeoff reports done within this of its height, metres.
pub const TAKEOFF_DONE_M: f64 = 0.02;

/// The airframe's response.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DroneParams {
    /// Velocity response time constant, seconds: the velocity loop's proportional gain is
    /// 1 / this (per second), and the vertical axis is a first-order lag with it.
    pub velocity_tau_s: f64,
    /// Integral gain of the horizontal velocity loop relative to its proportional gain, 1/s.
    /// ArduCopter's defaults PSC_VELXY_I = 1.0 over PSC_VELXY_P = 2.0 (AC_PosControl.cpp): 0.5.
    pub velocity_i_ratio_per_s: f64,
    /// Bound on the horizontal velocity loop's integral, m/s^2 (anti-windup). ArduCopter's
    /// PSC_VELXY_IMAX default is 1000 cm/s^2, above any lean-angle limit, so there the
    /// acceleration limit is what binds; here it is bounded at `max_accel_mps2` explicitly.
    pub velocity_i_max_mps2: f64,
    /// Linear drag on the air-relative horizontal velocity (rotor and body), 1/s: the airframe
    /// accelerates by this times (wind - velocity). An approximation: the rotor-drag literature
    /// (Martin & Salaün, ICRA 2010; Leishman et al., IEEE Control Systems 2014; Faessler et al.,
    /// RA-L 2018) identifies figures of order 0.3 to 0.5 1/s for small quadrotors.
    pub drag_per_s: f64,
    /// Gain of the position hold under the velocity loop, 1/s: the flight controller advances a
    /// horizontal position target by the velocity setpoint and adds this times the position
    /// error to it, so a gust's drift is flown back. ArduCopter's GUIDED velocity control does
    /// this with PSC_POSXY_P, default 1.0; DJI's velocity mode holds position on its vision
    /// positioning likewise (undocumented; the same gain is assumed).
    pub position_p_per_s: f64,
    /// Largest distance the position target may lead the drone, metres; farther, it is dragged
    /// along (ArduCopter's position-error limit, about this size at a small copter's limits).
    pub position_leash_m: f64,
    /// Largest acceleration, m/s^2.
    pub max_accel_mps2: f64,
    /// Largest speed, m/s.
    pub max_speed_mps: f64,
    /// Yaw-rate response time constant, seconds.
    pub yaw_tau_s: f64,
    /// Automatic takeoff climb rate, m/s.
    pub takeoff_climb_mps: f64,
    /// Automatic landing descent rate, m/s.
    pub autoland_descent_mps: f64,
    /// Side of the square footprint, metres (DJI Spark: 0.143).
    pub footprint_m: f64,
    /// Camera position in the body frame (forward, right, down), metres, relative to the
    /// drone's reference point: the bottom of its landing gear, which touches the ground.
    pub camera_offset_frd_m: Vector3<f64>,
    /// Gimbal tilt limits, radians (DJI Spark: -85 deg to 0).
    pub gimbal_min_rad: f64,
    /// Gimbal tilt limits, radians.
    pub gimbal_max_rad: f64,
    /// Largest gimbal tilt rate, rad/s.
    pub gimbal_max_rate_rps: f64,
}

impl DroneParams {
    /// A DJI Spark-like quadcopter.
    pub fn spark() -> Self {
        DroneParams {
            velocity_tau_s: 0.35,
            velocity_i_ratio_per_s: 0.5,
            velocity_i_max_mps2: 3.0,
            drag_per_s: 0.4,
            position_p_per_s: 1.0,
            position_leash_m: 0.5,
            max_accel_mps2: 3.0,
            max_speed_mps: 5.0,
            yaw_tau_s: 0.15,
            takeoff_climb_mps: 0.6,
            autoland_descent_mps: 0.4,
            footprint_m: 0.143,
            camera_offset_frd_m: Vector3::new(0.04, 0.0, -0.03),
            gimbal_min_rad: (-85f64).to_radians(),
            gimbal_max_rad: 0.0,
            gimbal_max_rate_rps: 90f64.to_radians(),
        }
    }
}

/// Wind: a steady part plus gusts (an Ornstein-Uhlenbeck process per horizontal axis), acting
/// through drag.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wind {
    /// Steady wind, the direction it blows towards (east, north), m/s.
    pub steady_en_mps: [f64; 2],
    /// The gusts' size and time scale.
    pub gusts: Gusts,
}

/// How the gusts are sized.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Gusts {
    /// Still air around the steady wind.
    #[default]
    None,
    /// A fixed size and time scale, for tests.
    Fixed {
        /// Standard deviation per axis, m/s.
        sd_mps: f64,
        /// Correlation time, seconds.
        tau_s: f64,
    },
    /// The low-altitude Dryden model ([`crate::sim::dryden`]): the intensity and the
    /// correlation time L_u(h) / V follow the drone's height, V being the steady wind's speed
    /// (the airspeed of a drone holding still).
    Dryden {
        /// The wind 20 ft above the ground, m/s.
        w20_mps: f64,
    },
}

impl Gusts {
    /// The standard deviation per axis (m/s) and the correlation time (s) at `height_m` in a
    /// steady wind of `airspeed_mps`.
    pub fn at(&self, height_m: f64, airspeed_mps: f64) -> (f64, f64) {
        match *self {
            Gusts::None => (0.0, 0.0),
            Gusts::Fixed { sd_mps, tau_s } => (sd_mps, tau_s),
            Gusts::Dryden { w20_mps } => (
                w20_mps.abs() * dryden::gust_sd_fraction(height_m),
                dryden::correlation_time_s(height_m, airspeed_mps),
            ),
        }
    }
}

impl Wind {
    /// A steady wind blowing east at `speed_mps` with the Dryden model's gusts for it. The
    /// speed is read as W20 and applied at the drone's height unreduced (no log-law shear, which
    /// would leave 40-70 % of it at 0.3-1.5 m): the harder case for the flight controller.
    pub fn from_west(speed_mps: f64) -> Self {
        Wind {
            steady_en_mps: [speed_mps, 0.0],
            gusts: Gusts::Dryden { w20_mps: speed_mps },
        }
    }
}

/// The drone's true state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DroneState {
    /// Position of the reference point (the landing gear's bottom) in the world (east, north,
    /// up), metres; up is the height above the ground.
    pub position_m: Vector3<f64>,
    /// Velocity in the world, m/s.
    pub velocity_mps: Vector3<f64>,
    /// Heading, radians, 0 = north, + clockwise.
    pub heading_rad: f64,
    /// Yaw rate, rad/s, + clockwise.
    pub yaw_rate_rps: f64,
    /// Body pitch (nose up +) and roll (right down +) from acceleration, radians.
    pub pitch_roll_rad: [f64; 2],
    /// Gimbal tilt relative to the horizon, radians, 0 forward, negative down.
    pub gimbal_tilt_rad: f64,
    /// Flight sequence.
    pub status: FlightStatus,
}

/// The drone, its gimbal and the air, advanced in fixed steps.
#[derive(Debug, Clone)]
pub struct World {
    /// Airframe parameters.
    pub params: DroneParams,
    /// Wind model.
    pub wind: Wind,
    /// True state.
    pub drone: DroneState,
    command: Command,
    takeoff_height_m: f64,
    gust_en_mps: [f64; 2],
    /// The horizontal velocity loop's integral (east, north), m/s^2.
    velocity_integral_en: Vector3<f64>,
    /// The acceleration the flight controller last commanded (thrust), m/s^2.
    commanded_accel: Vector3<f64>,
    /// The position hold's horizontal target (east, north), metres; `None` on the ground.
    position_target_en: Option<[f64; 2]>,
}

impl World {
    /// A drone on the ground at `east_north_m`, facing `heading_rad`, gimbal level.
    pub fn new(params: DroneParams, wind: Wind, east_north_m: [f64; 2], heading_rad: f64) -> Self {
        World {
            params,
            wind,
            drone: DroneState {
                position_m: Vector3::new(east_north_m[0], east_north_m[1], 0.0),
                velocity_mps: Vector3::zeros(),
                heading_rad,
                yaw_rate_rps: 0.0,
                pitch_roll_rad: [0.0, 0.0],
                gimbal_tilt_rad: 0.0,
                status: FlightStatus::OnGround,
            },
            command: Command::NEUTRAL,
            takeoff_height_m: 0.0,
            gust_en_mps: [0.0, 0.0],
            velocity_integral_en: Vector3::zeros(),
            commanded_accel: Vector3::zeros(),
            position_target_en: None,
        }
    }

    /// The acceleration the flight controller commanded in the last step (from thrust, without
    /// drag; world frame), m/s^2.
    pub fn commanded_accel_mps2(&self) -> Vector3<f64> {
        self.commanded_accel
    }

    /// The wind now, steady plus gust (east, north, 0), m/s.
    pub fn wind_now_mps(&self) -> Vector3<f64> {
        let w = self.wind.steady_en_mps;
        Vector3::new(w[0] + self.gust_en_mps[0], w[1] + self.gust_en_mps[1], 0.0)
    }

    /// The command in force (body velocities and rates); ignored outside `Flying`.
    pub fn set_command(&mut self, cmd: Command) {
        self.command = cmd;
    }

    /// Starts the automatic takeoff. Returns false when not on the ground.
    pub fn start_takeoff(&mut self, height_m: f64) -> bool {
        if self.drone.status != FlightStatus::OnGround {
            return false;
        }
        self.takeoff_height_m = height_m;
        self.drone.status = FlightStatus::TakingOff;
        true
    }

    /// Starts the automatic landing, which holds the horizontal position where it began.
    /// Returns false when not airborne.
    ///
    /// The hold's target moves to the drone, not the velocity mode's target (which the velocity
    /// setpoints advanced and which a gust's transient leaves up to the leash away): DJI's
    /// `startLanding` descends holding its position on the downward vision system, and the
    /// position it has is where the landing began. (ArduCopter's LAND keeps an active
    /// controller's target instead; with precision landing on it flies to the reported pad.)
    pub fn start_landing(&mut self) -> bool {
        match self.drone.status {
            FlightStatus::Flying | FlightStatus::TakingOff => {
                self.drone.status = FlightStatus::Landing;
                let p = self.drone.position_m;
                self.position_target_en = Some([p.x, p.y]);
                true
            }
            _ => false,
        }
    }

    /// Advances by `dt_s` seconds.
    pub fn step(&mut self, dt_s: f64, rng: &mut StdRng) {
        let p = self.params;
        let airborne = matches!(
            self.drone.status,
            FlightStatus::TakingOff | FlightStatus::Flying | FlightStatus::Landing
        );
        if !airborne {
            self.drone.velocity_mps = Vector3::zeros();
            self.drone.yaw_rate_rps = 0.0;
            self.velocity_integral_en = Vector3::zeros();
            self.commanded_accel = Vector3::zeros();
            self.position_target_en = None;
            return;
        }
        let (setpoint, yaw_rate_target, tilt_rate) = self.setpoint();
        let target = self.hold_position(setpoint, dt_s);
        self.advance_gusts(dt_s, rng);
        let accel = self.commanded_accel(&target, dt_s);
        let wind = self.wind_now_mps();
        let d = &mut self.drone;
        let mut drag = p.drag_per_s * (wind - d.velocity_mps);
        drag.z = 0.0;
        d.velocity_mps += (accel + drag) * dt_s;
        if d.velocity_mps.norm() > p.max_speed_mps {
            d.velocity_mps *= p.max_speed_mps / d.velocity_mps.norm();
        }
        d.position_m += d.velocity_mps * dt_s;
        // Tilt from the commanded (thrust) acceleration, in the body frame: leaning into the wind.
        let a_body = crate::pose::frames::level_from_world(d.heading_rad, &accel);
        d.pitch_roll_rad = [
            -(a_body.y / GRAVITY_MPS2).atan(),
            (a_body.x / GRAVITY_MPS2).atan(),
        ];
        d.yaw_rate_rps += (yaw_rate_target - d.yaw_rate_rps) * (dt_s / p.yaw_tau_s).min(1.0);
        d.heading_rad = crate::pose::frames::wrap_pi(d.heading_rad + d.yaw_rate_rps * dt_s);
        let rate = tilt_rate.clamp(-p.gimbal_max_rate_rps, p.gimbal_max_rate_rps);
        d.gimbal_tilt_rad =
            (d.gimbal_tilt_rad + rate * dt_s).clamp(p.gimbal_min_rad, p.gimbal_max_rad);

        if d.status == FlightStatus::TakingOff
            && d.position_m.z >= self.takeoff_height_m - TAKEOFF_DONE_M
        {
            d.status = FlightStatus::Flying;
        }
        if d.position_m.z <= 0.0 && d.velocity_mps.z <= 0.0 {
            // Ground contact: a descent into the ground is a touchdown; the motors stop.
            d.position_m.z = 0.0;
            if d.status != FlightStatus::TakingOff {
                d.status = FlightStatus::Landed;
                d.velocity_mps = Vector3::zeros();
                d.yaw_rate_rps = 0.0;
            }
        }
    }

    /// The velocity setpoint (world frame, m/s), yaw-rate and gimbal-rate targets (rad/s) of the
    /// flight sequence.
    fn setpoint(&self) -> (Vector3<f64>, f64, f64) {
        let (p, d) = (&self.params, &self.drone);
        match d.status {
            // The autopilot slows its climb as it nears the height, as real automatic takeoffs do.
            FlightStatus::TakingOff => {
                let climb = (2.0 * (self.takeoff_height_m - d.position_m.z))
                    .clamp(0.0, p.takeoff_climb_mps);
                (Vector3::new(0.0, 0.0, climb), 0.0, 0.0)
            }
            FlightStatus::Landing => (Vector3::new(0.0, 0.0, -p.autoland_descent_mps), 0.0, 0.0),
            _ => {
                let c = self.command;
                let planar = world_from_level(
                    d.heading_rad,
                    &Vector3::new(c.right_mps, c.forward_mps, 0.0),
                );
                (
                    Vector3::new(planar.x, planar.y, c.up_mps),
                    c.yaw_rate_dps.to_radians(),
                    c.gimbal_tilt_rate_dps.to_radians(),
                )
            }
        }
    }

    /// The position hold: the horizontal target advances by the setpoint, and the velocity loop
    /// is asked for the setpoint plus `position_p_per_s` times the error, the target kept within
    /// `position_leash_m` of the drone.
    fn hold_position(&mut self, setpoint: Vector3<f64>, dt_s: f64) -> Vector3<f64> {
        let p = self.params;
        let here = [self.drone.position_m.x, self.drone.position_m.y];
        let [mut e, mut n] = self.position_target_en.unwrap_or(here);
        e += setpoint.x * dt_s;
        n += setpoint.y * dt_s;
        let (de, dn) = (e - here[0], n - here[1]);
        let lead = de.hypot(dn);
        let k = if lead > p.position_leash_m {
            p.position_leash_m / lead
        } else {
            1.0
        };
        self.position_target_en = Some([here[0] + de * k, here[1] + dn * k]);
        Vector3::new(
            setpoint.x + p.position_p_per_s * de * k,
            setpoint.y + p.position_p_per_s * dn * k,
            setpoint.z,
        )
    }

    /// Advances the gusts: an Ornstein-Uhlenbeck process per axis, exact for any step, with the
    /// size and time scale at the drone's present height.
    fn advance_gusts(&mut self, dt_s: f64, rng: &mut StdRng) {
        let [e, n] = self.wind.steady_en_mps;
        let (sd, tau) = (self.wind.gusts).at(self.drone.position_m.z, e.hypot(n));
        if sd > 0.0 && tau > 0.0 {
            let a = (-dt_s / tau).exp();
            for g in &mut self.gust_en_mps {
                let n: f64 = StandardNormal.sample(rng);
                *g = a * *g + sd * (1.0 - a * a).sqrt() * n;
            }
        }
    }

    /// The flight controller's velocity loop: horizontally a PI on the velocity error (as
    /// ArduCopter's PSC_VELXY), vertically proportional (a first-order lag); the total within
    /// `max_accel_mps2`. The integral is bounded and frozen while the output saturates, so it
    /// never winds up. Returns the commanded acceleration, world frame, m/s^2.
    fn commanded_accel(&mut self, target: &Vector3<f64>, dt_s: f64) -> Vector3<f64> {
        let p = self.params;
        let error = target - self.drone.velocity_mps;
        let kp = 1.0 / p.velocity_tau_s;
        let mut accel = kp * error + self.velocity_integral_en;
        let saturated = accel.norm() > p.max_accel_mps2;
        if saturated {
            accel *= p.max_accel_mps2 / accel.norm();
        } else {
            let ki = p.velocity_i_ratio_per_s * kp;
            let mut i = self.velocity_integral_en + ki * dt_s * Vector3::new(error.x, error.y, 0.0);
            if i.norm() > p.velocity_i_max_mps2 {
                i *= p.velocity_i_max_mps2 / i.norm();
            }
            self.velocity_integral_en = i;
        }
        self.commanded_accel = accel;
        accel
    }

    /// The camera's pose: optical frame (x right, y down, z forward) to world.
    pub fn world_from_cam(&self) -> Isometry3<f64> {
        let d = &self.drone;
        let o = self.params.camera_offset_frd_m;
        let offset = world_from_level(d.heading_rad, &Vector3::new(o.y, o.x, -o.z));
        let world_from_level_rot =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -d.heading_rad);
        let rotation = world_from_level_rot * level_from_cam_for_tilt(d.gimbal_tilt_rad);
        Isometry3::from_parts(Translation3::from(d.position_m + offset), rotation)
    }

    /// The camera's attitude relative to the heading-turned level frame.
    pub fn level_from_cam(&self) -> UnitQuaternion<f64> {
        level_from_cam_for_tilt(self.drone.gimbal_tilt_rad)
    }

    /// The four corners of the footprint on the ground (east, north), metres.
    pub fn footprint_corners_en(&self) -> [[f64; 2]; 4] {
        let h = self.params.footprint_m / 2.0;
        let d = &self.drone;
        [(-h, -h), (h, -h), (h, h), (-h, h)].map(|(r, f)| {
            let w = world_from_level(d.heading_rad, &Vector3::new(r, f, 0.0));
            [d.position_m.x + w.x, d.position_m.y + w.y]
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn flying() -> World {
        let mut w = World::new(DroneParams::spark(), Wind::default(), [0.0, 0.0], 0.0);
        w.drone.status = FlightStatus::Flying;
        w.drone.position_m.z = 1.2;
        w
    }

    #[test]
    fn takeoff_climbs_to_the_height_then_flies() {
        let mut w = World::new(DroneParams::spark(), Wind::default(), [0.0, 0.0], 0.0);
        let mut rng = StdRng::seed_from_u64(1);
        assert!(w.start_takeoff(1.2));
        for _ in 0..2000 {
            w.step(0.005, &mut rng);
        }
        assert_eq!(w.drone.status, FlightStatus::Flying);
        assert!(
            (w.drone.position_m.z - 1.2).abs() < 0.1,
            "{}",
            w.drone.position_m.z
        );
    }

    #[test]
    fn forward_command_moves_along_the_heading_with_lag() {
        let mut w = flying();
        w.drone.heading_rad = std::f64::consts::FRAC_PI_2; // east
        let mut rng = StdRng::seed_from_u64(1);
        w.set_command(Command {
            forward_mps: 0.2,
            ..Command::NEUTRAL
        });
        w.step(0.005, &mut rng);
        assert!(
            w.drone.velocity_mps.x > 0.0 && w.drone.velocity_mps.x < 0.01,
            "lags"
        );
        for _ in 0..1000 {
            w.step(0.005, &mut rng);
        }
        assert!((w.drone.velocity_mps.x - 0.2).abs() < 1e-3 && w.drone.velocity_mps.y.abs() < 1e-9);
    }

    #[test]
    fn yaw_and_gimbal_follow_rates_within_limits() {
        let mut w = flying();
        let mut rng = StdRng::seed_from_u64(1);
        w.set_command(Command {
            yaw_rate_dps: 10.0,
            gimbal_tilt_rate_dps: -20.0,
            ..Command::NEUTRAL
        });
        for _ in 0..2000 {
            w.step(0.005, &mut rng);
        }
        assert!(
            (w.drone.heading_rad.to_degrees() - 98.5).abs() < 1.0,
            "{}",
            w.drone.heading_rad.to_degrees()
        );
        assert!(
            (w.drone.gimbal_tilt_rad.to_degrees() + 85.0).abs() < 1e-9,
            "stops at the limit"
        );
    }

    #[test]
    fn landing_touches_down_and_stops_the_motors() {
        let mut w = flying();
        let mut rng = StdRng::seed_from_u64(1);
        assert!(w.start_landing());
        for _ in 0..2000 {
            w.step(0.005, &mut rng);
        }
        assert_eq!(w.drone.status, FlightStatus::Landed);
        assert_eq!(w.drone.position_m.z, 0.0);
    }

    #[test]
    fn camera_looks_along_the_heading() {
        let mut w = flying();
        w.drone.heading_rad = std::f64::consts::FRAC_PI_2;
        let cam = w.world_from_cam();
        let z = cam.rotation * Vector3::z();
        assert!((z - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-9, "{z:?}");
        w.drone.gimbal_tilt_rad = -std::f64::consts::FRAC_PI_2;
        let up_in_image = w.world_from_cam().rotation * -Vector3::y();
        assert!(
            (up_in_image - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-9,
            "image top is forward"
        );
    }

    fn windy(wind: Wind) -> World {
        let mut w = flying();
        w.wind = wind;
        w
    }

    #[test]
    fn steady_wind_displaces_then_the_integral_holds_position() {
        let mut w = windy(Wind {
            steady_en_mps: [3.0, 0.0],
            ..Wind::default()
        });
        let mut rng = StdRng::seed_from_u64(1);
        let mut worst = 0.0f64;
        let mut run = |w: &mut World, s: f64| {
            for _ in 0..(s / 0.005) as usize {
                w.step(0.005, &mut rng);
                worst = worst.max(w.drone.position_m.x);
            }
        };
        run(&mut w, 1.0);
        assert!(w.drone.velocity_mps.x > 0.1, "blown downwind at first");
        run(&mut w, 9.0);
        assert!(
            w.drone.velocity_mps.norm() < 0.05,
            "rejected within 10 s: {:?}",
            w.drone.velocity_mps
        );
        let x = w.drone.position_m.x;
        run(&mut w, 10.0);
        assert!(worst > 0.1, "displaced first: {worst}");
        assert!((w.drone.position_m.x - x).abs() < 0.05, "stopped drifting");
        assert!(
            w.drone.position_m.x.abs() < 0.05,
            "the position hold flew it back: {}",
            w.drone.position_m.x
        );
        assert!(w.drone.velocity_mps.norm() < 1e-3);
        // Leaning into the wind: right down is + roll, the wind blows right (east) at heading 0.
        assert!(
            w.drone.pitch_roll_rad[1] < 0.0,
            "{:?}",
            w.drone.pitch_roll_rad
        );
    }

    #[test]
    fn a_gust_leaves_a_transient_error_that_decays() {
        let mut w = flying();
        let mut rng = StdRng::seed_from_u64(1);
        w.gust_en_mps = [0.0, 2.0];
        let mut peak = 0.0f64;
        for _ in 0..200 {
            w.step(0.005, &mut rng);
            peak = peak.max(w.drone.velocity_mps.norm());
        }
        w.gust_en_mps = [0.0, 0.0];
        for _ in 0..2000 {
            w.step(0.005, &mut rng);
            peak = peak.max(w.drone.velocity_mps.norm());
        }
        assert!(peak > 0.1, "the gust moved the drone: {peak}");
        assert!(
            w.drone.velocity_mps.norm() < 0.02,
            "{:?}",
            w.drone.velocity_mps
        );
    }

    #[test]
    fn commanded_acceleration_and_integral_stay_within_their_limits() {
        let mut w = windy(Wind::from_west(6.0));
        let p = w.params;
        let mut rng = StdRng::seed_from_u64(3);
        w.drone.velocity_mps = Vector3::new(-4.0, 3.0, 0.0);
        w.set_command(Command {
            forward_mps: 0.2,
            ..Command::NEUTRAL
        });
        for _ in 0..4000 {
            w.step(0.005, &mut rng);
            assert!(w.commanded_accel_mps2().norm() <= p.max_accel_mps2 + 1e-9);
            assert!(w.velocity_integral_en.norm() <= p.velocity_i_max_mps2 + 1e-9);
            assert!(w.drone.velocity_mps.norm() <= p.max_speed_mps + 1e-9);
        }
    }

    /// The gusts' spread and their correlation over `lag_s`, sampled at a fixed height.
    fn gust_statistics(height_m: f64, lag_s: f64) -> (f64, f64) {
        let mut w = windy(Wind::from_west(3.0));
        w.drone.position_m.z = height_m;
        let mut rng = StdRng::seed_from_u64(5);
        let dt = 0.05;
        let lag = (lag_s / dt) as usize;
        let samples: Vec<f64> = (0..200_000)
            .map(|_| {
                w.advance_gusts(dt, &mut rng);
                w.gust_en_mps[0]
            })
            .collect();
        let n = samples.len() as f64;
        let var = samples.iter().map(|g| g * g).sum::<f64>() / n;
        let cov = samples.windows(lag + 1).map(|p| p[0] * p[lag]).sum::<f64>()
            / (samples.len() - lag) as f64;
        (var.sqrt(), cov / var)
    }

    #[test]
    fn dryden_gusts_are_a_fifth_of_the_wind_and_quicker_near_the_ground() {
        let (sd_high, rho_high) = gust_statistics(1.2, 1.0);
        let (sd_low, rho_low) = gust_statistics(0.3, 1.0);
        // sigma_u = 0.199 x 3 m/s at both heights; L_u / V = 3.13 s and 0.79 s.
        for sd in [sd_high, sd_low] {
            assert!((sd - 0.6).abs() < 0.05, "{sd}");
        }
        assert!(
            (rho_high - (-1.0f64 / 3.13).exp()).abs() < 0.05,
            "{rho_high}"
        );
        assert!((rho_low - (-1.0f64 / 0.79).exp()).abs() < 0.05, "{rho_low}");
    }

    #[test]
    fn gusty_flight_is_deterministic_per_seed() {
        let fly = |seed| {
            let mut w = windy(Wind::from_west(3.0));
            let mut rng = StdRng::seed_from_u64(seed);
            for _ in 0..2000 {
                w.step(0.005, &mut rng);
            }
            w.drone.position_m
        };
        assert_eq!(fly(7), fly(7));
        assert_ne!(fly(7), fly(8));
    }

    #[test]
    fn the_landing_holds_where_it_began_not_the_velocity_modes_target() {
        let mut w = flying();
        w.drone.position_m.z = 0.5;
        let mut rng = StdRng::seed_from_u64(1);
        // A gust's transient left the velocity mode's target 0.3 m west of the drone.
        w.position_target_en = Some([-0.3, 0.0]);
        assert!(w.start_landing());
        while w.drone.status != FlightStatus::Landed {
            w.step(0.005, &mut rng);
        }
        let p = w.drone.position_m;
        assert!(p.x.hypot(p.y) < 1e-6, "landed where it began: {p:?}");
    }

    /// How far a blind landing from `height_m` ends from where it began, in the Dryden gusts of
    /// a 3 m/s wind after 30 s of hover (the loops settled): the median over `n` seeds, metres.
    fn blind_landing_drift_m(height_m: f64, n: u64) -> f64 {
        let mut drifts: Vec<f64> = (0..n)
            .map(|seed| {
                let mut w = windy(Wind::from_west(3.0));
                w.drone.position_m.z = height_m;
                let mut rng = StdRng::seed_from_u64(seed);
                for _ in 0..6000 {
                    w.step(0.005, &mut rng);
                }
                let start = w.drone.position_m;
                assert!(w.start_landing());
                while w.drone.status != FlightStatus::Landed {
                    w.step(0.005, &mut rng);
                }
                (w.drone.position_m - start).xy().norm()
            })
            .collect();
        drifts.sort_by(f64::total_cmp);
        drifts[drifts.len() / 2]
    }

    #[test]
    fn a_blind_landing_in_gusts_drifts_more_the_higher_it_begins() {
        let from_commit_whycode = blind_landing_drift_m(0.5, 200);
        let from_commit_nested = blind_landing_drift_m(0.2, 200);
        // docs/simulator.md gives these medians (4.7 and 3.7 cm; 6.6 and 4.4 cm when the landing
        // kept the velocity mode's target); the band says only "centimetres, more from higher".
        assert!(
            (0.03..0.09).contains(&from_commit_whycode),
            "{from_commit_whycode}"
        );
        assert!(
            from_commit_nested < from_commit_whycode,
            "{from_commit_nested} {from_commit_whycode}"
        );
    }
}
