"""The offline flights' tables as digests, to hold two commits of the code against each other: a change that
only moves, renames or restructures code leaves every digest as it was.

    python bench/trace_digest.py [--json]

Flies offline with ``--seed 3 --arm-at 0.5``: a 20 s hover, 20 s of waypoints, and a 12 s hover with a
200 ms IMU dropout (each ``simulate --timeseries``, the table `fly --timeseries` must equal); then, in
this process, a batch of six vehicles per law through IMU faults (a noise burst, NaN, a stuck IMU: rows
rejected and restored vehicle by vehicle). Prints the SHA-256 of each table and of each batch's trace.
Run it at both commits and compare the lines.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
FLIGHTS = {
    "hover": ["--mission", "hover", "--duration", "20"],
    "waypoints": ["--mission", "waypoints", "--duration", "20"],
    "hover, IMU dropout": ["--mission", "hover", "--duration", "12",
                           "--fault", "dropout start=8 duration=0.2 sensor=imu"],
}
BATCH_FAULTS = ("noise_burst start=2 duration=1 sensor=imu scale=400", "nan start=3.5 duration=0.03 sensor=imu",
                "stuck start=4 duration=0.5 sensor=imu", "dropout start=5 duration=0.2 sensor=sonar")


def table_digest(args: list[str], folder: Path) -> str:
    out = folder / "table.csv"
    subprocess.run([sys.executable, "-m", "quad_smc.cli", "simulate", "--seed", "3", "--arm-at", "0.5", *args,
                    "--timeseries", str(out)], cwd=HERE, check=True, capture_output=True, timeout=900)
    return hashlib.sha256(out.read_bytes()).hexdigest()


def batch_digest(law: str) -> str:
    import numpy as np

    from quad_sim.sensors import load_sensor_config
    from quad_sim.vehicle import load_vehicle
    from quad_smc.control.gains import load_gains
    from quad_smc.offline.simulation import Scenario, run
    scn = Scenario(load_vehicle("large"), load_gains("large"), law, sensors=load_sensor_config(), duration=7.0,
                   batch=6, seed=3, faults=BATCH_FAULTS)
    t, digest = run(scn, record=True).trace, hashlib.sha256()
    for a in (t.euler, t.command, t.measured_euler, t.reference, t.rotor_speed, t.measured_altitude):
        digest.update(np.ascontiguousarray(a).tobytes())
    return digest.hexdigest()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print the digests as one JSON object")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        digests = {name: table_digest(flags, Path(folder)) for name, flags in FLIGHTS.items()}
    digests.update({f"batch of 6, IMU faults, {law}": batch_digest(law) for law in ("pid", "smc", "adaptive_smc",
                                                                                     "smc_oc")})
    if args.json:
        print(json.dumps(digests))
    else:
        for name, digest in digests.items():
            print(f"{digest}  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
