"""A ROS flight against the offline run with the same inputs, as files: `fly --timeseries` twice (the
second while another process keeps one core busy) and `simulate --timeseries`, compared byte for byte.

    python bench/parity.py [--duration 20] [--json]

Flies, each with ``--seed 3 --arm-at 0.5``: waypoints composed (``--processes one``), waypoints in
separate processes, and a hover with an IMU dropout. Prints, per flight, whether the two ROS files and the
offline file are the same bytes, and the first differing row if not. Exits 1 when any differs.
"""
from __future__ import annotations

import argparse
import filecmp
import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
FLIGHTS = {
    "waypoints, one process": ["--mission", "waypoints", "--processes", "one"],
    "waypoints, separate processes": ["--mission", "waypoints", "--processes", "separate"],
    "hover, IMU dropout": ["--mission", "hover", "--fault", "dropout start=8 duration=0.2 sensor=imu"],
}


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "quad_smc.cli", *args], cwd=HERE, capture_output=True, text=True,
                          timeout=900)


def first_difference(a: Path, b: Path) -> str:
    for n, (x, y) in enumerate(zip(a.read_text().splitlines(), b.read_text().splitlines())):
        if x != y:
            return f"line {n + 1}: {x[:80]} | {y[:80]}"
    return "one file is longer"


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", default="20", help="seconds flown after arming (default 20)")
    parser.add_argument("--json", action="store_true", help="one JSON object")
    args = parser.parse_args(argv)
    common = ["--seed", "3", "--arm-at", "0.5", "--duration", args.duration]
    results, folder = {}, Path(tempfile.mkdtemp(prefix="parity-"))
    for name, options in FLIGHTS.items():
        files = [folder / f"{len(results)}-{which}.csv" for which in ("ros", "ros-loaded", "offline")]
        cli("fly", *common, *options, "--json", "--timeseries", str(files[0]))
        busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        try:
            cli("fly", *common, *options, "--json", "--timeseries", str(files[1]))
        finally:
            busy.kill()
            busy.wait()
        offline = [o for o in options if o not in ("--processes", "one", "separate")]
        cli("simulate", *common, *offline, "--timeseries", str(files[2]))
        missing = [f.name for f in files if not f.exists()]
        differ = [] if missing else [f for f in files[1:] if not filecmp.cmp(files[0], f, shallow=False)]
        why = ("missing " + ", ".join(missing) if missing else
               "; ".join(f"{f.name}: {first_difference(files[0], f)}" for f in differ))
        results[name] = {"identical": not missing and not differ, "why": why,
                         "rows": 0 if missing else len(files[2].read_text().splitlines()) - 1}
    if args.json:
        print(json.dumps(results))
    else:
        for name, r in results.items():
            print(f"{name:32s} {'identical' if r['identical'] else 'DIFFER'}  {r['rows']} rows  {r['why']}")
    return 0 if all(r["identical"] for r in results.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
