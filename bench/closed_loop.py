"""Closed-loop core speed: plant + sensors + estimator + smc_oc + mixer, vehicle-steps per second.

    python bench/closed_loop.py                 # N = 1, 64, 1024
    python bench/closed_loop.py --montecarlo    # also the wall time of `compare montecarlo --draws 1000`
    python bench/closed_loop.py --json

A vehicle-step is one 1 ms physics step of one vehicle; the controller runs on
every second one (500 Hz), exactly as in `quad-smc compare`.
"""
from __future__ import annotations

import time

import report

from quad_sim.sensors import load_sensor_config
from quad_sim.vehicle import load_vehicle
from quad_smc.control.gains import load_gains
from quad_smc.offline.paper import monte_carlo
from quad_smc.offline.simulation import Scenario, run


def scenario(batch: int, duration: float) -> Scenario:
    v = load_vehicle("large")
    return Scenario(v, load_gains("large"), "smc_oc", truth=v.rotor_set("nonidentical"),
                    sensors=load_sensor_config(), batch=batch, duration=duration)


def steps_per_second(batch: int, duration: float, repeats: int = 3) -> float:
    run(scenario(batch, 0.01))                  # warm-up: JIT compile
    best = 0.0
    for _ in range(repeats):
        scn = scenario(batch, duration)         # its files read before the clock starts: the loop is timed
        t0 = time.perf_counter()
        run(scn)
        best = max(best, batch * duration * 1000.0 / (time.perf_counter() - t0))
    return best


def measure(montecarlo: bool) -> dict:
    out = {f"closed_loop_steps_per_s_n{n}": steps_per_second(n, d) for n, d in ((1, 4.0), (64, 2.0), (1024, 1.0))}
    if montecarlo:
        t0 = time.perf_counter()
        monte_carlo(scenario(1, 30.0), 1000)
        out["montecarlo_1000_s"] = time.perf_counter() - t0
    return out


def show(r: dict) -> None:
    for key, value in r.items():
        unit = "s wall" if key.endswith("_s") else "vehicle-steps/s"
        print(f"  {key:<36} {value:>14,.1f} {unit}")


if __name__ == "__main__":
    report.main(__doc__, lambda args: measure(args.montecarlo), show, lambda parser: parser.add_argument(
        "--montecarlo", action="store_true", help="also time montecarlo --draws 1000 (minutes)"))
