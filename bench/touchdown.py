"""Touchdown: the true altitude at which a landing stops the motors, offline, with and without the hold.

    python bench/touchdown.py                  # 200 vehicles hover at 1 m and land at 6 s
    python bench/touchdown.py --vehicles 32 --json

The controller stops the motors once its altitude estimate has been under ``landed_altitude`` for
``landed_hold`` without a break. ``touchdown_held_m`` are the percentiles (0, 50, 99, 100) of the true
altitude at the stop with the default hold, ``touchdown_at_once_m`` with ``landed_hold: 0`` (the first
sample under it), and ``*_above_landed_altitude`` how many of the vehicles stopped above it.
"""
from __future__ import annotations

import numpy as np
import report

from quad_sim.config import validate
from quad_sim.sensors import load_sensor_config
from quad_sim.vehicle import load_vehicle
from quad_smc.control.gains import load_gains
from quad_smc.control.safety import SAFETY_SCHEMA
from quad_smc.offline.simulation import Scenario, run


def measure(vehicles: int, seed: int) -> dict:
    v = load_vehicle("large")
    scn = Scenario(v, load_gains("large"), "smc_oc", truth=v.rotor_set("nonidentical"), sensors=load_sensor_config(),
                   duration=11.0, batch=vehicles, seed=seed, land_at=6.0)
    limit = validate(SAFETY_SCHEMA, {})["landed_altitude"]
    out = {"vehicles": vehicles, "landed_altitude_m": limit}
    for name, safety in (("held", {}), ("at_once", {"landed_hold": 0.0})):
        z = run(scn.with_(safety=safety)).touchdown_altitude
        out[f"touchdown_{name}_m"] = [round(float(q), 4) for q in np.nanpercentile(z, [0, 50, 99, 100])]
        out[f"touchdown_{name}_above_landed_altitude"] = int((z > limit).sum())
        out[f"touchdown_{name}_not_landed"] = int(np.isnan(z).sum())
    return out


def show(r: dict) -> None:
    for key, value in r.items():
        print(f"  {key:<40} {value}")


if __name__ == "__main__":
    report.main(__doc__, lambda args: measure(args.vehicles, args.seed), show, lambda parser: (
        parser.add_argument("--vehicles", type=int, default=200, help="how many land, one batch (default 200)"),
        parser.add_argument("--seed", type=int, default=1, help="the noise's seed (default 1)")))
