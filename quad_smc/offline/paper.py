"""``quad-smc compare``: the paper's simulation studies, reproduced offline.

Each scenario is a list of cases (a label and a :class:`Scenario`); running it
gives one result row per case, plus figures and tables when asked. Everything
runs through the same core the ROS nodes use.
"""
from __future__ import annotations

import csv
import io
import multiprocessing
import os
import sys
import threading
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from quad_sim.vehicle import RotorSet

from ..control.laws import CONTROLLERS
from .simulation import Outcome, Scenario, run

SCENARIOS = ("rotors", "controllers", "filter", "gains", "montecarlo", "waypoints")
MONTE_CARLO_SPREAD = 0.05     # default: each k_i and alpha_i uniform within +-5 % of nominal
GAIN_FACTORS = {"lambda": (0.25, 1.0, 2.0), "M": (0.5, 1.0, 4.0), "C": (0.0, 1.0, 12.0)}
GAIN_KEYS = {"lambda": "gains.smc.lambda", "M": "gains.smc.M", "C": "gains.smc_oc.C"}


@dataclass
class Case:
    label: str
    group: str                 # which panel of the figure it belongs to
    scenario: Scenario
    fields: dict               # what identifies the case in the results table


def scaled_gains(gains: dict, factors: dict) -> dict:
    """``gains`` with the roll and pitch entries of each gain named in ``factors`` (``lambda``, ``M``, ``C``:
    :data:`GAIN_KEYS`) scaled by its factor, as the gains study, a sweep and the tuner vary them."""
    out = dict(gains)
    for gain, f in factors.items():
        key = GAIN_KEYS[gain]
        out[key] = [g * f if i < 2 else g for i, g in enumerate(gains[key])]
    return out


def draw_rotor_sets(center: RotorSet, spread: float, count: int, rng: np.random.Generator):
    """``count`` random rotor sets (k, alpha), each (count, 4): every coefficient uniform within +-``spread``
    (a fraction) of ``center``'s, k drawn first."""
    return (center.k * rng.uniform(1 - spread, 1 + spread, (count, 4)),
            center.alpha * rng.uniform(1 - spread, 1 + spread, (count, 4)))


def _cases(name: str, base: Scenario, rotors: str = "nonidentical", factors: dict | None = None,
           tracker: dict | None = None) -> list[Case]:
    """The cases of study ``name`` around ``base``, whose truth (named ``rotors``) the plant flies; the
    gains study varies each gain by ``factors`` (default :data:`GAIN_FACTORS`); the waypoint study flies
    ``tracker``'s mission (the position tracker's parameters). A base without a truth flies the rotor
    set named ``rotors``."""
    v = base.vehicle
    truth = base.truth or v.rotor_set(rotors)
    if name == "rotors":
        sets = [("identical", v.rotor_set("identical"))] + ([] if rotors == "identical" else [(rotors, truth)])
        return [Case(f"smc, {r} rotors", "roll", base.with_(law="smc", truth=t),
                     {"controller": "smc", "rotors": r}) for r, t in sets]
    if name == "controllers":
        return [Case(law, "roll", base.with_(law=law, truth=truth),
                     {"controller": law, "rotors": rotors}) for law in CONTROLLERS]
    if name == "filter":
        cases = []
        for law in ("smc", "smc_oc"):
            for enabled in (False, True):
                gains = {**base.gains, "filter.enabled": enabled}
                label = f"{law}, {'with' if enabled else 'without'} low-pass filter"
                cases.append(Case(label, law, base.with_(law=law, truth=truth, gains=gains),
                                  {"controller": law, "rotors": rotors, "filter": enabled}))
        return cases
    if name == "gains":
        # A 15 deg roll released in hover at 1 m: response time (lambda), vibration (M)
        # and offset removal / instability (C), each varied around the configured value.
        start = base.with_(law="smc_oc", truth=truth, initial_altitude=1.0, initial_euler=(np.radians(15), 0, 0))
        cases = []
        for group, fs in (factors or GAIN_FACTORS).items():
            key = GAIN_KEYS[group]
            for f in fs:
                gains = scaled_gains(base.gains, {group: f})
                cases.append(Case(f"{group} x {f:g} ({gains[key][0]:g})", group, start.with_(gains=gains),
                                  {"controller": "smc_oc", "rotors": rotors, "gain": group,
                                   "factor": f, "roll_gain": gains[key][0]}))
        return cases
    if name == "waypoints":
        # Paper Fig. 21: the path through A-D; the flight ends with the mission (as `fly` ends it).
        mission = {**(tracker or {}), "mission": "waypoints"}
        return [Case(law, "path", base.with_(law=law, truth=truth, tracker=mission, end_with_mission=True),
                     {"controller": law, "rotors": rotors}) for law in ("smc", "smc_oc")]
    raise ValueError(f"unknown scenario '{name}'")


def parse_factors(text: str) -> dict:
    """``--factors lambda=0.5,1,2;C=0,1`` as {gain: factors}; gains not named keep their defaults."""
    out = dict(GAIN_FACTORS)
    for part in filter(None, (x.strip() for x in text.split(";"))):
        gain, eq, values = part.partition("=")
        if not eq or gain.strip() not in GAIN_FACTORS:
            raise ValueError(f"--factors '{part}': expected GAIN=F1,F2,... with GAIN one of "
                             f"{', '.join(GAIN_FACTORS)}")
        try:
            fs = tuple(float(x) for x in values.split(","))
        except ValueError:
            raise ValueError(f"--factors '{part}': the factors must be numbers") from None
        if not fs or not all(0.0 <= f <= 100.0 for f in fs):
            raise ValueError(f"--factors '{part}': expected 1 or more factors within 0 to 100")
        out[gain.strip()] = fs
    return out


def run_scenario(name: str, base: Scenario, record: bool = True, **options) -> tuple[list[Case], list[Outcome]]:
    """Every case of study ``name`` (options: those of :func:`_cases`), one outcome each."""
    cases = _cases(name, base, **options)
    return cases, [run(c.scenario, record=record) for c in cases]


def _monte_carlo_row(base: Scenario, law: str, k: np.ndarray, alpha: np.ndarray, spread: float) -> dict:
    draws = k.shape[0]
    out = run(base.with_(law=law, batch=draws, truth_k=k, truth_alpha=alpha))
    rm = np.array([r["roll_mean_deg"] for r in out.results])
    pm = np.array([r["pitch_mean_deg"] for r in out.results])
    worst = np.maximum(np.abs(rm), np.abs(pm))
    return {
        "controller": law, "rotors": f"random +-{spread * 100:g}%", "draws": draws,
        "roll_mean_deg": float(rm.mean()), "pitch_mean_deg": float(pm.mean()),
        "abs_offset_mean_deg": float(worst.mean()), "abs_offset_median_deg": float(np.median(worst)),
        "abs_offset_p99_deg": float(np.percentile(worst, 99)),
        "abs_offset_max_deg": float(worst.max()),
        "share_within_0_1_deg": float(np.mean(worst <= 0.1)),
        "alt_mean_m": float(np.mean([r["alt_mean_m"] for r in out.results])),
        "chattering": float(np.mean([r["chattering"] for r in out.results])),
        "stable_share": float(np.mean([r["stable"] for r in out.results])),
        "stable": bool(all(r["stable"] for r in out.results)),
        "_offsets": worst,
    }


def monte_carlo(base: Scenario, draws: int, jobs: int | None = None, spread: float = MONTE_CARLO_SPREAD,
                center: RotorSet | None = None, controllers: tuple[str, ...] = CONTROLLERS) -> list[dict]:
    """Each of ``controllers`` (default: all four) on the same ``draws`` random rotor sets, flown as one batch.

    Each k_i and alpha_i is drawn uniform within +-``spread`` (a fraction) of ``center``'s (default:
    the vehicle's nominal rotors). The controllers fly in ``jobs`` worker processes (default: one per
    core, at most one per controller); each run seeds its own generator, so the rows do not depend on
    ``jobs``, nor on which other controllers fly.
    """
    k, alpha = draw_rotor_sets(center or base.vehicle.nominal, spread, draws, np.random.default_rng(base.seed))
    jobs = min(jobs or os.cpu_count() or 1, len(controllers))
    if jobs <= 1:
        return [_monte_carlo_row(base, law, k, alpha, spread) for law in controllers]
    # fork is cheapest (no re-import, nothing to pickle back but rows); a process with other threads
    # (DDS, a GUI) spawns instead, since a forked copy of a lock held by another thread deadlocks; so does
    # one that imported rclpy: the middleware's threads are native, and Python's count misses them.
    method = "fork" if os.name == "posix" and threading.active_count() == 1 and "rclpy" not in sys.modules \
        else "spawn"
    with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context(method)) as pool:
        futures = [pool.submit(_monte_carlo_row, base, law, k, alpha, spread) for law in controllers]
        return [f.result() for f in futures]


# ---------------------------------------------------------------- output

def results_rows(cases: list[Case], outcomes: list[Outcome]) -> list[dict]:
    """One row per case: what identifies it, vehicle 0's figures, and a mission's arrivals."""
    rows = []
    for c, o in zip(cases, outcomes):
        row = {"case": c.label, **c.fields, **o.results[0]}
        if o.tracker is not None:
            arrivals = o.tracker.mission.arrivals[0]
            row.update(reached=" ".join(a.name for a in arrivals),
                       arrivals_s=" ".join(f"{a.arrival_s:.2f}" for a in arrivals),
                       flown_s=o.flown_s)
        rows.append(row)
    return rows


def _table_columns(rows: list[dict]) -> list[str]:
    cols = []
    for row in rows:
        cols += [k for k in row if not k.startswith("_") and k not in cols]
    return cols


def markdown_table(rows: list[dict], columns: list[str] | None = None) -> str:
    cols = columns or _table_columns(rows)

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def csv_table(rows: list[dict]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=_table_columns(rows), extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


WAYPOINT_COLUMNS = ["case", "roll_mean_deg", "pitch_mean_deg", "yaw_mean_deg", "alt_mean_m", "reached",
                    "arrivals_s", "flown_s", "stable"]
SUMMARY_COLUMNS = ["case", "roll_mean_deg", "pitch_mean_deg", "yaw_mean_deg", "alt_mean_m", "roll_rms_deg",
                   "chattering", "settling_s", "stable"]
