"""Plant-core speed: single-vehicle steps/s, batched vehicle-steps/s, and RotorPy beside it.

    python bench/plant_speed.py            # table
    python bench/plant_speed.py --json     # one JSON object

RotorPy (``pip install rotorpy``, an optional extra) is timed in the same run
at the same time step, hovering with ``cmd_motor_speeds``, so the ratio holds
on a noisy machine. Each figure is the best of ``--repeats`` timed windows.
"""
from __future__ import annotations

import platform
import time

import numpy as np
import report

from quad_sim.dynamics import Plant
from quad_sim.vehicle import load_vehicle

DT = 1e-3


def best_rate(step, steps: int, repeats: int) -> float:
    """Best steps per second of ``repeats`` windows of ``steps`` calls."""
    step()  # warm-up (JIT compile, caches)
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        best = max(best, steps / (time.perf_counter() - t0))
    return best


def ours(batch: int, steps: int, repeats: int) -> float:
    v = load_vehicle("large")
    plant = Plant(v, v.rotor_set("nonidentical"), batch=batch, dt=DT)
    w = v.hover_speed()
    x = plant.initial_state(position=(0, 0, 1.0), rotor_speed=w)
    cmd = np.full((batch, 4), w)
    return best_rate(lambda: plant.step(x, cmd, out=x), steps, repeats) * batch


def rotorpy(steps: int, repeats: int) -> float | None:
    try:
        from rotorpy.vehicles.hummingbird_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError:
        return None
    w = float(np.sqrt(quad_params["mass"] * 9.81 / (4 * quad_params["k_eta"])))
    state = {"x": np.array([0.0, 0.0, 1.0]), "v": np.zeros(3), "q": np.array([0, 0, 0, 1.0]), "w": np.zeros(3),
             "wind": np.zeros(3), "rotor_speeds": np.full(4, w)}
    vehicle = Multirotor(quad_params, initial_state=state)
    control = {"cmd_motor_speeds": np.full(4, w)}
    holder = {"s": state}

    def step():
        holder["s"] = vehicle.step(holder["s"], control, DT)
    return best_rate(step, steps, repeats)


def measure(repeats: int = 3) -> dict:
    single = ours(1, 20000, repeats)
    batched = {n: ours(n, max(20, 20000 // n), repeats) for n in (1, 64, 1024)}
    ref = rotorpy(300, repeats)
    return {
        "machine": f"{platform.machine()} {platform.python_implementation()} {platform.python_version()}",
        "dt_s": DT,
        "plant_steps_per_s_n1": single,
        "plant_vehicle_steps_per_s": {str(n): r for n, r in batched.items()},
        "plant_vehicle_steps_per_s_n1024": batched[1024],
        "rotorpy_steps_per_s": ref,
        "plant_speedup_vs_rotorpy": (single / ref) if ref else None,
    }


def show(r: dict) -> None:
    print(f"plant core, dt = {DT * 1e3:g} ms, {r['machine']}")
    print(f"  single vehicle           {r['plant_steps_per_s_n1']:>14,.0f} steps/s")
    for n, rate in r["plant_vehicle_steps_per_s"].items():
        print(f"  batch N = {n:<5}          {rate:>14,.0f} vehicle-steps/s")
    if r["rotorpy_steps_per_s"]:
        print(f"  RotorPy Multirotor.step  {r['rotorpy_steps_per_s']:>14,.0f} steps/s")
        print(f"  speed-up vs RotorPy      {r['plant_speedup_vs_rotorpy']:>14,.0f} x")
    else:
        print("  RotorPy not installed (pip install rotorpy) - no ratio")


if __name__ == "__main__":
    report.main(__doc__, lambda args: measure(args.repeats), show, lambda parser: parser.add_argument(
        "--repeats", type=int, default=3, help="timed windows per figure (best is kept)"))
