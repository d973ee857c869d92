"""Loaded by every Python process of a flight that bench/python_calls.py starts (PYTHONPATH): in the one that
runs the simulator's loop, count the Python calls of each step, or add calls to every other block of steps,
and write what it found at exit."""
import atexit
import json
import os
import sys
import time

OUT, MODE = os.environ.get("QUAD_SMC_PYTHON_CALLS"), os.environ.get("QUAD_SMC_PYTHON_CALLS_MODE", "")
if OUT:
    from quad_smc.nodes import simulator

    found = {"steps": 0}
    integrate = simulator.Simulator.integrate

    if MODE == "count":
        calls = {"python": 0, "c": 0}

        def profile(frame, event, arg):
            if event == "call":
                calls["python"] += 1
            elif event == "c_call":
                calls["c"] += 1

        def counted(self):
            found["steps"] += 1
            return integrate(self)

        spin_flight = simulator.spin_flight

        def profiled(node, executor):
            sys.setprofile(profile)             # the loop and every callback it serves: one thread
            try:
                return spin_flight(node, executor)
            finally:
                sys.setprofile(None)
                found.update(calls)
        simulator.Simulator.integrate, simulator.spin_flight = counted, profiled
    else:
        added = int(MODE.partition(":")[2])
        BLOCK, SETTLE = 1000, 5000      # steps a block; steps left out at the start (arming, the climb)
        source = "".join(f"def f{i}(holder):\n    return holder.x + {i}\n" for i in range(added))
        space = {}
        exec(compile(source, "added_calls", "exec"), space)     # distinct code objects, as a step's own are
        functions = [space[f"f{i}"] for i in range(added)]
        holder = type("Holder", (), {"x": 1})()
        clock = time.perf_counter_ns
        totals = {"with": [0, 0], "without": [0, 0], "own_ns": 0, "last": None}

        def with_added(self):
            now, n = clock(), found["steps"]
            found["steps"] = n + 1
            adding = (n // BLOCK) % 2 == 1
            if totals["last"] is not None and n > SETTLE and n % BLOCK:     # a step wholly in its block
                entry = totals["with" if adding else "without"]
                entry[0] += now - totals["last"]
                entry[1] += 1
            totals["last"] = now
            if adding:
                start = clock()
                for f in functions:
                    f(holder)
                totals["own_ns"] += clock() - start
            return integrate(self)
        simulator.Simulator.integrate = with_added
        found["totals"] = totals

    @atexit.register
    def _write():
        if found["steps"]:                      # the process that ran the simulator's loop
            with open(OUT, "w") as f:
                json.dump({k: v for k, v in found.items() if k != "totals"} | (
                    {k: v for k, v in found["totals"].items() if k != "last"} if "totals" in found else {}), f)
