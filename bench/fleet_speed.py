"""A fleet in lockstep: the real-time factor of 4 and 8 vehicles composed in one process, beside one vehicle's.

    python bench/fleet_speed.py            # one vehicle composed, then fleets of 4 and 8 (30 s each)
    python bench/fleet_speed.py --json

Each fleet is large quadrotors on a 3 m grid, each with its own rotor draw, hovering above its start, flown
by `quad-smc fly --fleet` watched on /diagnostics only (as ``lockstep_rtf_composed`` is, and right after it):
``fleet_lockstep_rtf_N``, and ``fleet_vehicle_step_cost_vs_one_N``, what one vehicle's step costs in the
fleet against one vehicle's composed flight (1: no more; below 1: the fleet shares the executor, /clock and
the timers).
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import report


def fly(*args, timeout=900) -> dict:
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "fly", "--json", *args], capture_output=True,
                         text=True, timeout=timeout)
    return json.loads(out.stdout.strip().splitlines()[-1])


def fleet_file(folder: Path, count: int) -> Path:
    """``count`` large quadrotors on a 3 m grid, each with its own rotor draw, hovering above its start."""
    path = folder / f"fleet_{count}.yaml"
    rows = "".join(f"    - {{name: q{i + 1}, vehicle: large, rotor_spread: 5.0, start: [{3.0 * (i % 4)}, "
                   f"{3.0 * (i // 4)}, 0.0], mission: hover}}\n" for i in range(count))
    path.write_text("fleet:\n  vehicles:\n" + rows)
    return path


def measure(one_vehicle_rtf: float, seconds: str = "30") -> dict:
    """Fleets of 4 and 8, against ``one_vehicle_rtf`` (one vehicle composed, watched on /diagnostics)."""
    out = {}
    with tempfile.TemporaryDirectory() as folder:
        for count in (4, 8):
            flight = fly("--fleet", str(fleet_file(Path(folder), count)), "--duration", seconds, "--domain",
                         str(78 + count), "--monitor", "diagnostics")
            out[f"fleet_lockstep_rtf_{count}"] = flight["rtf"]
            out[f"fleet_flight_ok_{count}"] = flight["ok"]
            out[f"fleet_vehicle_step_cost_vs_one_{count}"] = one_vehicle_rtf / (count * flight["rtf"])
    return out


def standalone(args) -> dict:
    one = fly("--mission", "hover", "--duration", "30", "--domain", "76", "--monitor", "diagnostics",
              "--processes", "one")
    return {"lockstep_rtf_composed": one["rtf"], **measure(one["rtf"])}


if __name__ == "__main__":
    report.main(__doc__, standalone, lambda r: [print(f"  {k:<36} {v:.4g}" if isinstance(v, float) else
                                                       f"  {k:<36} {v}") for k, v in r.items()])
