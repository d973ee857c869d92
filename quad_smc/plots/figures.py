"""The studies' figures: every axis against time, as the paper draws them, and the waypoint path.

Each case's line is the true value (the filter study: what the controller read, since the filter acts
on that); the shaded start-up lies outside the steady window, and a dashed segment over the window
marks the case's mean there (the setpoint less the summary's mean error).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from quad_sim.vehicle import Vehicle

from ..offline.paper import Case
from ..offline.simulation import Outcome

TITLES = {"rotors": "Conventional SMC, identical vs nonidentical rotors (paper Fig. 10)",
          "controllers": "Four controllers, nonidentical rotors, measurement noise (paper Fig. 11)",
          "filter": "With and without the low-pass filter (paper Fig. 12)",
          "gains": "Influence of lambda, M and C on a 15 deg roll release (paper Fig. 9)",
          "waypoints": "The path through A, B, C, D (paper Fig. 21)"}
AXES = (("roll", "deg", 0), ("pitch", "deg", 1), ("yaw", "deg", 2), ("altitude", "m", 3))


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _series(name: str, o: Outcome, j: int) -> np.ndarray:
    tr = o.trace
    if j == 3:
        return tr.measured_altitude[:, 0] if name == "filter" else tr.altitude[:, 0]
    angles = tr.measured_euler if name == "filter" else tr.euler
    return np.degrees(angles[:, 0, j])


def _mean_value(o: Outcome, axis: str, j: int) -> float:
    """The window's mean of the true value: the setpoint less the mean error (the summary's)."""
    r = o.results[0]
    key = "alt_mean_m" if j == 3 else f"{axis}_mean_deg"
    ref = o.trace.reference[-1, 0, j]
    return float(ref - r[key]) if j == 3 else float(np.degrees(ref) - r[key])


def plot_scenario(name: str, vehicle: Vehicle, cases: list[Case], outcomes: list[Outcome], out: Path) -> Path:
    """Roll, pitch, yaw and altitude against time, a column per group of cases; the waypoint study adds
    its path from above. Returns the PNG's path."""
    if name == "waypoints":
        return plot_waypoints(vehicle, cases, outcomes, out)
    plt = _pyplot()
    groups = list(dict.fromkeys(c.group for c in cases))
    fig, axes = plt.subplots(len(AXES), len(groups), figsize=(5.0 * len(groups) + 4.0, 10.5), sharex=True,
                             squeeze=False)
    for col, group in enumerate(groups):
        members = [(c, o) for c, o in zip(cases, outcomes) if c.group == group]
        for row, (axis, unit, j) in enumerate(AXES):
            ax = axes[row, col]
            for c, o in members:
                line, = ax.plot(o.trace.t, _series(name, o, j), lw=0.9, label=c.label)
                steady = c.scenario.steady_from
                ax.plot([steady, o.trace.t[-1]], [_mean_value(o, axis, j)] * 2, ls="--", lw=1.2,
                        color=line.get_color())
            sp = cases[0].scenario.setpoint[j]
            ax.axhline(sp if j == 3 else np.degrees(sp), color="k", ls=":", lw=0.9)
            ax.axvspan(0, cases[0].scenario.steady_from, color="0.92", zorder=0)
            ax.set_ylabel(f"{'measured ' if name == 'filter' else ''}{axis} [{unit}]")
            ax.grid(True, alpha=0.3)
            if row == 0:
                ax.set_title(group if len(groups) > 1 else "", fontsize=9)
                ax.legend(fontsize=7, loc="best")
            if j < 3 and name != "gains":      # the gains study is about the release: show it whole
                _zoom(ax, [_mean_value(o, axis, j) for _, o in members], sp, c.scenario.steady_from,
                      [(o.trace.t, _series(name, o, j)) for _, o in members])
        axes[-1, col].set_xlabel("time [s]")
    fig.suptitle(f"{TITLES[name]} - {vehicle.name} quadrotor\nshaded: start-up, outside the steady window; "
                 "dashed: each case's mean over the window; dotted: setpoint", fontsize=10)
    fig.tight_layout()
    path = out / f"{name}_{vehicle.name}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _zoom(ax, means, setpoint, steady_from, series) -> None:
    """Angles: frame the steady window's values (a take-off transient of a few degrees would hide a 0.1 deg
    offset); the transient is clipped, not the window."""
    window = np.concatenate([y[t >= steady_from] for t, y in series])
    if window.size == 0 or not np.isfinite(window).all():
        return
    lo, hi = min(window.min(), min(means)), max(window.max(), max(means))
    pad = max(0.15 * (hi - lo), 0.05)
    ax.set_ylim(lo - pad, hi + pad)


def plot_waypoints(vehicle: Vehicle, cases: list[Case], outcomes: list[Outcome], out: Path) -> Path:
    """The path from above with the waypoints and their acceptance radius, and x, y, z, roll, pitch against
    time with each arrival marked."""
    plt = _pyplot()
    fig = plt.figure(figsize=(14, 9))
    grid = fig.add_gridspec(5, 2, width_ratios=(1.0, 1.3))
    top = fig.add_subplot(grid[:, 0])
    series = [fig.add_subplot(grid[i, 1]) for i in range(5)]
    tracker = cases[0].scenario.tracker
    names, xs, ys = tracker["waypoints.names"], tracker["waypoints.x"], tracker["waypoints.y"]
    for c, o in zip(cases, outcomes):
        pos = o.trace.position[:, 0]
        line, = top.plot(pos[:, 0], pos[:, 1], lw=1.0, label=c.label)
        arrivals = {a.name: a.arrival_s for a in o.tracker.mission.arrivals[0]}
        for ax, (label, y) in zip(series, (("x [m]", pos[:, 0]), ("y [m]", pos[:, 1]), ("z [m]", pos[:, 2]),
                                            ("roll [deg]", np.degrees(o.trace.euler[:, 0, 0])),
                                            ("pitch [deg]", np.degrees(o.trace.euler[:, 0, 1])))):
            ax.plot(o.trace.t, y, lw=0.9, color=line.get_color())
            ax.set_ylabel(label)
            for t in arrivals.values():
                ax.axvline(t, color=line.get_color(), lw=0.6, ls=":")
    radius = tracker["acceptance_radius"]
    for name, x, y in zip(names, xs, ys):
        top.add_patch(plt.Circle((x, y), radius, fill=False, color="k", lw=0.8))
        top.annotate(name, (x, y), textcoords="offset points", xytext=(8, 8), fontsize=11)
    top.set_aspect("equal")
    top.set_xlabel("x (east) [m]")
    top.set_ylabel("y (north) [m]")
    top.grid(True, alpha=0.3)
    top.legend(fontsize=8)
    top.set_title(f"from above; circles: acceptance radius {radius:g} m", fontsize=9)
    for ax in series:
        ax.grid(True, alpha=0.3)
    series[-1].set_xlabel("time [s] (dotted: arrivals)")
    fig.suptitle(f"{TITLES['waypoints']} - {vehicle.name} quadrotor", fontsize=10)
    fig.tight_layout()
    path = out / f"waypoints_{vehicle.name}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_monte_carlo(vehicle: Vehicle, rows: list[dict], out: Path) -> Path:
    plt = _pyplot()

    fig, ax = plt.subplots(figsize=(9, 4))
    data = [np.maximum(r["_offsets"], 1e-4) for r in rows]
    ax.boxplot(data, showfliers=True)
    ax.set_xticks(range(1, len(rows) + 1), [r["controller"] for r in rows])
    ax.set_yscale("log")
    ax.axhline(0.1, color="k", ls="--", lw=1.0, label="0.1 deg")
    ax.set_ylabel("max(|mean roll|, |mean pitch|) error [deg]")
    ax.set_xlabel("controller")
    ax.set_title(f"{rows[0]['draws']} random rotor sets (k, alpha: {rows[0]['rotors']}) - {vehicle.name} quadrotor",
                 fontsize=10)
    ax.grid(True, alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    path = out / f"montecarlo_{vehicle.name}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
