#!/usr/bin/env python3
"""A third-party driver: plays the boundary of a recorded run back into a live rig.

It stands where the testbed's drivers stand (`[boundary] source = "external"`, an entry
of role `boundary` in the rig file's `[[process]]` list) and uses only the `float_rig`
package and PyPI's `iceoryx2`. For each recorded tick it publishes the encoder frame and
the PSD frame, waits for the rig's valve and servo commands of that tick, and compares
them with the recorded ones. At the end of the log (or on SIGTERM) it writes
`driver_summary.json` into the run folder and exits 0.

    replay_driver.py --rig RIG.toml --run-dir DIR --log boundary.bin [--timeout S]
                     [--pause-at TICK]

`--pause-at` stops playing at that tick, as a hung driver would (for fault tests).
"""

import argparse
import json
import os
import signal
import sys
import time

# The package beside this example, when it is not installed (`pip install ./python`).
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from float_rig import Boundary, log, wire  # noqa: E402

stop = False


def on_term(_sig, _frame):
    global stop
    stop = True


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rig", required=True)
    ap.add_argument("--run-dir", required=True)
    ap.add_argument("--log", required=True)
    ap.add_argument("--timeout", type=float, default=10.0)
    ap.add_argument("--pause-at", type=int, default=None)
    ap.add_argument("--restarted", action="store_true")
    a = ap.parse_args()
    signal.signal(signal.SIGTERM, on_term)

    ticks = log.ticks(a.log)
    hw = Boundary(a.rig, node_name="py-driver")
    print(f"replay driver: {len(ticks)} ticks of {a.log}", flush=True)
    played = valves_mismatch = servos_mismatch = missing = 0
    first = None
    for tick, rec in ticks.items():
        if stop:
            break
        if "encoders" not in rec or "psd" not in rec:
            continue
        if tick == a.pause_at:
            print(f"replay driver: paused at tick {tick}", flush=True)
            while not stop:
                time.sleep(0.05)
            break
        hw.publish_frames(rec["encoders"], rec["psd"])
        v, s = hw.commands_of(tick, a.timeout, cancel=lambda: stop)
        played += 1
        missing += v is None or s is None
        vm = v is not None and "valves" in rec and wire.same_valves(v, rec["valves"])
        sm = s is not None and "servos" in rec and wire.same_servos(s, rec["servos"])
        valves_mismatch += not vm
        servos_mismatch += not sm
        if (not vm or not sm) and first is None:
            first = tick
        if played % 1000 == 0:
            print(f"replay driver: tick {tick}", flush=True)
    summary = {
        "ticks": played,
        "valves_mismatch": valves_mismatch,
        "servos_mismatch": servos_mismatch,
        "missing": missing,
        "first_mismatch": first,
        "stopped_by_signal": stop,
    }
    with open(os.path.join(a.run_dir, "driver_summary.json"), "w") as f:
        json.dump(summary, f)
    print(f"replay driver: {summary}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
