#!/usr/bin/env python3
"""A ground station (and a mocap relay) played by pymavlink, an independent MAVLink implementation,
against a running stack with the gcs-bridge (`voliro sim gcs-offboard --realtime --with gcs-bridge`).

  ground_station.py --listen PORT --bridge PORT --mode offboard|signed|mocap [--key HEX]

It listens for telemetry on udpin:127.0.0.1:<listen>, sends to the bridge at 127.0.0.1:<bridge>,
runs the mode's script, and prints one JSON object on its last stdout line with what it saw. The
Rust test (tests/tests/gcs.rs) checks it against the flight's ground_truth.csv. In mode `mocap`
it also relays the poses the test writes on stdin ("t_ms x y z qw qx qy qz" per line) as
ATT_POS_MOCAP from system 200.
"""

import argparse
import json
import math
import os
import socket
import sys
import threading
import time

os.environ["MAVLINK20"] = "1"
try:
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as mavlink2
except ImportError as e:
    print(json.dumps({"error": f"pymavlink is not importable: {e}"}), flush=True)
    sys.exit(3)

GCS_SYSTEM, GCS_COMPONENT = 255, 190
RELAY_SYSTEM = 200
VEHICLE = 1
# The heartbeat says PX4 (MAV_AUTOPILOT_PX4): custom_mode is PX4's (main mode in bits 16-23,
# sub mode in 24-31), the commander's phase as PX4's mode.
PHASES = {(4, 1): "Disarmed", (4, 4): "Mission", (4, 3): "Hold", (4, 6): "Land",
          (6, 0): "Offboard", (4, 2): "Takeoff", (4, 5): "Return"}


class Station:
    def __init__(self, listen, bridge, key):
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{listen}", source_system=GCS_SYSTEM,
            source_component=GCS_COMPONENT, dialect="common")
        self.bridge = ("127.0.0.1", bridge)
        self.key = key
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.lock = threading.Lock()
        self.counts = {}
        self.first = {}
        self.samples = []          # (time_boot_ms, x, y, z) from LOCAL_POSITION_NED
        self.attitudes = []        # (time_boot_ms, q1..q4)
        self.named = {}
        self.texts = []
        self.chunks = {}
        self.acks = []
        self.heartbeat = None
        self.position = None
        self.actuators = None
        self.landed_state = None
        self.autopilot_version = None
        self.timesync_answers = []
        self.ping_answers = []
        self.max_drop_rate = 0
        self.bad_data = 0
        self.stop = threading.Event()
        # Raw sends go out on the connection's own socket, so the bridge sees one peer.
        self.sock = self.conn.port
        threading.Thread(target=self.receive, daemon=True).start()

    def receive(self):
        while not self.stop.is_set():
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None:
                continue
            t = m.get_type()
            now = time.monotonic()
            with self.lock:
                if t == "BAD_DATA":
                    self.bad_data += 1
                    continue
                self.counts[t] = self.counts.get(t, 0) + 1
                self.first.setdefault(t, now)
                if t == "HEARTBEAT":
                    self.heartbeat = m
                elif t == "LOCAL_POSITION_NED":
                    self.position = m
                    self.samples.append((m.time_boot_ms, m.x, m.y, m.z))
                elif t == "ATTITUDE_QUATERNION":
                    self.attitudes.append((m.time_boot_ms, m.q1, m.q2, m.q3, m.q4))
                elif t == "NAMED_VALUE_INT":
                    self.named[m.name.rstrip("\x00")] = m.value
                elif t == "STATUSTEXT":
                    self.status_text(m)
                elif t == "COMMAND_ACK":
                    self.acks.append((m.command, m.result))
                elif t == "SYS_STATUS":
                    self.max_drop_rate = max(self.max_drop_rate, m.drop_rate_comm)
                elif t == "ACTUATOR_OUTPUT_STATUS":
                    self.actuators = list(m.actuator)
                elif t == "AUTOPILOT_VERSION":
                    self.autopilot_version = m
                elif t == "EXTENDED_SYS_STATE":
                    self.landed_state = m.landed_state
                elif t == "TIMESYNC" and m.tc1 != 0:
                    self.timesync_answers.append((m.tc1, m.ts1))
                elif t == "PING" and m.target_system == GCS_SYSTEM:
                    self.ping_answers.append(m.seq)

    def status_text(self, m):
        """MAVLink's long STATUSTEXT, reassembled as its spec says: id 0 is a whole text; chunks
        of one nonzero id come in chunk_seq order, and the one shorter than 50 bytes (it held a
        NUL) is the last. A missing chunk shows as "..."."""
        if m.id == 0:
            self.texts.append(m.text)
            return
        parts = self.chunks.setdefault(m.id, {})
        parts[m.chunk_seq] = m.text
        if len(m.text.encode()) < 50:
            del self.chunks[m.id]
            self.texts.append(
                "".join(parts.get(i, "...") for i in range(max(parts) + 1)))

    # Sending ---------------------------------------------------------------------------------

    def send(self, message, signed=True):
        """Encodes with pymavlink (signed when a key is set up, unless signed=False) and sends."""
        mav = self.conn.mav
        with self.lock:
            sign = mav.signing.sign_outgoing
            mav.signing.sign_outgoing = sign and signed
            data = message.pack(mav)
            mav.signing.sign_outgoing = sign
            mav.seq = (mav.seq + 1) % 256
        self.sock.sendto(data, self.bridge)

    def send_raw(self, data):
        self.sock.sendto(data, self.bridge)

    def setpoint(self, t_ms, position, q, signed=True):
        ignore_velocity_accel_yaw = 0b0000_1101_1111_1000
        self.send(mavlink2.MAVLink_set_position_target_local_ned_message(
            t_ms, VEHICLE, 1, mavlink2.MAV_FRAME_LOCAL_NED, ignore_velocity_accel_yaw,
            position[0], position[1], position[2], 0, 0, 0, 0, 0, 0, 0, 0), signed)
        ignore_rates_thrust = 0b0100_0111
        self.send(mavlink2.MAVLink_set_attitude_target_message(
            t_ms, VEHICLE, 1, ignore_rates_thrust, q, 0, 0, 0, 0), signed)

    def command(self, command, param1=0.0, signed=True, timeout_s=3.0, params=(0, 0, 0, 0, 0, 0),
                progress=None, as_int=False, confirmation=0):
        """The command's final COMMAND_ACK result (None: none within timeout_s). IN_PROGRESS
        acks are not final: they are counted in progress["in_progress"] if a dict is given.
        as_int sends it as COMMAND_INT (params 5 and 6 as integers)."""
        with self.lock:
            before = len(self.acks)
        if as_int:
            p = params
            message = mavlink2.MAVLink_command_int_message(
                VEHICLE, 1, mavlink2.MAV_FRAME_LOCAL_NED, command, 0, 0, param1, p[0], p[1], p[2],
                int(p[3]), int(p[4]), p[5])
        else:
            message = mavlink2.MAVLink_command_long_message(
                VEHICLE, 1, command, confirmation, param1, *params)
        self.send(message, signed)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                answers = [r for c, r in self.acks[before:] if c == command]
            final = [r for r in answers if r != mavlink2.MAV_RESULT_IN_PROGRESS]
            if progress is not None:
                progress["in_progress"] = len(answers) - len(final)
            if final:
                return final[0]
            time.sleep(0.02)
        return None

    def inject(self, unit, failure_type, instance, signed=True, timeout_s=6.0):
        """MAV_CMD_INJECT_FAILURE: (final result, number of IN_PROGRESS acks before it)."""
        progress = {}
        result = self.command(mavlink2.MAV_CMD_INJECT_FAILURE, float(unit), signed, timeout_s,
                              (float(failure_type), float(instance), 0, 0, 0, 0), progress)
        return result, progress.get("in_progress", 0)

    def named_after_next_report(self):
        """The NAMED_VALUE_INT counters of the next report (1 Hz) after now."""
        time.sleep(1.2)
        with self.lock:
            return dict(self.named)

    def rotor_speed(self, rotor):
        with self.lock:
            return self.actuators[rotor - 1] if self.actuators else None

    # Waiting ---------------------------------------------------------------------------------

    def wait(self, what, timeout_s, check):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if check():
                    return
            time.sleep(0.02)
        raise TimeoutError(f"{what} within {timeout_s} s")

    def phase(self):
        if self.heartbeat is None:
            return None
        mode = self.heartbeat.custom_mode
        return PHASES.get(((mode >> 16) & 0xFF, (mode >> 24) & 0xFF))

    def hovering(self):
        p = self.position
        return (self.heartbeat is not None and self.phase() == "Mission" and p is not None
                and p.z < -1.45 and abs(p.vz) < 0.05 and abs(p.vx) < 0.05)

    def stream(self, position, q, seconds, rate_hz=20.0, signed=True):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            with self.lock:
                t_ms = self.samples[-1][0] if self.samples else 0
            self.setpoint(t_ms, position, q, signed)
            time.sleep(1.0 / rate_hz)

    def rates(self, seconds):
        with self.lock:
            before = dict(self.counts)
        time.sleep(seconds)
        with self.lock:
            return {k: (v - before.get(k, 0)) / seconds for k, v in self.counts.items()}

    def last_time_ms(self):
        with self.lock:
            return self.samples[-1][0] if self.samples else 0


def roll_quaternion(deg):
    h = math.radians(deg) / 2
    return [math.cos(h), math.sin(h), 0.0, 0.0]


LEVEL = [1.0, 0.0, 0.0, 0.0]
FAILURE_UNIT_SENSOR_BARO, FAILURE_UNIT_SYSTEM_MOTOR = 3, 101
FAILURE_TYPE_OK, FAILURE_TYPE_OFF = 0, 1


def flood(gs, datagrams):
    """`datagrams` HEARTBEATs of the ground station's system as fast as this process sends them,
    from a socket of its own, then one datagram longer than the bridge reads; (sent, seconds)."""
    frame = mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(
            mavutil.mavlink.MAVLink(None, srcSystem=GCS_SYSTEM, srcComponent=GCS_COMPONENT))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = 0
    start = time.monotonic()
    for _ in range(datagrams):
        try:
            sock.sendto(frame, gs.bridge)
            sent += 1
        except BlockingIOError:
            pass
    seconds = time.monotonic() - start
    # Once the queue has drained (64 cycles of 16), an oversized one: dropped unread, counted.
    time.sleep(0.5)
    sock.sendto(frame * 60, gs.bridge)
    sock.close()
    return sent, seconds


def offboard(gs, out):
    gs.wait("a hover in the mission", 60, gs.hovering)
    out["rates_hz"] = gs.rates(3.0)
    with gs.lock:
        out["telemetry"] = gs.samples[-150:]
        out["attitude"] = gs.attitudes[-150:]
        start = (gs.position.x, gs.position.y, gs.position.z)
    # Refusals: a setpoint outside the fence, a NaN setpoint, a garbage datagram.
    t = gs.last_time_ms()
    gs.setpoint(t, (10.0, 0.0, -1.5), LEVEL)
    gs.setpoint(t + 1, (float("nan"), 0.0, -1.5), LEVEL)
    gs.send_raw(bytes([0xFD, 0x09, 0x00, 0x00, 0x07]) + b"not a MAVLink frame at all")
    out["disarm_in_air_ack"] = gs.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
    # PX4's modes, as MAVSDK and QGroundControl set them: a hold (AUTO.LOITER) by DO_SET_MODE,
    # and a mode this vehicle does not have refused, with its reason.
    with gs.lock:
        out["autopilot"] = gs.heartbeat.autopilot
        out["landed_state_hovering"] = gs.landed_state
    # QGroundControl's first request on connecting: AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE).
    out["autopilot_version_ack"] = gs.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, 148.0)
    gs.wait("AUTOPILOT_VERSION", 3.0, lambda: gs.autopilot_version is not None)
    with gs.lock:
        v = gs.autopilot_version
        out["capabilities"] = v.capabilities if v else None
    # TIMESYNC and PING requests, as QGroundControl and MAVProxy send them: each answered.
    gs.send(mavlink2.MAVLink_timesync_message(0, 123456789))
    gs.send(mavlink2.MAVLink_ping_message(int(time.time() * 1e6), 77, 0, 0))
    gs.wait("the TIMESYNC and PING answers", 3.0,
            lambda: gs.timesync_answers and gs.ping_answers)
    with gs.lock:
        out["timesync_answers"] = list(gs.timesync_answers)
        out["ping_answers"] = list(gs.ping_answers)
    out["hold_mode_ack"] = gs.command(mavlink2.MAV_CMD_DO_SET_MODE, 1.0, params=(4, 3, 0, 0, 0, 0))
    gs.wait("AUTO.LOITER after DO_SET_MODE", 3.0, lambda: gs.phase() == "Hold")
    # The same command resent (its ACK lost, confirmation 1): answered again, not carried out.
    out["hold_resent_ack"] = gs.command(mavlink2.MAV_CMD_DO_SET_MODE, 1.0,
                                        params=(4, 3, 0, 0, 0, 0), confirmation=1)
    out["manual_mode_ack"] = gs.command(mavlink2.MAV_CMD_DO_SET_MODE, 1.0, params=(1, 0, 0, 0, 0, 0))
    # Offboard needs a fresh setpoint: stream first, then switch, as MAVSDK's offboard.start()
    # does (DO_SET_MODE to OFFBOARD), here by COMMAND_INT.
    target = (start[0] + 1.0, start[1], start[2])
    q = roll_quaternion(30.0)
    streamer = threading.Thread(target=gs.stream, args=(target, q, 9.0))
    streamer.start()
    time.sleep(0.5)
    out["offboard_ack"] = gs.command(mavlink2.MAV_CMD_DO_SET_MODE, 1.0, params=(6, 0, 0, 0, 0, 0),
                                     as_int=True)
    out["offboard_from_ms"] = gs.last_time_ms()
    streamer.join()
    out["target"] = target
    out["target_q"] = q
    out["streamed_until_ms"] = gs.last_time_ms()
    with gs.lock:
        out["phase_while_streaming"] = gs.phase()
    # The stream stops: a hold.
    gs.wait("a hold after the stream stopped", 3.0, lambda: gs.phase() == "Hold")
    out["hold_after_ms"] = gs.last_time_ms()
    out["land_ack"] = gs.command(mavlink2.MAV_CMD_NAV_LAND)
    # A flood while it lands: dropped beyond the bridge's per-cycle budget and counted; a command
    # after it is still answered (a fault of a part the vehicle lacks: UNSUPPORTED).
    out["flood_sent"], out["flood_s"] = flood(gs, 30000)
    out["unsupported_ack"], _ = gs.inject(FAILURE_UNIT_SENSOR_BARO, FAILURE_TYPE_OFF, 0)
    # A command id our dialect does not define (a vendor's): answered, UNSUPPORTED, as
    # COMMAND_LONG and as COMMAND_INT.
    out["unknown_command_ack"] = gs.command(45000)
    out["unknown_command_int_ack"] = gs.command(45001, as_int=True)
    time.sleep(1.2)  # one NAMED_VALUE_INT period
    with gs.lock:
        out["named"] = dict(gs.named)
        out["texts"] = list(gs.texts)
        out["max_drop_rate_comm"] = gs.max_drop_rate


def signed(gs, out):
    gs.wait("a hover in the mission", 60, gs.hovering)
    with gs.lock:
        start = (gs.position.x, gs.position.y, gs.position.z)
    out["start"] = start
    target = (start[0] + 1.0, start[1], start[2])
    streamer = threading.Thread(target=gs.stream, args=(target, LEVEL, 4.0),
                                kwargs={"signed": False})
    out["unsigned_from_ms"] = gs.last_time_ms()
    streamer.start()
    time.sleep(0.5)
    out["unsigned_offboard_ack"] = gs.command(mavlink2.MAV_CMD_NAV_GUIDED_ENABLE, 1.0,
                                              signed=False, timeout_s=1.5)
    streamer.join()
    out["unsigned_until_ms"] = gs.last_time_ms()
    with gs.lock:
        out["phase_after_unsigned"] = gs.phase()
    inject_failure(gs, out)
    out["signed_land_ack"] = gs.command(mavlink2.MAV_CMD_NAV_LAND)
    time.sleep(1.2)
    with gs.lock:
        out["named"] = dict(gs.named)


def inject_failure(gs, out):
    """MAV_CMD_INJECT_FAILURE in the hover (the bridge's inject_failure = true): rotor 3 off,
    unsigned (refused, counted, no effect) then signed (in effect, the rotor stops), then OK; a
    unit the vehicle lacks (unsupported) and a rotor it lacks (denied)."""
    rotor = 3
    before = gs.named_after_next_report()
    out["unsigned_inject_ack"], _ = gs.inject(FAILURE_UNIT_SYSTEM_MOTOR, FAILURE_TYPE_OFF, rotor,
                                              signed=False, timeout_s=1.5)
    after = gs.named_after_next_report()
    out["unsigned_inject_counted"] = after.get("unsigned", 0) - before.get("unsigned", 0)
    out["rotor_speed_before_rad_s"] = gs.rotor_speed(rotor)
    out["inject_ack"], out["inject_in_progress"] = gs.inject(
        FAILURE_UNIT_SYSTEM_MOTOR, FAILURE_TYPE_OFF, rotor)
    # Its effect: the rotor's measured speed (ACTUATOR_OUTPUT_STATUS) decays with the motor's
    # time constant; the lowest seen over 1.5 s.
    lowest = None
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        w = gs.rotor_speed(rotor)
        if w is not None:
            lowest = w if lowest is None else min(lowest, w)
        time.sleep(0.05)
    out["rotor_speed_lowest_rad_s"] = lowest
    out["inject_end_ack"], _ = gs.inject(FAILURE_UNIT_SYSTEM_MOTOR, FAILURE_TYPE_OK, rotor)
    out["inject_end_again_ack"], _ = gs.inject(FAILURE_UNIT_SYSTEM_MOTOR, FAILURE_TYPE_OK, rotor)
    out["inject_unsupported_ack"], _ = gs.inject(FAILURE_UNIT_SENSOR_BARO, FAILURE_TYPE_OFF, 0)
    out["inject_denied_ack"], _ = gs.inject(FAILURE_UNIT_SYSTEM_MOTOR, FAILURE_TYPE_OFF, 7)
    with gs.lock:
        out["inject_texts"] = [t for t in gs.texts if t.startswith("inject")]


def mocap(gs, out):
    """Relays the poses on stdin as ATT_POS_MOCAP until stdin closes; lands once hovering."""
    relay = mavutil.mavlink.MAVLink(None, srcSystem=RELAY_SYSTEM, srcComponent=1)
    sent = 0
    landed = False
    settled_at = None
    for line in sys.stdin:
        parts = line.split()
        if len(parts) != 8:
            continue
        t_ms, x, y, z, qw, qx, qy, qz = (float(v) for v in parts)
        msg = mavlink2.MAVLink_att_pos_mocap_message(int(t_ms * 1000), [qw, qx, qy, qz], x, y, z)
        gs.send_raw(msg.pack(relay))
        relay.seq = (relay.seq + 1) % 256
        sent += 1
        if not landed:
            with gs.lock:
                hovering = gs.hovering()
            if hovering and settled_at is None:
                settled_at = time.monotonic()
            # Hover on the relay's poses for 3 s (past the scenario's scored window), then land.
            if settled_at is not None and time.monotonic() - settled_at > 3.0:
                out["hover_ms"] = gs.last_time_ms()
                landed = True
                out["land_ack"] = gs.command(mavlink2.MAV_CMD_NAV_LAND, timeout_s=0.5)
    out["relayed"] = sent
    with gs.lock:
        out["named"] = dict(gs.named)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--listen", type=int, required=True)
    parser.add_argument("--bridge", type=int, required=True)
    parser.add_argument("--mode", choices=["offboard", "signed", "mocap"], required=True)
    parser.add_argument("--key", default=None)
    args = parser.parse_args()
    key = bytes.fromhex(args.key) if args.key else None
    gs = Station(args.listen, args.bridge, key)
    # pymavlink's udpin answers the last sender; the test's first datagram tells the bridge
    # nothing it needs, but a heartbeat is what a ground station sends.
    gs.send(mavlink2.MAVLink_heartbeat_message(
        mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    out = {"mode": args.mode}
    try:
        {"offboard": offboard, "signed": signed, "mocap": mocap}[args.mode](gs, out)
    except Exception as e:  # reported to the Rust test, which fails with it
        out["error"] = f"{type(e).__name__}: {e}"
    gs.stop.set()
    with gs.lock:
        out["bad_data"] = gs.bad_data
        out["counts"] = dict(gs.counts)
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
