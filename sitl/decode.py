#!/usr/bin/env python3
"""Decode a file of raw MAVLink frames with pymavlink and print one JSON object per message.

The message-level tests write what the bridge sends into a file and read this script's output,
so our encoder is checked by an implementation that shares no code with it. NaN and infinities
are printed as the strings "NaN", "inf" and "-inf", which JSON cannot carry as numbers.
"""
import json
import math
import sys

from pymavlink.dialects.v20 import ardupilotmega as mavlink


def plain(value):
    if isinstance(value, float) and not math.isfinite(value):
        return "NaN" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, bytes):
        return list(value)
    return value


def main(path):
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = False
    with open(path, "rb") as f:
        data = f.read()
    messages = parser.parse_buffer(data) or []
    for m in messages:
        fields = {k: plain(v) for k, v in m.to_dict().items()}
        fields["_src_system"] = m.get_srcSystem()
        fields["_src_component"] = m.get_srcComponent()
        fields["_seq"] = m.get_seq()
        print(json.dumps(fields))
    if parser.total_receive_errors:
        print(f"{parser.total_receive_errors} frames failed to decode", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main(sys.argv[1])
