"""How much Python one composed lockstep step runs beyond its floor, and what one Python call costs there.

    python bench/python_calls.py              # calls a step: the stack's composed hover, bench/floor.py's loop
    python bench/python_calls.py --added 30   # a composed hover's step with 30 more Python calls and without
    python bench/python_calls.py --json

Counting: ``sys.setprofile`` in the process that runs the loop counts Python function calls and calls of C
functions. Two runs of different lengths each, so that start-up drops out: (calls of the long run - calls
of the short) / (steps of the long - steps of the short). The stack: a composed hover (``fly --processes
one``), its simulator's loop and every callback the loop serves; the floor: ``bench/floor.py``'s run.

Added calls: a composed hover in which every other block of 1000 steps calls N distinct one-line Python
functions in the simulator's step (``bench/python_calls_site``). The step's wall time with them and
without, in the same flight, so that the host's drift between flights drops out; the difference over N is
what one such call adds to a live step. Beside it, what the added calls took themselves (``perf_counter``
around them), and the same loop in this process alone.
"""
from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import timeit
from pathlib import Path

import report

HERE = Path(__file__).resolve().parent
_FLOOR_COUNT = """
import json, sys
sys.path.insert(0, {bench!r})
import floor
calls = {{"python": 0, "c": 0}}
def profile(frame, event, arg):
    if event == "call":
        calls["python"] += 1
    elif event == "c_call":
        calls["c"] += 1
sys.setprofile(profile)
r = floor.run({seconds})
sys.setprofile(None)
print(json.dumps({{"steps": r["steps"], **calls}}))
"""


def _stack(seconds: float, mode: str) -> dict:
    """A composed hover of ``seconds`` with the site's ``mode``: what its loop's process wrote."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "calls.json"
        report.composed_flight(seconds, HERE / "python_calls_site", {
            "QUAD_SMC_PYTHON_CALLS": str(out), "QUAD_SMC_PYTHON_CALLS_MODE": mode}, out, "python_calls")
        return json.loads(out.read_text())


def _floor(seconds: float) -> dict:
    env = {**os.environ, "ROS_DOMAIN_ID": os.environ.get("ROS_DOMAIN_ID", "79"),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    run = subprocess.run([sys.executable, "-c", _FLOOR_COUNT.format(bench=str(HERE), seconds=seconds)], env=env,
                         capture_output=True, text=True, timeout=seconds * 10 + 120)
    if run.returncode != 0:
        raise SystemExit(f"python_calls: bench/floor.py failed (exit {run.returncode}):\n{run.stderr[-2000:]}")
    return json.loads(run.stdout.strip().splitlines()[-1])


def _per_step(short: dict, long: dict) -> dict:
    steps = long["steps"] - short["steps"]
    return {kind: (long[kind] - short[kind]) / steps for kind in ("python", "c")}


def count() -> dict:
    stack = _per_step(_stack(10.0, "count"), _stack(20.0, "count"))
    floor = _per_step(_floor(2.0), _floor(4.0))
    return {"stack_python_calls_per_step": stack["python"], "stack_c_calls_per_step": stack["c"],
            "floor_python_calls_per_step": floor["python"], "floor_c_calls_per_step": floor["c"]}


def _alone_us(added: int) -> float:
    """The site's added calls in a loop in this process alone: us for ``added`` calls, best of five."""
    spec = importlib.util.spec_from_file_location("python_calls_site", HERE / "python_calls_site" / "sitecustomize.py")
    site = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(site)                   # its probe stays off: no QUAD_SMC_PYTHON_CALLS here
    functions, holder = site.added_functions(added), type("Holder", (), {"x": 1})()

    def loop():
        for f in functions:
            f(holder)
    return min(timeit.repeat(loop, number=20000, repeat=5)) / 20000 * 1e6


def added(n: int, seconds: float) -> dict:
    r = _stack(seconds, f"added:{n}")
    with_us, without_us = (r[k][0] / r[k][1] / 1000 for k in ("with", "without"))
    return {"added_calls": n, "step_us_with_added": with_us, "step_us_without": without_us,
            "added_us_per_call_live": (with_us - without_us) / n,
            "added_calls_own_us": r["own_ns"] / r["with"][1] / 1000,
            "added_calls_alone_us": _alone_us(n), "steps_with": r["with"][1], "steps_without": r["without"][1]}


def show(r: dict) -> None:
    if "added_calls" in r:
        print(f"a composed step with {r['added_calls']} more Python calls: {r['step_us_with_added']:.2f} us, without: "
              f"{r['step_us_without']:.2f} us ({r['steps_with']} and {r['steps_without']} steps of one flight)")
        print(f"  {r['added_us_per_call_live']:.3f} us a call live; the calls themselves "
              f"{r['added_calls_own_us']:.2f} us a step live, {r['added_calls_alone_us']:.2f} us in this process alone")
        return
    for who in ("stack", "floor"):
        print(f"{who}: {r[f'{who}_python_calls_per_step']:.1f} Python calls a step, "
              f"{r[f'{who}_c_calls_per_step']:.1f} calls of C functions")
    print(f"the stack beyond its floor: {r['stack_python_calls_per_step'] - r['floor_python_calls_per_step']:.1f} "
          f"Python calls a step")


if __name__ == "__main__":
    def options(parser) -> None:
        parser.add_argument("--added", type=int, default=0, metavar="N",
                            help="time a composed step with N more Python calls against one without, instead of "
                                 "counting (N >= 1)")
        parser.add_argument("--seconds", type=float, default=100.0,
                            help="simulated flight time with --added (default 100: 25 blocks of each)")

    def measure(args) -> dict:
        if args.added < 0:
            raise SystemExit(f"python_calls: --added {args.added}: expected a whole number of at least 1")
        if args.added and args.seconds < 30:
            raise SystemExit(f"python_calls: --seconds {args.seconds:g}: expected at least 30 with --added "
                             "(the first 10 s are left out)")
        return added(args.added, args.seconds) if args.added else count()
    report.main(__doc__, measure, show, options)
