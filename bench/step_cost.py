"""Where one lockstep step of the composed stack goes: each callback and loop stage, timed per call.

    python bench/step_cost.py                 # a 30 s hover, the nodes in one process (fly --processes one)
    python bench/step_cost.py --seconds 60 --json

Every process of the flight loads ``bench/step_cost_site/sitecustomize.py``, which wraps the nodes'
callbacks and the simulator's loop stages with ``time.perf_counter``; the container writes the totals.
The wrappers cost a few microseconds a call themselves, so the stack flies a little slower than alone.
Per IMU step: a stage's total time over the number of steps the simulator's loop waited for an answer.
"""
from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import report

HERE = Path(__file__).resolve().parent


def measure(seconds: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "cost.json"
        summary = report.composed_flight(seconds, HERE / "step_cost_site", {"QUAD_SMC_STEP_COST": str(out)}, out,
                                         "step_cost")
        totals = json.loads(out.read_text())
    steps = totals["PublicExecutor.poll"]["calls"]
    per_step = {k: round(v["s"] / steps * 1e6, 1) for k, v in sorted(totals.items(), key=lambda kv: -kv[1]["s"])}
    per_call = {k: round(v["s"] / v["calls"] * 1e6, 1) for k, v in totals.items()}
    return {"rtf": summary["rtf"], "steps": steps, "us_per_step": per_step, "us_per_call": per_call}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=30.0, help="simulated flight time after arming (>= 8)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    r = measure(args.seconds)
    if args.json:
        print(json.dumps(r))
        return
    print(f"composed lockstep flight: {r['rtf']:.2f} x real time (with the timing wrappers), {r['steps']} steps")
    print(f"  {'stage':<40} {'us/step':>8} {'us/call':>8}")
    for k, v in r["us_per_step"].items():
        print(f"  {k:<40} {v:8.1f} {r['us_per_call'][k]:8.1f}")
    print("  (PublicExecutor.poll holds the controller's and the simulator's callbacks: serving the answer)")


if __name__ == "__main__":
    main()
