#!/usr/bin/env python3
"""A PX4-like flight controller played by pymavlink, an independent MAVLink implementation.

It listens on udpin:127.0.0.1:<free port> and is driven by the Rust integration test
(pymavlink_fc.rs) one JSON request per stdin line, one JSON answer per stdout line:

  {"cmd": "wait_bridge", "timeout_s": T}        until the bridge's first frame has arrived
  {"cmd": "heartbeat", "armed": B, "rate_hz": R} stream HEARTBEAT (rate 0 stops it)
  {"cmd": "clock", "drift_ppm": D}              from now on the FC's crystal runs D ppm fast
  {"cmd": "imu", "count": N, "period_us": P, "seed": K}
                                                 stream N HIGHRES_IMU samples stamped on the FC's
                                                 clock, answer what was sent and when (mono_ns),
                                                 and how many TIMESYNC answers had gone out before
                                                 each (timesync_answers_before)
  {"cmd": "garbage", "seed": K}                  send malformed and foreign frames, then one valid
                                                 HIGHRES_IMU, answer how many frames must be dropped
  {"cmd": "timesync"}                            the TIMESYNC traffic: the bridge's requests as
                                                 received, and its answers to the FC's requests
  {"cmd": "esc_status", "time_usec": U, "rpm": [8 ints]}
                                                 one ESC_STATUS per four ESCs (index 0 and 4), as
                                                 PX4's streams/ESC_STATUS.hpp sends them
  {"cmd": "actuators", "since": I}               SET_ACTUATOR_CONTROL_TARGET frames received from
                                                 index I on, and what else the bridge sent
  {"cmd": "quit"}

Everything the bridge sends is decoded by pymavlink: a frame it cannot decode is counted
in "bad_data" and the Rust test requires that to stay zero.

The FC's clock is PX4's boot clock (hrt_absolute_time, whole µs): it started FC_BOOT_NS before
this script and runs (1 + drift) times as fast as CLOCK_MONOTONIC, which is the stack clock the
bridge stamps with (Python's time.monotonic_ns reads the same clock). TIMESYNC is played as
PX4's mavlink_timesync.cpp does: a request (tc1 == 0) is answered at once with tc1 = the FC's
clock in ns and ts1 echoed; the FC sends requests of its own at 10 Hz (tc1 = 0, ts1 = its clock
in ns) and records the bridge's answers with the CLOCK_MONOTONIC instants they were sent and
received, so that the test can check the answers' tc1 lies between them (ns, the stack clock).
"""

import json
import os
import random
import struct
import sys
import threading
import time

os.environ["MAVLINK20"] = "1"
try:
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as mavlink2
    from pymavlink.generator import mavcrc
except ImportError as e:  # the Rust test turns this into a failure with the install hint
    print(json.dumps({"event": "error", "error": f"pymavlink is not importable: {e}"}), flush=True)
    sys.exit(3)

FC_SYSTEM, FC_COMPONENT = 1, 1
STX = 0xFD
ALL_IMU_FIELDS = 0x3F
FC_BOOT_NS = 42_000_000_000


def f32(x):
    """The float32 nearest to x, as the Python float the wire value decodes to."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


class Fc:
    def __init__(self):
        self.conn = mavutil.mavlink_connection(
            "udpin:127.0.0.1:0", source_system=FC_SYSTEM, source_component=FC_COMPONENT, dialect="common"
        )
        self.port = self.conn.port.getsockname()[1]
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.heartbeat = {"armed": False, "rate_hz": 0.0}
        self.actuators = []
        self.bridge_heartbeats = []
        self.bad_data = 0
        self.other = {}
        self.first_frame = threading.Event()
        # The crystal: fc = base_fc + (mono - base_mono) * (1 + drift).
        self.clock_base = (time.monotonic_ns(), FC_BOOT_NS)
        self.drift = 0.0
        self.bridge_requests = []  # {"ts1", "tc1", "received_mono_ns", "target"}
        self.own_requests = {}  # FC ts1 -> CLOCK_MONOTONIC when sent
        self.bridge_answers = []  # {"tc1", "ts1", "sent_mono_ns", "received_mono_ns", "target"}
        # TIMESYNC answers sent so far, counted under the lock with the send on the one socket:
        # each IMU sample records it, so that the test knows how many answers reached the bridge
        # between two samples (its clock estimate changes only with an answer).
        self.timesync_answers_sent = 0
        threading.Thread(target=self.receive, daemon=True).start()
        threading.Thread(target=self.beat, daemon=True).start()
        threading.Thread(target=self.timesync_requests, daemon=True).start()

    def fc_ns(self, mono_ns=None):
        """The FC's clock, ns, in whole µs as PX4's hrt_absolute_time() * 1000."""
        mono_ns = time.monotonic_ns() if mono_ns is None else mono_ns
        base_mono, base_fc = self.clock_base
        exact = base_fc + (mono_ns - base_mono) * (1.0 + self.drift)
        return int(exact // 1000) * 1000

    def set_drift(self, drift_ppm):
        now = time.monotonic_ns()
        with self.lock:
            self.clock_base = (now, self.fc_ns(now))
            self.drift = drift_ppm * 1e-6

    def timesync_requests(self):
        while not self.stop.is_set():
            if self.first_frame.is_set():
                with self.lock:
                    mono = time.monotonic_ns()
                    ts1 = self.fc_ns(mono)
                    self.own_requests[ts1] = mono
                    self.conn.mav.send(self.conn.mav.timesync_encode(0, ts1))
            time.sleep(0.1)

    def send(self, message):
        with self.lock:
            self.conn.mav.send(message)

    def write(self, data):
        with self.lock:
            self.conn.write(data)

    def receive(self):
        while not self.stop.is_set():
            m = self.conn.recv_msg()
            if m is None:
                self.conn.select(0.02)
                continue
            kind = m.get_type()
            with self.lock:
                if kind == "BAD_DATA":
                    self.bad_data += 1
                    continue
                self.first_frame.set()
                source = [m.get_srcSystem(), m.get_srcComponent()]
                if kind == "SET_ACTUATOR_CONTROL_TARGET":
                    self.actuators.append(
                        {
                            "time_usec": m.time_usec,
                            "controls": list(m.controls),
                            "group": m.group_mlx,
                            "target": [m.target_system, m.target_component],
                            "source": source,
                        }
                    )
                elif kind == "TIMESYNC":
                    now = time.monotonic_ns()
                    # pymavlink 2.4.50 knows no target fields: the extension bytes are not read.
                    target = [getattr(m, "target_system", None), getattr(m, "target_component", None)]
                    if m.tc1 == 0:
                        # PX4: answer at once, tc1 = own clock in ns, ts1 echoed. (pymavlink
                        # 2.4.50's TIMESYNC has no target fields: the answer is broadcast, as
                        # PX4 v1.13's was.)
                        self.conn.mav.send(self.conn.mav.timesync_encode(self.fc_ns(now), m.ts1))
                        self.timesync_answers_sent += 1
                        self.bridge_requests.append(
                            {"ts1": m.ts1, "tc1": m.tc1, "received_mono_ns": now, "target": target}
                        )
                    else:
                        self.bridge_answers.append(
                            {
                                "tc1": m.tc1,
                                "ts1": m.ts1,
                                "sent_mono_ns": self.own_requests.get(m.ts1),
                                "received_mono_ns": now,
                                "target": target,
                            }
                        )
                elif kind == "HEARTBEAT":
                    self.bridge_heartbeats.append(
                        {"type": m.type, "autopilot": m.autopilot, "source": source}
                    )
                else:
                    self.other[kind] = self.other.get(kind, 0) + 1

    def beat(self):
        while not self.stop.is_set():
            with self.lock:
                armed, rate = self.heartbeat["armed"], self.heartbeat["rate_hz"]
            if rate > 0 and self.first_frame.is_set():
                base_mode = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                if armed:
                    base_mode |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
                self.send(
                    self.conn.mav.heartbeat_encode(
                        mavlink2.MAV_TYPE_HEXAROTOR,
                        mavlink2.MAV_AUTOPILOT_PX4,
                        base_mode,
                        0,
                        mavlink2.MAV_STATE_ACTIVE,
                    )
                )
                time.sleep(1.0 / rate)
            else:
                time.sleep(0.01)

    @staticmethod
    def imu_message(time_usec, acc, gyro, id=0):
        return mavlink2.MAVLink_highres_imu_message(
            time_usec, acc[0], acc[1], acc[2], gyro[0], gyro[1], gyro[2],
            0.2, 0.0, 0.4, 101325.0, 0.0, 10.0, 21.5, ALL_IMU_FIELDS, id,
        )

    def esc_status_frame(self, index, time_usec, rpm):
        """ESC_STATUS (291), framed here: pymavlink 2.4.50's common dialect no longer has it.
        The payload, the CRC_EXTRA and the framing follow the MAVLink definition and mavgen's
        rules, computed with pymavlink's CRC, independently of the Rust crate."""
        fields = [("uint64_t", "time_usec", 0), ("int32_t", "rpm", 4), ("float", "voltage", 4),
                  ("float", "current", 4), ("uint8_t", "index", 0)]  # wire order: by size
        crc = mavcrc.x25crc("ESC_STATUS ")
        for kind, name, length in fields:
            crc.accumulate(kind + " ")
            crc.accumulate(name + " ")
            if length:
                crc.accumulate(bytes([length]))
        crc_extra = (crc.crc & 0xFF) ^ (crc.crc >> 8)
        payload = struct.pack("<Q4i4f4fB", time_usec, *rpm, *([24.0] * 4), *([2.5] * 4), index)
        # MAVLink 2 drops trailing zero bytes of the payload (at least one byte stays).
        payload = payload.rstrip(b"\0") or b"\0"
        with self.lock:
            seq = self.conn.mav.seq
            self.conn.mav.seq = (seq + 1) % 256
        header = bytes([STX, len(payload), 0, 0, seq, FC_SYSTEM, FC_COMPONENT]) + (291).to_bytes(3, "little")
        crc = mavcrc.x25crc(header[1:] + payload)
        crc.accumulate(bytes([crc_extra]))
        return header + payload + struct.pack("<H", crc.crc)

    def handle(self, request):
        cmd = request["cmd"]
        if cmd == "wait_bridge":
            return {"ok": self.first_frame.wait(request.get("timeout_s", 20.0))}
        if cmd == "heartbeat":
            with self.lock:
                self.heartbeat = {"armed": bool(request["armed"]), "rate_hz": float(request["rate_hz"])}
            return {"ok": True}
        if cmd == "clock":
            self.set_drift(float(request["drift_ppm"]))
            return {"ok": True}
        if cmd == "timesync":
            with self.lock:
                return {
                    "ok": True,
                    "requests": list(self.bridge_requests),
                    "answers": list(self.bridge_answers),
                    "bad_data": self.bad_data,
                }
        if cmd == "imu":
            rng = random.Random(request.get("seed", 0))
            sent = []
            for k in range(request["count"]):
                mono_ns = time.monotonic_ns()
                # Level and near rest, body FRD: specific force about (0, 0, -g).
                acc = [f32(rng.uniform(-0.5, 0.5)), f32(rng.uniform(-0.5, 0.5)), f32(-9.80665 + rng.uniform(-0.2, 0.2))]
                gyro = [f32(rng.uniform(-0.1, 0.1)) for _ in range(3)]
                with self.lock:
                    time_usec = self.fc_ns(mono_ns) // 1000
                    self.conn.mav.send(self.imu_message(time_usec, acc, gyro))
                    answers = self.timesync_answers_sent
                sent.append(
                    {"time_usec": time_usec, "mono_ns": mono_ns, "acc": acc, "gyro": gyro, "timesync_answers_before": answers}
                )
                time.sleep(request["period_us"] * 1e-6)
            return {"ok": True, "sent": sent}
        if cmd == "esc_status":
            rpm = [int(r) for r in request["rpm"]]
            for index in (0, 4):
                self.write(self.esc_status_frame(index, request["time_usec"], rpm[index:index + 4]))
            return {"ok": True}
        if cmd == "garbage":
            mono_ns = time.monotonic_ns()
            with self.lock:
                marker_usec = self.fc_ns(mono_ns) // 1000
            return self.garbage(request["seed"], marker_usec, mono_ns)
        if cmd == "actuators":
            with self.lock:
                return {
                    "ok": True,
                    "total": len(self.actuators),
                    "frames": self.actuators[request.get("since", 0):],
                    "bridge_heartbeats": list(self.bridge_heartbeats),
                    "bad_data": self.bad_data,
                    "other": dict(self.other),
                }
        if cmd == "quit":
            self.stop.set()
            return {"ok": True}
        return {"ok": False, "error": f"unknown command {cmd}"}

    def garbage(self, seed, marker_usec, marker_mono_ns):
        """Malformed and foreign frames around a valid one. Every piece is built so that a start
        marker 0xFD appears only where a frame candidate is meant to begin: then the bridge
        must drop exactly `expected_dropped` frames, no more, no fewer."""
        rng = random.Random(seed)

        def packed(message, system, component, corrupt=None):
            for seq in range(256):
                mav = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
                mav.seq = seq
                frame = bytearray(message.pack(mav))
                if corrupt:
                    corrupt(frame)
                if frame.count(STX) == 1 and frame[0] == STX:
                    return bytes(frame)
            raise RuntimeError("no sequence number gives a frame free of stray start markers")

        def noise(n):
            return bytes(rng.choice([b for b in range(256) if b != STX]) for _ in range(n))

        def flip_payload_byte(frame):
            frame[12] ^= 0x01

        def unsupported_flag(frame):
            frame[2] = 0x80

        disarm = self.conn.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_HEXAROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, mavlink2.MAV_STATE_ACTIVE
        )
        imu = self.imu_message(marker_usec - 1, [0.0, 0.0, -9.8], [0.0, 0.0, 0.0])
        crc_broken = packed(imu, FC_SYSTEM, FC_COMPONENT, flip_payload_byte)
        flagged = packed(disarm, FC_SYSTEM, FC_COMPONENT, unsupported_flag)
        foreign_system = packed(disarm, 42, FC_COMPONENT)
        foreign_component = packed(disarm, FC_SYSTEM, 190)
        # Message id 60000 is in no dialect: its CRC cannot even be checked.
        unknown = bytes([STX, 4, 0, 0, 9, FC_SYSTEM, FC_COMPONENT]) + (60000).to_bytes(3, "little") + b"\x01\x02\x03\x04\x00\x00"
        marker_acc, marker_gyro = [f32(0.125), f32(-0.25), f32(-9.5)], [f32(0.0625), f32(0.0), f32(-0.03125)]
        marker = packed(self.imu_message(marker_usec, marker_acc, marker_gyro), FC_SYSTEM, FC_COMPONENT)
        truncated = packed(self.imu_message(marker_usec + 1, [0.0, 0.0, -9.8], [0.0] * 3), FC_SYSTEM, FC_COMPONENT)[:12]

        datagram = noise(300) + crc_broken + noise(17) + unknown + flagged + noise(5) + foreign_system + foreign_component + noise(40) + marker
        assert datagram.count(STX) == 6, datagram.count(STX)
        with self.lock:
            self.conn.write(datagram)
            answers = self.timesync_answers_sent
        self.write(truncated)
        self.write(noise(64))
        return {
            "ok": True,
            # CRC, unknown id, unsupported flag, two foreign senders, the truncated datagram.
            "expected_dropped": 6,
            "marker": {
                "time_usec": marker_usec,
                "mono_ns": marker_mono_ns,
                "acc": marker_acc,
                "gyro": marker_gyro,
                "timesync_answers_before": answers,
            },
        }


def main():
    fc = Fc()
    print(json.dumps({"event": "ready", "port": fc.port, "pymavlink": mavutil.__name__}), flush=True)
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            answer = fc.handle(json.loads(line))
        except Exception as e:  # reported to the test, which fails with it
            answer = {"ok": False, "error": repr(e)}
        print(json.dumps(answer), flush=True)
        if fc.stop.is_set():
            break
    fc.stop.set()


if __name__ == "__main__":
    main()
