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
import threading
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quad_sim.vehicle import Vehicle

from .laws import CONTROLLERS
from .simulation import Outcome, Scenario, run

SCENARIOS = ("rotors", "controllers", "filter", "gains", "montecarlo")
MONTE_CARLO_SPREAD = 0.05     # each k_i and alpha_i uniform within +-5 % of nominal


@dataclass
class Case:
    label: str
    group: str                 # which panel of the figure it belongs to
    scenario: Scenario
    fields: dict               # what identifies the case in the results table


def _cases(name: str, base: Scenario) -> list[Case]:
    v = base.vehicle
    nonid = v.rotor_set("nonidentical")
    if name == "rotors":
        return [Case(f"smc, {r} rotors", "roll", base.with_(law="smc", truth=v.rotor_set(r)),
                     {"controller": "smc", "rotors": r}) for r in ("identical", "nonidentical")]
    if name == "controllers":
        return [Case(law, "roll", base.with_(law=law, truth=nonid),
                     {"controller": law, "rotors": "nonidentical"}) for law in CONTROLLERS]
    if name == "filter":
        cases = []
        for law in ("smc", "smc_oc"):
            for enabled in (False, True):
                gains = {**base.gains, "filter.enabled": enabled}
                label = f"{law}, {'with' if enabled else 'without'} low-pass filter"
                cases.append(Case(label, law, base.with_(law=law, truth=nonid, gains=gains),
                                  {"controller": law, "rotors": "nonidentical", "filter": enabled}))
        return cases
    if name == "gains":
        # A 15 deg roll released in hover at 1 m: response time (lambda), vibration (M)
        # and offset removal / instability (C), each varied around the configured value.
        start = base.with_(law="smc_oc", truth=nonid, initial_altitude=1.0, initial_euler=(np.radians(15), 0, 0))
        cases = []
        for key, group, factors in (("gains.smc.lambda", "lambda", (0.25, 1.0, 2.0)),
                                    ("gains.smc.M", "M", (0.5, 1.0, 4.0)),
                                    ("gains.smc_oc.C", "C", (0.0, 1.0, 12.0))):
            for f in factors:
                gains = dict(base.gains)
                gains[key] = [g * f if i < 2 else g for i, g in enumerate(gains[key])]
                cases.append(Case(f"{group} x {f:g} ({gains[key][0]:g})", group, start.with_(gains=gains),
                                  {"controller": "smc_oc", "rotors": "nonidentical", "gain": group,
                                   "factor": f, "roll_gain": gains[key][0]}))
        return cases
    raise ValueError(f"unknown scenario '{name}'")


def run_scenario(name: str, base: Scenario, record: bool = True) -> tuple[list[Case], list[Outcome]]:
    cases = _cases(name, base)
    return cases, [run(c.scenario, record=record) for c in cases]


def _monte_carlo_row(base: Scenario, law: str, k: np.ndarray, alpha: np.ndarray) -> dict:
    draws = k.shape[0]
    out = run(base.with_(law=law, batch=draws, truth_k=k, truth_alpha=alpha))
    rm = np.array([r["roll_mean_deg"] for r in out.results])
    pm = np.array([r["pitch_mean_deg"] for r in out.results])
    worst = np.maximum(np.abs(rm), np.abs(pm))
    return {
        "controller": law, "rotors": f"random +-{MONTE_CARLO_SPREAD:.0%}", "draws": draws,
        "roll_mean_deg": float(rm.mean()), "pitch_mean_deg": float(pm.mean()),
        "abs_offset_median_deg": float(np.median(worst)),
        "abs_offset_p99_deg": float(np.percentile(worst, 99)),
        "abs_offset_max_deg": float(worst.max()),
        "share_within_0_1_deg": float(np.mean(worst <= 0.1)),
        "alt_mean_m": float(np.mean([r["alt_mean_m"] for r in out.results])),
        "chattering": float(np.mean([r["chattering"] for r in out.results])),
        "stable_share": float(np.mean([r["stable"] for r in out.results])),
        "stable": bool(all(r["stable"] for r in out.results)),
        "_offsets": worst,
    }


def monte_carlo(base: Scenario, draws: int, jobs: int | None = None) -> list[dict]:
    """Each controller on the same ``draws`` random rotor sets, flown as one batch.

    The controllers fly in ``jobs`` worker processes (default: one per core, at
    most one per controller); each run seeds its own generator, so the rows do
    not depend on ``jobs``.
    """
    v = base.vehicle
    rng = np.random.default_rng(base.seed)
    k = v.nominal.k * rng.uniform(1 - MONTE_CARLO_SPREAD, 1 + MONTE_CARLO_SPREAD, (draws, 4))
    alpha = v.nominal.alpha * rng.uniform(1 - MONTE_CARLO_SPREAD, 1 + MONTE_CARLO_SPREAD, (draws, 4))
    jobs = min(jobs or os.cpu_count() or 1, len(CONTROLLERS))
    if jobs <= 1:
        return [_monte_carlo_row(base, law, k, alpha) for law in CONTROLLERS]
    # fork is cheapest (no re-import, nothing to pickle back but rows); a process with other threads
    # (DDS, a GUI) spawns instead, since a forked copy of a lock held by another thread deadlocks.
    method = "fork" if threading.active_count() == 1 and os.name == "posix" else "spawn"
    with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context(method)) as pool:
        futures = [pool.submit(_monte_carlo_row, base, law, k, alpha) for law in CONTROLLERS]
        return [f.result() for f in futures]


# ---------------------------------------------------------------- output

def results_rows(cases: list[Case], outcomes: list[Outcome]) -> list[dict]:
    return [{"case": c.label, **c.fields, **o.results[0]} for c, o in zip(cases, outcomes)]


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


SUMMARY_COLUMNS = ["case", "roll_mean_deg", "pitch_mean_deg", "yaw_mean_deg", "alt_mean_m", "roll_rms_deg",
                   "chattering", "settling_s", "stable"]


def plot_scenario(name: str, vehicle: Vehicle, cases: list[Case], outcomes: list[Outcome], out: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = list(dict.fromkeys(c.group for c in cases))
    fig, axes = plt.subplots(len(groups), 1, figsize=(9, 3.2 * len(groups) + 0.6), sharex=True, squeeze=False)
    titles = {"rotors": "Conventional SMC, identical vs nonidentical rotors (paper Fig. 10)",
              "controllers": "Four controllers, nonidentical rotors, measurement noise (paper Fig. 11)",
              "filter": "With and without the low-pass filter (paper Fig. 12)",
              "gains": "Influence of lambda, M and C on a 15 deg roll release (paper Fig. 9)"}
    for ax, group in zip(axes[:, 0], groups):
        for c, o in zip(cases, outcomes):
            if c.group == group:
                tr = o.trace
                # The filter acts on what the controller reads, so that is what its figure shows.
                roll = tr.measured_euler if name == "filter" else tr.euler
                ax.plot(tr.t, np.degrees(roll[:, 0, 0]), lw=1.0,
                        label=f"{c.label}: mean error {o.results[0]['roll_mean_deg']:+.3f} deg")
        ax.axhline(np.degrees(cases[0].scenario.setpoint[0]), color="k", ls="--", lw=1.0, label="setpoint")
        ax.axvspan(0, cases[0].scenario.steady_from, color="0.9", zorder=0)
        ax.set_ylabel("measured roll [deg]" if name == "filter" else "roll angle [deg]")
        ax.set_title(group if len(groups) > 1 else "", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[-1, 0].set_xlabel("time [s] (shaded: start-up, outside the steady window)")
    fig.suptitle(f"{titles[name]} - {vehicle.name} quadrotor", fontsize=10)
    fig.tight_layout()
    path = out / f"{name}_{vehicle.name}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_monte_carlo(vehicle: Vehicle, rows: list[dict], out: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4))
    data = [np.maximum(r["_offsets"], 1e-4) for r in rows]
    ax.boxplot(data, showfliers=True)
    ax.set_xticks(range(1, len(rows) + 1), [r["controller"] for r in rows])
    ax.set_yscale("log")
    ax.axhline(0.1, color="k", ls="--", lw=1.0, label="0.1 deg")
    ax.set_ylabel("max(|mean roll|, |mean pitch|) error [deg]")
    ax.set_xlabel("controller")
    ax.set_title(f"{rows[0]['draws']} random rotor sets (k, alpha within +-5 %) - {vehicle.name} quadrotor",
                 fontsize=10)
    ax.grid(True, alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    path = out / f"montecarlo_{vehicle.name}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
