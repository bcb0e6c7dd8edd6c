#!/usr/bin/env python3
"""Summarise a telemetry log (.tlog) with pymavlink and print one JSON object.

A tlog is what MAVProxy and QGroundControl write: each record is an 8-byte big-endian count of
microseconds since the Unix epoch followed by one raw MAVLink frame (v1 or v2). The bridge writes
both directions into one file; what it sent carries its own component id (191), so the summary
counts messages by type and direction, by that id. It is read by pymavlink's own tlog reader, which
`mavutil.mavlink_connection(path)` picks for an existing file; this makes the script the proof that
pymavlink reads our tlog.

Exit status: 0 if at least one message decoded, nothing failed to decode and no record was cut
short; 1 otherwise; 2 if the file cannot be read.
"""
import argparse
import json
import os
import sys

# pymavlink picks its dialect module from the environment when mavutil is first imported; without
# MAVLINK20 it starts with the MAVLink 1 module. Set both before the import.
os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")
from pymavlink import mavutil  # noqa: E402

OUR_COMPONENT = 191  # MAV_COMP_ID_ONBOARD_COMPUTER, the bridge (mavlink.md §1)


def open_tlog(path):
    """pymavlink's reader for `path`, chosen as mavlink_connection chooses it for a .tlog.

    mavlink_connection would run a file whose path contains "/bin/" or ends in ".elf" as a
    program, and would open a path with a ':' and no log suffix as a UDP address; such paths are
    handed to the plain tlog reader instead.
    """
    suffix = path.rsplit(".", 1)[-1].lower() if "." in os.path.basename(path) else ""
    risky = "/bin/" in path or path.endswith(".elf") or (":" in path and suffix not in
                                                           ("mavlink", "log", "raw", "tlog"))
    if not os.path.isfile(path):
        raise FileNotFoundError("no such file")
    if risky or path.lower().endswith((".bin", ".px4log", ".log")):
        return mavutil.mavlogfile(path)
    return mavutil.mavlink_connection(path)


def read_tlog(path, tail=None):
    """Yields (unix_s, message) for every record of the tlog, BAD_DATA included.

    If `tail` is a dict, tail["incomplete_bytes"] is set at the end to the bytes of a last record
    that was cut short (a log whose writer was killed mid-record).
    """
    conn = open_tlog(path)
    try:
        while True:
            msg = conn.recv_msg()
            if msg is None:
                break
            yield msg._timestamp, msg
        if tail is not None:
            tail["incomplete_bytes"] = conn.mav.buf_len()
    finally:
        conn.close()


def summarise(path, our_component=OUR_COMPONENT):
    counts = {"sent": {}, "received": {}}
    sources = {}
    first = last = None
    records = bad = backwards = 0
    previous = None
    tail = {}
    last_setpoint = last_gimbal = None
    trailing_zero_setpoints = 0
    for t, msg in read_tlog(path, tail):
        kind = msg.get_type()
        if kind == "BAD_DATA":
            bad += 1
            continue
        records += 1
        first = t if first is None else first
        last = t
        if previous is not None and t < previous:
            backwards += 1
        previous = t
        direction = "sent" if msg.get_srcComponent() == our_component else "received"
        if direction == "sent" and kind == "SET_POSITION_TARGET_LOCAL_NED":
            last_setpoint = {k: getattr(msg, k) for k in ("vx", "vy", "vz", "yaw_rate")}
            zero = all(v == 0.0 for v in last_setpoint.values())
            trailing_zero_setpoints = trailing_zero_setpoints + 1 if zero else 0
        if direction == "sent" and kind == "GIMBAL_MANAGER_SET_PITCHYAW":
            last_gimbal = {"pitch_rate": msg.pitch_rate, "yaw_rate": msg.yaw_rate}
        counts[direction][kind] = counts[direction].get(kind, 0) + 1
        source = f"{msg.get_srcSystem()}/{msg.get_srcComponent()}"
        sources.setdefault(source, {})
        sources[source][kind] = sources[source].get(kind, 0) + 1
    return {
        "file": path,
        "messages": records,
        "bad_data": bad,
        "first_time_unix": first,
        "last_time_unix": last,
        "duration_s": (last - first) if first is not None else None,
        "time_went_backwards": backwards,
        "incomplete_tail_bytes": tail.get("incomplete_bytes", 0),
        "our_component": our_component,
        "sent": dict(sorted(counts["sent"].items())),
        "received": dict(sorted(counts["received"].items())),
        "by_source": {k: dict(sorted(v.items())) for k, v in sorted(sources.items())},
        # What we last commanded: after a safe stop, zeros.
        "last_setpoint": last_setpoint,
        "trailing_zero_setpoints": trailing_zero_setpoints,
        "last_gimbal_rate": last_gimbal,
    }


def main(argv=None):
    p = argparse.ArgumentParser(description="Print a JSON summary of a .tlog read by pymavlink.")
    p.add_argument("file")
    p.add_argument("--our-component", type=int, default=OUR_COMPONENT,
                   help="source component id of the messages we sent (default 191)")
    args = p.parse_args(argv)
    try:
        summary = summarise(args.file, args.our_component)
    except OSError as e:
        print(f"check_tlog: {args.file}: {e}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    clean = summary["bad_data"] == 0 and summary["incomplete_tail_bytes"] == 0
    return 0 if summary["messages"] > 0 and clean else 1


if __name__ == "__main__":
    sys.exit(main())
