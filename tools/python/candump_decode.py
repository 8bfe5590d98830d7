#!/usr/bin/env python3
"""Decode the base's RPDO1 frames (controlword 0x6040 + target velocity 0x60FF) from a candump log.

Reads the log with python-can's standard candump reader (can.CanutilsLogReader), which is the point:
the logs that sang-drivers writes (drivers/src/can/candump.rs) are plain `candump -L` format.

RPDO1 of node n has COB-ID 0x200 + n and six data bytes: controlword u16 LE, target velocity i32 LE in
encoder increments per second at the motor shaft.

    python3 tools/python/candump_decode.py LOG [--nodes 1,2] [--json]

Prints one line per RPDO1 frame (JSON object per line with --json) and a summary line at the end.
"""

import argparse
import json
import struct
import sys

import can  # python-can==4.4.2


def decode(path, nodes):
    rows = []
    other = 0
    with can.CanutilsLogReader(path) as reader:
        for msg in reader:
            cob = msg.arbitration_id
            node = cob - 0x200
            if msg.is_extended_id or msg.is_error_frame or not (1 <= node <= 127) or (nodes and node not in nodes):
                other += 1
                continue
            if msg.is_remote_frame or len(msg.data) != 6:
                other += 1
                continue
            controlword, target = struct.unpack("<Hi", bytes(msg.data))
            rows.append(
                {
                    "t": round(msg.timestamp, 6),
                    "node": node,
                    "controlword": controlword,
                    "target_velocity": target,
                }
            )
    return rows, other


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("--nodes", default="", help="comma-separated node ids (default: all)")
    ap.add_argument("--json", action="store_true", help="one JSON object per frame")
    a = ap.parse_args(argv)
    nodes = {int(n) for n in a.nodes.split(",") if n.strip()}
    rows, other = decode(a.log, nodes)
    for r in rows:
        if a.json:
            print(json.dumps(r))
        else:
            print(f"{r['t']:.6f} node {r['node']} cw 0x{r['controlword']:04X} target {r['target_velocity']} inc/s")
    print(f"summary: {len(rows)} RPDO1 frames, {other} other frames")
    return 0


if __name__ == "__main__":
    sys.exit(main())
