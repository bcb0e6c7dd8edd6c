//! What differs between ArduPilot Copter and PX4 (mavlink.md §4, §5, §7.1, §9): mode numbers,
//! how a mode is set and compared, the gimbal interface by version. One table per fact.

use mavlink::dialects::ardupilotmega::MavAutopilot;

/// The autopilot firmware. Also the CLI's `--autopilot` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Autopilot {
    /// ArduPilot Copter 4.3 or later (4.5 is the reference).
    Ardupilot,
    /// PX4 1.14 to 1.16.
    Px4,
}

/// A flight mode as HEARTBEAT.custom_mode carries it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Mode(pub u32);

/// ArduCopter's mode numbers (mavlink.md §4).
const ARDU_MODES: [(u32, &str); 8] = [
    (0, "STABILIZE"),
    (2, "ALT_HOLD"),
    (3, "AUTO"),
    (4, "GUIDED"),
    (5, "LOITER"),
    (6, "RTL"),
    (9, "LAND"),
    (16, "POSHOLD"),
];

/// PX4's (main, sub) modes; custom_mode = main << 16 | sub << 24.
const PX4_MODES: [((u32, u32), &str); 12] = [
    ((1, 0), "MANUAL"),
    ((2, 0), "ALTCTL"),
    ((3, 0), "POSCTL"),
    ((4, 2), "AUTO.TAKEOFF"),
    ((4, 3), "AUTO.LOITER"),
    ((4, 4), "AUTO.MISSION"),
    ((4, 5), "AUTO.RTL"),
    ((4, 6), "AUTO.LAND"),
    ((4, 9), "AUTO.PRECLAND"),
    ((5, 0), "ACRO"),
    ((6, 0), "OFFBOARD"),
    ((7, 0), "STABILIZED"),
];

const fn px4(main: u32, sub: u32) -> Mode {
    Mode(main << 16 | sub << 24)
}

impl Autopilot {
    /// The CLI and JSON name.
    pub fn name(self) -> &'static str {
        match self {
            Autopilot::Ardupilot => "ardupilot",
            Autopilot::Px4 => "px4",
        }
    }

    /// HEARTBEAT.autopilot of this firmware.
    pub fn mav_autopilot(self) -> MavAutopilot {
        match self {
            Autopilot::Ardupilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            Autopilot::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
        }
    }

    /// The mode we fly in on velocity setpoints.
    pub fn guided(self) -> Mode {
        match self {
            Autopilot::Ardupilot => Mode(4),
            Autopilot::Px4 => px4(6, 0),
        }
    }

    /// The landing commit's mode (precision landing on LANDING_TARGET).
    pub fn land(self) -> Mode {
        match self {
            Autopilot::Ardupilot => Mode(9),
            Autopilot::Px4 => px4(4, 9),
        }
    }

    /// PX4's fallback when AUTO.PRECLAND is refused (§12.2 step 10); ArduPilot has none.
    pub fn plain_land(self) -> Option<Mode> {
        match self {
            Autopilot::Ardupilot => None,
            Autopilot::Px4 => Some(px4(4, 6)),
        }
    }

    /// Modes the vehicle passes through on its own during our takeoff (PX4: AUTO.TAKEOFF,
    /// then AUTO.LOITER); seeing them is not a pilot's doing.
    pub fn takeoff_modes(self) -> [Mode; 2] {
        match self {
            Autopilot::Ardupilot => [Mode(4), Mode(4)],
            Autopilot::Px4 => [px4(4, 2), px4(4, 3)],
        }
    }

    /// True when two custom_mode values name the same mode (PX4: bits 16 to 31 only).
    pub fn same_mode(self, a: Mode, b: Mode) -> bool {
        match self {
            Autopilot::Ardupilot => a == b,
            Autopilot::Px4 => a.0 >> 16 == b.0 >> 16,
        }
    }

    /// DO_SET_MODE's param2 and param3 for `mode` (param1 is always CUSTOM_MODE_ENABLED).
    pub fn set_mode_params(self, mode: Mode) -> (f32, f32) {
        match self {
            Autopilot::Ardupilot => (mode.0 as f32, 0.0),
            Autopilot::Px4 => (((mode.0 >> 16) & 0xFF) as f32, (mode.0 >> 24) as f32),
        }
    }

    /// A mode's name for logs and errors ("LOITER", "AUTO.PRECLAND", or the number).
    pub fn mode_name(self, mode: Mode) -> String {
        let known = match self {
            Autopilot::Ardupilot => ARDU_MODES
                .iter()
                .find(|(n, _)| *n == mode.0)
                .map(|(_, s)| *s),
            Autopilot::Px4 => PX4_MODES
                .iter()
                .find(|((main, sub), _)| px4(*main, *sub).0 == mode.0 & 0xFFFF_0000)
                .map(|(_, s)| *s),
        };
        known.map_or_else(|| format!("mode {}", mode.0), str::to_string)
    }
}

/// How the gimbal's tilt is commanded (mavlink.md §7.1). Also the CLI's `--gimbal-protocol`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum GimbalProtocol {
    /// By autopilot and version: ArduPilot 4.5+ `pitchyaw`, 4.3/4.4 `manager-command`, PX4
    /// `manager-attitude`.
    Auto,
    /// GIMBAL_MANAGER_SET_PITCHYAW with rates (rad/s): ArduPilot 4.5+.
    Pitchyaw,
    /// MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW with rates (deg/s): ArduPilot 4.3 and 4.4.
    ManagerCommand,
    /// GIMBAL_MANAGER_SET_ATTITUDE with q NaN and an angular velocity: PX4.
    ManagerAttitude,
    /// MAV_CMD_DO_MOUNT_CONTROL angles, the rate integrated here: any gimbal that takes angles.
    MountControl,
    /// The old MOUNT_CONTROL message (centidegrees), the rate integrated here: ArduPilot builds
    /// with it compiled in.
    MountMessage,
}

impl GimbalProtocol {
    /// True for the forms that take angles only: the backend integrates the rate (§7.3).
    pub fn takes_angles(self) -> bool {
        matches!(
            self,
            GimbalProtocol::MountControl | GimbalProtocol::MountMessage
        )
    }

    /// The concrete protocol for `autopilot` at `version` (AUTOPILOT_VERSION's
    /// flight_sw_version, `None` when it did not answer: the newest is assumed).
    pub fn resolve(self, autopilot: Autopilot, version: Option<u32>) -> GimbalProtocol {
        if self != GimbalProtocol::Auto {
            return self;
        }
        match autopilot {
            Autopilot::Px4 => GimbalProtocol::ManagerAttitude,
            Autopilot::Ardupilot => match version.map(version_major_minor) {
                Some((major, minor)) if (major, minor) < (4, 5) => GimbalProtocol::ManagerCommand,
                _ => GimbalProtocol::Pitchyaw,
            },
        }
    }

    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            GimbalProtocol::Auto => "auto",
            GimbalProtocol::Pitchyaw => "pitchyaw",
            GimbalProtocol::ManagerCommand => "manager-command",
            GimbalProtocol::ManagerAttitude => "manager-attitude",
            GimbalProtocol::MountControl => "mount-control",
            GimbalProtocol::MountMessage => "mount-message",
        }
    }
}

/// (major, minor) of a flight_sw_version (`major << 24 | minor << 16 | patch << 8 | type`).
pub fn version_major_minor(v: u32) -> (u32, u32) {
    (v >> 24, (v >> 16) & 0xFF)
}

/// "4.5.5" of a flight_sw_version.
pub fn version_text(v: u32) -> String {
    format!("{}.{}.{}", v >> 24, (v >> 16) & 0xFF, (v >> 8) & 0xFF)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_modes_match_the_spec_table() {
        assert_eq!(Autopilot::Px4.guided().0, 393_216);
        assert_eq!(Autopilot::Px4.land().0, 151_257_088);
        assert_eq!(Autopilot::Px4.plain_land().unwrap().0, 100_925_440);
        assert_eq!(Autopilot::Px4.takeoff_modes()[1].0, 50_593_792);
        assert_eq!(
            Autopilot::Px4.set_mode_params(Autopilot::Px4.land()),
            (4.0, 9.0)
        );
        assert_eq!(Autopilot::Px4.mode_name(Mode(0x0904_0000)), "AUTO.PRECLAND");
        // Bits below 16 carry nothing PX4 compares.
        assert!(Autopilot::Px4.same_mode(Mode(0x0006_0000), Mode(0x0006_00FF)));
    }

    #[test]
    fn ardupilot_modes_and_gimbal_by_version() {
        assert_eq!(Autopilot::Ardupilot.set_mode_params(Mode(9)), (9.0, 0.0));
        assert_eq!(Autopilot::Ardupilot.mode_name(Mode(5)), "LOITER");
        assert_eq!(Autopilot::Ardupilot.mode_name(Mode(77)), "mode 77");
        let v455 = 4 << 24 | 5 << 16 | 5 << 8 | 255;
        let v444 = 4 << 24 | 4 << 16 | 4 << 8 | 255;
        let auto = GimbalProtocol::Auto;
        assert_eq!(
            auto.resolve(Autopilot::Ardupilot, Some(v455)),
            GimbalProtocol::Pitchyaw
        );
        assert_eq!(
            auto.resolve(Autopilot::Ardupilot, Some(v444)),
            GimbalProtocol::ManagerCommand
        );
        assert_eq!(
            auto.resolve(Autopilot::Ardupilot, None),
            GimbalProtocol::Pitchyaw
        );
        assert_eq!(
            auto.resolve(Autopilot::Px4, None),
            GimbalProtocol::ManagerAttitude
        );
        assert_eq!(version_text(v455), "4.5.5");
    }
}
