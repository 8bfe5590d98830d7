#!/usr/bin/env python3
"""An independent CANopen peer for the project's bus: python `canopen` over python-can's
`socketcand` interface, connected to the Rust socketcand server on loopback
(drivers/src/can/bus_socketcand.rs). Used by drivers/tests/can_interop.rs.

Modes:
  drive   one `canopen.LocalNode` per node id, built from the simulated drive's EDS, plays a
          CiA 402 drive: its NMT and SDO are canopen's own (SdoServer, NmtSlave); the state
          machine follows the controlword it receives by RPDO, its TPDOs answer SYNC as their
          communication and mapping parameters (written by the master over SDO) say. It records
          every SDO write and every RPDO it takes over and writes them to --report.
  master  `canopen.BaseNode402` (a RemoteNode) configures the project's simulated drive over SDO
          (heartbeat, RPDO1/TPDO1/TPDO2 with canopen's own PdoMap.save(), mode of operation),
          provokes two aborts, starts it, takes it to Operation Enabled with canopen's CiA 402
          transition table, runs it at a target velocity and quick-stops it; writes --report.
  od      prints canopen's object dictionary of --eds (node id --node) as JSON lines.

Lockstep, no wall-clock thresholds: a frame 0x7F0 is a barrier (one 100 ms cycle of the test's
simulated time); the side that receives it answers 0x7F1 once everything it was sent before has
been handled (python-can's notifier and the Rust harness both handle frames in order). 0x7F2
tells the drive peer to write its report and leave. Timeouts below only bound a broken run.
"""

import argparse
import json
import struct
import sys
import threading

import can  # noqa: F401  (python-can: the socketcand interface)
import canopen
from canopen.profiles.p402 import BaseNode402, State402

BARRIER, ECHO, DONE = 0x7F0, 0x7F1, 0x7F2
FAIL_AFTER_S = 30.0  # bounds a broken run only

HB_STATE = {"INITIALISING": 0x00, "PRE-OPERATIONAL": 0x7F, "OPERATIONAL": 0x05, "STOPPED": 0x04}
SW = {
    "SWITCH ON DISABLED": 0x0040,
    "READY TO SWITCH ON": 0x0021,
    "SWITCHED ON": 0x0023,
    "OPERATION ENABLED": 0x0027,
    "QUICK STOP ACTIVE": 0x0007,
    "FAULT": 0x0008,
}


def connect(port):
    net = canopen.Network()
    net.connect(interface="socketcand", channel="can0", host="127.0.0.1", port=port)
    return net


class Drive:
    """A CiA 402 drive around a canopen LocalNode (profile velocity mode, instant velocity loop)."""

    def __init__(self, net, node_id, eds):
        self.net = net
        self.id = node_id
        self.node = canopen.LocalNode(node_id, eds)
        # canopen's NmtSlave starts a wall-clock heartbeat thread when 0x1017 is written; this
        # peer's clock is the test's (one barrier = 100 ms), so it beats on barriers instead.
        self.node._write_callbacks.remove(self.node.nmt.on_write)
        self.node.add_write_callback(self.on_write)
        net.add_node(self.node)
        net.subscribe(0, self.on_nmt)
        net.subscribe(0x80, self.on_sync)
        net.subscribe(0x200 + node_id, self.on_rpdo)
        self.internal = False
        self.nmt = "INITIALISING"
        self.state = "SWITCH ON DISABLED"
        self.last_cw = 0
        self.velocity = 0
        self.position = 0
        self.pending = None
        self.writes = []
        self.rpdos = []
        self.resets = 0
        self.beats = 0

    def u(self, index, sub):
        return int.from_bytes(self.node.get_data(index, sub), "little")

    def on_write(self, index, subindex, od, data):
        if not self.internal:  # an SDO download, not the drive's own process data
            self.writes.append([index, subindex, data.hex()])

    def put(self, index, sub, data):
        self.internal = True
        try:
            self.node.set_data(index, sub, data)
        finally:
            self.internal = False

    def boot(self):
        self.node.data_store.clear()  # back to the EDS defaults (reset communication)
        self.nmt = "PRE-OPERATIONAL"
        self.net.send_message(0x700 + self.id, [0])

    def on_nmt(self, can_id, data, ts):
        cmd, target = data[0], data[1]
        if target not in (0, self.id):
            return
        if cmd == 0x01:
            self.nmt = "OPERATIONAL"
        elif cmd == 0x02:
            self.nmt = "STOPPED"
        elif cmd == 0x80:
            self.nmt = "PRE-OPERATIONAL"
        elif cmd in (0x81, 0x82):
            self.resets += 1
            self.boot()

    def pdo(self, comm, mapping):
        cob = self.u(comm, 1)
        entries = [self.u(mapping, s) for s in range(1, self.u(mapping, 0) + 1)]
        return cob & 0x80000000 == 0, cob & 0x7FF, self.u(comm, 2), entries

    def on_rpdo(self, can_id, data, ts):
        valid, cob, ttype, entries = self.pdo(0x1400, 0x1600)
        if self.nmt != "OPERATIONAL" or not valid or cob != can_id:
            return
        self.rpdos.append(bytes(data).hex())
        if ttype <= 240:
            self.pending = (bytes(data), entries)
        else:
            self.apply(bytes(data), entries)

    def apply(self, data, entries):
        at = 0
        for e in entries:
            index, sub, n = e >> 16, (e >> 8) & 0xFF, (e & 0xFF) // 8
            self.put(index, sub, data[at:at + n])
            at += n
        cw = self.u(0x6040, 0)
        self.transition(cw)
        self.last_cw = cw

    def transition(self, cw):
        s = self.state
        if s == "FAULT":
            if cw & 0x80 and not self.last_cw & 0x80:
                self.state = "SWITCH ON DISABLED"
            return
        if cw & 0x02 == 0:  # disable voltage
            self.state = "SWITCH ON DISABLED"
        elif cw & 0x04 == 0:  # quick stop
            self.state = "QUICK STOP ACTIVE" if s == "OPERATION ENABLED" else "SWITCH ON DISABLED"
        elif cw & 0x0F == 0x06:  # shutdown
            if s in ("SWITCH ON DISABLED", "SWITCHED ON", "OPERATION ENABLED"):
                self.state = "READY TO SWITCH ON"
        elif cw & 0x0F == 0x07:  # switch on
            if s in ("READY TO SWITCH ON", "OPERATION ENABLED"):
                self.state = "SWITCHED ON"
        elif cw & 0x0F == 0x0F:  # enable operation
            if s == "READY TO SWITCH ON":
                self.state = "SWITCHED ON"
            elif s in ("SWITCHED ON", "QUICK STOP ACTIVE"):
                self.state = "OPERATION ENABLED"

    def on_sync(self, can_id, data, ts):
        if self.nmt != "OPERATIONAL":
            return
        if self.pending is not None:
            self.apply(*self.pending)
            self.pending = None
        mode = struct.unpack("<b", self.node.get_data(0x6060, 0))[0]
        target = struct.unpack("<i", self.node.get_data(0x60FF, 0))[0]
        self.velocity = target if self.state == "OPERATION ENABLED" and mode == 3 else 0
        self.position = (self.position + self.velocity // 10) & 0xFFFFFFFF
        sw = SW[self.state] | 0x0200 | (0x0400 if self.velocity == target else 0)
        self.put(0x6041, 0, struct.pack("<H", sw))
        self.put(0x606C, 0, struct.pack("<i", self.velocity))
        self.put(0x6064, 0, struct.pack("<I", self.position))
        self.put(0x6061, 0, struct.pack("<b", mode))
        for n in range(2):
            valid, cob, ttype, entries = self.pdo(0x1800 + n, 0x1A00 + n)
            if not valid or ttype > 240:
                continue
            payload = b"".join(self.node.get_data(e >> 16, (e >> 8) & 0xFF) for e in entries)
            self.net.send_message(cob, payload)

    def on_barrier(self):
        period = self.u(0x1017, 0)
        if period and self.nmt != "INITIALISING":
            self.beats += 1
            self.net.send_message(0x700 + self.id, [HB_STATE[self.nmt]])

    def report(self):
        return {"nmt": self.nmt, "state": self.state, "writes": self.writes, "rpdos": self.rpdos,
                "resets": self.resets, "heartbeats": self.beats, "velocity": self.velocity}


def run_drive(args):
    net = connect(args.port)
    drives = [Drive(net, int(n), args.eds) for n in args.nodes.split(",")]
    done = threading.Event()

    def barrier(can_id, data, ts):
        for d in drives:
            d.on_barrier()
        net.send_message(ECHO, [])

    net.subscribe(BARRIER, barrier)
    net.subscribe(DONE, lambda *a: done.set())
    for d in drives:
        d.boot()  # power-on boot-up message
    net.send_message(ECHO, [])  # ready: every subscription is in place
    ok = done.wait(FAIL_AFTER_S * 4)
    with open(args.report, "w") as f:
        json.dump({str(d.id): d.report() for d in drives}, f)
    net.disconnect()
    return 0 if ok else 1


def run_master(args):
    net = connect(args.port)
    echo = threading.Event()
    net.subscribe(ECHO, lambda *a: echo.set())
    node = BaseNode402(args.node, args.eds)
    net.add_node(node)
    node.sdo.RESPONSE_TIMEOUT = FAIL_AFTER_S
    report = {"cycles": []}

    def cycle():
        echo.clear()
        net.send_message(BARRIER, [])
        if not echo.wait(FAIL_AFTER_S):
            raise RuntimeError("no barrier echo")

    node.nmt.send_command(0x82)  # reset communication
    cycle()
    report["nmt_after_reset"] = node.nmt.state
    report["device_type"] = node.sdo[0x1000].raw
    report["vendor_id"] = node.sdo[0x1018][1].raw
    report["product_code"] = node.sdo[0x1018][2].raw
    report["device_name"] = node.sdo[0x1008].raw  # 20 bytes: a segmented upload
    node.sdo[0x1017].raw = 20
    aborts = {}
    for what, obj, value in (("mode 1", node.sdo[0x6060], 1), ("statusword", node.sdo[0x6041], 0)):
        try:
            obj.raw = value
            aborts[what] = None
        except canopen.SdoAbortedError as e:
            aborts[what] = e.code
    node.tpdo.read()
    node.rpdo.read()
    report["defaults"] = {"rpdo1": [hex(v.index) for v in node.rpdo[1].map], "tpdo1_enabled": node.tpdo[1].enabled,
                          "tpdo1_trans_type": node.tpdo[1].trans_type, "tpdo2_enabled": node.tpdo[2].enabled}
    try:  # TPDO1 is valid out of the box: its mapping may not change (CiA 301)
        node.sdo[0x1A00][1].raw = 0x60640020
        aborts["mapping while valid"] = None
    except canopen.SdoAbortedError as e:
        aborts["mapping while valid"] = e.code
    report["aborts"] = aborts
    rpdo, tpdo1, tpdo2 = node.rpdo[1], node.tpdo[1], node.tpdo[2]
    rpdo.clear()
    rpdo.add_variable(0x6040)
    rpdo.add_variable(0x60FF)
    rpdo.trans_type = 1
    rpdo.enabled = True
    tpdo1.clear()
    tpdo1.add_variable(0x6041)
    tpdo1.add_variable(0x606C)
    tpdo1.trans_type = 1
    tpdo1.enabled = True
    tpdo2.clear()
    tpdo2.add_variable(0x6064)
    tpdo2.trans_type = 1
    tpdo2.enabled = True
    node.rpdo.save()
    node.tpdo.save()
    node.sdo[0x6060].raw = 3
    node.setup_402_state_machine()  # canopen reads the PDO configuration back over SDO
    report["read_back"] = {"rpdo1": [hex(v.index) for v in node.rpdo[1].map],
                           "tpdo1": [hex(v.index) for v in node.tpdo[1].map],
                           "tpdo2": [hex(v.index) for v in node.tpdo[2].map], "mode": node.sdo[0x6060].raw}
    node.nmt.state = "OPERATIONAL"

    def step(cw, target):
        rpdo["Controlword"].raw = cw
        rpdo["Target velocity"].raw = target
        rpdo.transmit()
        net.sync.transmit()
        cycle()
        row = {"cw": cw, "target": target, "state": node.state, "statusword": node.statusword,
               "velocity": tpdo1["Velocity actual value"].raw, "position": tpdo2["Position actual value"].raw,
               "nmt": node.nmt.state}
        report["cycles"].append(row)
        return row

    for _ in range(10):  # canopen's CiA 402 transitions towards Operation Enabled
        state = node.state
        if state == "OPERATION ENABLED":
            break
        nxt = node._next_state("OPERATION ENABLED")
        step(State402.TRANSITIONTABLE[(state, nxt)], 0)
    report["enabled"] = node.state
    for _ in range(8):
        step(0x0F, args.target)
    for _ in range(6):
        step(0x02, 0)  # quick stop
    json.dump(report, open(args.report, "w"))
    net.disconnect()
    return 0


def run_od(args):
    od = canopen.import_od(args.eds, node_id=args.node)
    for obj in od.values():
        members = [obj] if isinstance(obj, canopen.objectdictionary.ODVariable) else list(obj.values())
        for v in members:
            print(json.dumps({"index": v.index, "sub": v.subindex, "name": v.name, "data_type": v.data_type,
                              "access": v.access_type, "pdo": bool(v.pdo_mappable), "default": v.default}))
    return 0


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mode", choices=["drive", "master", "od"])
    p.add_argument("--port", type=int)
    p.add_argument("--eds", required=True)
    p.add_argument("--nodes", default="1,2")
    p.add_argument("--node", type=int, default=1)
    p.add_argument("--target", type=int, default=50000)
    p.add_argument("--report")
    a = p.parse_args()
    return {"drive": run_drive, "master": run_master, "od": run_od}[a.mode](a)


if __name__ == "__main__":
    sys.exit(main())
