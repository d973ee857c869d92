"""`quad-smc fly`: the whole stack as separate processes, as a launch file would start it.

Starts ``simulator``, ``attitude_controller`` and ``position_tracker`` in a
fresh ROS domain (localhost discovery), each with its parameter files, arms
the controller, watches the flight from a monitor node, prints a summary and
tears everything down at the end, on Ctrl-C, or when something fails.

The monitor takes odometry and setpoints (100 Hz each) for the attitude-error
summary; ``--monitor diagnostics`` watches /diagnostics only (1 Hz): no error
summary, but no observer on the stack's streams either. In lockstep that
observer costs the stack about a sixth of its speed on two cores (each sample
wakes one more process), so the benchmark measures the stack's speed so.

The summary's ``stack`` entry carries the nodes' last word on how the flight
went as a system: the controller's mode, the largest setpoint lag (the outer
loop's delay), the simulator's lockstep timeouts and watchdog stops: what
tells a stack that fell behind from a controller that flew differently.
"""
from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from quad_sim.config import ConfigError, package_share
from quad_sim.rotation import quat_to_euler, wrap_angle
from quad_sim.vehicle import load_vehicle

from ..gains import gains_file
from ..metrics import error_summary

NODES = ("simulator", "attitude_controller", "position_tracker")
MONITOR_PERIOD_S = 0.01          # the monitor takes odometry and setpoints this often [s, wall]
HOLD_SAMPLES = 50                # odometry samples it holds at most for their setpoints
ARM_RESEND_S = 5.0               # ask the controller to arm again after this long without an answer [s]
DIVERGED_TILT_DEG = 60.0


@dataclass
class FlightLog:
    """What the monitor accumulates; errors are setpoint - odometry from ``steady_from`` s after arming to
    ``until`` s after it (the flight's duration: not the samples that come while the flight is torn down)."""

    steady_from: float
    until: float = float("inf")
    armed_at: float | None = None
    setpoint: np.ndarray | None = None
    n: int = 0
    sums: np.ndarray = field(default_factory=lambda: np.zeros(4))
    squares: np.ndarray = field(default_factory=lambda: np.zeros(4))
    last_t: float = 0.0
    last_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    last_target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    diverged: str = ""
    estop: str = ""
    failsafe: str = ""            # the controller's first report of a failsafe (or of landing after one)
    tracker_seen: bool = False    # a report of the position tracker came
    waypoints: dict = field(default_factory=dict)
    controller_diag: dict = field(default_factory=dict)
    simulator_diag: dict = field(default_factory=dict)

    def on_odom(self, t: float, pos: np.ndarray, q: np.ndarray) -> None:
        self.last_t, self.last_position = t, pos
        euler = quat_to_euler(q[None])[0]
        if not np.isfinite(pos).all() or np.degrees(np.abs(euler[:2])).max() > DIVERGED_TILT_DEG:
            self.diverged = f"attitude or position diverged at t = {t:.2f} s"
        if self.armed_at is None or self.setpoint is None or not \
                self.armed_at + self.steady_from <= t <= self.armed_at + self.until:
            return
        err = self.setpoint - np.array([*euler, pos[2]])
        err[2] = wrap_angle(err[2])
        self.n += 1
        self.sums += err
        self.squares += err * err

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
        out["final_position_error_m"] = (float(np.linalg.norm(self.last_position - self.last_target)) if watched
                                         else None)
        return out


def waiting_for(service_ready: bool, sim_time: float, tracker_up: bool, lockstep: bool,
                stepping_in_lockstep: bool) -> list[str]:
    """What the flight still waits for before it arms (nothing: arm): the controller's arm service, the
    simulator's (or driver's) first samples, the tracker answering them and, in lockstep, the simulator's
    latest report saying it steps in lockstep.

    Until the controller's first answer the simulator steps in real time, and a flight armed then starts
    from a controller still catching up: of 36 conventional-SMC hovers, the 2 armed so had a mean pitch 0.08
    and 0.11 deg off the offline run's, the 34 others 0.012 at most. (When in simulated time it arms does not
    matter: the tracker starts its mission on arming.) Armed before the tracker answers, the controller
    idles on the ground without a setpoint while the tracker starts up beside a plant on the wall clock (a
    driver, or ``--real-time``); a CI flight with a driver ended disarmed after a failsafe without one
    setpoint taken while armed. In lockstep the simulator waits for the tracker's odometry subscription;
    on the wall clock nothing did.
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


def _number(text: str | None) -> float | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def _armed_at(answer: str, fallback: float) -> float:
    """The simulated time of arming from the arm service's answer ("... after the IMU sample at t = T s"):
    without odometry the monitor's own clock is the simulator's report, a second coarse."""
    found = re.search(r"at t = ([0-9.]+) s", answer)
    return float(found.group(1)) if found else fallback


def _write_params(folder: Path, name: str, node: str, values: dict) -> Path:
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": values}}))   # one file per node
    return path


def node_commands(args, folder: Path, namespace: str) -> dict[str, list[str]]:
    cfg = package_share() / "config"
    external = args.plant == "external"
    vehicle = args.vehicle
    controller_file = args.gains or gains_file(load_vehicle(vehicle).name)
    sim = {"vehicle": vehicle, "rotor_set": args.rotors, "seed": args.seed, "lockstep": not args.real_time,
           "wait_for_subscribers": ["imu/data", "odom"]}        # time starts once controller and tracker listen
    if args.truth:
        sim["truth_file"] = str(Path(args.truth).resolve())
    ctl = {"vehicle": vehicle, "controller": args.controller, "use_sim_time": not external}
    if args.model:
        ctl["model_file"] = str(Path(args.model).resolve())
    trk = {"mission": args.mission, "use_sim_time": not external}
    for node, values in (("simulator", sim), ("attitude_controller", ctl), ("position_tracker", trk)):
        values.update(args.overrides.get(node, {}))
    files = {
        "simulator": [cfg / "simulator.yaml", _write_params(folder, "simulator", "simulator", sim)],
        "attitude_controller": [Path(controller_file),
                                _write_params(folder, "controller", "attitude_controller", ctl)],
        "position_tracker": [cfg / "tracker.yaml", _write_params(folder, "tracker", "position_tracker", trk)],
    }
    if external:
        del files["simulator"]        # a driver started on its own takes its place
    cmds = {}
    for node, paths in files.items():
        cmd = [sys.executable, "-m", f"quad_smc.nodes.{node}", "--ros-args", "-r", f"__ns:={namespace}"]
        for p in paths:
            cmd += ["--params-file", str(p)]
        cmds[node] = cmd
    if args.record:
        rec = {"output": str(Path(args.record).resolve()), "use_sim_time": not external}
        cmds["recorder"] = [sys.executable, "-m", "quad_smc.nodes.recorder", "--ros-args", "-r", f"__ns:={namespace}",
                            "--params-file", str(_write_params(folder, "recorder", "recorder", rec))]
    return cmds


class Flight:
    def __init__(self, args):
        self.args = args
        self.domain = args.domain if args.domain is not None else random.randint(1, 200)
        self.env = {**os.environ, "ROS_DOMAIN_ID": str(self.domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        self.folder = Path(tempfile.mkdtemp(prefix="quad-smc-fly-"))
        self.procs: dict[str, subprocess.Popen] = {}
        self.log = FlightLog(steady_from=args.steady_from, until=args.duration)

    def start(self) -> None:
        for node, cmd in node_commands(self.args, self.folder, self.args.namespace).items():
            out = open(self.folder / f"{node}.log", "w")
            self.procs[node] = subprocess.Popen(cmd, env=self.env, stdout=out, stderr=subprocess.STDOUT,
                                                start_new_session=True)

    def dead(self) -> str:
        for node, proc in self.procs.items():
            if proc.poll() is not None:
                tail = (self.folder / f"{node}.log").read_text().strip().splitlines()[-3:]
                return f"node {node} exited with status {proc.returncode}: " + " | ".join(tail)
        return ""

    def cpu_seconds(self) -> dict[str, float]:
        """CPU time (user + system) each node process has used so far."""
        tick = os.sysconf("SC_CLK_TCK")
        out = {}
        for node, proc in self.procs.items():
            try:
                fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
                out[node] = (int(fields[11]) + int(fields[12])) / tick
            except (OSError, IndexError, ValueError):
                pass
        return out

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 10.0
        for proc in self.procs.values():
            try:
                proc.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()

    def run(self) -> dict:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry
        from std_srvs.srv import SetBool

        from .common import SENSOR_BURST_QOS
        from .executor import LeanExecutor
        from .wire import decode_odometry, decode_pose_stamped

        args, log = self.args, self.log
        streams_watched = args.monitor == "streams"
        ns = args.namespace.rstrip("/")
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=self.domain)
        node = rclpy.create_node("flight_monitor", context=context)

        # Odometry and setpoints are taken in batches (every MONITOR_PERIOD_S, everything queued) and
        # paired as `quad-smc analyze` pairs them in a bag: each odometry sample with the latest setpoint
        # stamped no later than it. A sample waits until a setpoint that new has come (the tracker
        # answers each odometry sample with one of the same stamp), or, without a tracker answering,
        # until HOLD_SAMPLES wait. Woken for each sample, this monitor had used a third more CPU beside
        # the three nodes it measures.
        pending, newest_setpoint, newest_odom = [], [-1], [0]     # stamps [ns]
        sim_clock = []            # (simulated s, monotonic s) of each simulator report: the time without odometry

        def on_odom(raw):
            sec, nanosec, p, q, _, _ = decode_odometry(raw)
            stamp_ns = sec * 1_000_000_000 + nanosec
            newest_odom[0] = max(newest_odom[0], stamp_ns)      # simulated time now, held samples or not
            pending.append((stamp_ns, 1, p, q))

        def on_setpoint(raw):
            sec, nanosec, p, q = decode_pose_stamped(raw)
            stamp_ns = sec * 1_000_000_000 + nanosec
            newest_setpoint[0] = max(newest_setpoint[0], stamp_ns)
            pending.append((stamp_ns, 0, p, q))          # before an odometry sample of the same stamp

        def apply_samples():
            pending.sort(key=lambda s: s[:2])
            waiting = sum(kind for _, kind, _, _ in pending)
            done = 0
            for stamp_ns, kind, p, q in pending:
                if kind == 1:
                    if stamp_ns > newest_setpoint[0] and waiting <= HOLD_SAMPLES:
                        break                            # its setpoint may still be on its way
                    log.on_odom(stamp_ns * 1e-9, np.array(p), np.array(q))
                    waiting -= 1
                else:
                    e = quat_to_euler(np.array([q]))[0]
                    log.setpoint = np.array([e[0], e[1], e[2], p[2]])
                done += 1
            del pending[:done]

        def on_diag(m):
            for s in m.status:
                kv = {v.key: v.value for v in s.values}
                if s.name.endswith("simulator"):
                    log.simulator_diag = kv
                    if "sim_time_s" in kv:
                        sim_clock.append((float(kv["sim_time_s"]), time.monotonic()))
                if s.name.endswith("attitude_controller"):
                    log.controller_diag = kv
                    if kv.get("mode") == "emergency_stop":
                        log.estop = s.message
                    if "failsafe" in s.message and not log.failsafe:
                        log.failsafe = kv.get("reason") or s.message
                    if not streams_watched:
                        log.check_tilt(kv)
                if s.name.endswith("position_tracker"):
                    log.tracker_seen = True
                    for k, v in kv.items():
                        if k.startswith("waypoint "):
                            log.waypoints[k[len("waypoint "):]] = dict(x.split("=") for x in v.split())

        streams = [node.create_subscription(Odometry, f"{ns}/odom", on_odom, SENSOR_BURST_QOS, raw=True),
                   node.create_subscription(PoseStamped, f"{ns}/setpoint", on_setpoint, SENSOR_BURST_QOS,
                                            raw=True)] if streams_watched else []   # every sample, in bursts
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
        arm = node.create_client(SetBool, f"{ns}/arm")
        executor = LeanExecutor(node, lazy_topics=tuple(s.topic_name for s in streams))

        def watch(seconds: float) -> None:
            """Wait up to ``seconds`` for diagnostics and service answers; then take the streams."""
            executor.spin_once(timeout_sec=min(seconds, MONITOR_PERIOD_S))
            apply_samples()

        def sim_now() -> float:
            if streams_watched:
                return newest_odom[0] * 1e-9
            return sim_clock[-1][0] if sim_clock else 0.0

        failure, wall_start, sim_start, cpu_start = "", time.monotonic(), 0.0, {}
        try:
            deadline = time.monotonic() + 60.0
            lockstep = args.plant == "sim" and args.overrides.get("simulator", {}).get("lockstep", not args.real_time)
            while missing := waiting_for(arm.service_is_ready(), sim_now(),
                                         newest_setpoint[0] >= 0 if streams_watched else log.tracker_seen,
                                         lockstep, log.simulator_diag.get("mode") == "lockstep"):
                watch(0.1)
                failure = self.dead() or (" and ".join(missing) + " did not appear within 60 s"
                                          if time.monotonic() > deadline else "")
                if failure:
                    raise RuntimeError(failure)
            # Asked again without an answer: a client that sees the service may not be matched on the
            # service's side yet, and the answer is then lost (seen under load, here and by others with
            # rclcpp clients; asked again, the service answers).
            future, asked = arm.call_async(SetBool.Request(data=True)), time.monotonic()
            while not future.done():
                watch(0.1)
                if self.dead():
                    raise RuntimeError(self.dead())
                if time.monotonic() > deadline:
                    raise RuntimeError("the controller's arm service did not answer within 60 s")
                if time.monotonic() - asked > ARM_RESEND_S:
                    arm.remove_pending_request(future)
                    future, asked = arm.call_async(SetBool.Request(data=True)), time.monotonic()
            log.armed_at = sim_start = sim_now() if streams_watched else _armed_at(future.result().message, sim_now())
            wall_start, cpu_start = time.monotonic(), self.cpu_seconds()
            if not args.json:
                print(f"armed at t = {log.armed_at:.2f} s (domain {self.domain}); flying {args.mission} "
                      f"for {args.duration:g} s of simulated time", file=sys.stderr)
            wall_limit = time.monotonic() + args.duration / 0.2 + 30.0
            while sim_now() < log.armed_at + args.duration:
                watch(0.1)
                failure = self.dead() or log.diverged or (f"emergency stop: {log.estop}" if log.estop else "")
                if not failure and time.monotonic() > wall_limit:
                    failure = "the flight ran slower than 0.2x real time; stopped"
                if failure:
                    break
            # A last spin for the diagnostics that report the final arrivals.
            end = time.monotonic() + 0.3
            while time.monotonic() < end:
                watch(0.05)
        except RuntimeError as exc:
            failure = str(exc)
        finally:
            wall = time.monotonic() - wall_start
            cpu = {k: v - cpu_start.get(k, 0.0) for k, v in self.cpu_seconds().items()}   # the flight's, not start-up's
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=context)
        if streams_watched:
            rtf = (sim_now() - sim_start) / max(wall, 1e-9)
        else:       # between the first and the last report of the flight, each dated on arrival
            seen = [c for c in sim_clock if c[0] >= sim_start]
            rtf = (seen[-1][0] - seen[0][0]) / max(seen[-1][1] - seen[0][1], 1e-9) if len(seen) > 1 else 0.0
        summary = self._summary(failure, rtf)
        summary["cpu_s"] = cpu
        summary["wall_s"] = wall
        latency = {k: float(v) for k, v in log.simulator_diag.items() if k.startswith(("latency", "late"))}
        if latency:
            summary["latency"] = latency
        # What tells a flight that went wrong from a controller that did: the last reports of the nodes.
        ctl, sim = log.controller_diag, log.simulator_diag
        summary["stack"] = {"controller_mode": ctl.get("mode"), "controller_reason": ctl.get("reason", ""),
                            "setpoint_lag_max_s": _number(ctl.get("setpoint_lag_max_s")),
                            "lockstep_timeouts": _number(sim.get("lockstep_timeouts")),
                            "watchdog_stops": _number(sim.get("watchdog_stops"))}
        return summary

    def _summary(self, failure: str, rtf: float) -> dict:
        log, args = self.log, self.args
        names = list(_mission_names(args.mission))
        waypoints = []
        for name in names:
            w = log.waypoints.get(name)
            waypoints.append({"name": name, "reached": w is not None,
                              "arrival_s": None if w is None else float(w["arrival_s"]) - (log.armed_at or 0.0),
                              "error_m": None if w is None else float(w["error_m"]),
                              "max_error_m": None if w is None else float(w["max_error_m"])})
        log.last_target = _mission_end(args.mission)
        # A flight the controller ended in a failsafe descent failed, whether or not it saw the waypoints first.
        failure = failure or (f"the controller went to failsafe ({log.failsafe})" if log.failsafe else "")
        ok = not failure and all(w["reached"] for w in waypoints)
        summary = {"ok": ok, "failure": failure or ("" if ok else "not every waypoint was reached"),
                   "vehicle": args.vehicle, "rotors": args.truth or args.rotors, "controller": args.controller,
                   "mission": args.mission, "duration_s": args.duration, "seed": args.seed,
                   "waypoints": waypoints, **log.summary(args.monitor == "streams"), "armed_at_s": log.armed_at,
                   "rtf": rtf, "monitor": args.monitor, "domain_id": self.domain,
                   "logs": str(self.folder)}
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

            from ..identification import asymmetry, load_rotor_model
            vehicle = load_vehicle(args.vehicle)
            truth = load_rotor_model(args.truth) if args.truth else vehicle.rotor_set(args.rotors)
            diag = log.controller_diag
            summary["lift_asymmetry_estimate"] = {"roll": float(diag["lift_asymmetry_roll"]),
                                                  "pitch": float(diag["lift_asymmetry_pitch"])}
            summary["lift_asymmetry_truth"] = dict(zip(("roll", "pitch"), asymmetry(vehicle, truth.k).tolist()))
        return summary


def _tracker_defaults() -> dict:
    from quad_sim.config import read_param_file, validate

    from ..tracker import TRACKER_SCHEMA
    pf = read_param_file(package_share() / "config" / "tracker.yaml", ["position_tracker"])
    return validate(TRACKER_SCHEMA, pf.values, pf.where, allow_unknown=True)


def _mission_names(mission: str):
    return ["hover"] if mission == "hover" else _tracker_defaults()["waypoints.names"]


def _mission_end(mission: str) -> np.ndarray:
    p = _tracker_defaults()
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
    if s["roll_mean_deg"] is None:
        print("  steady-state error and final position not watched (--monitor diagnostics); "
              f"real-time factor {s['rtf']:.2f}; node logs in {s['logs']}")
        return
    print(f"  steady-state mean error  roll {s['roll_mean_deg']:+.3f} deg  pitch {s['pitch_mean_deg']:+.3f} deg  "
          f"yaw {s['yaw_mean_deg']:+.3f} deg  altitude {s['alt_mean_m']:+.4f} m")
    print(f"  final position error {s['final_position_error_m']:.3f} m; real-time factor {s['rtf']:.2f}; "
          f"node logs in {s['logs']}")


def parse_overrides(items: list[str]) -> dict[str, dict]:
    """``NODE:NAME=VALUE`` items (VALUE read as YAML) as {node: {name: value}}; the node validates the value."""
    out: dict[str, dict] = {}
    if not items:
        return out
    from .attitude_controller import SCHEMA as CONTROLLER_SCHEMA
    from .position_tracker import SCHEMA as TRACKER_SCHEMA
    from .simulator import SCHEMA as SIMULATOR_SCHEMA
    floats = {node: {p.name for p in schema if p.kind == "float"} for node, schema in
              zip(NODES, (SIMULATOR_SCHEMA, CONTROLLER_SCHEMA, TRACKER_SCHEMA))}
    for item in items:
        node, sep, rest = item.partition(":")
        name, eq, value = rest.partition("=")
        if not (sep and eq and name) or node not in NODES:
            raise ConfigError(f"--param '{item}': expected NODE:NAME=VALUE with NODE one of {', '.join(NODES)}")
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise ConfigError(f"--param '{item}': the value is not YAML ({exc.problem})") from None
        if name in floats[node] and type(value) is int:
            value = float(value)             # YAML reads 0 as an integer; the parameter is a double
        out.setdefault(node, {})[name] = value
    return out


def fly(args) -> int:
    args.overrides = parse_overrides(args.param)
    if args.duration is None:
        args.duration = 40.0 if args.mission == "waypoints" else 30.0
    if not 6.0 <= args.duration <= 3600.0:
        raise ConfigError(f"--duration: expected 6 to 3600 s, got {args.duration:g}")
    if args.domain is not None and not 0 <= args.domain <= 232:
        raise ConfigError(f"--domain: expected a ROS domain id from 0 to 232, got {args.domain}")
    from quad_sim.vehicle import load_vehicle
    load_vehicle(args.vehicle).rotor_set(args.rotors)      # fail before starting anything
    if args.monitor == "diagnostics" and args.plant == "external":
        raise ConfigError("--monitor diagnostics: the flight's time comes from the simulator's diagnostics; "
                          "with --plant external use --monitor streams")
    if args.record and Path(args.record).exists():
        raise ConfigError(f"--record: {args.record} already exists (a bag is a new folder)")
    flight = Flight(args)
    interrupted = False
    try:
        flight.start()
        summary = flight.run()
    except KeyboardInterrupt:
        interrupted = True
        summary = flight._summary("interrupted", 0.0)
    finally:
        flight.stop()
    if args.json:
        print(json.dumps(summary))
    else:
        print_summary(summary)
    if interrupted:
        return 130
    return 0 if summary["ok"] else 1


def add_arguments(p) -> None:
    p.add_argument("--vehicle", default="large", metavar="NAME|PATH",
                   help="vehicle file: large, small, micro, heavy or a path (default: large)")
    p.add_argument("--rotors", default="nonidentical", help="the simulator's rotor set (default: nonidentical)")
    p.add_argument("--truth", metavar="PATH", help="identified-coefficients YAML as the simulator's rotor truth")
    p.add_argument("--controller", default="smc_oc", choices=("pid", "smc", "adaptive_smc", "smc_oc"))
    p.add_argument("--gains", metavar="PATH",
                   help="controller parameter file (default: config/controllers/<vehicle name>.yaml, "
                        "else config/controllers/default.yaml)")
    p.add_argument("--model", metavar="PATH", help="identified rotor coefficients for the controller's mixer")
    p.add_argument("--mission", default="hover", choices=("hover", "waypoints"))
    p.add_argument("--duration", type=float, default=None,
                   help="simulated flight time after arming [s] (default: 30 hover, 40 waypoints)")
    p.add_argument("--steady-from", type=float, default=5.0, help="steady window starts this long after arming [s]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--real-time", action="store_true", help="step on the wall clock instead of lockstep")
    p.add_argument("--namespace", default="/quad", help="namespace of the vehicle's nodes (default: /quad)")
    p.add_argument("--domain", type=int, default=None, help="ROS domain id (default: a random one)")
    p.add_argument("--plant", default="sim", choices=("sim", "external"),
                   help="sim: start the simulator; external: a driver started on its own (docs/hardware.md), "
                        "use_sim_time off")
    p.add_argument("--record", metavar="DIR", help="record the flight into this rosbag2 folder (MCAP)")
    p.add_argument("--param", action="append", default=[], metavar="NODE:NAME=VALUE",
                   help="override one node parameter (VALUE as YAML), e.g. simulator:command_poll=0.001; "
                        "repeatable; applied after the parameter files")
    p.add_argument("--monitor", default="streams", choices=("streams", "diagnostics"),
                   help="streams: take odometry and setpoints for the error summary (default); diagnostics: "
                        "/diagnostics only, no error summary, the stack without an observer on its 100 Hz "
                        "streams (how bench/run.py measures lockstep speed); not with --plant external")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object, nothing else")
