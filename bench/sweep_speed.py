"""Sweep speed: the same flights in one process and on a Dask LocalCluster of 2 workers, flights per second.

    python bench/sweep_speed.py             # 16 points x 128 rotor sets x 10 s = 2,048 flights, each way
    python bench/sweep_speed.py --quick     # 4 points x 64 x 6 s (a smoke run)
    python bench/sweep_speed.py --json

``montecarlo_flights_per_s`` flies the design's points one after the other in this process (each
point one batch, as `compare montecarlo` flies a controller); ``sweep_flights_per_s_local`` flies the
same chunks as Dask tasks on 2 worker processes, timed from the first chunk submitted to the last
written, the workers already started and warmed (imports, JIT cache); ``sweep_engine_start_s`` is that
start, and ``sweep_flights_per_s_local_with_start`` counts it in. Both write every row to disk, as a
sweep does. Needs the cluster extra (requirements-cluster.txt).
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import report

from quad_sim.sensors import load_sensor_config
from quad_sim.vehicle import load_vehicle
from quad_smc.control.gains import load_gains
from quad_smc.offline import sweep
from quad_smc.offline.simulation import Scenario


def measure(quick: bool, workers: int = 2) -> dict:
    v = load_vehicle("large")
    base = Scenario(v, load_gains("large"), "smc_oc", sensors=load_sensor_config(), duration=6.0 if quick else 10.0)
    design = sweep.grid({"C": [0.3, 1.0, 3.0, 10.0][:2 if quick else 4],
                         "spread": [2.0, 5.0, 10.0, 20.0][:2 if quick else 4]}, 64 if quick else 128)
    sweep._warm_up()
    out = {"sweep_flights": design.flights, "sweep_workers": workers}
    with tempfile.TemporaryDirectory() as tmp:
        one = sweep.run_sweep(base, design, Path(tmp) / "one")
        engine = sweep.DaskEngine(workers)
        try:
            many = sweep.run_sweep(base, design, Path(tmp) / "many", engine)
        finally:
            engine.close()
        same = (Path(tmp) / "one" / "flights.csv").read_text() == (Path(tmp) / "many" / "flights.csv").read_text()
    out.update(montecarlo_flights_per_s=one.flights_per_s, sweep_flights_per_s_local=many.flights_per_s,
               sweep_speedup_local=many.flights_per_s / one.flights_per_s, sweep_engine_start_s=many.engine_start_s,
               sweep_flights_per_s_local_with_start=design.flights / (many.wall_s + many.engine_start_s),
               sweep_rows_identical=same)
    return out


def show(r: dict) -> None:
    for key, value in r.items():
        print(f"  {key:<30} {value:>12,.3f}" if isinstance(value, float) else f"  {key:<30} {value!s:>12}")


if __name__ == "__main__":
    report.main(__doc__, lambda args: measure(args.quick), show, lambda parser: parser.add_argument(
        "--quick", action="store_true", help="a smaller design (a smoke run)"))
