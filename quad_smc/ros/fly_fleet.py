"""`quad-smc fly --fleet FILE`: a fleet's stack flown, as `fly` flies one vehicle's.

The stack description gives the nodes (``quad_smc.stack.fleet.describe_fleet``): the fleet's simulator and a
controller and a tracker per vehicle, in one container by default. Every controller arms at ``--arm-at`` and
lands at ``--arm-at + --duration`` (its ``arm_at``, ``land_at``), so a fleet's flight is a function of its
inputs as one vehicle's is. A monitor takes each vehicle's odometry and setpoints and /diagnostics; the
summary has a row per vehicle (a single flight's summary with ``name``) and the fleet's line: the closest
approach of any two vehicles, and a breach of the fleet's ``min_separation``, which fails the flight naming
the pair. The first Ctrl-C lands every vehicle (its ``land`` service), the second stops at once.
"""
from __future__ import annotations

import json
import sys
import time
from functools import partial
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from quad_sim.config import ConfigError
from quad_sim.vehicle import load_vehicle

from ..offline.fleet import truth_of
from ..stack.description import config_files, name_config, parse_overrides, schedule_commands, stack_args
from ..stack.fleet import SEPARATION_CHECKED, Fleet, load_fleet, mission_overrides, refuse_crossing
from ..stack.layouts import write_layouts
from .cdr_codecs import decode_odometry, decode_pose_stamped
from .fly import HOLD_SAMPLES, MONITOR_PERIOD_S, Flight
from .fly_monitor import FlightLog, add_stack_report, flight_summary, number
from .service_calls import answer, spin_for

# What a fleet file gives each vehicle: these options are refused beside --fleet (option, its default).
FLEET_GIVES = (("vehicle", "large"), ("rotors", "nonidentical"), ("truth", None), ("controller", "smc_oc"),
               ("gains", None), ("model", None), ("seed", 0), ("fault", []))


class FleetFlight(Flight):
    def __init__(self, args, fleet: Fleet):
        super().__init__(args)
        self.fleet = fleet
        self.missions = {v.name: vehicle_mission(v, args.mission) for v in fleet.vehicles}
        self.logs = {v.name: FlightLog(steady_from=args.steady_from, until=args.steady_until or args.duration,
                                       mission_names=tuple(self.missions[v.name][0]))
                     for v in fleet.vehicles}
        self.fleet_diag: dict = {}

    def connect(self) -> None:
        """The monitor's node: every vehicle's odometry and setpoints, /diagnostics, the land services."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry
        from rclpy.qos import QoSProfile
        from rclpy.signals import SignalHandlerOptions
        from std_srvs.srv import Trigger

        from .executors import make_executor
        from .qos import SENSOR_BURST_QOS
        args = self.args
        self.streams_watched = args.monitor == "streams"
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain, signal_handler_options=SignalHandlerOptions.NO)
        self.node = node = rclpy.create_node("flight_monitor", context=self.context)
        self.sim_clock = []
        qos = QoSProfile(depth=10000, reliability=SENSOR_BURST_QOS.reliability)
        self.land_clients = {}
        for name in self.logs:
            if self.streams_watched:
                node.create_subscription(Odometry, f"/{name}/odom", partial(self._on_odom_of, name), qos, raw=True)
                node.create_subscription(PoseStamped, f"/{name}/setpoint", partial(self._on_setpoint_of, name), qos,
                                         raw=True)
            self.land_clients[name] = node.create_client(Trigger, f"/{name}/land")
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)
        self.executor = make_executor(args.executor, [node])
        schedule = args.overrides.get("attitude_controller", {})
        self.arm_at, self.land_at = schedule.get("arm_at", -1.0), schedule.get("land_at", -1.0)

    def _on_odom_of(self, name: str, raw) -> None:
        sec, nanosec, p, q, _, _ = decode_odometry(raw)
        self.logs[name].queue(sec * 1_000_000_000 + nanosec, True, p, q)

    def _on_setpoint_of(self, name: str, raw) -> None:
        sec, nanosec, p, q = decode_pose_stamped(raw)
        self.logs[name].queue(sec * 1_000_000_000 + nanosec, False, p, q)

    def _on_diagnostics(self, m) -> None:
        for s in m.status:
            kv = {v.key: v.value for v in s.values}
            if s.name == "/simulator":
                self.fleet_diag = kv
                for log in self.logs.values():
                    log.simulator_diag = kv
                if "sim_time_s" in kv:
                    self.sim_clock.append((float(kv["sim_time_s"]), time.monotonic()))
                continue
            name = s.name.split("/")[1] if s.name.count("/") >= 2 else ""
            if name in self.logs:
                self.logs[name].on_diagnostics(s.name, kv, watched=self.streams_watched)

    def watch(self, seconds: float) -> None:
        end = time.monotonic() + min(seconds, MONITOR_PERIOD_S)
        while (left := end - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=left)
        for log in self.logs.values():
            log.apply_queued(HOLD_SAMPLES)

    def sim_now(self) -> float:
        """The simulated time every vehicle's odometry has reached [s] (without streams: the simulator's)."""
        if self.streams_watched:
            return min(log.newest_odom for log in self.logs.values()) * 1e-9
        return self.sim_clock[-1][0] if self.sim_clock else 0.0

    def run(self) -> dict:
        import signal
        self.connect()
        failure, landed, wall, cpu = "", False, 0.0, {}
        self.wall_start, self.sim_start, self.cpu_start = time.monotonic(), 0.0, {}
        previous = signal.signal(signal.SIGINT, self._on_sigint)
        try:
            self.wait_for_arming()
            failure = self.fly_to_the_end()
            if not self.dead() and not any(log.estop for log in self.logs.values()):
                landed, why = self.land_all()
                failure = failure or why
        except RuntimeError as exc:
            failure = str(exc)
        finally:
            signal.signal(signal.SIGINT, previous)
            wall = time.monotonic() - self.wall_start
            cpu = {k: v - self.cpu_start.get(k, 0.0) for k, v in self.cpu_seconds().items()}
            self.disconnect()
        return self.summary(failure, wall, cpu, landed)

    def wait_for_arming(self) -> None:
        """Until every controller reports when it armed (at its arm_at tick)."""
        deadline = time.monotonic() + 90.0
        while not all(log.controller_diag.get("armed_at_s") for log in self.logs.values()):
            self.watch(0.1)
            unarmed = [n for n, log in self.logs.items() if not log.controller_diag.get("armed_at_s")]
            failure = self.dead() or ("interrupted before arming" if self.interrupted else "") or (
                f"{', '.join(unarmed)}: the controller reported no arming time (armed_at_s); the node logs in "
                f"{self.folder} say why" if time.monotonic() > deadline else "")
            if failure:
                raise RuntimeError(failure)
        for log in self.logs.values():
            log.armed_at = float(log.controller_diag["armed_at_s"])
            log.armed_at_wall = number(log.controller_diag.get("armed_at_wall"))
        self.sim_start = min(log.armed_at for log in self.logs.values())
        self.wall_start, self.cpu_start = time.monotonic(), self.cpu_seconds()
        if not self.args.json:
            print(f"armed at t = {self.sim_start:.2f} s (domain {self.domain}); flying {len(self.logs)} vehicles "
                  f"for {self.args.duration:g} s of simulated time", file=sys.stderr)

    def fly_to_the_end(self) -> str:
        args, logs = self.args, self.logs.values()
        failure, wall_limit = "", time.monotonic() + args.duration / 0.1 + 60.0
        end = self.land_at if self.land_at >= 0 else self.sim_start + args.duration
        while self.sim_now() < end and not self.interrupted:
            self.watch(0.1)
            failure = failure or self.dead() or self.breach() or next(
                (f"{n}: {log.diverged}" for n, log in self.logs.items() if log.diverged), "") or next(
                (f"{n}: emergency stop: {log.estop}" for n, log in self.logs.items() if log.estop), "")
            slow = time.monotonic() > wall_limit
            if slow and not failure:
                failure = "the flight ran slower than 0.1x real time; stopped"
            if slow or failure and (not args.timeseries or self.dead()):
                break
        for log in logs:
            log.flown = min(self.sim_now(), end) - log.armed_at
            log.until = min(log.until, log.flown)
        return failure

    def breach(self) -> str:
        why = self.fleet_diag.get("separation_breach", "")
        return f"separation breached: {why}" if why else ""

    def land_all(self) -> tuple[bool, str]:
        """Every vehicle down, motors off: landed at its land_at tick, or asked now (Ctrl-C)."""
        from std_srvs.srv import Trigger
        if self.land_at < 0 or self.interrupted:
            for name, client in self.land_clients.items():
                reply = answer(client, Trigger.Request(), self.watch, time.monotonic() + 30.0, self.dead)
                if not reply.success:
                    return False, f"{name}: landing refused: {reply.message}"
        rate = float(self.args.overrides.get("attitude_controller", {}).get("descent_rate", 0.3))
        limit, wall_limit = self.sim_now() + 10.0 / rate + 10.0, time.monotonic() + 180.0
        while not all(log.controller_diag.get("mode") == "disarmed" and log.controller_diag.get("landed_at_s")
                      for log in self.logs.values()):
            self.watch(0.1)
            if self.dead() or self.sim_now() > limit or time.monotonic() > wall_limit:
                up = [n for n, log in self.logs.items() if not log.controller_diag.get("landed_at_s")]
                return False, self.dead() or f"{', '.join(up)} did not land in time"
        spin_for(self.watch, 0.3)
        return True, ""

    def summary(self, failure: str, wall: float, cpu: dict, landed: bool) -> dict:
        rtf = (self.sim_now() - self.sim_start) / max(wall, 1e-9)
        vehicles = []
        for fv in self.fleet.vehicles:
            truth, truth_name = truth_of(fv, load_vehicle(fv.vehicle))
            mine = SimpleNamespace(**{**vars(self.args), "vehicle": fv.vehicle, "rotors": truth_name, "truth": None,
                                      "controller": fv.controller, "mission": self.missions[fv.name][2],
                                      "seed": self.fleet.seed, "fault": list(fv.faults)})
            row = flight_summary(self.logs[fv.name], mine, "", rtf, self.domain, self.folder,
                                 mission=self.missions[fv.name][:2], truth=truth)
            add_stack_report(row, self.logs[fv.name])
            vehicles.append({"name": fv.name, **row, "start": list(fv.start)})
        failure = failure or "; ".join(f"{v['name']}: {v['failure']}" for v in vehicles if not v["ok"])
        d = self.fleet_diag
        return {"ok": not failure, "failure": failure, "fleet": self.fleet.source, "seed": self.fleet.seed,
                "duration_s": self.args.duration, "vehicles": vehicles, "landed": landed,
                "min_separation_m": self.fleet.min_separation,
                "closest_approach_m": number(d.get("closest_approach_m")),
                "closest_pair": d.get("closest_pair", "").split(" and ") if d.get("closest_pair") else [],
                "closest_at_s": number(d.get("closest_at_s")), "separation_breach": d.get("separation_breach", ""),
                "separation_checked": SEPARATION_CHECKED,
                "rtf": rtf, "cpu_s": cpu, "wall_s": wall, "domain_id": self.domain, "logs": str(self.folder),
                "interrupted": self.interrupted}

    def _on_sigint(self, signum, frame) -> None:
        if self.interrupted:
            raise KeyboardInterrupt
        self.interrupted = True
        print("fly: Ctrl-C: landing every vehicle, then stopping the nodes (Ctrl-C again: stop at once)",
              file=sys.stderr)


def vehicle_mission(fv, mission: str | None) -> tuple[list[str], np.ndarray | None, str]:
    """A fleet vehicle's waypoints whose holds end its mission, where the mission ends (odom), and its name."""
    p = mission_overrides(fv, mission)
    if p["mission"] == "none":
        return [], None, "none"
    if p["mission"] == "hover":
        return ["hover"], np.array(p["hover_position"]), "hover"
    return list(p["waypoints.names"]), np.array([p[f"waypoints.{a}"][-1] for a in "xyz"]), "waypoints"


def fly_fleet(args) -> int:
    """`fly --fleet`: refuse what the fleet file gives, start the fleet's stack, fly, summarise."""
    args.overrides = parse_overrides(args.param)
    given = [f"--{name.replace('_', '-')}" for name, default in FLEET_GIVES if getattr(args, name, default) != default]
    if given:
        raise ConfigError(f"--fleet: the fleet file gives each vehicle its own; drop {', '.join(given)}")
    if args.plant != "sim":
        raise ConfigError("--fleet: a fleet flies in the fleet's simulator (plant sim)")
    fleet = load_fleet(args.fleet)
    refuse_crossing(fleet if args.mission is None else fleet.with_mission(args.mission))
    if args.duration is None:
        args.duration = 40.0
    schedule_commands(args)
    folder = _fleet_files(args) if args.timeseries else None
    flight = FleetFlight(args, fleet)
    layouts = write_layouts(flight.folder, Path(fleet.source).stem, fleet.names) if args.visualize else []
    if layouts and not args.json:
        print(f"fly: layouts of the fleet for RViz and Foxglove: {', '.join(map(str, layouts))}", file=sys.stderr)
    try:
        flight.start()
        summary = flight.run()
    except KeyboardInterrupt:
        summary = {"ok": False, "failure": "interrupted", "fleet": fleet.source, "vehicles": [], "landed": False,
                   "interrupted": True}
    finally:
        flight.stop()
    name_config(config_files(stack_args(args)), summary)
    if layouts:
        summary["layouts"] = [str(p) for p in layouts]
    if folder is not None:
        _write_fleet_table(args, fleet, folder, summary)
    if args.json:
        print(json.dumps(summary))
    else:
        print_fleet_summary(summary)
    return 130 if flight.interrupted else 0 if summary["ok"] else 1


def _fleet_files(args) -> Path:
    """`fly --fleet --timeseries`: the folder (beside the table, removed once joined) the simulator and every
    controller record into (``<name>_simulator.npz``, ``<name>_controller.npz``)."""
    from ..offline.timeseries import flight_files
    flight_files(args)                              # the same refusals and checks as one vehicle's
    path = Path(args.timeseries).resolve()
    folder = path.with_name(f".{path.name}.fleet")
    folder.mkdir(parents=True, exist_ok=True)
    args.overrides["simulator"]["timeseries"] = str(folder)
    args.overrides["attitude_controller"]["timeseries"] = str(folder)
    return folder


def _write_fleet_table(args, fleet: Fleet, folder: Path, summary: dict) -> None:
    """Every vehicle's steps before the landing's tick, one case per vehicle, as `simulate --fleet` writes."""
    import shutil

    from ..offline.simulation import trace_of
    from ..offline.timeseries import write
    end_ns = round(args.overrides["attitude_controller"]["land_at"] * 1e9)
    traces = []
    try:
        for v in fleet.vehicles:
            arrays = [dict(np.load(folder / f"{v.name}_{side}.npz")) for side in ("simulator", "controller")]
            traces.append((v.name, trace_of(*arrays, end_ns)))
    except (OSError, ValueError) as exc:
        summary.update(ok=False, failure=summary.get("failure") or f"--timeseries {args.timeseries}: a node's "
                       f"record was not written ({exc}); the node logs say why")
        return
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    write(Path(args.timeseries), traces)
    summary["timeseries"] = str(args.timeseries)


def print_fleet_summary(s: dict) -> None:
    print(f"{'OK' if s['ok'] else 'FAILED'}: fleet {s['fleet']}, {len(s['vehicles'])} vehicles, "
          f"{s.get('duration_s', 0):g} s" + ("" if s["ok"] else f" - {s['failure']}"))
    print(f"  {'name':<10} {'vehicle':<8} {'controller':<12} {'mission':<10} {'roll mean':>10} {'pitch mean':>11}"
          f" {'waypoints':>9}  final position [m]")
    for v in s["vehicles"]:
        reached = f"{sum(w['reached'] for w in v['waypoints'])}/{len(v['waypoints'])}"
        final = v.get("final_position_m") or []
        print(f"  {v['name']:<10} {Path(v['vehicle']).stem:<8} {v['controller']:<12} {v['mission']:<10} "
              f"{_deg(v['roll_mean_deg'])} {_deg(v['pitch_mean_deg'], 11)} {reached:>9}  "
              f"({', '.join(f'{c:.2f}' for c in final)})" + ("" if v["ok"] else f"  {v['failure']}"))
    pair = s.get("closest_pair") or []
    print("  fleet: " + (f"closest approach {s['closest_approach_m']:.2f} m ({pair[0]} and {pair[1]}, at "
                         f"{s['closest_at_s']:.2f} s), min_separation {s['min_separation_m']:g} m" if len(pair) == 2
                         else "no separation reported") +
          f"; {'landed' if s.get('landed') else 'NOT landed'}; real-time factor {s.get('rtf', 0):.2f}; node logs in "
          f"{s.get('logs')}")
    if s.get("config_files"):
        print("  config: " + ", ".join(s["config_files"]))


def _deg(value, width: int = 10) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:+{width - 1}.3f}°"
