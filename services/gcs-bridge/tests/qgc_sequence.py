#!/usr/bin/env python3
"""What QGroundControl sends when it connects, played by pymavlink as QGroundControl (system
255, component 190), with QGroundControl's own timeouts and retries: AUTOPILOT_VERSION
(REQUEST_MESSAGE 148), the full parameter list (PARAM_REQUEST_LIST, then a PARAM_REQUEST_READ
for each index still missing), the home position (REQUEST_MESSAGE 242), then the mission, the
fence and the rally lists (MISSION_REQUEST_LIST, answered by MISSION_COUNT). A step fails only as
it would fail in QGroundControl: no answer after all its retries.

QGroundControl's PlanManager waits 1.5 s for an answer and retries 5 times; its command sender
waits 3 s per try, 3 tries; its ParameterManager re-requests missing parameters one by one. The
same numbers here.

Then it ends the flight a vehicle booted for it, as an operator would at QGroundControl: arm, take
off to 1 m, land. It prints one JSON line: each step with its wall time and retries.
"""

import argparse
import json
import sys
import time

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink import mavutil

PLAN_ACK_TIMEOUT_S, PLAN_RETRIES = 1.5, 5
COMMAND_TIMEOUT_S, COMMAND_TRIES = 3.0, 3
PARAM_TIMEOUT_S, PARAM_RETRIES = 3.0, 5
VEHICLE = 1


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--listen", type=int, required=True)
    args = parser.parse_args()
    link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{args.listen}", source_system=255,
                                      source_component=190, dialect="common")
    start = time.monotonic()
    steps, result = [], {}
    result["steps"] = steps

    def ran(name, t0, **extra):
        step = {"step": name, "t_s": round(time.monotonic() - start, 3),
                "took_s": round(time.monotonic() - t0, 3)}
        step.update(extra)
        steps.append(step)
        print(json.dumps(step), file=sys.stderr, flush=True)

    def until(types, timeout_s, accept=lambda m: True):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = link.recv_match(type=types, blocking=True, timeout=0.05)
            if m is not None and accept(m):
                return m
        return None

    def with_retries(name, send, types, timeout_s, tries, accept=lambda m: True):
        t0 = time.monotonic()
        for attempt in range(tries):
            send()
            m = until(types, timeout_s, accept)
            if m is not None:
                ran(name, t0, retries=attempt)
                return m
        raise TimeoutError(f"{name}: no answer after {tries} tries of {timeout_s} s")

    try:
        t0 = time.monotonic()
        if link.wait_heartbeat(timeout=20) is None:
            raise TimeoutError("no heartbeat within 20 s")
        ran("heartbeat", t0, autopilot=link.messages["HEARTBEAT"].autopilot)

        def request_message(msg_id):
            return lambda: link.mav.command_long_send(
                VEHICLE, 1, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0)

        version = with_retries("AUTOPILOT_VERSION", request_message(148), "AUTOPILOT_VERSION",
                               COMMAND_TIMEOUT_S, COMMAND_TRIES)
        result["capabilities"] = version.capabilities

        # The parameter list: all of it, then the missing ones by index.
        t0 = time.monotonic()
        values, count = {}, None
        link.mav.param_request_list_send(VEHICLE, 1)
        deadline = time.monotonic() + PARAM_TIMEOUT_S
        while time.monotonic() < deadline and (count is None or len(values) < count):
            m = until("PARAM_VALUE", 0.1)
            if m is not None:
                count = m.param_count
                values[m.param_index] = (m.param_id, m.param_value)
                deadline = time.monotonic() + PARAM_TIMEOUT_S
        if count is None:
            raise TimeoutError("no PARAM_VALUE within 3 s of PARAM_REQUEST_LIST")
        re_requested = 0
        for index in [i for i in range(count) if i not in values]:
            re_requested += 1
            m = with_retries(f"param {index}", lambda: link.mav.param_request_read_send(
                VEHICLE, 1, b"", index), "PARAM_VALUE", PARAM_TIMEOUT_S, PARAM_RETRIES,
                lambda m: m.param_index == index)
            values[index] = (m.param_id, m.param_value)
        ran("parameters", t0, count=count, re_requested=re_requested)
        result["parameters"] = {name: value for name, value in values.values()}

        home = with_retries("HOME_POSITION", request_message(242), "HOME_POSITION",
                            COMMAND_TIMEOUT_S, COMMAND_TRIES)
        result["home_ned_m"] = [home.x, home.y, home.z]

        for mission_type, name in [(mavlink2.MAV_MISSION_TYPE_MISSION, "mission"),
                                   (mavlink2.MAV_MISSION_TYPE_FENCE, "fence"),
                                   (mavlink2.MAV_MISSION_TYPE_RALLY, "rally")]:
            m = with_retries(name, lambda: link.mav.mission_request_list_send(
                VEHICLE, 1, mission_type), "MISSION_COUNT", PLAN_ACK_TIMEOUT_S, PLAN_RETRIES,
                lambda m: m.mission_type == mission_type)
            result[f"{name}_count"] = m.count

        # The operator at QGroundControl: arm, take off, land.
        def command(name, cmd, *params, accept_results=(mavlink2.MAV_RESULT_ACCEPTED,)):
            params = list(params) + [0] * (7 - len(params))
            return with_retries(name, lambda: link.mav.command_long_send(
                VEHICLE, 1, cmd, 0, *params), "COMMAND_ACK", COMMAND_TIMEOUT_S, COMMAND_TRIES,
                lambda m: m.command == cmd and m.result in accept_results)

        t0 = time.monotonic()
        deadline = time.monotonic() + 30.0
        while True:
            link.mav.command_long_send(VEHICLE, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                       0, 0, 0, 0, 0, 0)
            ack = until("COMMAND_ACK", COMMAND_TIMEOUT_S,
                        lambda m: m.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM)
            if ack is not None and ack.result == mavlink2.MAV_RESULT_ACCEPTED:
                break
            if time.monotonic() > deadline:
                raise TimeoutError("never armed")
            time.sleep(1.0)
        ran("armed", t0)
        command("takeoff", mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.0)
        # Up, and holding: PX4's AUTO.LOITER (main 4, sub 3) in the heartbeat.
        t0 = time.monotonic()
        holding = until("HEARTBEAT", 20.0,
                        lambda m: (m.custom_mode >> 16) & 0xFF == 4
                        and (m.custom_mode >> 24) & 0xFF == 3)
        if holding is None:
            raise TimeoutError("never holding after the take-off")
        ran("climbed", t0)
        command("land", mavlink2.MAV_CMD_NAV_LAND)
        t0 = time.monotonic()
        down = until("HEARTBEAT", 30.0,
                     lambda m: not m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        if down is None:
            raise TimeoutError("never disarmed")
        ran("landed", t0)
    except Exception as e:  # the test prints what failed, with the steps before it
        result["error"] = f"{type(e).__name__}: {e}"
    print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
