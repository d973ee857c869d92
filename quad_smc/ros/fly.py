"""`quad-smc fly`: the whole stack, as a launch file would start it.

Starts ``simulator``, ``attitude_controller`` and ``position_tracker`` (``--processes``: in one process or
one each) in a fresh ROS domain (localhost discovery), each with its parameter files. The controller arms
itself after the IMU sample at ``--arm-at`` s of simulated time (pre-arm checks first) and lands at
``--arm-at + --duration`` (its ``arm_at``, ``land_at``), so a seed gives one flight on any host; with
``--plant external`` it is armed on its service once the checks pass, and landed on its service; a driver that
is a lifecycle node is configured and activated before, deactivated after (managed_driver.py). The first
Ctrl-C lands (the ``land`` service), the second stops at once. A monitor node takes odometry and setpoints
(100 Hz each) for the attitude-error summary; ``--monitor diagnostics`` watches /diagnostics only (no error
summary, no observer on the stack's streams: BENCHMARKS.md). The summary's ``stack`` entry carries the
nodes' last word: the controller's mode, the largest setpoint lag, the simulator's lockstep timeouts and
watchdog stops.
"""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from quad_sim.config import ConfigError

from ..offline.timeseries import flight_files, write_flight
from ..stack.description import (config_files, describe, name_config, node_commands, parse_overrides, schedule_commands,
                                 stack_args)
from .cdr_codecs import decode_odometry, decode_pose_stamped
from .fly_monitor import (FlightLog, add_stack_report, cpu_seconds, flight_summary, mission_names, number,
                          print_summary, waiting_for)
from .service_calls import answer, arm_until, spin_for

MONITOR_PERIOD_S = 0.01          # the monitor takes odometry and setpoints this often [s, wall]
HOLD_SAMPLES = 50                # odometry samples it holds at most for their setpoints
OBSERVERS = ("recorder", "visualizer")  # nodes whose exit does not stop the flight
LANDING_ALTITUDE_LIMIT_M = 10.0  # the landing's wait allows a descent from this high [m]


class Flight:
    def __init__(self, args):
        self.args = args
        self.domain = args.domain if args.domain is not None else random.randint(1, 200)
        self.env = {**os.environ, "ROS_DOMAIN_ID": str(self.domain),
                    "ROS_AUTOMATIC_DISCOVERY_RANGE": getattr(args, "discovery_range", "LOCALHOST")}
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = self.env["ROS_AUTOMATIC_DISCOVERY_RANGE"]   # the monitor too
        self.folder = Path(tempfile.mkdtemp(prefix="quad-smc-fly-"))
        self.procs: dict[str, subprocess.Popen] = {}
        self.observer_died: dict[str, str] = {}     # observer -> why it exited
        self.interrupted = False                    # a first Ctrl-C came: land, then stop
        self.driver = None                          # a managed driver's lifecycle (--plant external)
        self.log = FlightLog(steady_from=args.steady_from, until=args.steady_until or args.duration,
                             mission_names=tuple(mission_names(args.mission)) if args.mission != "hover" else ())

    def start(self) -> None:
        for node, cmd in node_commands(self.args, self.folder).items():
            out = open(self.folder / f"{node}.log", "w")
            self.procs[node] = subprocess.Popen(cmd, env=self.env, stdout=out, stderr=subprocess.STDOUT,
                                                start_new_session=True)

    def dead(self) -> str:
        """Why the flight cannot go on: a node of the stack that exited. An observer that dies (the recorder,
        the visualizer) does not stop the flight (what the recorder wrote stays recoverable: `quad-smc bag
        recover`); the summary says so."""
        for node, proc in self.procs.items():
            if proc.poll() is not None:
                tail = (self.folder / f"{node}.log").read_text().strip().splitlines()[-3:]
                why = f"node {node} exited with status {proc.returncode}: " + " | ".join(tail)
                if node not in OBSERVERS and not node.endswith(tuple(f"_{o}" for o in OBSERVERS)):  # a fleet's
                    return why
                if node not in self.observer_died:
                    self.observer_died[node] = why
                    hint = " (`quad-smc bag recover` reads what it wrote)" if node == "recorder" else ""
                    print(f"fly: {why}; flying on{hint}", file=sys.stderr)
        return ""

    def cpu_seconds(self) -> dict[str, float]:
        """CPU time (user + system) each node process has used so far."""
        return cpu_seconds({node: proc.pid for node, proc in self.procs.items()})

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
        """The flight from the monitor's side, one phase after the other: connect, wait for the arming, fly to
        the end, land, disconnect, summarise. Any phase may end the flight with the reason."""
        self.connect()
        failure, landed, wall, cpu = "", False, 0.0, {}
        self.wall_start, self.sim_start, self.cpu_start = time.monotonic(), 0.0, {}
        previous_sigint = signal.signal(signal.SIGINT, self._on_sigint)
        try:
            self.wait_for_arming()
            failure = self.fly_to_the_end()
            if not self.log.estop and not self.dead():
                landed, why = self.land(call=self.land_at < 0 or self.interrupted)
                failure = failure or why
        except RuntimeError as exc:
            failure = str(exc)
        finally:
            signal.signal(signal.SIGINT, previous_sigint)
            wall = time.monotonic() - self.wall_start
            cpu = {k: v - self.cpu_start.get(k, 0.0) for k, v in self.cpu_seconds().items()}   # the flight's own
            stood_down = self.stand_down_driver()         # also after a failure: motors to zero
            failure = failure or stood_down
            self.disconnect()
        return self.summary(failure, wall, cpu, landed)

    def connect(self) -> None:
        """The monitor's node in the flight's domain: the streams (unless --monitor diagnostics), /diagnostics,
        the arm and land services, on the nodes' executor."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry
        from rclpy.qos import QoSProfile
        from rclpy.signals import SignalHandlerOptions
        from std_srvs.srv import SetBool, Trigger

        from .executors import make_executor
        from .qos import SENSOR_BURST_QOS

        args = self.args
        self.streams_watched = args.monitor == "streams"
        ns = args.namespace.rstrip("/")
        self.context = rclpy.Context()
        # Ctrl-C is this process's to handle (the first lands, the second stops): rclpy's handler would
        # shut the context down, and with it the service calls the landing needs.
        rclpy.init(context=self.context, domain_id=self.domain, signal_handler_options=SignalHandlerOptions.NO)
        self.node = node = rclpy.create_node("flight_monitor", context=self.context)
        # Odometry and setpoints are queued as they come and paired by the log every MONITOR_PERIOD_S.
        self.sim_clock = []       # (simulated s, monotonic s) of each simulator report: the time without odometry
        if self.streams_watched:  # every sample, in bursts: best effort (never slowing the flight), queued deep
            qos = QoSProfile(depth=10000, reliability=SENSOR_BURST_QOS.reliability)  # (a monitor descheduled)
            node.create_subscription(Odometry, f"{ns}/odom", self._on_odom, qos, raw=True)
            node.create_subscription(PoseStamped, f"{ns}/setpoint", self._on_setpoint, qos, raw=True)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)
        self.arm_client = node.create_client(SetBool, f"{ns}/arm")
        self.land_client = node.create_client(Trigger, f"{ns}/land")
        self.executor = make_executor(args.executor, [node])            # the nodes' (events by default)
        schedule = args.overrides.get("attitude_controller", {})
        self.arm_at, self.land_at = schedule.get("arm_at", -1.0), schedule.get("land_at", -1.0)

    def _on_odom(self, raw) -> None:
        sec, nanosec, p, q, _, _ = decode_odometry(raw)
        self.log.queue(sec * 1_000_000_000 + nanosec, True, p, q)

    def _on_setpoint(self, raw) -> None:
        sec, nanosec, p, q = decode_pose_stamped(raw)
        self.log.queue(sec * 1_000_000_000 + nanosec, False, p, q)

    def _on_diagnostics(self, m) -> None:
        for s in m.status:
            kv = {v.key: v.value for v in s.values}
            self.log.on_diagnostics(s.name, kv, watched=self.streams_watched)
            if s.name.endswith("simulator") and "sim_time_s" in kv:
                self.sim_clock.append((float(kv["sim_time_s"]), time.monotonic()))

    def watch(self, seconds: float) -> None:
        """Serve diagnostics, service answers and the streams for ``seconds`` (at most the period)."""
        end = time.monotonic() + min(seconds, MONITOR_PERIOD_S)
        while (left := end - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=left)
        self.log.apply_queued(HOLD_SAMPLES)

    def sim_now(self) -> float:
        """The newest simulated time the monitor has seen [s]."""
        if self.streams_watched:
            return self.log.newest_odom * 1e-9
        return self.sim_clock[-1][0] if self.sim_clock else 0.0

    def wait_for_arming(self) -> None:
        """Until the controller reports when it armed (at its arm_at tick, or on the service once the checks
        pass when there is no tick); the flight counts from there, on the simulated and the wall clock."""
        log, deadline = self.log, time.monotonic() + 60.0
        if self.arm_at < 0:
            self.arm_on_service(deadline)
        while not log.controller_diag.get("armed_at_s"):
            self.watch(0.1)
            failure = self.dead() or ("interrupted before arming" if self.interrupted else "")
            if not failure and time.monotonic() > deadline + 30.0:
                failure = ("the controller reported no arming time (armed_at_s)" +
                           (f"; arm_at {self.arm_at:g} s: its log says why "
                            f"({self.folder / 'attitude_controller.log'})" if self.arm_at >= 0 else ""))
            if failure:
                raise RuntimeError(failure)
        log.armed_at = self.sim_start = float(log.controller_diag["armed_at_s"])
        log.armed_at_wall = number(log.controller_diag.get("armed_at_wall"))
        self.wall_start, self.cpu_start = time.monotonic(), self.cpu_seconds()
        if not self.args.json:
            print(f"armed at t = {log.armed_at:.2f} s (domain {self.domain}); flying {self.args.mission} "
                  f"for {self.args.duration:g} s of simulated time", file=sys.stderr)

    def fly_to_the_end(self) -> str:
        """Watch the flight until its end in simulated time (its land_at tick, or --duration after arming, or
        the mission done), a failure, or Ctrl-C; the failure, or "". A flight written as a table flies on to
        the end after a failure, so that every step is in it."""
        args, log = self.args, self.log
        failure, wall_limit = "", time.monotonic() + args.duration / 0.2 + 30.0
        # With land_at the controller lands at that tick itself (a mission done earlier holds its last point).
        end = self.land_at if self.land_at >= 0 else log.armed_at + args.duration
        while self.sim_now() < end and not self.interrupted and (self.land_at >= 0 or not log.mission_done):
            self.watch(0.1)
            failure = failure or self.dead() or log.diverged or (log.estop and f"emergency stop: {log.estop}")
            slow = time.monotonic() > wall_limit
            if slow and not failure:
                failure = "the flight ran slower than 0.2x real time; stopped"
            if slow or failure and (not args.timeseries or self.dead()):
                break
        log.flown = (min(self.sim_now(), end) if self.land_at >= 0 else self.sim_now()) - log.armed_at
        log.until = min(log.until, log.flown)              # then the landing: not in the window
        return failure

    def disconnect(self) -> None:
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def summary(self, failure: str, wall: float, cpu: dict, landed: bool) -> dict:
        """The flight's summary: the log's figures, the real-time factor, CPU per process, the stack's report."""
        log = self.log
        if self.streams_watched:
            rtf = (self.sim_now() - self.sim_start) / max(wall, 1e-9)
        else:       # between the first and the last report of the flight, each dated on arrival
            seen = [c for c in self.sim_clock if c[0] >= self.sim_start]
            rtf = (seen[-1][0] - seen[0][0]) / max(seen[-1][1] - seen[0][1], 1e-9) if len(seen) > 1 else 0.0
        summary = flight_summary(log, self.args, failure, rtf, self.domain, self.folder)
        summary.update(cpu_s=cpu, **self.observer_died, wall_s=wall, landed=landed, interrupted=self.interrupted)
        latency = {k: float(v) for k, v in log.simulator_diag.items() if k.startswith(("latency", "late"))}
        if latency:
            summary["latency"] = latency
        add_stack_report(summary, log)
        if self.driver is not None:
            summary["driver_lifecycle"] = {"node": self.driver.name, "transitions": self.driver.done}
        return summary

    def _on_sigint(self, signum, frame) -> None:
        """The first Ctrl-C lands the vehicle, the second stops everything at once."""
        if self.interrupted:
            raise KeyboardInterrupt
        self.interrupted = True
        print("fly: Ctrl-C: landing, then stopping the nodes (Ctrl-C again: stop at once)", file=sys.stderr)

    def arm_on_service(self, deadline: float) -> None:
        """Arm on the controller's service once the stack is up (a plant on the wall clock: a driver)."""
        from std_srvs.srv import SetBool
        args, log, watch, sim_now = self.args, self.log, self.watch, self.sim_now
        lockstep = args.plant == "sim" and args.overrides.get("simulator", {}).get("lockstep", not args.real_time)
        while missing := waiting_for(self.arm_client.service_is_ready(), sim_now(),
                                     log.newest_setpoint >= 0 if args.monitor == "streams" else log.tracker_seen,
                                     lockstep, log.simulator_diag.get("mode") == "lockstep"):
            self.bring_up_driver()
            watch(0.1)
            failure = self.dead() or ("interrupted before arming" if self.interrupted else "") or (
                " and ".join(missing) + " did not appear within 60 s" if time.monotonic() > deadline else "")
            if failure:
                raise RuntimeError(failure)
        self.bring_up_driver()
        # Refused while a pre-arm check fails (docs/safety.md): asked again until the deadline.
        arm_until(self.arm_client, SetBool.Request(data=True), watch, deadline, self.dead, lambda: self.interrupted)

    def bring_up_driver(self) -> None:
        """--plant external: a driver that is a lifecycle node (its change_state service in the namespace),
        once seen, configured and activated (a plain node: nothing to do)."""
        if self.args.plant != "external" or self.driver is not None:
            return
        from .managed_driver import ManagedDriver, find_managed
        name = find_managed(self.node, self.args.namespace)
        if name:
            self.driver = ManagedDriver(self.node, name, self.watch)
            why = self.driver.bring_up()
            if why:
                raise RuntimeError(why)
            print(f"fly: driver {name} is a lifecycle node: " + (", ".join(self.driver.done) or "active already")
                  + "; deactivated after the flight", file=sys.stderr)

    def stand_down_driver(self) -> str:
        """A managed driver deactivated (motors to zero) after the flight: "" or why not."""
        if self.driver is None:
            return ""
        try:
            return "" if self.driver.change("deactivate") else f"driver {self.driver.name}: deactivate failed"
        except RuntimeError as exc:
            return f"driver {self.driver.name}: deactivate: {exc}"

    def land(self, call: bool = True) -> tuple[bool, str]:
        """Ask the controller to land (``call``; else it lands at its land_at) and wait until it reports the
        vehicle down, motors off: (landed, why not). The wait allows the descent from the highest altitude the
        stack may fly, at its rate."""
        from std_srvs.srv import Trigger
        log, watch, sim_now = self.log, self.watch, self.sim_now
        if call:
            reply = answer(self.land_client, Trigger.Request(), watch, time.monotonic() + 30.0, self.dead)
            if not reply.success:
                return False, f"landing refused: {reply.message}"
        rate = float(self.args.overrides.get("attitude_controller", {}).get("descent_rate", 0.3))
        limit = sim_now() + LANDING_ALTITUDE_LIMIT_M / rate + 10.0
        wall_limit = time.monotonic() + 120.0
        while log.controller_diag.get("mode") != "disarmed" or not log.controller_diag.get("landed_at_s"):
            watch(0.1)
            if self.dead() or log.estop or sim_now() > limit or time.monotonic() > wall_limit:
                return False, self.dead() or (f"emergency stop while landing: {log.estop}" if log.estop
                                              else "the vehicle did not land in time")
        spin_for(watch, 0.3)                    # the odometry of the touchdown
        return True, ""


def fly(args) -> int:
    args.overrides = parse_overrides(args.param)      # the options' ranges: checked as they were parsed
    args.mission = args.mission or "hover"
    if args.duration is None:
        args.duration = 40.0 if args.mission == "waypoints" else 30.0
    if args.steady_until is not None and not args.steady_from < args.steady_until <= args.duration:
        raise ConfigError(f"--steady-until: expected more than --steady-from ({args.steady_from:g} s) and at most "
                          f"--duration ({args.duration:g} s), got {args.steady_until:g}")
    from quad_sim.config import read_param_file
    from quad_sim.vehicle import load_vehicle
    load_vehicle(args.vehicle).rotor_set(args.rotors)      # fail before starting anything
    for node in describe(stack_args(args)):                # every file a node is given: readable, YAML
        for path in node.params_files:
            read_param_file(path, [node.name])
    from ..rotors.identification import load_rotor_model
    for path in filter(None, (args.truth, args.model)):
        load_rotor_model(path)
    schedule_commands(args)
    files = flight_files(args) if args.timeseries else None
    if args.monitor == "diagnostics" and args.plant == "external":
        raise ConfigError("--monitor diagnostics: the flight's time comes from the simulator's diagnostics; "
                          "with --plant external use --monitor streams")
    flight = Flight(args)
    try:
        flight.start()
        summary = flight.run()
    except KeyboardInterrupt:                    # the second Ctrl-C: no landing
        summary = {**flight_summary(flight.log, args, "interrupted", 0.0, flight.domain, flight.folder),
                   "landed": False, "interrupted": True}
    finally:
        flight.stop()
    name_config(config_files(stack_args(args)), summary)
    if files:
        write_flight(args.timeseries, args.controller, files, args.overrides["attitude_controller"]["land_at"],
                     summary)
    if args.json:
        print(json.dumps(summary))
    else:
        print_summary(summary)
    if flight.interrupted:
        return 130
    return 0 if summary["ok"] else 1
