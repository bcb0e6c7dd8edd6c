#!/usr/bin/env python3
"""A vehicle double of ArduCopter 4.5 for the bridge's MAVLink tests.

This is a test double, not an autopilot. It speaks MAVLink like ArduCopter 4.5.5 SITL does and
models only what the bridge relies on (the project's MAVLink contract, mavlink.md, the "spec" below):

- two TCP listeners, like SITL's SERIAL0 (the bridge; its first connection starts the simulation)
  and SERIAL1 (a watcher or GCS); each link has its own stream rates, and broadcast messages are
  routed between them as ArduPilot routes them;
- HEARTBEAT at 1 Hz; nothing else is streamed until SET_MESSAGE_INTERVAL asks (spec §2);
  AUTOPILOT_VERSION for 4.5.5 on REQUEST_MESSAGE;
- parameters: built-in defaults for what the bridge reads (spec §10), a .parm file over them,
  PARAM_REQUEST_READ/PARAM_SET/PARAM_REQUEST_LIST; an unknown name gets no reply;
- readiness: no LOCAL_POSITION_NED, GUIDED or arming until the "EKF origin" (spec §5);
- modes STABILIZE, GUIDED, LOITER, RTL and LAND; arming, DISARM_DELAY, NAV_TAKEOFF and its
  interruption by a velocity setpoint; SET_POSITION_TARGET_LOCAL_NED as GUIDED handles it
  (frames, ignore groups, GUID_TIMEOUT) (spec §6);
- a servo gimbal that reports its target angles, driven by the four gimbal interfaces of spec §7,
  with rate integration at 50 Hz and no rate timeout;
- LANDING_TARGET and a precision-landing estimator with AC_PrecLand's timing (spec §8.2), used
  by LAND (and RTL's final descent) to steer to the target.

The kinematics are deliberately simple: a point mass whose velocity follows the commanded one
with a first-order lag, a tilt proportional to the acceleration, the ground at z = 0, physics at
200 Hz. What is not modelled: RC input, batteries and failsafes, missions, the EKF's noise, wind,
the precision-landing retry behaviour (PLND_STRICT, PLND_RET_*), MOUNT_CONTROL (157), and the
gimbal's yaw axis (reported as 0 relative to the vehicle).
"""
import argparse
import collections
import json
import math
import os
import random
import selectors
import signal
import socket
import sys
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

# --- identity (spec §1, §12) ---------------------------------------------------------------------
SYSID = 1
COMPID = 1
FIRMWARE_VERSION = (4, 5, 5)
FIRMWARE_TYPE_OFFICIAL = 255  # FIRMWARE_VERSION_TYPE_OFFICIAL, the low byte of flight_sw_version
FIRMWARE_GIT_HASH = b"142aece5"  # the V4.5.5 release commit the spec's observations used
# ArduPilot declares the C-cast parameter encoding; the rest is what a Copter build reports.
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
)

# --- ArduCopter mode numbers (spec §4) -----------------------------------------------------------
STABILIZE, GUIDED, LOITER, RTL, LAND = 0, 4, 5, 6, 9
MODE_NAMES = {STABILIZE: "STABILIZE", GUIDED: "GUIDED", LOITER: "LOITER", RTL: "RTL", LAND: "LAND"}
MODES_NEEDING_POSITION = {GUIDED, LOITER, RTL}
MODES_ARMABLE = {STABILIZE, GUIDED, LOITER}

# --- MAVLink enum values used here ---------------------------------------------------------------
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6
LANDED_UNDEFINED, LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 0, 1, 2, 3, 4
BASE_CUSTOM_MODE, BASE_STABILIZE, BASE_GUIDED, BASE_MANUAL_INPUT, BASE_ARMED = 1, 16, 8, 64, 128
FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED = 1, 7, 8, 9
FRAME_BODY_FRD, FRAME_LOCAL_FRD = 12, 20
FORCE_ARM_DISARM = 21196  # param2 of MAV_CMD_COMPONENT_ARM_DISARM that skips the checks

# type_mask bits of SET_POSITION_TARGET_LOCAL_NED; a group counts as ignored if ANY bit is set
MASK_POS, MASK_VEL, MASK_ACC = 0x007, 0x038, 0x1C0
MASK_FORCE, MASK_YAW, MASK_YAW_RATE = 0x200, 0x400, 0x800

# COMMAND_LONG ids
CMD_NAV_RETURN_TO_LAUNCH, CMD_NAV_LAND, CMD_NAV_TAKEOFF = 20, 21, 22
CMD_DO_SET_MODE, CMD_DO_MOUNT_CONFIGURE, CMD_DO_MOUNT_CONTROL = 176, 204, 205
CMD_PREFLIGHT_REBOOT, CMD_ARM_DISARM = 246, 400
CMD_SET_MESSAGE_INTERVAL, CMD_REQUEST_MESSAGE, CMD_REQUEST_CAPABILITIES = 511, 512, 520
CMD_GIMBAL_PITCHYAW, CMD_GIMBAL_CONFIGURE = 1000, 1001

# message ids this double can stream (SET_MESSAGE_INTERVAL) or send once (REQUEST_MESSAGE)
MSG_SYS_STATUS, MSG_ATTITUDE, MSG_LOCAL_POSITION_NED, MSG_GLOBAL_POSITION_INT = 1, 30, 32, 33
MSG_DISTANCE_SENSOR, MSG_AUTOPILOT_VERSION, MSG_HOME_POSITION = 132, 148, 242
MSG_EXTENDED_SYS_STATE, MSG_GIMBAL_DEVICE_ATTITUDE_STATUS = 245, 285
STREAMABLE = {MSG_SYS_STATUS, MSG_ATTITUDE, MSG_LOCAL_POSITION_NED, MSG_GLOBAL_POSITION_INT,
              MSG_HOME_POSITION, MSG_EXTENDED_SYS_STATE, MSG_GIMBAL_DEVICE_ATTITUDE_STATUS}
# ArduPilot maps these ids too but has nothing to send here (no rangefinder in SITL)
ACCEPTED_SILENT = {0, MSG_DISTANCE_SENSOR}  # HEARTBEAT keeps its 1 Hz
MIN_STREAM_INTERVAL_S = 0.005  # the physics rate; faster requests are served at this rate

# --- kinematics and timing -----------------------------------------------------------------------
PHYSICS_DT_S = 0.005  # 200 Hz
MOUNT_DT_S = 0.02  # AP_MOUNT_UPDATE_DT: ArduPilot integrates gimbal rates at 50 Hz
VELOCITY_TAU_S = 0.3  # first-order velocity response
YAW_RATE_TAU_S = 0.2
GRAVITY_MPS2 = 9.80665
POS_HOLD_GAIN = 1.0  # 1/s, like PSC_POSXY_P
PRECLAND_GAIN = 1.5  # 1/s, stiffer than position hold so the final metres converge
PRECLAND_SPEED_MAX_MPS = 1.0
HOLD_SPEED_MAX_MPS = 5.0
GUIDED_SPEED_MAX_MPS = 10.0
TAKEOFF_SPEED_MPS = 1.0
TAKEOFF_DONE_M = 0.05
STABILIZE_SINK_MPS = 1.5  # no RC in the double: STABILIZE's throttle sits low and the vehicle sinks
FALL_SPEED_MPS = 5.0  # disarmed in the air
GROUND_CONTACT_M = 0.01
LAND_DETECTOR_S = 1.0  # LAND_DETECTOR_TRIGGER_SEC
YAW_TARGET_RATE_MAX_RADPS = math.radians(90)
STATE_HISTORY_S = 1.0  # for PLND_LAG: the attitude and position a measurement is matched to

# --- precision landing (AC_PrecLand timing, spec §8.2) -------------------------------------------
PLND_LOS_VALID_S = 1.0  # a line of sight is valid for 1 s after its message
PLND_TARGET_LOST_S = 2.0
PLND_INIT_S = 2.0  # the Kalman filter initialises after ~2 s of updates ...
PLND_INIT_GAP_S = 0.5  # ... spaced less than this apart
PLND_FILTER_TAU_S = 0.15  # the double's stand-in for the Kalman filter: a low-pass

PREARM_REPEAT_S = 30.0  # ArduPilot repeats failing pre-arm checks every 30 s
REBOOT_SILENCE_S = 2.0
OUTBUF_MAX_BYTES = 1 << 20  # a peer that stops reading loses output beyond this, not the process

# --- parameters: ArduCopter 4.5 defaults for what the bridge reads (spec §10) --------------------
T_INT8, T_INT16, T_INT32, T_REAL32 = (mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_INT16,
                                      mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32)
DEFAULT_PARAMS = {
    "SYSID_THISMAV": (1, T_INT16), "SYSID_MYGCS": (255, T_INT16),
    # Only SITL builds have the SIM_ group; the bridge's synthetic camera checks for it.
    "SIM_SPEEDUP": (1.0, T_REAL32),
    "FRAME_CLASS": (1, T_INT8), "FRAME_TYPE": (1, T_INT8),
    "ARMING_CHECK": (1, T_INT32), "DISARM_DELAY": (10, T_INT8),
    "FS_GCS_ENABLE": (0, T_INT8), "AHRS_EKF_TYPE": (3, T_INT8),
    "GUID_TIMEOUT": (3.0, T_REAL32), "GUID_OPTIONS": (0, T_INT32),
    "LAND_SPEED": (50, T_INT16), "LAND_SPEED_HIGH": (0, T_INT16), "LAND_ALT_LOW": (1000, T_INT16),
    "WPNAV_SPEED": (1000.0, T_REAL32), "WPNAV_SPEED_UP": (250.0, T_REAL32),
    "WPNAV_SPEED_DN": (150.0, T_REAL32), "PILOT_TKOFF_ALT": (0.0, T_REAL32),
    "RTL_ALT": (1500, T_INT32), "RTL_SPEED": (0, T_INT16), "RTL_ALT_FINAL": (0, T_INT16),
    "PLND_ENABLED": (0, T_INT8), "PLND_TYPE": (0, T_INT8), "PLND_BUS": (-1, T_INT8),
    "PLND_EST_TYPE": (1, T_INT8), "PLND_ORIENT": (25, T_INT8), "PLND_YAW_ALIGN": (0.0, T_REAL32),
    "PLND_LAG": (0.02, T_REAL32), "PLND_CAM_POS_X": (0.0, T_REAL32),
    "PLND_CAM_POS_Y": (0.0, T_REAL32), "PLND_CAM_POS_Z": (0.0, T_REAL32),
    "PLND_XY_DIST_MAX": (2.5, T_REAL32), "PLND_STRICT": (1, T_INT8), "PLND_RET_MAX": (4, T_INT8),
    "PLND_TIMEOUT": (4.0, T_REAL32), "PLND_RET_BEHAVE": (0, T_INT8),
    "PLND_ALT_MIN": (0.75, T_REAL32), "PLND_ALT_MAX": (8.0, T_REAL32),
    "PLND_LAND_OFS_X": (0.0, T_REAL32), "PLND_LAND_OFS_Y": (0.0, T_REAL32),
    "PLND_OPTIONS": (0, T_INT16), "PLND_ACC_P_NSE": (2.5, T_REAL32),
    "MNT1_TYPE": (0, T_INT8), "MNT1_DEFLT_MODE": (3, T_INT8), "MNT1_RC_RATE": (0.0, T_REAL32),
    "MNT1_ROLL_MIN": (-30.0, T_REAL32), "MNT1_ROLL_MAX": (30.0, T_REAL32),
    "MNT1_PITCH_MIN": (-90.0, T_REAL32), "MNT1_PITCH_MAX": (20.0, T_REAL32),
    "MNT1_YAW_MIN": (-180.0, T_REAL32), "MNT1_YAW_MAX": (180.0, T_REAL32),
    "MNT1_NEUTRAL_X": (0.0, T_REAL32), "MNT1_NEUTRAL_Y": (0.0, T_REAL32),
    "MNT1_NEUTRAL_Z": (0.0, T_REAL32), "MNT1_RETRACT_X": (0.0, T_REAL32),
    "MNT1_RETRACT_Y": (0.0, T_REAL32), "MNT1_RETRACT_Z": (0.0, T_REAL32),
    "MNT1_OPTIONS": (0, T_INT32), "MNT1_SYSID_DFLT": (0, T_INT16), "MNT1_DEVID": (0, T_INT32),
    "SERVO9_FUNCTION": (0, T_INT16), "SERVO10_FUNCTION": (0, T_INT16),
    "SERVO11_FUNCTION": (0, T_INT16),
}
# AP_PARAM_FLAG_ENABLE: the rest of a group is hidden while its enable parameter is 0
PARAM_GROUP_ENABLES = {"PLND_": "PLND_ENABLED", "MNT1_": "MNT1_TYPE"}


def log(text):
    print(f"vehicle_double: {text}", file=sys.stderr, flush=True)


def clamp(value, low, high):
    return max(low, min(high, value))


def wrap_pi(angle):
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def finite(*values):
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


def rot_body_to_ned(roll, pitch, yaw):
    """R_nb = Rz(yaw)·Ry(pitch)·Rx(roll), as rows."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def mat_vec(m, v):
    return tuple(m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2] for i in range(3))


def body_to_ne(x_fwd, y_right, yaw):
    """Turns a level body vector by the heading only (ArduPilot's body_to_earth2D)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * x_fwd - s * y_right, s * x_fwd + c * y_right)


def euler_to_quat(roll, pitch, yaw):
    """(w, x, y, z) of the Z-Y-X Euler angles."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def quat_to_euler(q):
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(clamp(2 * (w * y - z * x), -1.0, 1.0))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


# --- parameters ----------------------------------------------------------------------------------
class ParamFileError(Exception):
    pass


def read_param_file(path):
    """[(name, value)] of an ArduPilot .parm file: NAME VALUE (or NAME,VALUE) per line, # comments."""
    entries = []
    with open(path, encoding="utf-8") as f:
        for number, raw in enumerate(f, 1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            tokens = line.replace(",", " ").replace("=", " ").split()
            if len(tokens) < 2:
                raise ParamFileError(f"{path}:{number}: expected NAME VALUE, found {raw.strip()!r}")
            name = tokens[0].upper()
            if len(name) > 16:
                raise ParamFileError(f"{path}:{number}: {name} is longer than 16 characters")
            try:
                value = float(tokens[1])
            except ValueError:
                raise ParamFileError(f"{path}:{number}: {name}: {tokens[1]!r} is not a number")
            if not math.isfinite(value):
                raise ParamFileError(f"{path}:{number}: {name}: {tokens[1]!r} is not finite")
            entries.append((name, value))
    return entries


class Params:
    """Name -> (value, MAV_PARAM_TYPE). Values are stored as the float they travel as."""

    def __init__(self):
        self.values = {name: (float(v), t) for name, (v, t) in DEFAULT_PARAMS.items()}

    def load(self, path):
        unknown = []
        for name, value in read_param_file(path):
            kind = self.values.get(name, (0.0, T_REAL32))[1]
            if name not in self.values:
                unknown.append(name)
            self.values[name] = (self.coerce(value, kind), kind)
        if unknown:
            log(f"{path}: not modelled by the double, stored anyway: {', '.join(unknown)}")

    @staticmethod
    def coerce(value, kind):
        return float(round(value)) if kind != T_REAL32 else float(value)

    def get(self, name):
        return self.values[name][0]

    def visible(self, name):
        if name not in self.values:
            return False
        for prefix, enable in PARAM_GROUP_ENABLES.items():
            if name.startswith(prefix) and name != enable and self.get(enable) == 0:
                return False
        return True

    def visible_names(self):
        return sorted(n for n in self.values if self.visible(n))

    def set(self, name, value):
        kind = self.values[name][1]
        self.values[name] = (self.coerce(value, kind), kind)


# --- one MAVLink link: a TCP listener and at most one client -------------------------------------
class Link:
    def __init__(self, name, port):
        self.name = name
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", port))
        self.listener.listen(1)
        self.listener.setblocking(False)
        self.port = self.listener.getsockname()[1]
        self.conn = None
        self.out = bytearray()
        self.dropped_bytes = 0
        self.parser = None
        self.sender = mavlink.MAVLink(self, srcSystem=SYSID, srcComponent=COMPID)
        self.intervals = {}  # msgid -> [interval_s, next_due_s]; per channel, kept across reconnects
        self.seen_systems = set()
        self.connections = 0
        self.bad_frames = 0

    def attach(self, conn):
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn = conn
        self.out.clear()
        self.parser = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)
        self.parser.robust_parsing = True
        self.seen_systems = set()
        self.connections += 1

    def detach(self):
        if self.conn is not None:
            try:
                self.conn.close()
            except OSError:
                pass
        self.conn = None
        self.out.clear()

    def write(self, buf):  # called by pymavlink's MAVLink.send
        if self.conn is None:
            return
        if len(self.out) + len(buf) > OUTBUF_MAX_BYTES:
            self.dropped_bytes += len(buf)
            return
        self.out += buf

    def send(self, msg):
        self.sender.send(msg)

    def forward(self, raw):
        self.write(bytes(raw))

    def flush(self):
        """Writes what the socket takes now; False if the peer is gone."""
        while self.conn is not None and self.out:
            try:
                sent = self.conn.send(self.out)
            except (BlockingIOError, InterruptedError):
                return True
            except OSError:
                return False
            if sent <= 0:
                return True
            del self.out[:sent]
        return True


# --- the servo gimbal (spec §7, §13) -------------------------------------------------------------
class Gimbal:
    """A servo mount: it reports its target angles; rates integrate at 50 Hz with no timeout."""

    def __init__(self, params):
        self.params = params
        self.pitch_deg = 0.0
        self.pitch_rate_dps = 0.0
        self.rate_control = False
        self.next_update_s = 0.0
        self.primary_control = (0, 0)  # sysid, compid from DO_GIMBAL_MANAGER_CONFIGURE

    def limits(self):
        return self.params.get("MNT1_PITCH_MIN"), self.params.get("MNT1_PITCH_MAX")

    def set_angle(self, pitch_deg):
        low, high = self.limits()
        self.pitch_deg = clamp(pitch_deg, low, high)
        self.rate_control = False
        self.pitch_rate_dps = 0.0

    def set_rate(self, pitch_rate_dps):
        self.pitch_rate_dps = pitch_rate_dps
        self.rate_control = True

    def neutral(self):
        self.set_angle(self.params.get("MNT1_NEUTRAL_Y"))

    def retract(self):
        self.set_angle(self.params.get("MNT1_RETRACT_Y"))

    def update(self, sim_s):
        while self.next_update_s <= sim_s:
            self.next_update_s += MOUNT_DT_S
            if self.rate_control:
                low, high = self.limits()
                self.pitch_deg = clamp(self.pitch_deg + self.pitch_rate_dps * MOUNT_DT_S, low, high)

    def quaternion(self):
        return euler_to_quat(0.0, math.radians(self.pitch_deg), 0.0)


# --- precision landing (AC_PrecLand with a MAVLink backend, spec §8) -----------------------------
class PrecLand:
    def __init__(self, enabled, raw_estimator):
        self.enabled = enabled
        self.raw_estimator = raw_estimator  # PLND_EST_TYPE 0: no initialisation delay
        self.last_meas_s = None
        self.run_start_s = None
        self.initialised = False
        self.acquired = False
        self.target_ne = None
        self.wrong_frame_reported = False

    def measurement(self, now_s, target_ned):
        """A target position in the local NED frame, from one LANDING_TARGET. Returns texts."""
        texts = []
        previous_s = self.last_meas_s
        if previous_s is None or now_s - previous_s >= PLND_INIT_GAP_S:
            self.run_start_s = now_s
        self.last_meas_s = now_s
        if not self.initialised:
            if self.raw_estimator or now_s - self.run_start_s >= PLND_INIT_S:
                self.initialised = True
                self.target_ne = (target_ned[0], target_ned[1])
                texts.append("PrecLand: Init Complete")
        else:
            dt = max(now_s - previous_s, 0.0)
            a = 1.0 if self.raw_estimator else 1.0 - math.exp(-dt / PLND_FILTER_TAU_S)
            tn, te = self.target_ne
            self.target_ne = (tn + a * (target_ned[0] - tn), te + a * (target_ned[1] - te))
        if self.initialised and not self.acquired:
            self.acquired = True
            texts.append("PrecLand: Target Found")
        return texts

    def update(self, now_s):
        """Loss handling; returns texts."""
        if self.last_meas_s is not None and self.acquired and now_s - self.last_meas_s > PLND_TARGET_LOST_S:
            self.acquired = False
            self.initialised = False
            return ["PrecLand: Target Lost"]
        return []

    def usable(self, now_s):
        return (self.enabled and self.initialised and self.last_meas_s is not None
                and now_s - self.last_meas_s <= PLND_LOS_VALID_S)


# --- the vehicle double --------------------------------------------------------------------------
class VehicleDouble:
    def __init__(self, args):
        self.args = args
        self.rng = random.Random(args.seed)
        self.params = Params()
        if args.not_a_simulator:
            # A real flight controller has no SIM_ parameters.
            self.params.values = {k: v for k, v in self.params.values.items() if not k.startswith("SIM_")}
        for path in args.params:
            self.params.load(path)
        self.bridge = Link("bridge", args.port)
        self.watch = Link("watch", args.watch_port)
        self.links = (self.bridge, self.watch)
        self.selector = selectors.DefaultSelector()
        for link in self.links:
            self.selector.register(link.listener, selectors.EVENT_READ, ("listen", link))
        self.running = True
        self.started_mono = None  # the bridge's first connection starts the simulation
        self.record = {
            "seed": args.seed, "params_files": list(args.params), "setpoints": [],
            "mode_changes": [], "mode_refusals": [], "arming": [], "commands": [],
            "landing_targets": {"received": 0, "used": 0, "ignored_not_enabled": 0,
                                "dropped_frame": 0, "dropped_distance": 0},
            "touchdowns": [], "touchdown": None, "gimbal_messages": {}, "statustexts": [],
            "bad_frames": 0, "connections": {},
        }
        self.boot(first=True)

    # --- boot and reboot -------------------------------------------------------------------------
    def boot(self, first):
        """(Re)initialises everything but the parameters, as a power cycle would."""
        self.boot_sim_s = 0.0 if first else self.sim_s()
        self.silent_until_s = 0.0 if first else self.boot_sim_s + REBOOT_SILENCE_S
        self.mode = STABILIZE
        self.armed = False
        self.armed_at_s = None
        self.ready = False
        self.ready_at_s = self.boot_sim_s + self.args.ready_after
        self.last_prearm_s = None
        self.pos = [0.0, 0.0, 0.0] if first else self.pos
        self.vel = [0.0, 0.0, 0.0]
        self.acc = [0.0, 0.0, 0.0]
        self.yaw = math.radians(self.args.heading_deg) if first else self.yaw
        self.yaw_rate = 0.0
        self.roll = self.pitch = 0.0
        self.roll_rate = self.pitch_rate = 0.0
        self.land_complete = True
        self.contact_since_s = None
        self.landed_since_s = None
        self.touchdown_recorded = False
        self.guided = {"sub": "hold", "hold": tuple(self.pos)}
        self.hold_target = tuple(self.pos)
        self.land_state = {}
        self.rtl_stage = None
        self.next_physics_s = self.boot_sim_s
        self.next_heartbeat_s = self.boot_sim_s
        self.history = collections.deque()
        # hardware that exists only if enabled at boot (spec §10: the reboot parameters)
        self.mount_present = self.params.get("MNT1_TYPE") != 0
        plnd_on = self.params.get("PLND_ENABLED") == 1 and self.params.get("PLND_TYPE") == 1
        self.precland = PrecLand(plnd_on, self.params.get("PLND_EST_TYPE") == 0)
        self.gimbal = Gimbal(self.params)
        self.gimbal.next_update_s = self.boot_sim_s
        for link in self.links:
            link.intervals = {}
        self.reboot_pending = False
        if not first:
            self.text(SEV_INFO, "ArduCopter V%d.%d.%d (vehicle double)" % FIRMWARE_VERSION)

    # --- time ------------------------------------------------------------------------------------
    def sim_s(self):
        if self.started_mono is None:
            return 0.0
        return time.monotonic() - self.started_mono

    def boot_ms(self):
        return int((self.sim_s() - self.boot_sim_s) * 1000) & 0xFFFFFFFF

    def muted(self):
        s = self.sim_s()
        stop = self.args.heartbeat_stop_after
        return (stop is not None and s >= stop) or s < self.silent_until_s

    # --- output ----------------------------------------------------------------------------------
    def send(self, link, msg):
        if link.conn is None or self.started_mono is None or self.muted():
            return
        link.send(msg)

    def broadcast(self, msg):
        for link in self.links:
            self.send(link, msg)

    def text(self, severity, text):
        self.record["statustexts"].append({"t_unix": time.time(), "severity": severity, "text": text})
        log(f"STATUSTEXT {text}")
        self.broadcast(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))

    def heartbeat_msg(self):
        base = BASE_CUSTOM_MODE | BASE_STABILIZE | BASE_MANUAL_INPUT
        if self.mode in (GUIDED, LOITER, RTL):
            base |= BASE_GUIDED
        if self.armed:
            base |= BASE_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode, status, 3)

    def landed_state(self):
        if self.land_complete:
            return LANDED_ON_GROUND
        if self.mode == LAND or (self.mode == RTL and self.rtl_stage == "land"):
            return LANDED_LANDING
        if self.mode == GUIDED and self.guided["sub"] == "takeoff":
            return LANDED_TAKEOFF
        return LANDED_IN_AIR

    def home_latlon(self, north_m, east_m):
        lat0, lon0 = math.radians(self.args.home[0]), math.radians(self.args.home[1])
        earth_m = 6378137.0
        lat = lat0 + north_m / earth_m
        lon = lon0 + east_m / (earth_m * math.cos(lat0))
        return int(math.degrees(lat) * 1e7), int(math.degrees(lon) * 1e7)

    def make_message(self, msgid):
        """The message `msgid` now, or None if there is nothing to send."""
        t = self.boot_ms()
        if msgid == MSG_ATTITUDE:
            return mavlink.MAVLink_attitude_message(t, self.roll, self.pitch, wrap_pi(self.yaw),
                                                    self.roll_rate, self.pitch_rate, self.yaw_rate)
        if msgid == MSG_LOCAL_POSITION_NED:
            if not self.ready:
                return None
            noise = self.args.position_noise_m
            x, y, z = (p + (self.rng.gauss(0.0, noise) if noise > 0 else 0.0) for p in self.pos)
            return mavlink.MAVLink_local_position_ned_message(t, x, y, z, *self.vel)
        if msgid == MSG_GLOBAL_POSITION_INT:
            if self.ready:
                lat, lon = self.home_latlon(self.pos[0], self.pos[1])
                rel_mm = int(-self.pos[2] * 1000)
                alt_mm = int(self.args.home[2] * 1000) + rel_mm
            else:
                lat = lon = alt_mm = rel_mm = 0
            hdg = int(math.degrees(self.yaw) * 100) % 36000
            vx, vy, vz = (int(v * 100) for v in self.vel)
            return mavlink.MAVLink_global_position_int_message(t, lat, lon, alt_mm, rel_mm, vx, vy, vz, hdg)
        if msgid == MSG_EXTENDED_SYS_STATE:
            return mavlink.MAVLink_extended_sys_state_message(0, self.landed_state())
        if msgid == MSG_SYS_STATUS:
            sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                       | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY)
            health = sensors if self.ready else sensors & ~mavlink.MAV_SYS_STATUS_SENSOR_GPS
            return mavlink.MAVLink_sys_status_message(sensors, sensors, health, 0, 12600, 0, 100,
                                                      0, 0, 0, 0, 0, 0)
        if msgid == MSG_HOME_POSITION:
            if not self.ready:
                return None
            lat, lon = self.home_latlon(0.0, 0.0)
            return mavlink.MAVLink_home_position_message(
                lat, lon, int(self.args.home[2] * 1000), 0.0, 0.0, 0.0, (1.0, 0.0, 0.0, 0.0),
                0.0, 0.0, 0.0, int(time.time() * 1e6))
        if msgid == MSG_GIMBAL_DEVICE_ATTITUDE_STATUS:
            if not self.mount_present:
                return None
            flags = mavlink.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | mavlink.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
            if self.args.gimbal_yaw_in_vehicle_flag:
                flags |= mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
            nan = float("nan")
            return mavlink.MAVLink_gimbal_device_attitude_status_message(
                0, 0, t, flags, self.gimbal.quaternion(), nan, nan, nan, 0, nan, nan, 1)
        if msgid == MSG_AUTOPILOT_VERSION:
            major, minor, patch = FIRMWARE_VERSION
            version = major << 24 | minor << 16 | patch << 8 | FIRMWARE_TYPE_OFFICIAL
            return mavlink.MAVLink_autopilot_version_message(
                CAPABILITIES, version, 0, 0, 0, list(FIRMWARE_GIT_HASH), [0] * 8, [0] * 8, 0, 0, 0)
        return None

    def stream(self, sim_s):
        for link in self.links:
            if link.conn is None:
                continue
            for msgid, slot in link.intervals.items():
                interval, due = slot
                if sim_s < due:
                    continue
                slot[1] = due + interval if sim_s - due < interval else sim_s + interval
                msg = self.make_message(msgid)
                if msg is not None:
                    self.send(link, msg)

    # --- input -----------------------------------------------------------------------------------
    def accept(self, link):
        try:
            conn, peer = link.listener.accept()
        except OSError:
            return
        link.attach(conn)
        self.selector.unregister(link.listener)  # one client per serial port, as SITL
        self.selector.register(conn, selectors.EVENT_READ, ("conn", link))
        self.record["connections"].setdefault(link.name, []).append(time.time())
        log(f"{link.name} link connected from {peer[0]}:{peer[1]}")
        if link is self.bridge and self.started_mono is None:
            self.started_mono = time.monotonic()
            self.next_physics_s = 0.0
            log("simulation started")
            self.text(SEV_INFO, "ArduCopter V%d.%d.%d (vehicle double)" % FIRMWARE_VERSION)

    def drop(self, link):
        try:
            self.selector.unregister(link.conn)
        except (KeyError, ValueError):
            pass
        link.detach()
        self.selector.register(link.listener, selectors.EVENT_READ, ("listen", link))
        log(f"{link.name} link disconnected")

    def receive(self, link):
        try:
            data = link.conn.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self.drop(link)
            return
        try:
            messages = link.parser.parse_buffer(data) or []
        except Exception as e:  # a parser that trips over garbage is reset, never fatal
            link.bad_frames += 1
            self.record["bad_frames"] += 1
            log(f"{link.name}: parser reset after {type(e).__name__}: {e}")
            link.parser = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)
            link.parser.robust_parsing = True
            return
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                link.bad_frames += 1
                self.record["bad_frames"] += 1
                continue
            try:
                self.route(link, msg)
                self.handle(link, msg)
            except Exception as e:  # one odd message must not end the simulation
                log(f"{link.name}: {msg.get_type()} not handled: {type(e).__name__}: {e}")

    def route(self, link, msg):
        """Forwards as ArduPilot's MAVLink routing does: broadcasts, and targets seen elsewhere."""
        link.seen_systems.add(msg.get_srcSystem())
        target = getattr(msg, "target_system", None)
        for other in self.links:
            if other is link or other.conn is None:
                continue
            if target is None or target == 0 or (target != SYSID and target in other.seen_systems):
                if not self.muted():
                    other.forward(msg.get_msgbuf())

    def for_us(self, msg):
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, SYSID) and tc in (0, COMPID)

    def handle(self, link, msg):
        if self.started_mono is None:
            return
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if self.for_us(msg):
                self.handle_command(link, msg)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self.record["setpoints"].append({
                "t_unix": time.time(), "link": link.name, "src_system": msg.get_srcSystem(),
                "src_component": msg.get_srcComponent(), "vx": msg.vx, "vy": msg.vy, "vz": msg.vz,
                "yaw_rate": msg.yaw_rate, "frame": msg.coordinate_frame, "mask": msg.type_mask})
            if self.for_us(msg):
                self.handle_position_target(msg)
        elif kind == "LANDING_TARGET":
            self.handle_landing_target(msg)
        elif kind in ("GIMBAL_MANAGER_SET_PITCHYAW", "GIMBAL_MANAGER_SET_ATTITUDE"):
            self.count_gimbal(kind)
            if self.for_us(msg):
                self.handle_gimbal_message(msg)
        elif kind in ("PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "PARAM_SET"):
            if self.for_us(msg):
                self.handle_param(link, msg)
        elif kind == "SET_MODE":
            if msg.target_system in (0, SYSID):
                ok = bool(msg.base_mode & BASE_CUSTOM_MODE) and self.set_mode(msg.custom_mode, link)
                self.send(link, mavlink.MAVLink_command_ack_message(
                    11, ACCEPTED if ok else FAILED, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:
                self.send(link, mavlink.MAVLink_timesync_message(int(self.sim_s() * 1e9), msg.ts1))

    def count_gimbal(self, kind):
        counts = self.record["gimbal_messages"]
        counts[kind] = counts.get(kind, 0) + 1

    # --- commands --------------------------------------------------------------------------------
    def handle_command(self, link, msg):
        if msg.get_type() == "COMMAND_LONG":
            p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        else:  # COMMAND_INT: x and y are integers, z is param7
            p = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
        cmd = msg.command
        self.record["commands"].append({"t_unix": time.time(), "link": link.name, "command": cmd,
                                        "params": [v if math.isfinite(v) else str(v) for v in p]})
        if cmd in (CMD_GIMBAL_PITCHYAW, CMD_DO_MOUNT_CONTROL, CMD_GIMBAL_CONFIGURE, CMD_DO_MOUNT_CONFIGURE):
            self.count_gimbal(f"COMMAND_LONG:{cmd}")
        after = []  # messages that follow the ACK
        try:
            result = self.command(link, cmd, p, after)
        except Exception as e:
            log(f"command {cmd} failed inside the double: {type(e).__name__}: {e}")
            result = FAILED
        self.send(link, mavlink.MAVLink_command_ack_message(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        for m in after:
            self.send(link, m)

    def command(self, link, cmd, p, after):
        if cmd == CMD_DO_SET_MODE:
            if not finite(p[0], p[1]) or not int(p[0]) & BASE_CUSTOM_MODE:
                return UNSUPPORTED
            return ACCEPTED if self.set_mode(int(p[1]), link) else FAILED
        if cmd == CMD_NAV_LAND:
            return ACCEPTED if self.set_mode(LAND, link) else FAILED
        if cmd == CMD_NAV_RETURN_TO_LAUNCH:
            return ACCEPTED if self.set_mode(RTL, link) else FAILED
        if cmd == CMD_ARM_DISARM:
            return self.arm_disarm(link, p[0], p[1])
        if cmd == CMD_NAV_TAKEOFF:
            return self.takeoff(p[6])
        if cmd == CMD_SET_MESSAGE_INTERVAL:
            return self.set_interval(link, p[0], p[1])
        if cmd == CMD_REQUEST_MESSAGE:
            return self.request_message(p[0], after)
        if cmd == CMD_REQUEST_CAPABILITIES:
            if p[0] != 1:
                return FAILED
            after.append(self.make_message(MSG_AUTOPILOT_VERSION))
            return ACCEPTED
        if cmd == CMD_PREFLIGHT_REBOOT:
            if int(p[0]) != 1:
                return UNSUPPORTED
            if self.armed:
                return FAILED
            self.reboot_pending = True
            return ACCEPTED
        if cmd in (CMD_GIMBAL_PITCHYAW, CMD_DO_MOUNT_CONTROL, CMD_GIMBAL_CONFIGURE, CMD_DO_MOUNT_CONFIGURE):
            return self.gimbal_command(link, cmd, p)
        return UNSUPPORTED

    def set_interval(self, link, msgid, interval_us):
        if not finite(msgid, interval_us):
            return FAILED
        msgid = int(msgid)
        if msgid not in STREAMABLE and msgid not in ACCEPTED_SILENT:
            return FAILED  # ArduPilot answers FAILED for ids it cannot map
        if interval_us < 0 or interval_us == 0:  # -1 disables; 0 restores the default, which is off
            link.intervals.pop(msgid, None)
            return ACCEPTED
        if msgid in ACCEPTED_SILENT:
            return ACCEPTED
        interval = max(interval_us / 1e6, MIN_STREAM_INTERVAL_S)
        link.intervals[msgid] = [interval, self.sim_s()]
        return ACCEPTED

    def request_message(self, msgid, after):
        if not finite(msgid):
            return FAILED
        msg = self.make_message(int(msgid))
        if msg is None:
            return FAILED
        after.append(msg)
        return ACCEPTED

    def set_mode(self, number, link):
        old = self.mode
        if number not in MODE_NAMES:
            self.refuse_mode(number, link, "Mode change failed: mode %d is not modelled" % number)
            return False
        name = MODE_NAMES[number]
        if number in MODES_NEEDING_POSITION and not self.ready:
            self.refuse_mode(number, link, f"Mode change failed: {name} requires position")
            return False
        if number == old:
            return True
        self.mode = number
        self.enter_mode(number)
        self.record["mode_changes"].append({"t_unix": time.time(), "from": MODE_NAMES[old], "to": name,
                                            "link": link.name if link else "internal"})
        log(f"mode {MODE_NAMES[old]} -> {name} ({link.name if link else 'internal'})")
        return True

    def refuse_mode(self, number, link, text):
        self.record["mode_refusals"].append({"t_unix": time.time(), "to": number, "link": link.name,
                                             "reason": text})
        self.text(SEV_WARNING, text)

    def stopping_point(self):
        return tuple(self.pos[i] + self.vel[i] * VELOCITY_TAU_S for i in range(2)) + (self.pos[2],)

    def enter_mode(self, number):
        if number == GUIDED:
            self.guided = {"sub": "hold", "hold": self.stopping_point()}
        elif number == LOITER:
            self.hold_target = self.stopping_point()
        elif number == LAND:
            self.land_state = {"hold": self.stopping_point()[:2]}
        elif number == RTL:
            self.rtl_stage = "climb"
            self.land_state = {"hold": (0.0, 0.0)}

    def arm_disarm(self, link, p1, p2):
        if p1 == 1:
            if self.armed:
                return ACCEPTED
            forced = p2 == FORCE_ARM_DISARM
            reason = None
            if self.args.refuse_arm and not forced:
                reason = "PreArm: Hardware safety switch"
            elif not self.ready and not forced:
                reason = "PreArm: Need Position Estimate"
            elif self.mode not in MODES_ARMABLE:
                reason = "Arm: Mode not armable"
            if reason is not None:
                self.text(SEV_CRITICAL, reason)
                self.record["arming"].append({"t_unix": time.time(), "armed": False, "refused": reason,
                                              "link": link.name})
                return FAILED
            self.set_armed(True, f"command on {link.name}")
            return ACCEPTED
        if p1 == 0:
            if not self.armed:
                return ACCEPTED
            if not self.land_complete and p2 != FORCE_ARM_DISARM:
                return FAILED
            self.set_armed(False, f"command on {link.name}")
            return ACCEPTED
        return FAILED

    def set_armed(self, armed, reason):
        self.armed = armed
        self.armed_at_s = self.sim_s() if armed else None
        self.landed_since_s = self.sim_s() if (armed and self.land_complete) else None
        self.record["arming"].append({"t_unix": time.time(), "armed": armed, "reason": reason,
                                      "north_m": self.pos[0], "east_m": self.pos[1]})
        log(f"{'armed' if armed else 'disarmed'} ({reason})")
        if armed and self.mode == GUIDED:
            self.guided = {"sub": "hold", "hold": tuple(self.pos)}

    def takeoff(self, alt_m):
        if self.mode not in (GUIDED, LOITER) or not self.armed or not self.land_complete:
            return FAILED
        if not finite(alt_m) or alt_m <= -self.pos[2]:
            return FAILED
        target_z = -alt_m
        self.land_complete = False
        self.contact_since_s = None
        self.landed_since_s = None
        self.touchdown_recorded = False
        if self.mode == GUIDED:
            self.guided = {"sub": "takeoff", "z": target_z, "hold": tuple(self.pos[:2])}
        else:
            self.hold_target = (self.pos[0], self.pos[1], target_z)
        return ACCEPTED

    def gimbal_command(self, link, cmd, p):
        if not self.mount_present:
            return FAILED
        if cmd == CMD_GIMBAL_CONFIGURE:
            if finite(p[0], p[1]):
                self.gimbal.primary_control = (int(p[0]), int(p[1]))
            return ACCEPTED
        if cmd == CMD_DO_MOUNT_CONFIGURE:
            return ACCEPTED
        if cmd == CMD_DO_MOUNT_CONTROL:
            mode = int(p[6]) if finite(p[6]) else -1
            if mode in (mavlink.MAV_MOUNT_MODE_RETRACT,):
                self.gimbal.retract()
                return ACCEPTED
            if mode in (mavlink.MAV_MOUNT_MODE_NEUTRAL,):
                self.gimbal.neutral()
                return ACCEPTED
            if mode in (mavlink.MAV_MOUNT_MODE_RC_TARGETING, mavlink.MAV_MOUNT_MODE_HOME_LOCATION):
                return ACCEPTED
            if mode != mavlink.MAV_MOUNT_MODE_MAVLINK_TARGETING:
                return FAILED
            pitch, roll, yaw = p[0], p[1], p[2]
            if not finite(pitch, roll, yaw) or abs(pitch) > 90 or abs(roll) > 180 or abs(yaw) > 360:
                self.text(SEV_WARNING, "Mount: invalid angle targets")
                return FAILED
            self.gimbal.set_angle(pitch)
            return ACCEPTED
        # MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: degrees and degrees per second
        flags = int(p[4]) if finite(p[4]) else 0
        device = int(p[6]) if finite(p[6]) else 0
        if device not in (0, 1):
            return FAILED
        if flags & mavlink.GIMBAL_MANAGER_FLAGS_RETRACT:
            self.gimbal.retract()
            return ACCEPTED
        if flags & mavlink.GIMBAL_MANAGER_FLAGS_NEUTRAL:
            self.gimbal.neutral()
            return ACCEPTED
        if finite(p[0], p[1]):
            self.gimbal.set_angle(p[0])
            return ACCEPTED
        if finite(p[2], p[3]):
            self.gimbal.set_rate(p[2])
            return ACCEPTED
        return FAILED

    def handle_gimbal_message(self, msg):
        if not self.mount_present or msg.gimbal_device_id not in (0, 1):
            return
        if msg.flags & mavlink.GIMBAL_MANAGER_FLAGS_RETRACT:
            self.gimbal.retract()
            return
        if msg.flags & mavlink.GIMBAL_MANAGER_FLAGS_NEUTRAL:
            self.gimbal.neutral()
            return
        if msg.get_type() == "GIMBAL_MANAGER_SET_PITCHYAW":
            angles = finite(msg.pitch, msg.yaw)
            rates = finite(msg.pitch_rate, msg.yaw_rate)
            if angles and rates:
                return  # all four set: ambiguous, ignored (spec §7.1)
            if angles:
                self.gimbal.set_angle(math.degrees(msg.pitch))
            elif rates:
                self.gimbal.set_rate(math.degrees(msg.pitch_rate))
            return
        # GIMBAL_MANAGER_SET_ATTITUDE: a finite q is an angle target; q all NaN means rates, and
        # the 4.5 check reads (x, y, y), so only x and y have to be finite (spec §7.1)
        q = list(msg.q)
        if all(math.isnan(v) for v in q):
            if finite(msg.angular_velocity_x, msg.angular_velocity_y):
                self.gimbal.set_rate(math.degrees(msg.angular_velocity_y))
        elif finite(*q):
            self.gimbal.set_angle(math.degrees(quat_to_euler(q)[1]))

    # --- parameters ------------------------------------------------------------------------------
    def param_value_msg(self, name):
        names = self.params.visible_names()
        value, kind = self.params.values[name]
        return mavlink.MAVLink_param_value_message(name.encode(), value, kind, len(names), names.index(name))

    def handle_param(self, link, msg):
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            for name in self.params.visible_names():
                self.send(link, self.param_value_msg(name))
            return
        name = msg.param_id
        if isinstance(name, bytes):
            name = name.decode("ascii", "replace")
        name = name.rstrip("\x00")
        if kind == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                names = self.params.visible_names()
                if msg.param_index >= len(names):
                    return
                name = names[msg.param_index]
            if self.params.visible(name):
                self.send(link, self.param_value_msg(name))
            return
        # PARAM_SET: unknown names and non-finite values get no reply, as in ArduPilot
        if not self.params.visible(name) or not finite(msg.param_value):
            return
        self.params.set(name, msg.param_value)
        log(f"PARAM_SET {name} = {self.params.get(name):g} ({link.name})")
        self.broadcast(self.param_value_msg(name))

    # --- guided setpoints (spec §6) --------------------------------------------------------------
    def handle_position_target(self, msg):
        if self.mode != GUIDED:
            return
        frame, mask = msg.coordinate_frame, msg.type_mask
        if frame not in (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED):
            self.guided_stop()
            return
        pos_ignore, vel_ignore = bool(mask & MASK_POS), bool(mask & MASK_VEL)
        acc_ignore, force = bool(mask & MASK_ACC), bool(mask & MASK_FORCE)
        yaw_ignore, yaw_rate_ignore = bool(mask & MASK_YAW), bool(mask & MASK_YAW_RATE)
        if force and not acc_ignore:
            self.guided_stop()
            return
        body = frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
        pos = vel = acc = None
        if not pos_ignore:
            if not finite(msg.x, msg.y, msg.z):
                self.guided_stop()
                return
            x, y = body_to_ne(msg.x, msg.y, self.yaw) if body else (msg.x, msg.y)
            z = msg.z
            if frame != FRAME_LOCAL_NED:
                x, y, z = x + self.pos[0], y + self.pos[1], z + self.pos[2]
            pos = (x, y, z)
        if not vel_ignore:
            if not finite(msg.vx, msg.vy, msg.vz):
                self.guided_stop()
                return
            vx, vy = body_to_ne(msg.vx, msg.vy, self.yaw) if body else (msg.vx, msg.vy)
            vel = (vx, vy, msg.vz)
        if not acc_ignore:
            if not finite(msg.afx, msg.afy, msg.afz):
                self.guided_stop()
                return
            ax, ay = body_to_ne(msg.afx, msg.afy, self.yaw) if body else (msg.afx, msg.afy)
            acc = (ax, ay, msg.afz)
        yaw = None
        if not yaw_ignore and finite(msg.yaw):
            yaw = msg.yaw + (self.yaw if body else 0.0)
        yaw_rate = msg.yaw_rate if (not yaw_rate_ignore and finite(msg.yaw_rate)) else None
        now = self.sim_s()
        common = {"t": now, "yaw": yaw, "yaw_rate": yaw_rate}
        # any accepted setpoint replaces the takeoff sub-mode: the climb stops (spec §5 pitfall)
        if pos is not None and vel is not None:
            self.guided = dict(common, sub="posvel", pos=pos, vel=vel, acc=acc or (0.0, 0.0, 0.0))
        elif pos is None and vel is not None:
            self.guided = dict(common, sub="velaccel", vel=vel, acc=acc or (0.0, 0.0, 0.0))
        elif pos is None and vel is None and acc is not None:
            self.guided = dict(common, sub="accel", acc=acc, vel=tuple(self.vel))
        elif pos is not None and vel is None and acc is None:
            self.guided = dict(common, sub="pos", pos=pos)
        else:
            self.guided_stop()

    def guided_stop(self):
        """ModeGuided::init(true): stop at the stopping point and hold."""
        if self.land_complete:
            self.guided = {"sub": "hold", "hold": tuple(self.pos)}
        else:
            self.guided = {"sub": "hold", "hold": self.stopping_point()}

    # --- landing target (spec §8.1) --------------------------------------------------------------
    def state_at(self, t):
        """(pos, roll, pitch, yaw) recorded nearest to sim time t."""
        best = None
        for entry in reversed(self.history):
            best = entry
            if entry[0] <= t:
                break
        if best is None:
            return tuple(self.pos), self.roll, self.pitch, self.yaw
        return best[1], best[2], best[3], best[4]

    def handle_landing_target(self, msg):
        counts = self.record["landing_targets"]
        counts["received"] += 1
        if not self.precland.enabled:
            counts["ignored_not_enabled"] += 1
            return
        frames = (FRAME_BODY_FRD,) if self.args.body_frd_only else (FRAME_BODY_FRD, FRAME_LOCAL_FRD)
        if msg.frame not in frames:
            counts["dropped_frame"] += 1
            if not self.precland.wrong_frame_reported:
                self.precland.wrong_frame_reported = True
                self.text(SEV_INFO, "Plnd: Frame not supported")
            return
        distance = msg.distance
        if not finite(distance) or distance <= 0:
            counts["dropped_distance"] += 1
            return
        if getattr(msg, "position_valid", 0) == 1:
            if not finite(msg.x, msg.y, msg.z):
                counts["dropped_distance"] += 1
                return
            los = (msg.x / distance, msg.y / distance, msg.z / distance)
        else:
            if not finite(msg.angle_x, msg.angle_y):
                counts["dropped_distance"] += 1
                return
            v = (-math.tan(msg.angle_y), math.tan(msg.angle_x), 1.0)
            n = math.sqrt(sum(c * c for c in v))
            los = tuple(c / n for c in v)
        now = self.sim_s()
        pos, roll, pitch, yaw = self.state_at(now - self.params.get("PLND_LAG"))
        if msg.frame == FRAME_LOCAL_FRD:
            r = rot_body_to_ned(0.0, 0.0, yaw)  # LOCAL_FRD: level, turned by the heading
        else:
            r = rot_body_to_ned(roll, pitch, yaw)
        rel = mat_vec(r, tuple(c * distance for c in los))
        cam = mat_vec(rot_body_to_ned(roll, pitch, yaw), (self.params.get("PLND_CAM_POS_X"),
                                                           self.params.get("PLND_CAM_POS_Y"),
                                                           self.params.get("PLND_CAM_POS_Z")))
        target = (pos[0] + cam[0] + rel[0], pos[1] + cam[1] + rel[1], pos[2] + cam[2] + rel[2])
        counts["used"] += 1
        for text in self.precland.measurement(now, target):
            self.text(SEV_INFO, text)

    # --- physics ---------------------------------------------------------------------------------
    def hold_velocity(self, target_ne, gain=POS_HOLD_GAIN, vmax=HOLD_SPEED_MAX_MPS):
        vn = gain * (target_ne[0] - self.pos[0])
        ve = gain * (target_ne[1] - self.pos[1])
        speed = math.hypot(vn, ve)
        if speed > vmax:
            vn, ve = vn * vmax / speed, ve * vmax / speed
        return vn, ve

    def climb_velocity(self, target_z, vmax):
        """Down velocity towards target_z (NED)."""
        return clamp(1.5 * (target_z - self.pos[2]), -vmax, vmax)

    def precland_horizontal(self, now):
        """Horizontal velocity and whether descent may continue, for LAND's final stage."""
        if self.precland.usable(now) and self.precland.target_ne is not None:
            tn, te = self.precland.target_ne
            # PLND_LAND_OFS_X/Y are centimetres, forward/right of the camera: turned by the heading
            ofs_n, ofs_e = body_to_ne(self.params.get("PLND_LAND_OFS_X") / 100.0,
                                      self.params.get("PLND_LAND_OFS_Y") / 100.0, self.yaw)
            tn, te = tn + ofs_n, te + ofs_e
            self.land_state["hold"] = (tn, te)
            vn, ve = self.hold_velocity((tn, te), PRECLAND_GAIN, PRECLAND_SPEED_MAX_MPS)
            xy_max = self.params.get("PLND_XY_DIST_MAX")
            error = math.hypot(tn - self.pos[0], te - self.pos[1])
            return vn, ve, not (xy_max > 0 and error > xy_max)
        vn, ve = self.hold_velocity(self.land_state.get("hold", tuple(self.pos[:2])))
        return vn, ve, True

    def land_descent_speed(self):
        alt = -self.pos[2]
        if alt > self.params.get("LAND_ALT_LOW") / 100.0:
            high = self.params.get("LAND_SPEED_HIGH")
            return (high if high > 0 else self.params.get("WPNAV_SPEED_DN")) / 100.0
        return self.params.get("LAND_SPEED") / 100.0

    def commanded(self, now):
        """(velocity NED target, yaw-rate target) for this step."""
        zero_yaw = 0.0
        if not self.armed:
            return (0.0, 0.0, 0.0 if self.pos[2] >= 0 else FALL_SPEED_MPS), zero_yaw
        if self.land_complete:
            return (0.0, 0.0, 0.0), zero_yaw
        if self.mode == GUIDED:
            return self.guided_command(now)
        if self.mode == LOITER:
            vn, ve = self.hold_velocity(self.hold_target)
            return (vn, ve, self.climb_velocity(self.hold_target[2], 2.5)), zero_yaw
        if self.mode == LAND:
            vn, ve, descend = self.precland_horizontal(now)
            return (vn, ve, self.land_descent_speed() if descend else 0.0), zero_yaw
        if self.mode == RTL:
            return self.rtl_command(now), zero_yaw
        return (0.0, 0.0, STABILIZE_SINK_MPS), zero_yaw

    def guided_command(self, now):
        g = self.guided
        sub = g["sub"]
        if sub == "takeoff":
            vn, ve = self.hold_velocity(g["hold"])
            vz = self.climb_velocity(g["z"], TAKEOFF_SPEED_MPS)
            if abs(self.pos[2] - g["z"]) < TAKEOFF_DONE_M:
                self.guided = {"sub": "hold", "hold": (g["hold"][0], g["hold"][1], g["z"]),
                               "takeoff_done": True}
            return (vn, ve, vz), 0.0
        if sub == "hold":
            h = g["hold"]
            vn, ve = self.hold_velocity(h)
            return (vn, ve, self.climb_velocity(h[2], 2.5)), 0.0
        if sub != "pos" and now - g["t"] > self.params.get("GUID_TIMEOUT"):
            # GUID_TIMEOUT: velocity and acceleration go to zero, the yaw holds, still GUIDED
            return (0.0, 0.0, 0.0), 0.0
        yaw_rate = self.yaw_command(g)
        if sub == "velaccel":
            return tuple(clamp(v, -GUIDED_SPEED_MAX_MPS, GUIDED_SPEED_MAX_MPS) for v in g["vel"]), yaw_rate
        if sub == "accel":
            g["vel"] = tuple(g["vel"][i] + g["acc"][i] * PHYSICS_DT_S for i in range(3))
            return tuple(clamp(v, -GUIDED_SPEED_MAX_MPS, GUIDED_SPEED_MAX_MPS) for v in g["vel"]), yaw_rate
        pos = g["pos"]
        ff = g.get("vel", (0.0, 0.0, 0.0))
        vn, ve = self.hold_velocity(pos)
        vz = self.climb_velocity(pos[2], 2.5)
        return (vn + ff[0], ve + ff[1], vz + ff[2]), yaw_rate

    def yaw_command(self, g):
        if g.get("yaw_rate") is not None:
            return g["yaw_rate"]
        if g.get("yaw") is not None:
            return clamp(2.0 * wrap_pi(g["yaw"] - self.yaw), -YAW_TARGET_RATE_MAX_RADPS,
                         YAW_TARGET_RATE_MAX_RADPS)
        return 0.0

    def rtl_command(self, now):
        rtl_alt = max(self.params.get("RTL_ALT") / 100.0, -self.pos[2])
        if self.rtl_stage == "climb":
            self.land_state.setdefault("rtl_z", -rtl_alt)
            z = self.land_state["rtl_z"]
            vn, ve = self.hold_velocity(self.land_state.get("climb_hold", tuple(self.pos[:2])))
            self.land_state.setdefault("climb_hold", tuple(self.pos[:2]))
            if abs(self.pos[2] - z) < 0.1:
                self.rtl_stage = "return"
            return vn, ve, self.climb_velocity(z, self.params.get("WPNAV_SPEED_UP") / 100.0)
        if self.rtl_stage == "return":
            speed = self.params.get("RTL_SPEED") or self.params.get("WPNAV_SPEED")
            vn, ve = self.hold_velocity((0.0, 0.0), POS_HOLD_GAIN, speed / 100.0)
            if math.hypot(self.pos[0], self.pos[1]) < 0.2:
                self.rtl_stage = "land"
                self.land_state["hold"] = (0.0, 0.0)
            return vn, ve, self.climb_velocity(self.land_state["rtl_z"], 2.5)
        vn, ve, descend = self.precland_horizontal(now)
        return vn, ve, self.land_descent_speed() if descend else 0.0

    def physics_step(self, now):
        dt = PHYSICS_DT_S
        v_cmd, yaw_rate_cmd = self.commanded(now)
        k = 1.0 - math.exp(-dt / VELOCITY_TAU_S)
        old_vel = list(self.vel)
        for i in range(3):
            self.vel[i] += (v_cmd[i] - self.vel[i]) * k
        self.yaw_rate += (yaw_rate_cmd - self.yaw_rate) * (1.0 - math.exp(-dt / YAW_RATE_TAU_S))
        if not self.armed or self.land_complete:
            self.yaw_rate = 0.0
        self.yaw = wrap_pi(self.yaw + self.yaw_rate * dt)
        for i in range(3):
            self.pos[i] += self.vel[i] * dt
        if self.pos[2] > 0.0:  # the ground
            self.pos[2] = 0.0
            self.vel[2] = min(self.vel[2], 0.0)
        if self.pos[2] >= 0.0 and v_cmd[2] >= 0.0:  # feet on the ground: no sliding
            self.vel[0] = self.vel[1] = 0.0
        self.acc = [(self.vel[i] - old_vel[i]) / dt for i in range(3)]
        # a multicopter tilts into its horizontal acceleration
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        a_fwd = c * self.acc[0] + s * self.acc[1]
        a_right = -s * self.acc[0] + c * self.acc[1]
        roll = math.atan2(a_right, GRAVITY_MPS2)
        pitch = -math.atan2(a_fwd, GRAVITY_MPS2)
        self.roll_rate, self.pitch_rate = (roll - self.roll) / dt, (pitch - self.pitch) / dt
        self.roll, self.pitch = roll, pitch
        self.history.append((now, tuple(self.pos), self.roll, self.pitch, self.yaw))
        while self.history and self.history[0][0] < now - STATE_HISTORY_S:
            self.history.popleft()
        self.land_detector(now, v_cmd)

    def land_detector(self, now, v_cmd):
        if self.land_complete:
            if self.armed and self.landed_since_s is not None:
                in_land = self.mode == LAND or (self.mode == RTL and self.rtl_stage == "land")
                if in_land:
                    self.set_armed(False, "landed")  # LAND disarms once the land detector fires
                else:
                    delay = self.params.get("DISARM_DELAY")  # 0 disables the auto-disarm
                    if delay > 0 and now - self.landed_since_s >= delay:
                        self.set_armed(False, "auto-disarm (DISARM_DELAY)")
            return
        touching = self.pos[2] >= -GROUND_CONTACT_M and v_cmd[2] >= 0.0
        if not touching:
            self.contact_since_s = None
            return
        if self.contact_since_s is None:
            self.contact_since_s = now
        if now - self.contact_since_s >= LAND_DETECTOR_S:
            self.land_complete = True
            self.landed_since_s = now
            touchdown = {"t_unix": time.time(), "north_m": self.pos[0], "east_m": self.pos[1],
                         "mode": MODE_NAMES.get(self.mode, str(self.mode)),
                         "precland_target_ne": list(self.precland.target_ne) if self.precland.target_ne else None}
            self.record["touchdowns"].append(touchdown)
            self.record["touchdown"] = touchdown
            log(f"touchdown at N {self.pos[0]:.3f} E {self.pos[1]:.3f} in {touchdown['mode']}")
            if self.mode == GUIDED:
                self.guided = {"sub": "hold", "hold": tuple(self.pos)}

    # --- the loop --------------------------------------------------------------------------------
    def tick(self):
        if self.started_mono is None:
            return
        now = self.sim_s()
        if self.reboot_pending:
            self.reboot_pending = False
            log("rebooting")
            self.boot(first=False)
            return
        if not self.ready and now >= self.ready_at_s:
            self.ready = True
            self.text(SEV_INFO, "EKF3 IMU0 origin set")
            self.text(SEV_INFO, "EKF3 IMU0 is using GPS")
        if not self.ready and not self.armed:
            if self.last_prearm_s is None or now - self.last_prearm_s >= PREARM_REPEAT_S:
                self.last_prearm_s = now
                self.text(SEV_CRITICAL, "PreArm: Need Position Estimate")
        if now - self.next_physics_s > 0.5:  # stalled (a debugger, a loaded machine): do not spiral
            self.next_physics_s = now
        while self.next_physics_s <= now:
            self.physics_step(self.next_physics_s)
            self.next_physics_s += PHYSICS_DT_S
        self.gimbal.update(now)
        for text in self.precland.update(now):
            self.text(SEV_INFO, text)
        if now >= self.next_heartbeat_s:
            self.next_heartbeat_s += 1.0
            if now - self.next_heartbeat_s > 1.0:
                self.next_heartbeat_s = now + 1.0
            self.broadcast(self.heartbeat_msg())
        self.stream(now)

    def run(self):
        while self.running:
            timeout = 0.1  # nothing to simulate until the bridge connects
            if self.started_mono is not None:
                timeout = clamp(self.next_physics_s - self.sim_s(), 0.0, PHYSICS_DT_S)
            for key, _ in self.selector.select(timeout):
                kind, link = key.data
                if kind == "listen":
                    self.accept(link)
                elif link.conn is not None:
                    self.receive(link)
            self.tick()
            for link in self.links:
                if link.conn is not None and not link.flush():
                    self.drop(link)

    def close(self):
        for link in self.links:
            link.detach()
            try:
                link.listener.close()
            except OSError:
                pass
        self.record["dropped_output_bytes"] = {l.name: l.dropped_bytes for l in self.links}

    def write_log(self, path):
        self.record["gimbal_final_pitch_deg"] = self.gimbal.pitch_deg
        self.record["final"] = {"mode": MODE_NAMES.get(self.mode, self.mode), "armed": self.armed,
                                "north_m": self.pos[0], "east_m": self.pos[1], "down_m": self.pos[2]}
        tmp = path + ".tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(self.record, f, indent=1, default=str)
        os.replace(tmp, path)


def parse_args(argv):
    p = argparse.ArgumentParser(
        description="A pymavlink vehicle double of ArduCopter 4.5 (a test double, not an autopilot). "
                    "Prints one JSON line {\"port\": P, \"watch_port\": Q} on stdout once it listens.")
    p.add_argument("--port", type=int, default=5760, help="TCP port for the bridge (SERIAL0); 0 picks one")
    p.add_argument("--watch-port", type=int, default=5762,
                   help="TCP port for a watcher or GCS (SERIAL1); 0 picks one")
    p.add_argument("--params", action="append", default=[], metavar="FILE",
                   help="an ArduPilot .parm file loaded over the built-in defaults (repeatable, in order)")
    p.add_argument("--ready-after", type=float, default=3.0, metavar="S",
                   help="seconds from the bridge's connection to the EKF origin (SITL: about 40)")
    p.add_argument("--refuse-arm", action="store_true", help="refuse every arming with a PreArm STATUSTEXT")
    p.add_argument("--heartbeat-stop-after", type=float, default=None, metavar="S",
                   help="stop all output S seconds after the bridge connects; the connection stays open")
    p.add_argument("--seed", type=int, default=0, help="seed of the double's randomness (position noise)")
    p.add_argument("--not-a-simulator", action="store_true",
                   help="hide the SIM_ parameters, as a real flight controller has none")
    p.add_argument("--position-noise-m", type=float, default=0.0,
                   help="standard deviation of the noise on LOCAL_POSITION_NED, metres (default 0)")
    p.add_argument("--home", default="-35.363261,149.165230,584",
                   help="LAT,LON,ALT of home (default: SITL's CMAC); write --home=LAT,... when LAT is negative")
    p.add_argument("--heading-deg", type=float, default=0.0, help="initial heading, degrees")
    p.add_argument("--gimbal-yaw-in-vehicle-flag", action="store_true",
                   help="also set YAW_IN_VEHICLE_FRAME in GIMBAL_DEVICE_ATTITUDE_STATUS (4.5.5 does not)")
    p.add_argument("--body-frd-only", action="store_true",
                   help="accept LANDING_TARGET in BODY_FRD only (older AC_PrecLand), not LOCAL_FRD as well")
    p.add_argument("--log-json", metavar="FILE", help="at exit, write what the double saw to FILE")
    args = p.parse_args(argv)
    try:
        home = tuple(float(v) for v in args.home.split(","))
        if len(home) != 3:
            raise ValueError
    except ValueError:
        p.error(f"--home {args.home!r}: expected LAT,LON,ALT")
    args.home = home
    return args


def main(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        double = VehicleDouble(args)
    except (OSError, ParamFileError) as e:
        print(f"vehicle_double: {e}", file=sys.stderr)
        return 2

    def stop(signum, _frame):
        double.running = False
        log(f"signal {signum}: stopping")

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print(json.dumps({"port": double.bridge.port, "watch_port": double.watch.port}), flush=True)
    try:
        double.run()
    finally:
        double.close()
        if args.log_json:
            double.write_log(args.log_json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
