#!/usr/bin/env python3
"""MAVSDK-Python (4.1.0, the native binding) flies the vehicle as a new user would, with MAVSDK's
defaults (system 245, component 190): connect, wait until armable and home is known, arm, take
off, fly offboard 0.5 m north with set_position_ned, hold, then land (`--finish land`) or return
to launch (`--finish rtl`), and wait until on the ground.

It prints one JSON line: each step with its wall time from the start, the flight modes and
landed states MAVSDK decoded on the way, the offboard target (NED, m), and where MAVSDK's own
telemetry put the vehicle. The Rust test (tests/tests/gcs.rs) judges the flight from the
simulator's ground truth, not from this.
"""

import argparse
import json
import sys
import threading
import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Offboard, PositionNedYaw
from mavsdk.plugins.param import Param, ParamError
from mavsdk.plugins.telemetry import Telemetry


class Steps:
    def __init__(self):
        self.start = time.monotonic()
        self.done = []

    def ran(self, name, **extra):
        step = {"step": name, "t_s": round(time.monotonic() - self.start, 3)}
        step.update(extra)
        self.done.append(step)
        print(json.dumps(step), file=sys.stderr, flush=True)


def wait_for(what, predicate, timeout_s, poll_s=0.05):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll_s)
    raise TimeoutError(f"{what}: not within {timeout_s} s")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--listen", type=int, required=True,
                        help="the UDP port the bridge sends telemetry to")
    parser.add_argument("--north-m", type=float, default=0.5)
    parser.add_argument("--settle-s", type=float, default=5.0)
    parser.add_argument("--finish", choices=["land", "rtl"], default="land")
    parser.add_argument("--set-param", nargs=2, metavar=("NAME", "VALUE"),
                        help="in the hover after the take-off: get it, set it, get it again, "
                             "and set it out of its range")
    args = parser.parse_args()

    steps = Steps()
    seen_modes, seen_landed = [], []
    lock = threading.Lock()
    result = {"steps": steps.done}
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        connected = mavsdk.add_any_connection(f"udpin://127.0.0.1:{args.listen}")
        result["connection"] = str(connected)
        system = mavsdk.first_autopilot(15.0)
        if system is None:
            raise TimeoutError("no autopilot discovered within 15 s")
        steps.ran("discovered")
        telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)
        param = Param(system)

        def on_mode(mode, _):
            with lock:
                if not seen_modes or seen_modes[-1] != mode.name:
                    seen_modes.append(mode.name)

        def on_landed(state, _):
            with lock:
                if not seen_landed or seen_landed[-1] != state.name:
                    seen_landed.append(state.name)

        telemetry.subscribe_flight_mode(on_mode)
        telemetry.subscribe_landed_state(on_landed)

        wait_for("armable", lambda: telemetry.health().is_armable, 30.0)
        # MAVSDK asks for HOME_POSITION every 2 s until it has one.
        wait_for("home", lambda: telemetry.health().is_home_position_ok, 10.0)
        health = telemetry.health()
        steps.ran("armable", local_position_ok=health.is_local_position_ok,
                  home_position_ok=health.is_home_position_ok)
        action.arm()
        steps.ran("armed")
        action.takeoff()
        steps.ran("takeoff accepted")
        # Above where it armed: MAVSDK's takeoff() names no height, the bridge's is 1 m.
        ground_down_m = telemetry.position_velocity_ned().position.down_m
        wait_for("1 m up", lambda: telemetry.position_velocity_ned().position.down_m
                 < ground_down_m - 0.95, 20.0)
        steps.ran("climbed", ground_down_m=ground_down_m)
        # The take-off ends in a hold once its profile is flown (the last centimetres come
        # slowly): wait for it, as a MAVSDK user would, rather than for a fixed time (a second
        # once fell short under load, and offboard then started from TAKEOFF).
        wait_for("hold after the take-off", lambda: telemetry.flight_mode().name == "HOLD", 10.0)
        time.sleep(1.0)
        if args.set_param:
            name, value = args.set_param[0], float(args.set_param[1])
            before = param.get_param_float(name)
            param.set_param_float(name, value)
            steps.ran("param set")
            after = param.get_param_float(name)
            try:
                param.set_param_float(name, 1000.0)
                refused = None
            except ParamError as e:
                refused = e.result.name
            result["param"] = {"name": name, "before": before, "after": after,
                               "out_of_range_refused": refused,
                               "after_refusal": param.get_param_float(name)}
            steps.ran("param checked")
            time.sleep(1.0)
        here = telemetry.position_velocity_ned().position
        target = PositionNedYaw(here.north_m + args.north_m, here.east_m, here.down_m, 0.0)
        offboard.set_position_ned(target)
        offboard.start()
        steps.ran("offboard started")
        result["target_ned_m"] = [target.north_m, target.east_m, target.down_m]
        wait_for("offboard flight mode", lambda: telemetry.flight_mode().name == "OFFBOARD", 5.0)
        time.sleep(args.settle_s)
        there = telemetry.position_velocity_ned().position
        result["telemetry_after_offboard_ned_m"] = [there.north_m, there.east_m, there.down_m]
        steps.ran("offboard flown")
        action.hold()
        wait_for("hold flight mode", lambda: telemetry.flight_mode().name == "HOLD", 5.0)
        steps.ran("holding")
        time.sleep(1.0)
        if args.finish == "land":
            action.land()
            steps.ran("land accepted")
        else:
            action.return_to_launch()
            steps.ran("return to launch accepted")
        wait_for("on the ground", lambda: telemetry.landed_state().name == "ON_GROUND"
                 and not telemetry.armed(), 30.0)
        # The mode and landed state of those same messages: MAVSDK's getters have them at once,
        # its callbacks (on MAVSDK's own thread) a moment later.
        wait_for("the disarmed mode", lambda: telemetry.flight_mode().name == "READY", 5.0)
        on_mode(telemetry.flight_mode(), None)
        on_landed(telemetry.landed_state(), None)
        steps.ran("landed")
    except Exception as e:  # the test prints what failed, with the steps before it
        result["error"] = f"{type(e).__name__}: {e}"
    finally:
        with lock:
            result["flight_modes"] = list(seen_modes)
            result["landed_states"] = list(seen_landed)
        print(json.dumps(result), flush=True)
        mavsdk.destroy()


if __name__ == "__main__":
    main()
