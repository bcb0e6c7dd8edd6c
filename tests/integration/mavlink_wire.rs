//! What the MAVLink bridge puts on the wire, decoded by pymavlink (an independent
//! implementation): frames, masks, units and signs as mavlink.md §6–§8 require.

use std::collections::HashMap;

use fiducial_lander::types::Command;
use fiducial_lander::vehicle::mavlink::convert::{ardupilot_target, body_velocity};
use fiducial_lander::vehicle::mavlink::wire::{self, Target, OUR_COMPONENT_ID};
use nalgebra::Vector3;
use serde_json::Value;

use crate::python::sitl_script;

/// float32 on the wire, printed by Python as a double.
const F32_TOL: f64 = 1e-6;

const AUTOPILOT: Target = Target {
    system: 1,
    component: 1,
};

fn decode(frames: &[Vec<u8>]) -> Vec<Value> {
    let dir = std::env::temp_dir().join(format!("fl-wire-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("frames.bin");
    std::fs::write(&path, frames.concat()).expect("write frames");
    let out = sitl_script("decode.py", &[path.as_os_str()]);
    let _ = std::fs::remove_dir_all(&dir);
    out.lines()
        .map(|l| serde_json::from_str(l).expect("decode.py prints JSON"))
        .collect()
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number: {v}"))
}

fn close(v: &Value, key: &str, want: f64) {
    let got = num(v, key);
    assert!(
        (got - want).abs() < F32_TOL,
        "{key} = {got}, want {want}: {v}"
    );
}

#[test]
fn pymavlink_reads_what_the_bridge_sends() {
    let setpoint = wire::setpoint(
        AUTOPILOT,
        &body_velocity(&Command {
            forward_mps: 0.2,
            right_mps: -0.1,
            up_mps: -0.15,
            yaw_rate_dps: 10.0,
            gimbal_tilt_rate_dps: 0.0,
        }),
    );
    let target = ardupilot_target(&Vector3::new(0.5, 0.3, 2.0)).expect("below the camera");
    let messages = [
        wire::heartbeat(),
        setpoint,
        wire::gimbal_rate_ardupilot(AUTOPILOT, 0.25),
        wire::gimbal_rate_px4(AUTOPILOT, -0.25),
        wire::landing_target_ardupilot(1_500_000, &target),
        wire::landing_target_px4(2_000_000, [10.0, 21.0, 0.0]),
        wire::gimbal_rate_command(AUTOPILOT, -12.5),
        wire::mount_angle_command(AUTOPILOT, -45.0),
        wire::mount_angle_message(AUTOPILOT, -30.25),
    ];
    let frames: Vec<Vec<u8>> = messages
        .iter()
        .enumerate()
        .map(|(i, m)| wire::encode_v2(1, i as u8, m))
        .collect();
    assert!(frames.iter().all(|f| f[0] == 0xFD), "MAVLink 2 only");
    let decoded = decode(&frames);
    assert_eq!(decoded.len(), messages.len(), "{decoded:?}");
    for (i, d) in decoded.iter().enumerate() {
        assert_eq!(d["_src_component"], u64::from(OUR_COMPONENT_ID));
        assert_eq!(d["_seq"], i as u64);
    }
    let by_type: HashMap<&str, Vec<&Value>> = decoded.iter().fold(HashMap::new(), |mut m, d| {
        m.entry(d["mavpackettype"].as_str().expect("type"))
            .or_default()
            .push(d);
        m
    });

    let hb = by_type["HEARTBEAT"][0];
    assert_eq!(
        (hb["type"].as_u64(), hb["autopilot"].as_u64()),
        (Some(18), Some(8))
    );
    assert_eq!(hb["system_status"], 4);

    let sp = by_type["SET_POSITION_TARGET_LOCAL_NED"][0];
    assert_eq!(sp["coordinate_frame"], 8, "MAV_FRAME_BODY_NED");
    assert_eq!(sp["type_mask"], 1479);
    assert_eq!(
        (
            sp["target_system"].as_u64(),
            sp["target_component"].as_u64()
        ),
        (Some(1), Some(1))
    );
    close(sp, "vx", 0.2);
    close(sp, "vy", -0.1);
    close(sp, "vz", 0.15);
    close(sp, "yaw_rate", 10f64.to_radians());

    let ap = by_type["GIMBAL_MANAGER_SET_PITCHYAW"][0];
    assert_eq!(
        (ap["pitch"].as_str(), ap["yaw"].as_str()),
        (Some("NaN"), Some("NaN"))
    );
    close(ap, "pitch_rate", 0.25);
    close(ap, "yaw_rate", 0.0);

    let px = by_type["GIMBAL_MANAGER_SET_ATTITUDE"][0];
    assert!(px["q"].as_array().expect("q").iter().all(|c| c == "NaN"));
    close(px, "angular_velocity_x", 0.0);
    close(px, "angular_velocity_y", -0.25);
    close(px, "angular_velocity_z", 0.0);

    let targets = &by_type["LANDING_TARGET"];
    let (ardu, px4) = (targets[0], targets[1]);
    assert_eq!(ardu["frame"], 12, "MAV_FRAME_BODY_FRD");
    assert_eq!(ardu["time_usec"], 1_500_000);
    for (k, want) in [
        ("x", 0.5),
        ("y", 0.3),
        ("z", 2.0),
        ("distance", 2.0833),
        ("angle_x", 0.14889),
        ("angle_y", -0.24498),
    ] {
        assert!((num(ardu, k) - want).abs() < 1e-4, "{k}: {ardu}");
    }
    assert_eq!(px4["frame"], 1, "MAV_FRAME_LOCAL_NED");
    close(px4, "y", 21.0);
    for t in [ardu, px4] {
        assert_eq!(
            t["position_valid"], 1,
            "the extension fields reach the wire: {t}"
        );
        assert_eq!(t["type"], 2, "VISION_FIDUCIAL");
        assert_eq!(t["q"], serde_json::json!([1.0, 0.0, 0.0, 0.0]));
    }

    // The command forms: ArduPilot 4.3/4.4's rate command in deg/s, the angle fallbacks.
    let commands = &by_type["COMMAND_LONG"];
    let (rate, mount) = (commands[0], commands[1]);
    assert_eq!(rate["command"], 1000, "MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW");
    assert_eq!(
        (rate["param1"].as_str(), rate["param2"].as_str()),
        (Some("NaN"), Some("NaN"))
    );
    close(rate, "param3", -12.5);
    close(rate, "param4", 0.0);
    assert_eq!(mount["command"], 205, "MAV_CMD_DO_MOUNT_CONTROL");
    close(mount, "param1", -45.0);
    close(mount, "param3", 0.0);
    close(mount, "param7", 2.0);
    let old = by_type["MOUNT_CONTROL"][0];
    assert_eq!(old["input_a"], -3025, "centidegrees");
    assert_eq!(
        (old["input_b"].as_i64(), old["input_c"].as_i64()),
        (Some(0), Some(0))
    );
}
