//! Port 14556, board to app: the text lines (dji-app-link.md §3, §4). A command line is five
//! numbers in the app's field order and units; the mode words and toasts are the only other
//! lines we send. The app closes the session on an empty line, so nothing here can make one.

use crate::types::Command;

/// App units per physical unit, field by field: right and forward velocity and up velocity
/// 1 per m/s, yaw 1 per 50 deg/s, gimbal tilt 1 per 100 deg/s (§4.2).
const YAW_DPS_PER_UNIT: f64 = 50.0;
const TILT_DPS_PER_UNIT: f64 = 100.0;

/// The neutral line (§4.4): hover in place, gimbal still.
pub const NEUTRAL: &str = "0.0000,0.0000,0.0000,0.0000,0.0000\n";

/// The five fields `roll,pitch,yaw,throttle,gimbal_tilt` of `cmd`, in app units, each clamped
/// to the app's ±1 (the last guard: the profile's limits are the controller's), a non-finite
/// value made 0.
pub fn fields(cmd: &Command) -> [f64; 5] {
    let unit = |v: f64| {
        if v.is_finite() {
            v.clamp(-1.0, 1.0)
        } else {
            0.0
        }
    };
    [
        unit(cmd.right_mps),
        unit(cmd.forward_mps),
        unit(cmd.yaw_rate_dps / YAW_DPS_PER_UNIT),
        unit(cmd.up_mps),
        unit(cmd.gimbal_tilt_rate_dps / TILT_DPS_PER_UNIT),
    ]
}

/// The command line of `cmd`: four decimals, `.` as the point, no sign on zero, one `\n`
/// (§4.3). At most 40 bytes.
pub fn command_line(cmd: &Command) -> String {
    let mut line = String::with_capacity(40);
    for (i, v) in fields(cmd).into_iter().enumerate() {
        if i > 0 {
            line.push(',');
        }
        // Rounds to the printed precision first, so -0.00004 prints 0.0000, never -0.0000.
        let r = (v * 1e4).round() / 1e4;
        let r = if r == 0.0 { 0.0 } else { r };
        line.push_str(&format!("{r:.4}"));
    }
    line.push('\n');
    line
}

/// The app's command of a line we sent, in physical units: what it repeats every 100 ms.
pub fn executed(fields: &[f64; 5]) -> Command {
    Command {
        right_mps: fields[0],
        forward_mps: fields[1],
        yaw_rate_dps: fields[2] * YAW_DPS_PER_UNIT,
        up_mps: fields[3],
        gimbal_tilt_rate_dps: fields[4] * TILT_DPS_PER_UNIT,
    }
}

/// A toast for the operator (§3.2 rule 2): `+` and at most 60 printable ASCII characters; `None`
/// when nothing printable is left.
pub fn toast(text: &str) -> Option<String> {
    let clean: String = text
        .chars()
        .filter(|c| c.is_ascii_graphic() || *c == ' ')
        .take(60)
        .collect();
    let clean = clean.trim();
    (!clean.is_empty()).then(|| format!("+{clean}\n"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cmd(right: f64, forward: f64, yaw: f64, up: f64, tilt: f64) -> Command {
        Command {
            right_mps: right,
            forward_mps: forward,
            yaw_rate_dps: yaw,
            up_mps: up,
            gimbal_tilt_rate_dps: tilt,
        }
    }

    #[test]
    fn the_spec_examples_are_byte_exact() {
        // §4.4 and §4.5 steps 1, 5 and 6.
        assert_eq!(command_line(&Command::NEUTRAL), NEUTRAL);
        assert_eq!(NEUTRAL.len(), 35);
        let l = command_line(&cmd(0.0, 0.1, 0.0, 0.0, 20.0));
        assert_eq!(l, "0.0000,0.1000,0.0000,0.0000,0.2000\n");
        assert_eq!(l.len(), 35);
        let l = command_line(&cmd(0.05, -0.2, 10.0, -0.15, -15.0));
        assert_eq!(l, "0.0500,-0.2000,0.2000,-0.1500,-0.1500\n");
        assert_eq!(l.len(), 38);
        assert_eq!(
            toast("tracking pad 2").as_deref(),
            Some("+tracking pad 2\n")
        );
    }

    #[test]
    fn non_finite_negative_zero_and_out_of_range_values_are_tamed() {
        let l = command_line(&cmd(f64::NAN, -0.0, f64::INFINITY, -7.0, -0.000_04));
        assert_eq!(l, "0.0000,0.0000,0.0000,-1.0000,0.0000\n");
        assert_eq!(toast("\n\t"), None);
        assert_eq!(toast(&"x".repeat(99)).map(|t| t.len()), Some(62));
    }

    #[test]
    fn executed_inverts_the_fields() {
        let c = cmd(0.05, -0.2, 10.0, -0.15, -15.0);
        let back = executed(&fields(&c));
        for (a, b) in [
            (back.right_mps, c.right_mps),
            (back.forward_mps, c.forward_mps),
            (back.yaw_rate_dps, c.yaw_rate_dps),
            (back.up_mps, c.up_mps),
            (back.gimbal_tilt_rate_dps, c.gimbal_tilt_rate_dps),
        ] {
            assert!((a - b).abs() < 1e-12);
        }
    }

    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            any::<f64>(),
            -200.0..200.0f64,
            Just(f64::NAN),
            Just(f64::NEG_INFINITY),
            Just(-0.0)
        ]
    }

    proptest! {
        #[test]
        fn no_line_is_empty_long_odd_or_out_of_range(
            a in any_f64(), b in any_f64(), c in any_f64(), d in any_f64(), e in any_f64()
        ) {
            let l = command_line(&cmd(a, b, c, d, e));
            prop_assert!(l.len() > 1 && l.len() <= 40, "{l:?}");
            prop_assert!(l.ends_with('\n') && l.matches('\n').count() == 1);
            let body = l.trim_end_matches('\n');
            prop_assert!(!body.contains(['e', 'E', 'N', 'n', 'I', '+', ' ']), "{l:?}");
            let values: Vec<f64> = body.split(',').map(|f| f.parse().unwrap()).collect();
            prop_assert_eq!(values.len(), 5);
            for (v, f) in values.iter().zip(body.split(',')) {
                prop_assert!(v.abs() <= 1.0, "{l:?}");
                prop_assert!(!f.starts_with("-0.0000"), "{l:?}");
                prop_assert_eq!(f.split('.').nth(1).map(str::len), Some(4));
            }
        }
    }
}
