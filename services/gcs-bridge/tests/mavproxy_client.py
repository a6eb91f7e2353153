#!/usr/bin/env python3
"""MAVProxy (PyPI MAVProxy, headless, its defaults: system 255, component 230) flies the vehicle
as a user at its console would: `arm throttle`, `takeoff 1`, `mode LOITER` (and, as MAVProxy
cannot send that one to a PX4 vehicle, `long DO_SET_MODE 1 4 3`), then `land`, typed into its
stdin, each once the vehicle says the one before is done.

MAVProxy is run as users run it (`mavproxy.py --master=udpin:...`, as `python3 -m
MAVProxy.mavproxy`, which needs no script directory on the PATH), its console piped. This
script only types and reads what MAVProxy prints: its COMMAND_ACK lines ("Got COMMAND_ACK:
NAV_TAKEOFF: ACCEPTED"), the vehicle's STATUSTEXTs and the mode it shows. It prints one JSON line
with each step's wall time; the Rust test (tests/tests/ground_tools.rs) judges the flight on the
simulator's ground truth.
"""

import argparse
import json
import os
import queue
import re
import subprocess
import sys
import threading
import time


class Console:
    def __init__(self, listen, logs):
        # MAVProxy writes its telemetry log and parameters (mav.tlog, mav.parm) where it runs.
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{listen}",
             "--source-system=255", "--source-component=230", "--nowait", "--streamrate=-1"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, bufsize=1, cwd=logs)
        self.lines = queue.Queue()
        self.seen = []
        threading.Thread(target=self.read, daemon=True).start()

    def read(self):
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def type(self, command):
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def wait_for(self, what, pattern, timeout_s):
        """The first line matching `pattern` (a regex) within timeout_s."""
        deadline = time.monotonic() + timeout_s
        regex = re.compile(pattern)
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            self.seen.append(line)
            if regex.search(line):
                return line
        raise TimeoutError(f"{what}: no line like {pattern!r} within {timeout_s} s")

    def close(self):
        try:
            self.type("exit")
            self.proc.wait(timeout=5)
        except Exception:
            self.proc.kill()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--listen", type=int, required=True,
                        help="the UDP port the bridge sends telemetry to")
    parser.add_argument("--logs", required=True,
                        help="the directory MAVProxy runs in and writes its logs to")
    args = parser.parse_args()
    start = time.monotonic()
    steps = []

    def ran(name, **extra):
        step = {"step": name, "t_s": round(time.monotonic() - start, 3)}
        step.update(extra)
        steps.append(step)
        print(json.dumps(step), file=sys.stderr, flush=True)

    result = {"steps": steps}
    os.makedirs(args.logs, exist_ok=True)
    console = Console(args.listen, args.logs)
    try:
        console.wait_for("the vehicle", r"Detected vehicle|online system", 20.0)
        ran("detected")
        # Armed once the pre-arm checks pass: DENIED (with its reason) until then.
        deadline = time.monotonic() + 30.0
        while True:
            console.type("arm throttle")
            ack = console.wait_for("the arm's answer", r"COMMAND_ACK: COMPONENT_ARM_DISARM", 5.0)
            if "ACCEPTED" in ack:
                break
            if time.monotonic() > deadline:
                raise TimeoutError(f"never armed: {ack}")
            time.sleep(1.0)
        ran("armed", ack=ack)
        console.type("takeoff 1")
        ran("takeoff", ack=console.wait_for("the take-off's answer",
                                            r"COMMAND_ACK: NAV_TAKEOFF", 5.0))
        # The take-off ends in a hold, which the vehicle announces.
        console.wait_for("the take-off's end", r"mode Hold", 20.0)
        ran("climbed")
        # `mode LOITER` cannot reach any PX4 vehicle from MAVProxy 1.8.75 with pymavlink 2.4.50:
        # pymavlink's PX4 mode table holds (base, main, sub) tuples and set_mode_px4() packs
        # the tuple into a float field; MAVProxy prints the error and sends nothing. What it
        # prints is recorded; the mode then goes by its PX4 numbers, as MAVProxy's `long` does.
        console.type("mode LOITER")
        try:
            result["mode_by_name"] = console.wait_for(
                "mode by name", r"ERROR in command|COMMAND_ACK: DO_SET_MODE", 5.0)
        except TimeoutError:
            result["mode_by_name"] = None
        console.type("long DO_SET_MODE 1 4 3")
        ran("mode AUTO.LOITER", ack=console.wait_for("the mode's answer",
                                                     r"COMMAND_ACK: DO_SET_MODE", 5.0))
        time.sleep(1.0)
        console.type("land")
        ran("land", ack=console.wait_for("the landing's answer",
                                         r"COMMAND_ACK: DO_LAND_START", 5.0))
        console.wait_for("the touchdown", r"mode Disarmed", 30.0)
        ran("landed")
        result["fence_breach_announced"] = any("fence breach" in line for line in console.seen)
    except Exception as e:  # the test prints what failed, with the steps before it
        result["error"] = f"{type(e).__name__}: {e}"
        result["console_tail"] = console.seen[-40:]
    finally:
        result["modes_shown"] = sorted({m for line in console.seen
                                        for m in re.findall(r"^([A-Z.]+)> ", line)})
        console.close()
        print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
