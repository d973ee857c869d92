"""What `quad-smc fly` makes of a flight: the monitor's log, when to arm, the summary. No ROS in here."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quad_sim.config import package_share
from quad_sim.rotation import quat_to_euler, wrap_angle

from ..offline.metrics import error_summary

DIVERGED_TILT_DEG = 60.0


@dataclass
class FlightLog:
    """What the monitor accumulates; errors are setpoint - odometry from ``steady_from`` s after arming to
    ``until`` s after it (the flight's duration: not the samples that come while the flight is torn down)."""

    steady_from: float
    until: float = float("inf")
    armed_at: float | None = None         # simulated time of arming (the controller's armed_at_s)
    armed_at_wall: float | None = None    # ... and wall time (UNIX), the controller's armed_at_wall
    setpoint: np.ndarray | None = None
    n: int = 0
    sums: np.ndarray = field(default_factory=lambda: np.zeros(4))
    squares: np.ndarray = field(default_factory=lambda: np.zeros(4))
    last_t: float = 0.0
    last_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    window_position: np.ndarray = field(default_factory=lambda: np.zeros(3))   # the last one in the window
    last_target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    diverged: str = ""
    estop: str = ""
    failsafe: str = ""            # the controller's first report of a failsafe (or of landing after one)
    tracker_seen: bool = False    # a report of the position tracker came
    mission_done: bool = False    # the tracker reported its last waypoint's hold complete
    flown: float | None = None    # simulated time from arming to the landing [s]
    waypoints: dict = field(default_factory=dict)
    controller_diag: dict = field(default_factory=dict)
    simulator_diag: dict = field(default_factory=dict)
    mission_names: tuple = ()     # the waypoints whose holds end the mission (none: hover until the end)
    # Odometry and setpoints as they come, paired in apply_queued: stamps [ns], newest of each.
    queued: list = field(default_factory=list)
    newest_setpoint: int = -1
    newest_odom: int = 0

    def queue(self, stamp_ns: int, is_odom: bool, position, orientation) -> None:
        """An odometry sample or a setpoint (position, orientation w x y z), to pair in :meth:`apply_queued`."""
        if is_odom:
            self.newest_odom = max(self.newest_odom, stamp_ns)
        else:
            self.newest_setpoint = max(self.newest_setpoint, stamp_ns)
        self.queued.append((stamp_ns, int(is_odom), position, orientation))   # a setpoint first at one stamp

    def apply_queued(self, hold_samples: int) -> None:
        """Pair as `quad-smc analyze` pairs them in a bag: each odometry sample with the latest setpoint
        stamped no later than it. A sample waits until a setpoint that new has come (the tracker answers
        each odometry sample with one of the same stamp), or, without a tracker answering, until
        ``hold_samples`` wait."""
        self.queued.sort(key=lambda s: s[:2])
        waiting = sum(kind for _, kind, _, _ in self.queued)
        done = 0
        for stamp_ns, kind, p, q in self.queued:
            if kind == 1:
                if stamp_ns > self.newest_setpoint and waiting <= hold_samples:
                    break                            # its setpoint may still be on its way
                self.on_odom(stamp_ns * 1e-9, np.array(p), np.array(q))
                waiting -= 1
            else:
                e = quat_to_euler(np.array([q]))[0]
                self.setpoint = np.array([e[0], e[1], e[2], p[2]])
            done += 1
        del self.queued[:done]

    def on_odom(self, t: float, pos: np.ndarray, q: np.ndarray) -> None:
        self.last_t, self.last_position = t, pos
        euler = quat_to_euler(q[None])[0]
        if not np.isfinite(pos).all() or np.degrees(np.abs(euler[:2])).max() > DIVERGED_TILT_DEG:
            self.diverged = f"attitude or position diverged at t = {t:.2f} s"
        if self.armed_at is not None and t <= self.armed_at + self.until:
            self.window_position = pos
        if self.armed_at is None or self.setpoint is None or not \
                self.armed_at + self.steady_from <= t <= self.armed_at + self.until:
            return
        err = self.setpoint - np.array([*euler, pos[2]])
        err[2] = wrap_angle(err[2])
        self.n += 1
        self.sums += err
        self.squares += err * err

    def on_diagnostics(self, name: str, kv: dict, watched: bool) -> None:
        """A node's /diagnostics key-values (the fields docs/interfaces.md lists; no message text read)."""
        if name.endswith("simulator"):
            self.simulator_diag = kv
        elif name.endswith("attitude_controller"):
            self.controller_diag = kv
            if kv.get("mode") == "emergency_stop":
                self.estop = kv.get("reason", "")
            if kv.get("failsafe_at_s") and not self.failsafe:
                self.failsafe = kv.get("reason", "")
            if not watched:
                self.check_tilt(kv)
        elif name.endswith("position_tracker"):
            self.tracker_seen = True
            for k, v in kv.items():
                if k.startswith("waypoint "):
                    self.waypoints[k[len("waypoint "):]] = dict(x.split("=") for x in v.split())
            self.mission_done = bool(self.mission_names) and all(n in self.waypoints for n in self.mission_names)

    def check_tilt(self, controller_diag: dict) -> None:
        """Divergence from the controller's reports, when odometry is not watched."""
        try:
            tilt = max(abs(float(controller_diag["roll_deg"])), abs(float(controller_diag["pitch_deg"])))
        except (KeyError, ValueError):
            return
        if not tilt <= DIVERGED_TILT_DEG:
            self.diverged = f"attitude diverged (the controller reports a tilt of {tilt:.1f} deg)"

    def summary(self, watched: bool = True) -> dict:
        """The error summary; ``watched`` False (odometry not taken): its fields are None."""
        n = max(self.n, 1)
        out = error_summary(self.sums / n, np.sqrt(self.squares / n))
        if not watched:
            out = dict.fromkeys(out)
        out["steady_samples"] = self.n
        # At the end of the window (before the landing), and the altitude where the flight ended.
        out["final_position_error_m"] = (float(np.linalg.norm(self.window_position - self.last_target))
                                         if watched and self.last_target is not None else None)
        out["final_position_m"] = self.last_position.tolist() if watched else None
        out["final_altitude_m"] = float(self.last_position[2]) if watched else number(
            self.controller_diag.get("altitude_m"))
        return out


def waiting_for(service_ready: bool, sim_time: float, tracker_up: bool, lockstep: bool,
                stepping_in_lockstep: bool) -> list[str]:
    """What the flight still waits for before it arms (nothing: arm): the controller's arm service, the
    simulator's (or driver's) first samples, the tracker answering them and, in lockstep, the simulator's
    latest report saying it steps in lockstep.

    Why each: armed before the simulator steps in lockstep, a flight starts from a controller still
    catching up; armed before the tracker answers, the controller idles on the ground without a setpoint
    while a plant on the wall clock runs on (BENCHMARKS.md, "Why the code waits where it does"). When in
    simulated time it arms does not matter: the tracker starts its mission on arming.
    """
    missing = []
    if not service_ready:
        missing.append("the controller's arm service")
    if not sim_time > 0.0:
        missing.append("odometry")
    if not tracker_up:
        missing.append("the tracker's setpoints")
    if lockstep and not stepping_in_lockstep:
        missing.append("the simulator stepping in lockstep")
    return missing


def number(text: str | None) -> float | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        return None

def lockstep_broken(sim: dict) -> str:
    """Why a lockstep flight is no longer a function of its inputs, from the simulator's last report ("" when
    it is): a step that went on without the controller's answer or acknowledgement, named."""
    waits = {"lockstep_timeouts": "no command answered an IMU sample", "input_timeouts": "an input went "
             "unacknowledged"}
    said = [f"{text} within lockstep_timeout ({int(number(sim.get(key)))} times)" for key, text in waits.items()
            if number(sim.get(key))]
    if not said:
        return ""
    return (f"lockstep broken: {'; '.join(said)}, last {sim.get('silent', '?')}: the controller or the tracker "
            "fell silent (the node logs say which); this flight is not a function of its inputs")



def add_stack_report(summary: dict, log: FlightLog) -> None:
    """What tells a flight that went wrong from a controller that did, from the nodes' last reports: a
    ``stack`` section, and a broken lockstep fails the flight."""
    ctl, sim = log.controller_diag, log.simulator_diag
    summary["stack"] = {"controller_mode": ctl.get("mode"), "controller_reason": ctl.get("reason", ""),
                        "setpoint_lag_max_s": number(ctl.get("setpoint_lag_max_s")),
                        "lockstep_timeouts": number(sim.get("lockstep_timeouts")),
                        "input_timeouts": number(sim.get("input_timeouts")),
                        "watchdog_stops": number(sim.get("watchdog_stops"))}
    broken = lockstep_broken(sim)
    if broken and summary["ok"]:
        summary["ok"], summary["failure"] = False, broken


def flight_summary(log: FlightLog, args, failure: str, rtf: float, domain: int, folder, mission=None,
                   truth=None) -> dict:
    """The summary `fly` prints (`--json`: this dict). ``mission`` (a fleet's vehicle): its waypoint names and
    where it ends (default: the tracker's, of ``args.mission``); ``truth``: its rotors (default: of the args)."""
    names = list(mission_names(args.mission)) if mission is None else list(mission[0])
    waypoints = []
    for name in names:
        w = log.waypoints.get(name)
        waypoints.append({"name": name, "reached": w is not None,
                          "arrival_s": None if w is None else float(w["arrival_s"]) - (log.armed_at or 0.0),
                          "error_m": None if w is None else float(w["error_m"]),
                          "max_error_m": None if w is None else float(w["max_error_m"])})
    log.last_target = _mission_end(args.mission) if mission is None else mission[1]
    # A flight the controller ended in a failsafe descent failed, whether or not it saw the waypoints first.
    failure = failure or (f"the controller went to failsafe ({log.failsafe})" if log.failsafe else "")
    ok = not failure and all(w["reached"] for w in waypoints)
    summary = {"ok": ok, "failure": failure or ("" if ok else "not every waypoint was reached"),
               "vehicle": args.vehicle, "rotors": args.truth or args.rotors, "controller": args.controller,
               "mission": args.mission, "duration_s": args.duration, "flown_s": log.flown, "seed": args.seed,
               "faults": list(getattr(args, "fault", [])),
               "waypoints": waypoints, **log.summary(args.monitor == "streams"), "armed_at_s": log.armed_at,
               "armed_at_wall": log.armed_at_wall, "rtf": rtf, "monitor": args.monitor, "domain_id": domain,
               "logs": str(folder)}
    integ = {k[len("oc_integral_"):]: float(v) for k, v in log.controller_diag.items()
             if k.startswith("oc_integral_")}
    if args.plant == "external":
        summary["rotors"] = "external"
    if args.record:
        summary["bag"] = str(Path(args.record).resolve())
    if integ and args.plant == "external":
        summary["oc_integrals"] = integ
    elif integ:
        summary["oc_integrals"] = integ
        from quad_sim.vehicle import load_vehicle

        from ..rotors.identification import asymmetry, load_rotor_model
        vehicle = load_vehicle(args.vehicle)
        truth = truth or (load_rotor_model(args.truth) if args.truth else vehicle.rotor_set(args.rotors))
        diag = log.controller_diag
        summary["lift_asymmetry_estimate"] = {"roll": float(diag["lift_asymmetry_roll"]),
                                              "pitch": float(diag["lift_asymmetry_pitch"])}
        summary["lift_asymmetry_truth"] = dict(zip(("roll", "pitch"), asymmetry(vehicle, truth.k).tolist()))
    return summary




def _tracker_defaults() -> dict:
    from quad_sim.config import read_param_file, validate

    from ..mission.tracker import TRACKER_SCHEMA
    pf = read_param_file(package_share() / "config" / "tracker.yaml", ["position_tracker"])
    return validate(TRACKER_SCHEMA, pf.values, pf.where, allow_unknown=True)


def mission_names(mission: str):
    fixed = {"hover": ["hover"], "none": []}
    return fixed[mission] if mission in fixed else _tracker_defaults()["waypoints.names"]


def _mission_end(mission: str) -> np.ndarray | None:
    """Where the mission ends (none: nowhere)."""
    p = _tracker_defaults()
    if mission == "none":
        return None
    if mission == "hover":
        return np.array(p["hover_position"])
    return np.array([p["waypoints.x"][-1], p["waypoints.y"][-1], p["waypoints.z"][-1]])


def print_summary(s: dict) -> None:
    print(f"{'OK' if s['ok'] else 'FAILED'}: {s['vehicle']} quadrotor, {s['rotors']} rotors, controller "
          f"{s['controller']}, mission {s['mission']}, {s['duration_s']:g} s" +
          ("" if s["ok"] else f" - {s['failure']}"))
    for w in s["waypoints"]:
        if w["reached"]:
            print(f"  {w['name']:<6} reached {w['arrival_s']:6.2f} s after arming, mean distance during the "
                  f"hold {w['error_m']:.3f} m (max {w['max_error_m']:.3f} m)")
        else:
            print(f"  {w['name']:<6} not reached")
    if "landed" in s:
        alt = s.get("final_altitude_m")
        print(f"  {'landed' if s['landed'] else 'NOT landed'}" + (
            "" if alt is None else f", final altitude {alt:.3f} m") + (" (interrupted: Ctrl-C)" if s.get("interrupted")
                                                                       else ""))
    if s["roll_mean_deg"] is None:
        print("  steady-state error and final position not watched (--monitor diagnostics); "
              f"real-time factor {s['rtf']:.2f}; node logs in {s['logs']}")
    else:
        print(f"  steady-state mean error  roll {s['roll_mean_deg']:+.3f} deg  pitch {s['pitch_mean_deg']:+.3f} deg"
              f"  yaw {s['yaw_mean_deg']:+.3f} deg  altitude {s['alt_mean_m']:+.4f} m")
        error = s["final_position_error_m"]
        print(f"  final position ({', '.join(f'{v:.2f}' for v in s['final_position_m'])}) m" +
              ("" if error is None else f", {error:.3f} m from the mission's end") +
              f"; real-time factor {s['rtf']:.2f}; node logs in {s['logs']}")
    if s.get("config_files"):
        print("  config: " + ", ".join(s["config_files"]))


def cpu_seconds(pids: dict[str, int]) -> dict[str, float]:
    """CPU time (user + system) each process ({name: pid}) has used so far [s]; a gone one is left out."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for name, pid in pids.items():
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            out[name] = (int(fields[11]) + int(fields[12])) / tick
        except (OSError, IndexError, ValueError):
            pass
    return out
