//! The MAVLink messages the bridge sends, built from [`convert`](super::convert)'s values
//! (mavlink.md §1, §6, §7.1, §8.1), and their MAVLink 2 bytes.
//!
//! No message type leaves this backend: everything above it speaks `Command` and
//! `PadObservation`. The message-level test decodes these bytes with pymavlink, an independent
//! implementation, and checks frames, masks, units and signs.

use mavlink::dialects::ardupilotmega as dialect;
use mavlink::MavHeader;

use dialect::{
    GimbalManagerFlags, LandingTargetType, MavAutopilot, MavBool, MavCmd, MavFrame, MavMessage,
    MavModeFlag, MavState, MavType, PositionTargetTypemask,
};

use super::convert::{BodyVelocity, TargetFields, VELOCITY_YAW_RATE_MASK};

/// Our component id: MAV_COMP_ID_ONBOARD_COMPUTER (mavlink.md §1).
pub const OUR_COMPONENT_ID: u8 = 191;

/// Who a message is for: the autopilot found by its heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Target {
    /// The autopilot's system id.
    pub system: u8,
    /// The autopilot's component id (1).
    pub component: u8,
}

/// Our 1 Hz heartbeat as an onboard controller (mavlink.md §1).
pub fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(dialect::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// A body-frame velocity and yaw-rate setpoint (mavlink.md §6); zeros hold the vehicle.
pub fn setpoint(target: Target, v: &BodyVelocity) -> MavMessage {
    // Both autopilots still require BODY_NED for yaw-turned body velocity (§14 pitfall 5).
    #[allow(deprecated)]
    let frame = MavFrame::MAV_FRAME_BODY_NED;
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(dialect::SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: 0,
        target_system: target.system,
        target_component: target.component,
        coordinate_frame: frame,
        type_mask: PositionTargetTypemask::from_bits_truncate(VELOCITY_YAW_RATE_MASK),
        x: 0.0,
        y: 0.0,
        z: 0.0,
        vx: v.vx,
        vy: v.vy,
        vz: v.vz,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: 0.0,
        yaw_rate: v.yaw_rate,
    })
}

/// The gimbal's tilt rate for ArduPilot 4.5+: GIMBAL_MANAGER_SET_PITCHYAW with the angles NaN
/// and the rates set (mavlink.md §7.1), rad/s, + up.
pub fn gimbal_rate_ardupilot(target: Target, pitch_rate_rad_s: f32) -> MavMessage {
    MavMessage::GIMBAL_MANAGER_SET_PITCHYAW(dialect::GIMBAL_MANAGER_SET_PITCHYAW_DATA {
        flags: GimbalManagerFlags::empty(),
        pitch: f32::NAN,
        yaw: f32::NAN,
        pitch_rate: finite_or_zero(pitch_rate_rad_s),
        yaw_rate: 0.0,
        target_system: target.system,
        target_component: target.component,
        gimbal_device_id: 0,
    })
}

/// The gimbal's tilt rate for PX4: GIMBAL_MANAGER_SET_ATTITUDE with q NaN and ω = (0, rate, 0)
/// (mavlink.md §7.1; never NaN in ω, ArduPilot's check reads the wrong component).
pub fn gimbal_rate_px4(target: Target, pitch_rate_rad_s: f32) -> MavMessage {
    MavMessage::GIMBAL_MANAGER_SET_ATTITUDE(dialect::GIMBAL_MANAGER_SET_ATTITUDE_DATA {
        flags: GimbalManagerFlags::empty(),
        q: [f32::NAN; 4],
        angular_velocity_x: 0.0,
        angular_velocity_y: finite_or_zero(pitch_rate_rad_s),
        angular_velocity_z: 0.0,
        target_system: target.system,
        target_component: target.component,
        gimbal_device_id: 0,
    })
}

/// The gimbal's tilt rate for ArduPilot 4.3 and 4.4: MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW with
/// the angles NaN and the rates in **deg/s** (mavlink.md §7.1), + up.
pub fn gimbal_rate_command(target: Target, pitch_rate_deg_s: f32) -> MavMessage {
    let rate = finite_or_zero(pitch_rate_deg_s);
    command_long(
        target,
        MavCmd::MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
        [f32::NAN, f32::NAN, rate, 0.0, 0.0, 0.0, 0.0],
    )
}

/// The angle-only fallback: MAV_CMD_DO_MOUNT_CONTROL, pitch in degrees (+ up), roll and yaw 0
/// (a yaw would turn a Copter without a pan axis), mode 2, MAVLink targeting (§7.1).
pub fn mount_angle_command(target: Target, pitch_deg: f32) -> MavMessage {
    // Deprecated in the XML, but the angle form every ArduPilot mount accepts.
    #[allow(deprecated)]
    let mount = MavCmd::MAV_CMD_DO_MOUNT_CONTROL;
    let pitch = finite_or_zero(pitch_deg);
    command_long(target, mount, [pitch, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0])
}

/// The old MOUNT_CONTROL message (pitch in centidegrees), for builds that take only it.
pub fn mount_angle_message(target: Target, pitch_deg: f32) -> MavMessage {
    // Deprecated like the command, for the builds that still accept only it.
    #[allow(deprecated)]
    let msg = MavMessage::MOUNT_CONTROL(dialect::MOUNT_CONTROL_DATA {
        input_a: (finite_or_zero(pitch_deg) * 100.0).round() as i32,
        input_b: 0,
        input_c: 0,
        target_system: target.system,
        target_component: target.component,
        save_position: 0,
    });
    msg
}

/// A COMMAND_LONG to the autopilot, first transmission (the sequences count resends in
/// `confirmation`).
pub fn command_long(target: Target, command: MavCmd, p: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command,
        target_system: target.system,
        target_component: target.component,
        confirmation: 0,
    })
}

/// LANDING_TARGET for ArduPilot: body FRD, position valid, distance > 0 (mavlink.md §8.1).
pub fn landing_target_ardupilot(capture_us: u64, t: &TargetFields) -> MavMessage {
    landing_target(
        capture_us,
        MavFrame::MAV_FRAME_BODY_FRD,
        t.xyz,
        t.distance,
        [t.angle_x, t.angle_y],
    )
}

/// LANDING_TARGET for PX4: the pad's absolute position in the local NED frame (mavlink.md
/// §8.1); angles and distance are not read and stay 0.
pub fn landing_target_px4(capture_us: u64, pad_ned_m: [f32; 3]) -> MavMessage {
    landing_target(
        capture_us,
        MavFrame::MAV_FRAME_LOCAL_NED,
        pad_ned_m,
        0.0,
        [0.0, 0.0],
    )
}

fn landing_target(
    capture_us: u64,
    frame: MavFrame,
    xyz: [f32; 3],
    distance: f32,
    [angle_x, angle_y]: [f32; 2],
) -> MavMessage {
    MavMessage::LANDING_TARGET(dialect::LANDING_TARGET_DATA {
        time_usec: capture_us,
        target_num: 0,
        frame,
        angle_x,
        angle_y,
        distance,
        size_x: 0.0,
        size_y: 0.0,
        x: xyz[0],
        y: xyz[1],
        z: xyz[2],
        q: [1.0, 0.0, 0.0, 0.0],
        mavtype: LandingTargetType::LANDING_TARGET_TYPE_VISION_FIDUCIAL,
        position_valid: MavBool::MAV_BOOL_TRUE,
    })
}

fn finite_or_zero(v: f32) -> f32 {
    if v.is_finite() {
        v
    } else {
        0.0
    }
}

/// The MAVLink 2 frame of `msg` from us (`system`, component 191) with sequence number `seq`.
pub fn encode_v2(system: u8, seq: u8, msg: &MavMessage) -> Vec<u8> {
    let header = MavHeader {
        system_id: u32::from(system),
        component_id: OUR_COMPONENT_ID,
        sequence: seq,
    };
    let mut out = Vec::with_capacity(280);
    mavlink::write_v2_msg(&mut out, header, msg).expect("writing to a Vec cannot fail");
    out
}
