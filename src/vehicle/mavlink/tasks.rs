//! The backend's two tasks (mavlink.md §14): the reader, which turns frames into telemetry and
//! replies, and the writer, which owns the link's sending half and sends on a fixed 50 ms tick
//! what the shared state says (heartbeat, setpoints, gimbal), plus whatever is queued
//! (commands, LANDING_TARGET) at once.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::{GimbalDeviceFlags, MavMessage, MavModeFlag, MavResult};
use tokio::sync::{broadcast, mpsc, oneshot};
use tokio::time::MissedTickBehavior;
use tracing::{debug, info, warn};

use super::autopilot::{Autopilot, GimbalProtocol, Mode};
use super::convert::{body_velocity, GimbalAttitude};
use super::framing::{DecodeCounts, Decoder};
use super::link::{LinkReader, LinkWriter, Tlog};
use super::state::{Flow, Shared};
use super::wire::{self, Target};
use crate::types::Command;
use crate::vehicle::VehicleEvent;

/// The writer's tick: the setpoint and gimbal rate (mavlink.md §6: 20 Hz).
pub const TICK: Duration = Duration::from_millis(50);

/// A reply the command sequences wait for.
#[derive(Debug, Clone)]
pub enum Reply {
    /// COMMAND_ACK.
    Ack {
        /// The command's id.
        command: u32,
        /// Its result.
        result: MavResult,
    },
    /// PARAM_VALUE.
    Param {
        /// The name.
        name: String,
        /// The value field as sent (PX4 INT32: the bits of an integer).
        value: f32,
        /// MAV_PARAM_TYPE.
        integer: bool,
    },
    /// AUTOPILOT_VERSION.flight_sw_version.
    Version(u32),
}

/// What the writer is asked to send.
pub enum Out {
    /// One message, now (boxed: a message is up to 280 bytes, the queue's other items a few).
    Message(Box<MavMessage>),
    /// Neutral outputs three times, 50 ms apart (mavlink.md §7.3); then the reply.
    Stop(oneshot::Sender<()>),
}

/// Locks the shared state (a panic elsewhere never leaves it unusable here).
pub fn lock(shared: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    shared.lock().unwrap_or_else(|p| p.into_inner())
}

/// The reader: frames from the link into `shared` and `replies`. The first heartbeat of the
/// wanted autopilot (component 1) names the target, sent once on `found`.
pub async fn read_loop(
    mut link: LinkReader,
    tlog: Option<Tlog>,
    shared: Arc<Mutex<Shared>>,
    replies: broadcast::Sender<Reply>,
    found: oneshot::Sender<Target>,
) {
    let autopilot = lock(&shared).autopilot;
    let mut decoder = Decoder::new();
    let mut buf = vec![0u8; 4096];
    let mut target: Option<Target> = None;
    let mut found = Some(found);
    let mut reported = DecodeCounts::default();
    loop {
        let n = match link.read(&mut buf).await {
            Ok(n) => n,
            Err(e) => {
                warn!(error = %e, "MAVLink link failed");
                let reason = format!("reading: {e}");
                lock(&shared).lose_control(VehicleEvent::LinkLost { reason });
                return;
            }
        };
        decoder.push(&buf[..n]);
        while let Some(frame) = decoder.next_frame() {
            if let Some(t) = &tlog {
                t.record(&frame.raw);
            }
            let Some(msg) = frame.message else { continue };
            let (sys, comp) = (frame.header.system_id as u8, frame.header.component_id);
            if target.is_none() {
                if let MavMessage::HEARTBEAT(hb) = &msg {
                    if hb.autopilot == autopilot.mav_autopilot() && comp == 1 {
                        let t = Target {
                            system: sys,
                            component: comp,
                        };
                        info!(system = sys, "autopilot found by its heartbeat");
                        target = Some(t);
                        if let Some(f) = found.take() {
                            let _ = f.send(t);
                        }
                    } else {
                        debug!(system = sys, component = comp, autopilot = ?hb.autopilot, "other heartbeat ignored");
                    }
                }
            }
            let Some(t) = target else { continue };
            if sys == t.system {
                handle(&shared, &replies, &msg, comp == t.component);
            }
        }
        report_counts(&decoder.counts(), &mut reported);
    }
}

/// Warns when a kind of bad input first appears and each time its count doubles.
fn report_counts(now: &DecodeCounts, reported: &mut DecodeCounts) {
    let kinds = [
        ("CRC errors", now.crc_errors, &mut reported.crc_errors),
        (
            "unknown messages",
            now.unknown_messages,
            &mut reported.unknown_messages,
        ),
        (
            "unparsable payloads",
            now.bad_payloads,
            &mut reported.bad_payloads,
        ),
        (
            "frames with unknown flags",
            now.bad_flags,
            &mut reported.bad_flags,
        ),
        ("MAVLink 1 frames", now.v1_frames, &mut reported.v1_frames),
    ];
    for (what, count, seen) in kinds {
        if count > *seen && (count.is_power_of_two() || *seen == 0) {
            warn!(
                count,
                frames = now.frames,
                "MAVLink input: {what} (skipped and counted)"
            );
        }
        *seen = count;
    }
}

fn handle(
    shared: &Mutex<Shared>,
    replies: &broadcast::Sender<Reply>,
    msg: &MavMessage,
    from_autopilot: bool,
) {
    let mut s = lock(shared);
    match msg {
        MavMessage::HEARTBEAT(hb) if from_autopilot => {
            let armed = hb
                .base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
            s.heartbeat(Mode(hb.custom_mode), armed);
        }
        MavMessage::ATTITUDE(a) => s.attitude([a.roll, a.pitch, a.yaw]),
        MavMessage::LOCAL_POSITION_NED(p) => {
            s.tele.local = Some(([p.x, p.y, p.z], [p.vx, p.vy, p.vz]));
        }
        MavMessage::GLOBAL_POSITION_INT(g) => {
            s.tele.relative_alt_m = Some(f64::from(g.relative_alt) / 1000.0);
        }
        MavMessage::HOME_POSITION(h) => {
            s.tele.home_amsl_m = Some(f64::from(h.altitude) / 1000.0);
            if [h.x, h.y, h.z].iter().all(|v| v.is_finite()) {
                s.tele.home_local = Some([h.x, h.y, h.z]);
            }
        }
        MavMessage::EXTENDED_SYS_STATE(e) => s.tele.landed_state = e.landed_state as u8,
        MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(g) => {
            s.tele.gimbal = Some(GimbalAttitude {
                q: g.q,
                yaw_in_earth_frame: yaw_in_earth_frame(g.flags, s.autopilot),
            });
        }
        MavMessage::STATUSTEXT(t) => {
            let text = t.text.to_str().unwrap_or("").trim().to_string();
            // The runner logs every text as a notice; errors are also warnings here (§11).
            if (t.severity as u8) <= 3 {
                warn!(%text, "autopilot reports an error");
            }
            if s.runner_attached {
                s.events.push(VehicleEvent::Notice(text.clone()));
            } else {
                info!(%text, "autopilot says");
            }
            s.tele.last_text = Some(text);
        }
        MavMessage::COMMAND_ACK(a) => {
            let _ = replies.send(Reply::Ack {
                command: a.command as u32,
                result: a.result,
            });
        }
        MavMessage::PARAM_VALUE(p) => {
            let _ = replies.send(Reply::Param {
                name: p.param_id.to_str().unwrap_or("").to_string(),
                value: p.param_value,
                integer: (p.param_type as u8) <= 8,
            });
        }
        MavMessage::AUTOPILOT_VERSION(v) => {
            let _ = replies.send(Reply::Version(v.flight_sw_version));
        }
        _ => {}
    }
}

/// §7.4: yaw against north if flagged so, or (older senders, neither frame flag) if locked.
/// PX4 is the exception: 1.15 in SIH reports flags NEUTRAL | ROLL_LOCK | PITCH_LOCK | YAW_LOCK
/// with yaw 0 while its yaw-less gimbal turns with the vehicle, so without a frame flag its yaw
/// is taken against the vehicle (observed; read as north it pinned the camera to north).
fn yaw_in_earth_frame(flags: GimbalDeviceFlags, autopilot: Autopilot) -> bool {
    let earth = flags.contains(GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME);
    let vehicle = flags.contains(GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME);
    let locked = flags.contains(GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_LOCK);
    earth || (!vehicle && locked && autopilot == Autopilot::Ardupilot)
}

/// The writer's settings.
#[derive(Debug, Clone, Copy)]
pub struct WriterConfig {
    /// The autopilot.
    pub target: Target,
    /// A command older than this is replaced by zeros.
    pub command_stale: Duration,
    /// No heartbeat for this long: the link is lost.
    pub heartbeat_timeout: Duration,
}

/// The writer: sends queued messages at once and the periodic ones every [`TICK`], until the
/// queue closes or the link fails.
pub async fn write_loop(
    mut link: LinkWriter,
    tlog: Option<Tlog>,
    shared: Arc<Mutex<Shared>>,
    mut queue: mpsc::UnboundedReceiver<Out>,
    config: WriterConfig,
) {
    let mut w = Writer {
        link: &mut link,
        tlog,
        seq: 0,
        system: config.target.system,
        unsent: 0,
    };
    let mut tick = tokio::time::interval(TICK);
    tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let mut gimbal = GimbalDriver::new(config);
    let mut ticks: u64 = 0;
    loop {
        let ok = tokio::select! {
            _ = tick.tick() => {
                ticks += 1;
                let beat = ticks % 20 == 1;
                periodic(&mut w, &shared, &mut gimbal, &config, beat).await
            }
            out = queue.recv() => match out {
                None => return,
                Some(Out::Message(m)) => w.send(&m).await,
                Some(Out::Stop(done)) => {
                    let ok = neutral_three_times(&mut w, &shared, &mut gimbal).await;
                    let _ = done.send(());
                    ok
                }
            },
        };
        if !ok {
            return;
        }
    }
}

struct Writer<'a> {
    link: &'a mut LinkWriter,
    tlog: Option<Tlog>,
    seq: u8,
    system: u8,
    unsent: u64,
}

impl Writer<'_> {
    /// Sends `msg`; false when the link has failed (reported as a lost link by the caller).
    async fn send(&mut self, msg: &MavMessage) -> bool {
        let frame = wire::encode_v2(self.system, self.seq, msg);
        self.seq = self.seq.wrapping_add(1);
        match self.link.write(&frame).await {
            Ok(true) => {
                if let Some(t) = &self.tlog {
                    t.record(&frame);
                }
                true
            }
            Ok(false) => {
                self.unsent += 1;
                if self.unsent.is_power_of_two() {
                    warn!(
                        unsent = self.unsent,
                        "nothing sent yet: the autopilot has not been heard on this udpin link"
                    );
                }
                true
            }
            Err(e) => {
                warn!(error = %e, "MAVLink send failed");
                false
            }
        }
    }
}

/// One tick: link watchdog, heartbeat, setpoint and gimbal from the newest fresh command.
async fn periodic(
    w: &mut Writer<'_>,
    shared: &Mutex<Shared>,
    gimbal: &mut GimbalDriver,
    config: &WriterConfig,
    beat: bool,
) -> bool {
    let (setpoint, gimbal_msg) = {
        let mut s = lock(shared);
        let silent = s
            .tele
            .last_heartbeat
            .is_some_and(|t| t.elapsed() > config.heartbeat_timeout);
        if silent && s.flow != Flow::Lost {
            let reason = format!(
                "no heartbeat from the autopilot for {:.1} s",
                config.heartbeat_timeout.as_secs_f64()
            );
            warn!(%reason, "link lost: commanding nothing more");
            s.lose_control(VehicleEvent::LinkLost { reason });
        }
        let fresh = s
            .command
            .filter(|(_, at)| at.elapsed() <= config.command_stale)
            .map_or(Command::NEUTRAL, |(c, _)| c);
        let setpoint = s.setpoints.then(|| {
            let v = body_velocity(&fresh);
            s.hold_sent = v.is_hold();
            wire::setpoint(config.target, &v)
        });
        let gimbal_msg = gimbal.step(&mut s, fresh.gimbal_tilt_rate_dps);
        (setpoint, gimbal_msg)
    };
    let mut ok = true;
    if beat {
        ok &= w.send(&wire::heartbeat()).await;
    }
    if let Some(m) = setpoint {
        ok &= w.send(&m).await;
    }
    if let Some(m) = gimbal_msg {
        ok &= w.send(&m).await;
    }
    if !ok {
        let reason = "sending failed".to_string();
        lock(shared).lose_control(VehicleEvent::LinkLost { reason });
    }
    ok
}

/// `stop()`: hold setpoints (while ours) and gimbal rate 0, three times, 50 ms apart.
async fn neutral_three_times(
    w: &mut Writer<'_>,
    shared: &Mutex<Shared>,
    gimbal: &mut GimbalDriver,
) -> bool {
    for i in 0..3 {
        let (setpoint, gimbal_msg) = {
            let mut s = lock(shared);
            s.command = Some((Command::NEUTRAL, Instant::now()));
            s.hold_sent |= s.setpoints;
            let sp = s
                .setpoints
                .then(|| wire::setpoint(gimbal.config.target, &body_velocity(&Command::NEUTRAL)));
            (sp, gimbal.stop_message(&s))
        };
        for m in [setpoint, gimbal_msg].into_iter().flatten() {
            if !w.send(&m).await {
                return false;
            }
        }
        if i < 2 {
            tokio::time::sleep(TICK).await;
        }
    }
    true
}

/// The gimbal channel: a rate each tick while we track, a watchdog zero when the rate is
/// stale, one zero when control is lost, and the rate integrated into an angle for gimbals
/// that take only angles (mavlink.md §7.3).
struct GimbalDriver {
    config: WriterConfig,
    angle_deg: Option<f64>,
    was_on: bool,
}

impl GimbalDriver {
    fn new(config: WriterConfig) -> Self {
        GimbalDriver {
            config,
            angle_deg: None,
            was_on: false,
        }
    }

    /// The tick's gimbal message for a tilt rate of `rate_dps` (0 when stale).
    fn step(&mut self, s: &mut Shared, rate_dps: f64) -> Option<MavMessage> {
        if !s.gimbal_on || s.flow == Flow::Lost {
            if self.was_on {
                // Control went away (or tracking ended): stop the gimbal once (§11).
                self.was_on = false;
                s.gimbal_on = false;
                return Some(self.message(s.gimbal.protocol, 0.0));
            }
            return None;
        }
        self.was_on = true;
        let rate = if rate_dps.is_finite() { rate_dps } else { 0.0 };
        if s.gimbal.protocol.takes_angles() {
            let (lo, hi) = s.gimbal.pitch_limits_deg;
            let measured = s.tele.gimbal.as_ref().map(measured_pitch_deg);
            let angle = self.angle_deg.or(measured).unwrap_or(0.0);
            let next = (angle + rate * TICK.as_secs_f64()).clamp(lo, hi);
            self.angle_deg = Some(next);
        }
        Some(self.message(s.gimbal.protocol, rate))
    }

    /// Rate 0 (or the held angle), if the gimbal is ours to command.
    fn stop_message(&self, s: &Shared) -> Option<MavMessage> {
        (s.flow != Flow::Lost).then(|| self.message(s.gimbal.protocol, 0.0))
    }

    fn message(&self, protocol: GimbalProtocol, rate_dps: f64) -> MavMessage {
        let t = self.config.target;
        let rad = rate_dps.to_radians() as f32;
        match protocol {
            GimbalProtocol::Pitchyaw | GimbalProtocol::Auto => wire::gimbal_rate_ardupilot(t, rad),
            GimbalProtocol::ManagerAttitude => wire::gimbal_rate_px4(t, rad),
            GimbalProtocol::ManagerCommand => wire::gimbal_rate_command(t, rate_dps as f32),
            GimbalProtocol::MountControl => {
                wire::mount_angle_command(t, self.angle_deg.unwrap_or(0.0) as f32)
            }
            GimbalProtocol::MountMessage => {
                wire::mount_angle_message(t, self.angle_deg.unwrap_or(0.0) as f32)
            }
        }
    }
}

fn measured_pitch_deg(g: &GimbalAttitude) -> f64 {
    let [w, x, y, z] = g.q.map(f64::from);
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    q.euler_angles().1.to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::MonotonicClock;
    use crate::vehicle::mavlink::state::GimbalSetup;
    use mavlink::dialects::ardupilotmega::MavCmd;

    fn driver_and_state(protocol: GimbalProtocol) -> (GimbalDriver, Shared) {
        let config = WriterConfig {
            target: Target {
                system: 1,
                component: 1,
            },
            command_stale: Duration::from_millis(250),
            heartbeat_timeout: Duration::from_secs(3),
        };
        let mut s = Shared::new(Autopilot::Ardupilot, MonotonicClock::start());
        s.gimbal = GimbalSetup {
            protocol,
            pitch_limits_deg: (-90.0, 20.0),
        };
        s.gimbal_on = true;
        s.flow = Flow::Flying;
        (GimbalDriver::new(config), s)
    }

    #[test]
    fn the_command_forms_carry_degrees_and_the_angle_forms_integrate_the_rate() {
        let (mut g, mut s) = driver_and_state(GimbalProtocol::ManagerCommand);
        let Some(MavMessage::COMMAND_LONG(c)) = g.step(&mut s, -20.0) else {
            panic!("a command")
        };
        assert_eq!(c.command, MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW);
        assert!(c.param1.is_nan() && c.param2.is_nan());
        assert_eq!(c.param3, -20.0, "deg/s on ArduPilot 4.3/4.4");

        let (mut g, mut s) = driver_and_state(GimbalProtocol::MountControl);
        for _ in 0..20 {
            g.step(&mut s, -20.0); // one second at -20 deg/s
        }
        let Some(MavMessage::COMMAND_LONG(c)) = g.step(&mut s, 0.0) else {
            panic!("a command")
        };
        assert!((c.param1 + 20.0).abs() < 1e-3, "{}", c.param1);
        assert_eq!(
            (c.param3, c.param7),
            (0.0, 2.0),
            "no yaw, MAVLink targeting"
        );
        for _ in 0..200 {
            g.step(&mut s, -20.0);
        }
        assert_eq!(g.angle_deg, Some(-90.0), "clamped to the mount's limit");

        let (mut g, mut s) = driver_and_state(GimbalProtocol::MountMessage);
        g.step(&mut s, 10.0);
        let Some(MavMessage::MOUNT_CONTROL(m)) = g.step(&mut s, 10.0) else {
            panic!("MOUNT_CONTROL")
        };
        assert_eq!(
            m.input_a, 100,
            "1 deg after 0.1 s at 10 deg/s, in centidegrees"
        );
    }

    #[test]
    fn gimbal_yaw_frames_follow_the_flags_and_px4s_practice() {
        let f = |bits: u16| GimbalDeviceFlags::from_bits_truncate(bits);
        let ap = Autopilot::Ardupilot;
        assert!(yaw_in_earth_frame(f(64), ap), "YAW_IN_EARTH_FRAME");
        assert!(
            !yaw_in_earth_frame(f(32 | 16), ap),
            "YAW_IN_VEHICLE_FRAME wins over the lock"
        );
        assert!(
            !yaw_in_earth_frame(f(4 | 8), ap),
            "ArduPilot's servo mount: body-relative"
        );
        assert!(
            yaw_in_earth_frame(f(16), ap),
            "an old sender's lock means north"
        );
        assert!(
            !yaw_in_earth_frame(f(30), Autopilot::Px4),
            "PX4 1.15 SIH's flags 30"
        );
        assert!(yaw_in_earth_frame(f(64), Autopilot::Px4));
    }

    #[test]
    fn a_lost_vehicle_gets_one_gimbal_stop_and_then_nothing() {
        let (mut g, mut s) = driver_and_state(GimbalProtocol::Pitchyaw);
        assert!(g.step(&mut s, 5.0).is_some());
        s.flow = Flow::Lost;
        let Some(MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(m)) = g.step(&mut s, 5.0) else {
            panic!("one stop")
        };
        assert_eq!(m.pitch_rate, 0.0);
        assert!(g.step(&mut s, 5.0).is_none());
        assert!(g.stop_message(&s).is_none());
    }
}
