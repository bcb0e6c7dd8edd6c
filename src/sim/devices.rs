//! The simulator as the pipeline sees it: a [`FrameSource`], the vehicle's controls and
//! telemetry, a clock and the ground truth, all views of one shared simulated world advanced by
//! the simulated clock. (`vehicle::sim` wraps the controls as a `Vehicle`.)
//!
//! Time advances only when the runner waits for the next frame: the world is stepped to that
//! frame's delivery time or to the runner's deadline, whichever is first, rendering each frame
//! at its capture time and sampling telemetry at its rate on the way. Every frame goes through
//! the renderer and, in the runner, the real detector: nothing here hands the pipeline the true
//! pose. The truth is only for the records and the metrics.
//!
//! The vehicle's side is the backend's as it is: telemetry goes through the profile's
//! [`Sensors`] and is delivered after its delay (stamped with the instant it describes), and
//! commands reach the world through the profile's [`Actuator`] tick.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::Rng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use crate::camera::{CameraError, CameraModel, FramePoll, FrameSource};
use crate::clock::Clock;
use crate::pad::{Pad, PadPlacement};
use crate::pose::frames::{level_from_world, wrap_pi};
use crate::sim::actuation::Actuator;
use crate::sim::link::Link;
use crate::sim::pipeline::Pipeline;
use crate::sim::render::{Renderer, View};
use crate::sim::scenario::Scenario;
use crate::sim::sensors::Sensors;
use crate::sim::world::World;
use crate::types::{Command, FlightStatus, Frame, Timestamp, VehicleState};

/// What a simulator knows and a real vehicle does not: the truth, for records and metrics.
pub trait TruthSource {
    /// The truth at frame `seq`'s capture, while it is kept (the last few seconds of frames).
    fn frame_truth(&self, seq: u64) -> Option<FrameTruth>;
    /// The touchdown, once it happened.
    fn touchdown(&self) -> Option<Touchdown>;
    /// Where the drone was when the backend's automatic landing began; `None` where the truth
    /// does not know it (off the built-in simulator).
    fn commit(&self) -> Option<CommitTruth> {
        None
    }
}

/// The truth when the automatic landing began: it splits a touchdown error into what the
/// tracking left and what the blind landing added.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommitTruth {
    /// Horizontal distance from the camera to the pad centre, metres (as the touchdown's).
    pub error_m: f64,
    /// Horizontal speed over the ground, m/s.
    pub speed_mps: f64,
}

/// What really was, when a frame was captured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameTruth {
    /// The pad centre relative to the camera in the level frame, metres.
    pub target_level_m: Vector3<f64>,
    /// The pad's yaw relative to the heading, radians.
    pub pad_yaw_rad: f64,
    /// The true `cam_from_pad` rotation.
    pub cam_from_pad: UnitQuaternion<f64>,
}

/// The touchdown, judged geometrically (method.md §3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touchdown {
    /// When, simulated seconds.
    pub time_s: f64,
    /// Horizontal distance from the camera to the pad centre, metres (the paper's measure).
    pub error_m: f64,
    /// Horizontal distance from the airframe's centre, the footprint's, to the pad centre,
    /// metres: the same as `error_m` for a camera at the centre.
    pub centre_error_m: f64,
    /// The footprint, turned by the drone's yaw, lies entirely inside the pad's outline.
    pub on_pad: bool,
}

struct Pending {
    deliver_s: f64,
    frame: Frame,
}

struct SimState {
    world: World,
    camera: CameraModel,
    renderer: Renderer,
    pipeline: Pipeline,
    /// The camera's pose one physics step ago, and that step's length: its velocity, for the
    /// motion blur.
    cam_before: (Isometry3<f64>, f64),
    pad: Pad,
    placement: PadPlacement,
    link: Link,
    time_s: f64,
    dt_s: f64,
    max_time_s: f64,
    next_capture_s: f64,
    telemetry_period_s: f64,
    next_telemetry_s: f64,
    /// Sampled telemetry waiting for its delivery time (seconds), oldest first.
    telemetry: VecDeque<(f64, VehicleState)>,
    sensors: Sensors,
    actuator: Actuator,
    seq: u64,
    queue: VecDeque<Pending>,
    /// The renderer's frame at the render camera's size, before the pipeline's stages.
    rendered: image::GrayImage,
    /// Delivered frames' buffers, back from the runner, at the output size.
    pool: Vec<image::GrayImage>,
    truths: VecDeque<(u64, FrameTruth)>,
    touchdown: Option<Touchdown>,
    commit: Option<CommitTruth>,
    velocity_noise: Normal<f64>,
    rng_world: StdRng,
    rng_render: StdRng,
    rng_link: StdRng,
    rng_sensor: StdRng,
}

/// The shared simulated world; hand out its views with the accessor methods.
#[derive(Clone)]
pub struct Sim {
    state: Rc<RefCell<SimState>>,
}

/// Why a scenario could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The pad could not be drawn.
    #[error("pad: {0}")]
    Pad(#[from] crate::pad::PadError),
    /// A scenario value is out of range.
    #[error("scenario: {0}")]
    Invalid(String),
}

impl Sim {
    /// Builds the world of `scenario`, rendered through `camera` (the detector sees it through
    /// the scenario's pipeline: [`Sim::frame_source`]'s camera).
    ///
    /// # Errors
    /// When the pad cannot be drawn or a value is out of range.
    pub fn new(scenario: &Scenario, camera: CameraModel) -> Result<Sim, SimError> {
        if !(scenario.start_distance_m.is_finite() && scenario.start_distance_m > 0.0) {
            return Err(SimError::Invalid(format!(
                "start distance {} m must be positive",
                scenario.start_distance_m
            )));
        }
        scenario.sensors.validate().map_err(SimError::Invalid)?;
        scenario.actuation.validate().map_err(SimError::Invalid)?;
        if !scenario.pad_yaw_deg.is_finite() {
            return Err(SimError::Invalid("pad yaw must be finite".into()));
        }
        let pad = Pad::new(scenario.marker, &scenario.pad)?;
        // The pad at the origin, its top edge pointing away from the drone (north) before the
        // requested turn; the drone due south of it, facing south.
        let placement = PadPlacement {
            centre_en_m: [0.0, 0.0],
            yaw_rad: scenario.pad_yaw_deg.to_radians(),
        };
        let world = World::new(
            scenario.drone,
            scenario.wind,
            [0.0, -scenario.start_distance_m],
            std::f64::consts::PI,
        );
        let seed = scenario.seed;
        let mut render = scenario.render;
        let pipeline = scenario.pipeline;
        render.vignetting = pipeline.vignetting;
        if pipeline.optics_blur_sigma_px > 0.0 {
            render.blur_sigma_px = pipeline.optics_blur_sigma_px;
        }
        if let Some([lo, hi]) = pipeline.floor_gain_range {
            // A stream of its own, so that the floor does not shift any other random draw.
            let mut rng = StdRng::seed_from_u64(seed ^ 0x5bd1_e995_f1ee_7b0d);
            render.floor_gain = rng.random_range(lo..=hi);
        }
        let renderer = Renderer::new(camera.clone(), render, seed ^ 0x9e37_79b9_7f4a_7c15);
        let cam_before = (world.world_from_cam(), 0.0);
        let link = Link::new(scenario.latency.params());
        let velocity_noise = Normal::new(0.0, scenario.velocity_noise_sd_mps.max(0.0))
            .map_err(|e| SimError::Invalid(format!("velocity noise: {e}")))?;
        Ok(Sim {
            state: Rc::new(RefCell::new(SimState {
                world,
                pipeline: Pipeline::new(pipeline, camera.clone()),
                camera: pipeline.output_camera(&camera),
                renderer,
                cam_before,
                pad,
                placement,
                link,
                time_s: 0.0,
                dt_s: scenario.physics_dt_s,
                max_time_s: scenario.max_time_s,
                next_capture_s: 0.0,
                telemetry_period_s: 1.0 / scenario.sensors.telemetry_rate_hz,
                next_telemetry_s: 0.0,
                telemetry: VecDeque::with_capacity(64),
                sensors: Sensors::new(scenario.sensors),
                actuator: Actuator::new(scenario.actuation),
                seq: 0,
                queue: VecDeque::new(),
                rendered: image::GrayImage::new(0, 0),
                pool: Vec::new(),
                truths: VecDeque::new(),
                touchdown: None,
                commit: None,
                velocity_noise,
                rng_world: StdRng::seed_from_u64(seed.wrapping_mul(4) + 1),
                rng_render: StdRng::seed_from_u64(seed.wrapping_mul(4) + 2),
                rng_link: StdRng::seed_from_u64(seed.wrapping_mul(4) + 3),
                rng_sensor: StdRng::seed_from_u64(seed.wrapping_mul(4) + 4),
            })),
        })
    }

    /// The camera view.
    pub fn frame_source(&self) -> SimCamera {
        let camera = self.state.borrow().camera.clone();
        SimCamera {
            sim: self.clone(),
            camera,
        }
    }

    /// The simulated time now.
    pub fn now(&self) -> Timestamp {
        Timestamp::from_secs_f64(self.state.borrow().time_s)
    }

    /// The pad's markers, as the detector needs them.
    pub fn markers(&self) -> Vec<crate::fiducial::MarkerSpec> {
        self.state.borrow().pad.markers().to_vec()
    }

    /// Moves the telemetry delivered since the last call into `out`, oldest first; samples
    /// still within their delay stay queued.
    pub fn drain_telemetry(&self, out: &mut Vec<VehicleState>) {
        let mut s = self.state.borrow_mut();
        let now_s = s.time_s;
        while s
            .telemetry
            .front()
            .is_some_and(|(at, _)| *at <= now_s + 1e-12)
        {
            let (_, state) = s.telemetry.pop_front().expect("front exists");
            out.push(state);
        }
    }

    /// The runner's command from now on: it reaches the drone at the backend's next tick
    /// (ignored unless flying).
    pub fn set_command(&self, cmd: Command) {
        let mut s = self.state.borrow_mut();
        if let Some(now) = s.actuator.set(cmd) {
            s.world.set_command(now);
        }
    }

    /// Starts the automatic takeoff; `Err` with the drone's status when it cannot.
    ///
    /// # Errors
    /// When the drone is not on the ground.
    pub fn start_takeoff(&self, height_m: f64) -> Result<(), FlightStatus> {
        let mut s = self.state.borrow_mut();
        if s.world.start_takeoff(height_m) {
            Ok(())
        } else {
            Err(s.world.drone.status)
        }
    }

    /// Starts the automatic landing (the command is cleared first).
    ///
    /// # Errors
    /// When the drone is not airborne.
    pub fn start_landing(&self) -> Result<(), FlightStatus> {
        let mut s = self.state.borrow_mut();
        // No older motion command may follow the landing out of the actuator's queue.
        s.actuator.set(Command::NEUTRAL);
        s.world.set_command(Command::NEUTRAL);
        if s.world.start_landing() {
            s.commit = Some(s.judge_commit());
            Ok(())
        } else {
            Err(s.world.drone.status)
        }
    }
}

impl Clock for Sim {
    fn now(&self) -> Timestamp {
        Sim::now(self)
    }
}

impl TruthSource for Sim {
    fn frame_truth(&self, seq: u64) -> Option<FrameTruth> {
        self.state
            .borrow()
            .truths
            .iter()
            .rev()
            .find(|(s, _)| *s == seq)
            .map(|(_, t)| *t)
    }

    fn touchdown(&self) -> Option<Touchdown> {
        self.state.borrow().touchdown
    }

    fn commit(&self) -> Option<CommitTruth> {
        self.state.borrow().commit
    }
}

impl SimState {
    fn advance_to(&mut self, t_s: f64) {
        while self.time_s < t_s - 1e-12 {
            if self.time_s >= self.next_telemetry_s - 1e-12 {
                self.sample_telemetry();
            }
            if self.time_s >= self.actuator.next_tick_s() - 1e-12 {
                let cmd = self.actuator.tick(self.time_s);
                self.world.set_command(cmd);
            }
            let next_event_s = self.next_telemetry_s.min(self.actuator.next_tick_s());
            let dt = self
                .dt_s
                .min(t_s - self.time_s)
                .min((next_event_s - self.time_s).max(1e-9));
            let before = self.world.drone.status;
            let cam = self.world.world_from_cam();
            self.world.step(dt, &mut self.rng_world);
            self.time_s += dt;
            // Steps cut short to meet a sample time are too short to tell a velocity.
            if dt >= 1e-4 {
                self.cam_before = (cam, dt);
            }
            if before != FlightStatus::Landed && self.world.drone.status == FlightStatus::Landed {
                self.touchdown = Some(self.judge_touchdown());
            }
        }
    }

    /// One telemetry sample of the drone now, through the sensors, queued for its delivery.
    fn sample_telemetry(&mut self) {
        let d = self.world.drone;
        let noise = Vector3::from_fn(|_, _| self.velocity_noise.sample(&mut self.rng_sensor));
        let truth = VehicleState {
            time: Timestamp::from_secs_f64(self.time_s),
            status: d.status,
            height_m: d.position_m.z,
            velocity_enu_mps: d.velocity_mps + noise,
            heading_rad: d.heading_rad,
            gimbal_tilt_rad: Some(d.gimbal_tilt_rad),
            level_from_cam: Some(self.world.level_from_cam()),
        };
        let reported = self.sensors.measure(&truth, &mut self.rng_sensor);
        let deliver_s = self.time_s + self.sensors.params().telemetry_delay_s;
        self.telemetry.push_back((deliver_s, reported));
        // Nobody polling (a stalled loop) must not grow memory without bound.
        if self.telemetry.len() > 4096 {
            self.telemetry.drain(..2048);
        }
        self.next_telemetry_s += self.telemetry_period_s;
    }

    fn ended(&self) -> bool {
        let landed_for = self.touchdown.map(|t| self.time_s - t.time_s);
        self.time_s >= self.max_time_s || landed_for.is_some_and(|d| d > 1.0)
    }

    fn judge_touchdown(&self) -> Touchdown {
        let cam = self.world.world_from_cam().translation.vector;
        let centre = self.world.drone.position_m;
        let c = self.placement.centre_en_m;
        let half = self.pad.half_width_m();
        let on_pad = self.world.footprint_corners_en().iter().all(|&[e, n]| {
            let [x, y] = self.placement.pad_from_world(e, n);
            x.abs() <= half && y.abs() <= half
        });
        Touchdown {
            time_s: self.time_s,
            error_m: (cam.x - c[0]).hypot(cam.y - c[1]),
            centre_error_m: (centre.x - c[0]).hypot(centre.y - c[1]),
            on_pad,
        }
    }

    fn judge_commit(&self) -> CommitTruth {
        let d = &self.world.drone;
        let cam = self.world.world_from_cam().translation.vector;
        let [pad_e, pad_n] = self.placement.centre_en_m;
        CommitTruth {
            error_m: (cam.x - pad_e).hypot(cam.y - pad_n),
            speed_mps: d.velocity_mps.x.hypot(d.velocity_mps.y),
        }
    }

    fn truth_now(&self) -> FrameTruth {
        let world_from_cam = self.world.world_from_cam();
        let world_from_pad = self.placement.world_from_pad();
        let heading = self.world.drone.heading_rad;
        let rel = world_from_pad.translation.vector - world_from_cam.translation.vector;
        FrameTruth {
            target_level_m: level_from_world(heading, &rel),
            pad_yaw_rad: wrap_pi(self.placement.yaw_rad - heading),
            cam_from_pad: world_from_cam.rotation.inverse() * world_from_pad.rotation,
        }
    }

    fn capture(&mut self) -> Result<(), CameraError> {
        let capture_s = self.next_capture_s;
        self.next_capture_s += 1.0 / self.link.params().frame_rate_hz;
        self.seq += 1;
        let Some(deliver_s) = self.link.deliver(capture_s, &mut self.rng_link) else {
            return Ok(());
        };
        let mut image = self.pool.pop().unwrap_or_default();
        let world_from_cam = self.world.world_from_cam();
        let (before, dt) = self.cam_before;
        let p = self.world.drone.position_m;
        let effects = self.pipeline.effects(
            &world_from_cam,
            &before,
            dt,
            &self.placement,
            [p.x, p.y, p.z],
        );
        let view = View {
            world_from_cam: &world_from_cam,
            pad: &self.pad,
            placement: &self.placement,
        };
        let metered =
            self.renderer
                .render_with(&view, &effects, &mut self.rng_render, &mut self.rendered);
        self.pipeline.meter(metered, capture_s);
        self.pipeline
            .deliver(&self.rendered, &mut image)
            .map_err(|e| CameraError::Malformed {
                seq: self.seq,
                reason: format!(
                    "the simulated {} pipeline: {e}",
                    self.pipeline.params().name
                ),
            })?;
        let truth = self.truth_now();
        self.truths.push_back((self.seq, truth));
        if self.truths.len() > 256 {
            self.truths.pop_front();
        }
        let frame = Frame {
            seq: self.seq,
            capture_time: Timestamp::from_secs_f64(capture_s),
            image,
        };
        self.queue.push_back(Pending { deliver_s, frame });
        Ok(())
    }
}

/// The simulated camera: frames rendered at capture, delivered after the link's latency.
pub struct SimCamera {
    sim: Sim,
    camera: CameraModel,
}

impl FrameSource for SimCamera {
    fn camera(&self) -> &CameraModel {
        &self.camera
    }

    fn recycle(&mut self, frame: Frame) {
        // Steady-state rendering then allocates nothing.
        self.sim.state.borrow_mut().pool.push(frame.image);
    }

    fn next_frame(&mut self, deadline: Timestamp) -> Result<FramePoll, CameraError> {
        let mut s = self.sim.state.borrow_mut();
        let deadline_s = deadline.as_secs_f64().min(s.max_time_s);
        loop {
            if s.ended() {
                return Ok(FramePoll::Ended);
            }
            let due = s.queue.front().map(|p| p.deliver_s);
            let next_event_s = due.unwrap_or(f64::INFINITY).min(s.next_capture_s);
            if next_event_s > deadline_s {
                let until = deadline_s.max(s.time_s);
                s.advance_to(until);
                return Ok(if s.ended() {
                    FramePoll::Ended
                } else {
                    FramePoll::NotYet
                });
            }
            match due {
                Some(at) if at <= s.next_capture_s => {
                    s.advance_to(at);
                    let mut newest = s.queue.pop_front().expect("front exists");
                    // Latest wins: anything else already delivered is dropped.
                    while s.queue.front().is_some_and(|p| p.deliver_s <= s.time_s) {
                        let older = std::mem::replace(
                            &mut newest,
                            s.queue.pop_front().expect("front exists"),
                        );
                        s.pool.push(older.frame.image);
                    }
                    return Ok(FramePoll::Frame(newest.frame));
                }
                _ => {
                    let at = s.next_capture_s;
                    s.advance_to(at);
                    s.capture()?;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fiducial::Kind;
    use crate::sim::actuation::ActuationParams;
    use crate::sim::link::LatencyProfile;
    use crate::sim::sensors::SensorParams;

    fn sim(profile: LatencyProfile) -> Sim {
        let mut scenario = Scenario::paper(Kind::AprilTag48h12, 5);
        scenario.sensors = SensorParams::for_profile(profile);
        scenario.actuation = ActuationParams::for_profile(profile);
        let sim = Sim::new(&scenario, CameraModel::spark()).expect("valid scenario");
        {
            let mut s = sim.state.borrow_mut();
            s.world.drone.status = FlightStatus::Flying;
            s.world.drone.position_m.z = 1.2;
        }
        sim
    }

    fn advance(sim: &Sim, t_s: f64) {
        sim.state.borrow_mut().advance_to(t_s);
    }

    #[test]
    fn delayed_telemetry_arrives_in_order_after_its_delay() {
        let sim = sim(LatencyProfile::Paper);
        let delay_s = SensorParams::dji_spark().telemetry_delay_s;
        let mut got = Vec::new();
        let mut last_s = -1.0;
        for step in 1..=40 {
            let now_s = step as f64 * 0.025;
            advance(&sim, now_s);
            got.clear();
            sim.drain_telemetry(&mut got);
            for state in &got {
                let t = state.time.as_secs_f64();
                assert!(t > last_s, "in order: {t} after {last_s}");
                assert!(
                    t + delay_s <= now_s + 1e-9,
                    "{t} delivered early at {now_s}"
                );
                // Delivered at the first drain after its delivery time, never later.
                assert!(t + delay_s > now_s - 0.025 - 1e-9, "{t} held too long");
                last_s = t;
            }
        }
        // At 10 Hz, the samples of 0 .. 0.9 s have come by 1 s.
        assert!((last_s - 0.9).abs() < 1e-9, "{last_s}");
    }

    #[test]
    fn a_command_between_ticks_reaches_the_world_at_the_next_tick() {
        let sim = sim(LatencyProfile::Paper);
        advance(&sim, 0.23);
        sim.set_command(Command {
            forward_mps: 0.2,
            ..Command::NEUTRAL
        });
        advance(&sim, 0.299);
        let speed = || sim.state.borrow().world.drone.velocity_mps.norm();
        assert_eq!(speed(), 0.0, "still hovering before the 0.3 s tick");
        advance(&sim, 0.32);
        assert!(speed() > 0.0, "moving after the tick");
    }

    #[test]
    fn none_gives_exact_instant_telemetry() {
        let sim = sim(LatencyProfile::None);
        sim.set_command(Command {
            forward_mps: 0.2,
            yaw_rate_dps: 10.0,
            gimbal_tilt_rate_dps: -20.0,
            ..Command::NEUTRAL
        });
        let sample_s = {
            let mut s = sim.state.borrow_mut();
            s.velocity_noise = Normal::new(0.0, 0.0).expect("zero sd");
            s.advance_to(0.5);
            let at = s.next_telemetry_s;
            s.advance_to(at);
            at
        };
        let truth = sim.state.borrow().world.clone();
        advance(&sim, sample_s + 0.001);
        let mut got = Vec::new();
        sim.drain_telemetry(&mut got);
        let r = got.last().expect("a sample");
        assert!((r.time.as_secs_f64() - sample_s).abs() < 1e-6);
        assert_eq!(r.height_m, truth.drone.position_m.z);
        assert_eq!(r.heading_rad, truth.drone.heading_rad);
        assert_eq!(r.velocity_enu_mps, truth.drone.velocity_mps);
        assert_eq!(r.gimbal_tilt_rad, Some(truth.drone.gimbal_tilt_rad));
        assert_eq!(r.level_from_cam, Some(truth.level_from_cam()));
    }

    #[test]
    fn the_commit_truth_splits_off_the_blind_landing() {
        let sim = sim(LatencyProfile::None);
        assert_eq!(TruthSource::commit(&sim), None, "no landing yet");
        let (start_e, start_n) = {
            let mut s = sim.state.borrow_mut();
            // 0.1 m east and 0.2 m north of the pad, facing north.
            s.world.drone.heading_rad = 0.0;
            s.world.drone.position_m = Vector3::new(0.1, 0.2, 0.5);
            s.advance_to(0.1);
            let d = s.world.drone.position_m;
            (d.x, d.y)
        };
        sim.start_landing().expect("airborne");
        let c = TruthSource::commit(&sim).expect("the landing began");
        let cam_n = start_n + sim.state.borrow().world.params.camera_offset_frd_m.x;
        assert!((c.error_m - start_e.hypot(cam_n)).abs() < 1e-9, "{c:?}");
        advance(&sim, 5.0);
        let td = TruthSource::touchdown(&sim).expect("landed");
        assert!(
            (td.error_m - c.error_m).abs() < 0.005,
            "calm: straight down {td:?} {c:?}"
        );
        // The centre's error leaves out the camera's lead, 0.04 m north here.
        assert!(
            (td.centre_error_m - start_e.hypot(start_n)).abs() < 0.005,
            "{td:?}"
        );
        assert!(td.error_m - td.centre_error_m > 0.02, "{td:?}");
    }
}
