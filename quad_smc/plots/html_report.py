"""`quad-smc analyze BAG --html FILE`: one self-contained page per flight report.

Every plot is a PNG drawn by matplotlib and embedded in the page as a data URI, and the style is inline:
the page needs no network and no file beside it, so it can be mailed, attached to an issue or opened on a
vehicle computer without a connection.
"""
from __future__ import annotations

import base64
import html
import io

import numpy as np

from ..bags.flights import FlightData

MODES = ("disarmed", "armed", "failsafe", "emergency_stop")
PLOTS = ("attitude and altitude", "path from above", "rotor speeds", "offset-cancellation integrals",
         "mode timeline")
SUMMARY_KEYS = (
    ("roll_mean_deg", "mean roll error [deg]"), ("pitch_mean_deg", "mean pitch error [deg]"),
    ("yaw_mean_deg", "mean yaw error [deg]"), ("alt_mean_m", "mean altitude error [m]"),
    ("roll_rms_deg", "RMS roll error [deg]"), ("pitch_rms_deg", "RMS pitch error [deg]"),
    ("path_error_rms_m", "RMS path error [m]"), ("chattering", "chattering [rad/s per step]"),
    ("latency_median_ms", "command latency, median [ms]"), ("latency_p99_ms", "command latency, p99 [ms]"),
    ("armed_at_s", "armed at [s]"), ("duration_s", "flown after arming [s]"),
    ("steady_samples", "samples in the steady window"),
)


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    import matplotlib.pyplot as plt
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _steady(ax, result: dict) -> None:
    start = result["armed_at_s"] + result.get("steady_from_s", 5.0)
    ax.axvspan(start, result["armed_at_s"] + result["duration_s"], color="0.9", zorder=0)


def _attitude(d: FlightData, result: dict):
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(4, 1, figsize=(11, 9), sharex=True)
    t, e, pos = np.array(d.odom_t), np.degrees(np.array(d.euler)), np.array(d.position)
    st, sp = np.array(d.setpoint_t), np.array(d.setpoint)
    flown = (e[:, 0], e[:, 1], np.degrees(np.unwrap(np.radians(e[:, 2]))), pos[:, 2])
    wanted = (np.degrees(sp[:, 0]), np.degrees(sp[:, 1]), np.degrees(sp[:, 2]), sp[:, 3])
    means = (result["roll_mean_deg"], result["pitch_mean_deg"], result["yaw_mean_deg"], result["alt_mean_m"])
    for ax, y, ref, mean, label in zip(axes, flown, wanted, means,
                                       ("roll [deg]", "pitch [deg]", "yaw [deg]", "altitude [m]")):
        _steady(ax, result)
        ax.plot(t, y, lw=0.8, label="odometry")
        ax.plot(st, ref, "k--", lw=0.8, label="setpoint")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.set_title(f"mean error (setpoint - odometry) in the steady window (grey): {mean:+.4f}", fontsize=8,
                     loc="right")
        ax.legend(fontsize=7, loc="upper left")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def _path(d: FlightData):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 6.5))
    pos, ref = np.array(d.position), np.array(d.setpoint_pos)
    ax.plot(pos[:, 0], pos[:, 1], lw=1.0, label="flown (odometry)")
    ax.plot(ref[:, 0], ref[:, 1], "k--", lw=0.8, label="reference")
    for name, w in d.waypoints.items():
        i = int(np.argmin(np.abs(np.array(d.odom_t) - float(w["arrival_s"]))))
        ax.annotate(name, pos[i, :2], fontsize=11, fontweight="bold")
    ax.set_xlabel("x [m] (odom, east)")
    ax.set_ylabel("y [m] (odom, north)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _rotors(d: FlightData):
    """Speeds, and each rotor's departure from the four's mean: where unequal rotors show."""
    import matplotlib.pyplot as plt
    fig, (ax, dev) = plt.subplots(2, 1, figsize=(11, 6), sharex=True, height_ratios=(3, 2))
    cmd = np.array(d.command)
    mean = cmd.mean(axis=1, keepdims=True)
    for i in range(cmd.shape[1]):
        line, = ax.plot(d.command_t, cmd[:, i], lw=0.6, label=f"rotor_{i + 1} commanded")
        if d.measured:
            ax.plot(d.measured_t, np.array(d.measured)[:, i], lw=1.2, ls=":", color=line.get_color(),
                    label=f"rotor_{i + 1} measured")
        dev.plot(d.command_t, cmd[:, i] - mean[:, 0], lw=0.5, color=line.get_color())
    ax.set_ylabel("rotor speed [rad/s]")
    dev.set_ylabel("commanded - mean\nof the four [rad/s]")
    dev.set_xlabel("time [s]")
    for a in (ax, dev):
        a.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=4)
    fig.tight_layout()
    return fig


def _integrals(d: FlightData):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(11, 3.5))
    drawn = False
    for axis in ("roll", "pitch", "yaw", "altitude"):
        pts = [(t, float(c[f"oc_integral_{axis}"])) for t, c in zip(d.controller_t, d.controller)
               if f"oc_integral_{axis}" in c]
        if pts:
            ax.plot(*zip(*pts), marker=".", lw=1.0, label=axis)
            drawn = True
    if not drawn:
        ax.text(0.5, 0.5, "this controller has no offset-cancellation integral", ha="center", va="center",
                transform=ax.transAxes)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("C int e [rad/s^2, m/s^2]")
    ax.grid(True, alpha=0.3)
    if drawn:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _timeline(d: FlightData):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(11, 2.6))
    pts = [(t, MODES.index(c["mode"])) for t, c in zip(d.controller_t, d.controller) if c.get("mode") in MODES]
    if pts:
        ax.step(*zip(*pts), where="post", lw=2.0)
    last = d.controller[-1] if d.controller else {}
    for key, colour in (("armed_at_s", "tab:green"), ("failsafe_at_s", "tab:orange"), ("landed_at_s", "tab:blue")):
        if last.get(key):
            ax.axvline(float(last[key]), color=colour, ls="--", lw=1.0, label=f"{key[:-5]} {float(last[key]):.2f} s")
    ax.set_yticks(range(len(MODES)), MODES)
    ax.set_ylim(-0.5, len(MODES) - 0.5)
    ax.set_xlabel("time [s] (the controller's /diagnostics, once a second)")
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return fig


def html_report(data: FlightData, result: dict, title: str) -> str:
    """The page: the summary table, then one plot per entry of PLOTS, each an <img class="plot">."""
    import matplotlib
    matplotlib.use("Agg")
    figures = (_attitude(data, result), _path(data), _rotors(data), _integrals(data), _timeline(data))
    rows = "".join(f"<tr><td>{html.escape(label)}</td><td>{'-' if result.get(k) is None else f'{result[k]:.4g}'}"
                   "</td></tr>" for k, label in SUMMARY_KEYS if k in result)
    waypoints = "".join(f"<tr><td>waypoint {html.escape(w['name'])}</td><td>at {w['arrival_s']:.2f} s after "
                        f"arming, error {w['error_m']:.3f} m</td></tr>" for w in result.get("waypoints", []))
    plots = "".join(f'<h2>{html.escape(name.capitalize())}</h2>\n<img class="plot" id="plot-{i}" alt="{name}" '
                    f'src="data:image/png;base64,{_png(fig)}">\n' for i, (name, fig) in enumerate(zip(PLOTS, figures)))
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>
body {{ font-family: sans-serif; margin: 24px; max-width: 1040px; color: #222; }}
table {{ border-collapse: collapse; }} td {{ border: 1px solid #bbb; padding: 3px 10px; }}
img.plot {{ display: block; max-width: 100%; border: 1px solid #ddd; }}
</style></head>
<body>
<h1>{html.escape(title)}</h1>
<p>Errors are setpoint - odometry over the steady window ({result.get('steady_from_s', 5.0):g} s after arming
to the end); times on the bag's clock ({html.escape(str(result.get('receive_clock', '')))} receive times).</p>
<table>{rows}{waypoints}</table>
{plots}</body></html>
"""
