"""Loaded by every Python process of a flight that bench/step_cost.py starts (PYTHONPATH): in the one that
hosts the nodes, time each callback and step of the loop, and write the totals at exit."""
import atexit
import collections
import json
import os
import time

OUT = os.environ.get("QUAD_SMC_STEP_COST")
if OUT:
    totals = collections.defaultdict(lambda: [0, 0.0])

    def timed(cls, name):
        inner, label = getattr(cls, name), f"{cls.__name__}.{name}"

        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                entry = totals[label]
                entry[0] += 1
                entry[1] += time.perf_counter() - start
        setattr(cls, name, wrapper)

    from quad_sim import runtime
    from quad_smc.control import runtime as control_runtime
    from quad_smc.nodes import attitude_controller, position_tracker, simulator
    from quad_smc.ros import executors as hosting
    for name in ("publish_due", "send_prepared", "publish_after", "integrate", "_on_command"):
        timed(simulator.Simulator, name)
    for name in ("_on_imu", "_on_setpoint", "_on_sonar", "_on_odom"):
        timed(attitude_controller.AttitudeController, name)
    timed(position_tracker.PositionTrackerNode, "_on_odom")
    timed(hosting.PublicExecutor, "poll")
    for name in ("samples", "advance_into"):      # stage by stage (faults), the fused step (every other step)
        timed(runtime.SimRuntime, name)
    timed(control_runtime.ControllerRuntime, "imu")

    @atexit.register
    def _write():
        if totals.get("PublicExecutor.poll"):           # the process that hosted the simulator's loop
            with open(OUT, "w") as f:
                json.dump({k: {"calls": n, "s": s} for k, (n, s) in totals.items()}, f)
