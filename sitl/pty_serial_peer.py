#!/usr/bin/env python3
"""A serial link that vanishes: a test double of an autopilot on a pseudo-terminal.

It opens a pty pair, prints `{"device": SLAVE_PATH}` on stdout, sends an ArduCopter HEARTBEAT
(system 1, component 1) every 0.2 s on the master side for `--vanish-after` seconds, then closes
the master, which is what the bridge sees when a USB serial adapter is pulled: reads fail with
EIO. It answers nothing else; it is not an autopilot.
"""
import argparse
import json
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vanish-after", type=float, default=2.0, metavar="S")
    args = p.parse_args()
    master, slave = os.openpty()
    print(json.dumps({"device": os.ttyname(slave)}), flush=True)

    class Out:
        def write(self, data):
            os.write(master, data)

    mav = mavlink.MAVLink(Out(), srcSystem=1, srcComponent=1)
    end = time.monotonic() + args.vanish_after
    while time.monotonic() < end:
        mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                           mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mavlink.MAV_STATE_STANDBY)
        time.sleep(0.2)
    os.close(master)
    os.close(slave)
    return 0


if __name__ == "__main__":
    sys.exit(main())
