"""Flights read from rosbag2 bags with `rosbags`, and analysed.

The analysis reads a bag with rosbags' ``AnyReader`` and computes the same
steady-state figures as ``quad-smc fly``: errors are setpoint - odometry after
``steady_from`` s of armed flight (arming: the first non-zero command).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quad_sim.config import ConfigError
from quad_sim.rotation import quat_to_euler, wrap_angle

from ..offline.metrics import error_summary
from .writer import RECEIVE_CLOCK_KEY, typestore


@dataclass
class FlightData:
    odom_t: list = field(default_factory=list)
    position: list = field(default_factory=list)
    euler: list = field(default_factory=list)
    setpoint_t: list = field(default_factory=list)
    setpoint: list = field(default_factory=list)          # roll, pitch, yaw, z
    setpoint_pos: list = field(default_factory=list)
    command_t: list = field(default_factory=list)
    command: list = field(default_factory=list)
    command_latency: list = field(default_factory=list)   # bag time - command stamp [s]
    receive_clock: str = "system"                         # bag times: "system" or "simulated"
    measured_t: list = field(default_factory=list)
    measured: list = field(default_factory=list)          # motor_speeds: the rotors' speeds [rad/s]
    controller_t: list = field(default_factory=list)
    controller: list = field(default_factory=list)        # the controller's /diagnostics key-values
    waypoints: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)


def _stamp(h) -> float:
    return h.stamp.sec + h.stamp.nanosec * 1e-9


def open_bag(path: Path, salvage: bool = False):
    """rosbags' reader on a bag folder, opened; ``salvage``: what a damaged MCAP file still holds, read directly
    (:class:`quad_smc.bags.recovery.SalvageReader`). A damaged bag is refused with the recover command named."""
    from rosbags.highlevel import AnyReader

    if not path.exists():
        raise ConfigError(f"{path}: no such bag")
    if salvage:
        from .recovery import SalvageReader
        return SalvageReader(path)
    try:
        reader = AnyReader([path], default_typestore=typestore())
        reader.open()
        return reader
    except Exception as exc:  # noqa: BLE001 - rosbags raises its own types for a broken bag
        hint = ""
        if path.is_dir() and any(path.glob("*.mcap")):
            hint = (f"; if its recorder died, `quad-smc bag recover {path}` rebuilds a readable bag "
                    "(`quad-smc analyze --salvage` reads it as it is)")
        raise ConfigError(f"{path}: not a readable rosbag2 bag ({exc}){hint}") from None


def vehicle_namespaces(path: str | Path, salvage: bool = False) -> list[str]:
    """The namespaces of the vehicles a bag holds (each with its ``odom``): one, or a fleet's (`fly --fleet
    --record`), sorted (a bag keeps its topics in the order the recorder found them)."""
    reader = open_bag(Path(path), salvage)
    try:
        topics = [c.topic for c in reader.connections]
    finally:
        reader.close()
    return sorted({t[:-len("/odom")] for t in topics if t.endswith("/odom") and t.count("/") >= 2})


def read_flight(path: str | Path, namespace: str = "/quad", salvage: bool = False) -> FlightData:
    path, ns = Path(path), namespace.rstrip("/")
    data = FlightData()
    reader_cm = open_bag(path, salvage)
    try:
        wanted = {f"{ns}/odom", f"{ns}/setpoint", f"{ns}/command/motor_speed", f"{ns}/motor_speeds", "/diagnostics"}
        data.counts = {c.topic: c.msgcount for c in reader_cm.connections}
        data.receive_clock = _receive_clock(reader_cm, _custom_data(path))
        conns = [c for c in reader_cm.connections if c.topic in wanted]
        for conn, t_ns, raw in reader_cm.messages(connections=conns) if conns else ():   # [] would read all
            msg = reader_cm.deserialize(raw, conn.msgtype)
            if conn.topic.endswith("/odom"):
                p, o = msg.pose.pose.position, msg.pose.pose.orientation
                data.odom_t.append(_stamp(msg.header))
                data.position.append((p.x, p.y, p.z))
                data.euler.append(quat_to_euler(np.array([[o.w, o.x, o.y, o.z]]))[0])
            elif conn.topic.endswith("/setpoint"):
                o = msg.pose.orientation
                e = quat_to_euler(np.array([[o.w, o.x, o.y, o.z]]))[0]
                data.setpoint_t.append(_stamp(msg.header))
                data.setpoint.append((e[0], e[1], e[2], msg.pose.position.z))
                data.setpoint_pos.append((msg.pose.position.x, msg.pose.position.y, msg.pose.position.z))
            elif conn.topic.endswith("/command/motor_speed"):
                data.command_t.append(_stamp(msg.header))
                data.command.append(list(msg.velocity))
                data.command_latency.append(t_ns / 1e9 - _stamp(msg.header))
            elif conn.topic.endswith("/motor_speeds"):
                data.measured_t.append(_stamp(msg.header))
                data.measured.append(list(msg.velocity))
            else:
                for s in msg.status:
                    if not s.name.startswith(ns + "/"):       # a fleet's bag: another vehicle's node
                        continue
                    if s.name.endswith("attitude_controller"):
                        data.controller_t.append(_stamp(msg.header))
                        data.controller.append({kv.key: kv.value for kv in s.values})
                    if s.name.endswith("position_tracker"):
                        for kv in s.values:
                            if kv.key.startswith("waypoint "):
                                data.waypoints[kv.key[9:]] = dict(x.split("=") for x in kv.value.split())
    finally:
        reader_cm.close()
    return data


def _custom_data(path: Path) -> dict:
    """rosbag2's ``custom_data`` (metadata.yaml, version >= 6) of a bag folder; {} when absent."""
    import yaml
    try:
        info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    except (OSError, KeyError, TypeError, yaml.YAMLError):
        return {}
    return (info.get("custom_data") if isinstance(info, dict) else None) or {}


def _receive_clock(reader, custom: dict) -> str:
    """The clock of a bag's receive times: as the recorder wrote it, else judged from /clock.

    A recorder on simulated time (``ros2 bag record --use-sim-time``) receives each /clock message
    at about the time it carries; on the system clock, at an unrelated epoch.
    """
    if custom.get(RECEIVE_CLOCK_KEY) in ("system", "simulated"):
        return custom[RECEIVE_CLOCK_KEY]
    clocks = [c for c in reader.connections if c.topic == "/clock"]
    offsets = []
    for conn, t_ns, raw in reader.messages(connections=clocks):
        c = reader.deserialize(raw, conn.msgtype).clock
        offsets.append(t_ns - (c.sec * 1_000_000_000 + c.nanosec))
        if len(offsets) == 100:
            break
    return "simulated" if offsets and abs(float(np.median(offsets))) < 1e8 else "system"


def analyze(data: FlightData, steady_from: float = 5.0, until: float | None = None) -> dict:
    """Errors (setpoint - odometry) from ``steady_from`` to ``until`` s after arming (None: the bag's end)."""
    if not data.odom_t or not data.setpoint_t or not data.command_t:
        raise ConfigError("the bag lacks odom, setpoint or command/motor_speed messages: nothing to analyse")
    cmd_t, cmd = np.array(data.command_t), np.array(data.command)
    spinning = np.flatnonzero(cmd.max(axis=1) > 0)
    armed_at = float(cmd_t[spinning[0]]) if spinning.size else float(cmd_t[0])
    t, pos, euler = np.array(data.odom_t), np.array(data.position), np.array(data.euler)
    sp_t, sp, sp_pos = np.array(data.setpoint_t), np.array(data.setpoint), np.array(data.setpoint_pos)
    # The setpoint in force at each odometry sample: the latest one not newer than it.
    idx = np.searchsorted(sp_t, t, side="right") - 1
    end = math.inf if until is None else armed_at + until
    ok = (idx >= 0) & (t >= armed_at + steady_from) & (t <= end)
    if not ok.any():
        raise ConfigError(f"the bag ends before the steady window ({steady_from:g} s after arming)")
    err = sp[idx[ok]] - np.column_stack([euler[ok], pos[ok, 2]])
    err[:, 2] = wrap_angle(err[:, 2])
    out = error_summary(err.mean(axis=0), np.sqrt((err ** 2).mean(axis=0)))
    track = np.linalg.norm(pos[ok, :2] - sp_pos[idx[ok], :2], axis=1)
    out["path_error_rms_m"] = float(np.sqrt((track ** 2).mean()))
    steady_cmd = cmd[(cmd_t >= armed_at + steady_from) & (cmd_t <= end)]
    out["chattering"] = float(np.abs(np.diff(steady_cmd, axis=0)).mean()) if len(steady_cmd) > 1 else 0.0
    # Receive time - stamp is a latency on the system clock only: on simulated time it counts /clock
    # steps (the recorder's clock is one behind the command, or more), so it is left out.
    out["receive_clock"] = data.receive_clock
    if data.receive_clock == "system":
        lat = np.array(data.command_latency) * 1e3
        out["latency_median_ms"], out["latency_p99_ms"] = float(np.median(lat)), float(np.percentile(lat, 99))
    else:
        out["latency_median_ms"] = out["latency_p99_ms"] = None
    out["armed_at_s"], out["duration_s"], out["steady_samples"] = armed_at, float(t[-1] - armed_at), int(ok.sum())
    out["steady_from_s"] = steady_from
    out["waypoints"] = [{"name": n, "arrival_s": float(w["arrival_s"]) - armed_at, "error_m": float(w["error_m"])}
                        for n, w in data.waypoints.items()]
    out["message_counts"] = data.counts
    return out


def plot_flights(flights: dict[str, FlightData], out: Path) -> list[Path]:
    """Roll and pitch (paper Figs. 14-17), altitude (18), yaw (19) and the x-y path (21)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    for label, d in flights.items():
        t, e, pos = np.array(d.odom_t), np.degrees(np.array(d.euler)), np.array(d.position)
        for ax, series, name in zip(axes, (e[:, 0], e[:, 1], pos[:, 2], e[:, 2]), ("roll", "pitch", "altitude", "yaw")):
            ax.plot(t, series, lw=0.9, label=f"{label}: {name}")
    for label, d in flights.items():
        st, sp = np.array(d.setpoint_t), np.array(d.setpoint)
        for ax, series in zip(axes, (np.degrees(sp[:, 0]), np.degrees(sp[:, 1]), sp[:, 3], np.degrees(sp[:, 2]))):
            ax.plot(st, series, "k--", lw=0.8, label=f"{label}: setpoint")
    for ax, ylabel in zip(axes, ("roll [deg]", "pitch [deg]", "altitude [m]", "yaw [deg]")):
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Recorded flight: roll, pitch (paper Figs. 14-17), altitude (Fig. 18), yaw (Fig. 19)", fontsize=10)
    fig.tight_layout()
    paths.append(out / "flight_attitude.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6.5, 6))
    for label, d in flights.items():
        pos = np.array(d.position)
        ax.plot(pos[:, 0], pos[:, 1], lw=1.0, label=f"{label}: path")
        sp = np.array(d.setpoint_pos)
        ax.plot(sp[:, 0], sp[:, 1], "k--", lw=0.8, label=f"{label}: reference")
        for name, w in d.waypoints.items():
            i = int(np.argmin(np.abs(np.array(d.odom_t) - float(w["arrival_s"]))))
            ax.annotate(name, pos[i, :2], fontsize=11, fontweight="bold")
    ax.set_xlabel("x [m] (odom, east)")
    ax.set_ylabel("y [m] (odom, north)")
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("x-y path through the waypoints (paper Fig. 21)", fontsize=10)
    fig.tight_layout()
    paths.append(out / "flight_path.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths
