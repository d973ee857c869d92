"""The controller's fused sample (quad_smc.control.fused): the same numbers as its stages, nothing allocated."""
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from quad_sim.config import validate
from quad_sim.vehicle import load_vehicle
from quad_smc.control.gains import load_gains
from quad_smc.control.runtime import ControllerRuntime
from quad_smc.control.safety import SAFETY_SCHEMA

pytestmark = pytest.mark.unit

VEHICLE = load_vehicle("large")
PARAMS = {**load_gains("large"), **validate(SAFETY_SCHEMA, {})}
SAMPLE_NS = 2_000_000


def flown(law: str, batch: int, filtered: bool, fused: bool, samples: int = 600) -> dict:
    """A flight of random IMU samples, sonar ranges and setpoints (some samples invalid or stuck, per vehicle),
    with the fused sample (``fused``) or with every sample stage by stage; what the runtime holds after it."""
    params = {**PARAMS, "controller": law, "filter.enabled": filtered, "imu_stuck_samples": 3}
    rt = ControllerRuntime(VEHICLE, params, 500.0, batch=batch)
    idle, descending = [], []
    if not fused:
        rt._steady, rt._idle, rt._descending = (lambda seen_ns: False), (lambda: False), (lambda: False)
    else:
        is_idle, is_descending = rt._idle, rt._descending
        rt._idle = lambda: idle.append(is_idle()) or idle[-1]
        rt._descending = lambda: descending.append(is_descending()) or descending[-1]
    rng = np.random.default_rng(7)
    rt.arm(0)
    commands, stuck = [], np.array([[1.0, 0.0, 0.0, 0.0]] * batch)
    for i in range(1, samples):
        t_ns = i * SAMPLE_NS
        if i % 10 == 0:
            rt.sonar(t_ns, t_ns, 1.0 + rng.normal(0, 0.05, batch))
        if i % 5 == 0:
            euler = rng.normal(0, 0.05, (batch, 3))
            rt.setpoint(t_ns / 1e9, t_ns, 1.0 + rng.normal(0, 0.1, batch),
                        np.column_stack([np.cos(euler[:, 0] / 2), np.sin(euler[:, 0] / 2), 0 * euler[:, :2]]))
        q = np.array([[1.0, 0.0, 0.0, 0.0]] * batch) + rng.normal(0, 0.02, (batch, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        w, f = rng.normal(0, 0.2, (batch, 3)), np.array([[0.0, 0.0, 9.81]] * batch) + rng.normal(0, 0.3, (batch, 3))
        if i % 97 == 0:
            w[i % batch, 1] = math.nan                    # one vehicle's sample invalid
        if 200 <= i < 206 or 520 <= i < 526:             # the same sample again: stuck after three
            q, w, f = stuck, np.zeros((batch, 3)), np.array([[0.0, 0.0, 9.81]] * batch)
        if i == 380:
            rt.land()                                     # the supervisors' descent
        if i == 480:
            rt.stop("stopped", list(range(batch)))        # the motors off: idle samples from here on
        rt.imu(t_ns / 1e9, t_ns, q, w, f)
        commands.append(rt.command.copy())
    est, ctrl = rt.estimator, rt.ctrl
    return {"commands": np.array(commands), "euler": est.euler, "rates": est.euler_rate, "altitude": est.altitude,
            "climb": est.climb_rate, "integral": ctrl.integral, "wrench": ctrl.wrench,
            "saturated": ctrl.saturated, "rejected": dict(rt.rejected), "counts": (rt.command_count,
                                                                                  rt.saturated_count),
            "M": getattr(ctrl.law, "M", None), "mode": [s.mode for s in rt.supervisors], "last_imu": rt.last_imu, **(
                {"idle_samples": sum(idle), "descending_samples": sum(descending)} if fused else {})}


@pytest.mark.parametrize("law", ["pid", "smc", "adaptive_smc", "smc_oc"])
@pytest.mark.parametrize("batch,filtered", [(1, True), (3, True), (2, False)])
def test_the_fused_sample_computes_what_the_stages_compute_bit_for_bit(law, batch, filtered):
    fused, stages = flown(law, batch, filtered, True), flown(law, batch, filtered, False)
    assert fused["mode"] == ["emergency_stop"] * batch and fused["idle_samples"] > 100
    assert fused["descending_samples"] > 90
    assert fused["rejected"]["imu"] > 2 and fused["rejected"]["imu_stuck"] > 2       # armed and idle both
    for key, value in stages.items():
        if isinstance(value, np.ndarray):
            assert np.array_equal(fused[key], value, equal_nan=True), key
        else:
            assert fused[key] == value, key


_ALLOCATIONS = """
import numpy as np
from numba.core.runtime import rtsys
from quad_sim.config import validate
from quad_sim.vehicle import load_vehicle
from quad_smc.control.gains import load_gains
from quad_smc.control.runtime import ControllerRuntime
from quad_smc.control.safety import SAFETY_SCHEMA

rt = ControllerRuntime(load_vehicle("large"), {**load_gains("large"), **validate(SAFETY_SCHEMA, {}),
                                               "controller": "%s"}, 500.0)
rt.warm_up()
rt.arm(0)
rt.set_reference(np.array([[0.01, 0.0, 0.0, 1.0]]))
q, w, f = np.array([[1.0, 0.0, 0.0, 0.0]]), np.zeros((1, 3)), np.array([[0.0, 0.0, 9.81]])
owners = [rt.command, rt.estimator.euler, rt.ctrl.speeds, rt.ctrl.saturated, rt.ctrl.law.integrator.value
          if rt.ctrl.law.integrator is not None else rt.ctrl.wrench]
before = None
for i in range(1, 301):
    w[0, 0] = i * 1e-6                             # a live sensor never repeats a sample
    if i <= 100 and i %% 10 == 0:                   # sonar until the window: the altitude's source stays fresh
        rt.sonar(i * 2_000_000, i * 2_000_000, np.array([1.0]))
    rt.imu(i * 0.002, i * 2_000_000, q, w, f)
    if i == 100:
        before = rtsys.get_allocation_stats().alloc
after = rtsys.get_allocation_stats().alloc
same = [a is b for a, b in zip(owners, [rt.command, rt.estimator.euler, rt.ctrl.speeds, rt.ctrl.saturated,
        rt.ctrl.law.integrator.value if rt.ctrl.law.integrator is not None else rt.ctrl.wrench])]
arena = rt._step.arena.buffer
print(rt.mode, (after - before) / 200, all(same), all(np.shares_memory(a, arena) for a in owners if a.dtype == float))
"""


@pytest.mark.parametrize("law", ["smc_oc", "pid", "adaptive_smc"])
def test_a_steady_sample_allocates_nothing_and_writes_the_same_buffers(law):
    """200 armed samples: numba's runtime allocates (its own count, NUMBA_NRT_STATS) only the eight records
    that hand the fused call its eight arrays (q, w, f, the setpoint, the arena's three buffers and its
    layout), nothing inside it; the command, the estimate and the law's state stay the same arrays, views
    of the fused step's arena."""
    out = subprocess.run([sys.executable, "-c", _ALLOCATIONS % law], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "NUMBA_NRT_STATS": "1"})
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split() == ["armed", "8.0", "True", "True"], out.stdout
