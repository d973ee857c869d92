"""Loaded by every Python process of a flight that bench/python_calls.py starts (PYTHONPATH): in the one that
runs the simulator's loop, count the Python calls of each step, or add calls to every other block of steps,
and write what it found at exit."""
import atexit
import json
import os
import sys
import time


def added_functions(n: int) -> list:
    """``n`` distinct one-line Python functions of one argument (distinct code objects, as a step's own are);
    bench/python_calls.py times the same ones alone."""
    space = {}
    exec(compile("".join(f"def f{i}(holder):\n    return holder.x + {i}\n" for i in range(n)), "added_calls",
                 "exec"), space)
    return [space[f"f{i}"] for i in range(n)]


OUT, MODE = os.environ.get("QUAD_SMC_PYTHON_CALLS"), os.environ.get("QUAD_SMC_PYTHON_CALLS_MODE", "")
if OUT:
    from quad_smc.nodes import simulator

    found = {"steps": 0}
    integrate = simulator.Simulator.integrate

    if MODE == "count":
        found.update(python=0, c=0)

        def profile(frame, event, arg):
            if event == "call":
                found["python"] += 1
            elif event == "c_call":
                found["c"] += 1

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
        simulator.Simulator.integrate, simulator.spin_flight = counted, profiled
    else:
        BLOCK, SETTLE = 1000, 5000      # steps a block; steps left out at the start (arming, the climb)
        functions = added_functions(int(MODE.partition(":")[2]))
        holder = type("Holder", (), {"x": 1})()
        clock, last = time.perf_counter_ns, [None]
        found.update({"with": [0, 0], "without": [0, 0], "own_ns": 0})     # [ns, steps] each

        def with_added(self):
            now, n = clock(), found["steps"]
            found["steps"] = n + 1
            adding = (n // BLOCK) % 2 == 1
            if last[0] is not None and n > SETTLE and n % BLOCK:     # a step wholly in its block
                entry = found["with" if adding else "without"]
                entry[0] += now - last[0]
                entry[1] += 1
            last[0] = now
            if adding:
                start = clock()
                for f in functions:
                    f(holder)
                found["own_ns"] += clock() - start
            return integrate(self)
        simulator.Simulator.integrate = with_added

    @atexit.register
    def _write():
        if found["steps"]:                      # the process that ran the simulator's loop
            with open(OUT, "w") as f:
                json.dump(found, f)
