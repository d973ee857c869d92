"""`fleet_simulator`: every vehicle of a fleet file as one ROS 2 node. It owns /clock.

Each vehicle (``fleet``, docs/fleet.md) is the one-vehicle ``simulator``'s plant and sensors with its own
rotors, noise stream, start and faults, its topics under its name (``/large/imu/data``, ...); their plants
step as one batch (:class:`quad_sim.runtime.FleetRuntime`). It paces them as the ``simulator`` paces one
(``quad_smc.ros.pacing``): in lockstep a step waits for every vehicle's command answering its IMU sample,
and for every vehicle's lockstep inputs, so a fleet's flight is a function of its inputs too. /tf carries
``odom -> <name>/base_link`` per vehicle; /diagnostics the closest two vehicles and whether they came
within the fleet's ``min_separation``. The node is named ``simulator``, as the one-vehicle simulator, so
that the simulator's parameter files (``config/simulator.yaml``) apply to it.
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header

from quad_sim.dynamics import POS
from quad_sim.runtime import FleetRuntime, sensor_config

from ..offline.fleet import SeparationWatch, sim_runtime
from ..offline.metrics import AnswerLatency
from ..ros.diagnostics import publish_status
from ..ros.lockstep import ACK_QOS, TraceFile
from ..ros.message_codecs import codecs
from ..ros.messages import bodies_tf, stamp
from ..ros.node import SchemaParameters, run_node
from ..ros.pacing import await_inputs, resend_awaited, send_prepared, spin_flight
from ..ros.qos import CLOCK_QOS
from ..ros.realtime import RealTimeHold
from ..ros.vehicle_link import VehicleLink
from ..stack.fleet import load_fleet
from ..stack.parameters import FLEET_SIMULATOR_SCHEMA as SCHEMA, check_simulator

TOPICS = """topics (per vehicle NAME of the fleet file; the simulator's, docs/interfaces.md):
  publishes  /NAME/imu/data, /NAME/sonar/range, /NAME/odom, /NAME/motor_speeds
             /clock, /tf (odom -> NAME/base_link), /tf_static, /diagnostics (the closest pair)
             /NAME/separation (std_msgs/Header, frame_id: the pair) once two vehicles came too close
  subscribes /NAME/command/motor_speed, /NAME/input_ack (lockstep_inputs, the trackers' separation ack)"""


class FleetSimulator(Node):
    def __init__(self, **options):      # rclpy Node options: cli_args, context, ... (a container's)
        # Named as the one-vehicle simulator: its parameter files (config/simulator.yaml's /**/simulator) apply.
        super().__init__("simulator", **options)
        self.params = p = SchemaParameters(self, SCHEMA, read_only=tuple(q.name for q in SCHEMA),
                                           cross_check=check_simulator)
        self.fleet = load_fleet(p["fleet"])
        sims = [sim_runtime(v, sensor_config(p.values), p["physics_rate"], p["command_timeout"])
                for v in self.fleet.vehicles]
        self.sim = FleetRuntime(sims)
        self.clock_every = int(round(p["physics_rate"] / p["clock_rate"]))
        self.stats = dict.fromkeys("imu_samples answered lockstep_timeouts input_timeouts watchdog_stops".split(), 0)
        self.in_lockstep, self.latency, self._due_at = False, AnswerLatency(), None
        names, odom = self.fleet.names, p["odom_frame"]
        self.tf_pub, tf_msgs = bodies_tf(self, odom, [(f"{n}/base_link", f"{n}/sonar_link") for n in names]) \
            if p["publish_tf"] else (None, [])
        codec = codecs(p["cdr_codec"])
        # A breach of the separation goes to every tracker, which holds and acknowledges it (in lockstep awaited).
        inputs = (*p["lockstep_inputs"], "separation") if p["lockstep"] else ()
        self.links = [VehicleLink(self, n, s, f"/{n}", (f"{n}/base_link", odom, f"{n}/sonar_link"), p["cdr_codec"],
                                  inputs, codec["transform"](tf_msgs[i]) if tf_msgs else None)
                      for i, (n, s) in enumerate(zip(names, sims))]
        self.separation_pubs = [self.create_publisher(Header, f"/{n}/separation", ACK_QOS) for n in names]
        # Per NAME:TOPIC, the stamps sent and not yet acknowledged (each link holds its own vehicle's sets).
        self.awaited_inputs = {f"{link.name}:{topic}": stamps for link in self.links
                               for topic, stamps in link.awaited.items()}
        for link in self.links:
            link.on_answer = self._on_answer
        self.clock_pub = self.create_publisher(Clock, "/clock", CLOCK_QOS) if p["publish_clock"] else None
        self.clock_wire = codec["clock"]()
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.separation = SeparationWatch(names, self.fleet.min_separation)
        self.breach = ""                             # the breach in words, once it came
        self._wall_start = time.monotonic()
        for s in sims:
            s.warm_up()
        self.stamp_offset_ns = 0 if p["publish_clock"] else time.time_ns()     # system time (spin_flight)
        folder = p["timeseries"]
        self.trace_files = [TraceFile(self, s, f"{folder}/{n}_simulator.npz") for n, s in zip(names, sims)] \
            if folder else []
        self.real_time = RealTimeHold(self, p["cpu_wake_latency_us"], 0 if p["lockstep"] else p["thread_priority"])
        pace = "lockstep" if p["lockstep"] else f"real time x{p['real_time_factor']:g}"
        self.get_logger().info(f"fleet {self.fleet.source}: {', '.join(names)}; {p['physics_rate']:g} Hz "
                               f"physics, one batch, {pace}")

    def destroy_node(self):
        self.real_time.close()
        for f in self.trace_files:
            f.write()
        super().destroy_node()

    # ------------------------------------------------------------ what the pacing asks of a simulator
    _awaiting, _answering, _imu_out = -1, False, False
    _after: list | None = None      # per vehicle: odometry and motor speeds, sent after the answer
    _outbox: list | None = None     # (publisher, message) prepared by publish_due(ahead=True)
    _inputs: list = []              # (publisher, message) of the inputs sent last, to send again at the start
    _awaited_msgs: list = []        # the IMU messages of the step, to send again at the start

    @property
    def last_command_stamp(self) -> int:
        """The step's stamp once every vehicle has answered its IMU sample, else -1."""
        return self._awaiting if all(link.answered for link in self.links) else -1

    @property
    def inputs_awaited(self) -> bool:
        return any(self.awaited_inputs.values())

    def _on_answer(self) -> None:
        if self.last_command_stamp != self._awaiting or self._awaiting < 0:
            return
        if self.latency.answered_by(self._awaiting, time.monotonic()):
            self.stats["answered"] += 1
        if self.params["lockstep"] and not self.in_lockstep:
            self.in_lockstep = True
            self.get_logger().info("every controller answering: stepping in lockstep")

    def publish_due(self, ahead: bool = False) -> bool:
        """Prepare (``ahead``) or publish the sonar and IMU samples every vehicle has due now; True when an IMU
        sample is among them (the simulator's publish_due)."""
        self._answering = self.last_command_stamp == self._awaiting
        outbox, afters, sonar, imus = [], [], [], []
        for link in self.links:
            out, after, stamps, imu = link.prepare(self.stamp_offset_ns)
            outbox += out
            afters.append(after)
            sonar.append(stamps)
            if imu is not None:
                imus.append((link.imu_pub, imu))
        self._imu_out, self._prepared_imus = bool(imus), imus
        self._prepared_stamp = self.stamp_offset_ns + self.sim.t_ns
        self._outbox, self._after, self._sonar_stamps = outbox, afters, sonar
        self.stats["imu_samples"] += 1
        return self._imu_out if ahead else self.send_prepared()

    def send_inputs(self) -> bool:
        """In lockstep with ``lockstep_inputs``: every vehicle's sonar and odometry (with its setpoint) ahead of
        the IMU samples of their step, awaited; True when some are awaited (the simulator's send_inputs)."""
        if not self.awaited_inputs or self._outbox is None:
            return False
        sonar_pubs = {link.sonar_pub for link in self.links}
        self._inputs = [(p, m) for p, m in self._outbox if p in sonar_pubs]
        self._outbox = [(p, m) for p, m in self._outbox if p not in sonar_pubs]
        for link, stamps, after in zip(self.links, self._sonar_stamps, self._after):
            odometry = [self.stamp_offset_ns + s.stamp_ns for _, _, s in after if s.sensor == "odom"]
            for topic, sent in (("sonar/range", stamps), ("odom", odometry), ("setpoint", odometry)):
                if f"{link.name}:{topic}" in self.awaited_inputs:
                    link.awaited[topic].update(sent)
        for publisher, msg in self._inputs:
            publisher.publish(msg)
        if any(self._after):
            for link, after in zip(self.links, self._after):
                self._inputs += link.publish_samples(after, self.tf_pub)
            self._after = [[] for _ in self.links]
        return self.inputs_awaited

    def resend_inputs(self) -> None:
        for publisher, msg in self._inputs:
            publisher.publish(msg)

    send_prepared = send_prepared           # what publish_due prepared, then awaited (ros/pacing.py)
    resend_awaited = resend_awaited

    def publish_after(self) -> None:
        """Every vehicle's odometry and motor speeds, then /clock and the diagnostics."""
        if self._after is None:
            return
        after, self._after = self._after, None
        for link, samples in zip(self.links, after):
            link.publish_samples(samples, self.tf_pub)
        t_ns = self.sim.t_ns
        if self.clock_pub is not None and self.sim.step % self.clock_every == 0:
            if not self._imu_out:           # no command to wait for: each controller acknowledges the clock
                for link in self.links:
                    if f"{link.name}:/clock" in self.awaited_inputs:
                        link.awaited["/clock"].add(self.stamp_offset_ns + t_ns)
            self.clock_pub.publish(self.clock_wire.pack(*divmod(self.stamp_offset_ns + t_ns, 1_000_000_000)))
        if t_ns % 1_000_000_000 == 0:
            self._publish_diagnostics(t_ns)

    def integrate(self) -> None:
        for link, stopped in zip(self.links, self.sim.advance()):
            if stopped:
                self.stats["watchdog_stops"] += 1
                self.get_logger().warning(f"{link.name}: no command for {self.params['command_timeout']:g} s: "
                                          "motors stopped")
        t_ns = self.sim.t_ns
        breach = self.separation.update(t_ns / 1e9, self.sim.state[:, POS])
        if breach is not None:
            self.breach = f"{breach.words} at {breach.at_s:.2f} s (min_separation {self.fleet.min_separation:g} m)"
            self.get_logger().error(f"separation breached: {self.breach}; every tracker holds")
            self._tell_trackers(t_ns, self.separation.reason(breach))

    def _tell_trackers(self, t_ns: int, why: str) -> None:
        """Every tracker holds (the separation topic); in lockstep the next step waits for all of them, so that
        they hold from the same odometry sample as offline."""
        stamp_ns = self.stamp_offset_ns + t_ns
        for link, publisher in zip(self.links, self.separation_pubs):
            if "separation" in link.awaited:
                link.awaited["separation"].add(stamp_ns)
            publisher.publish(Header(stamp=stamp(stamp_ns), frame_id=why))
        if self.in_lockstep and self._executor is not None:
            await_inputs(self, self._executor, self.params["lockstep_timeout"], t_ns)

    def _publish_diagnostics(self, t_ns: int) -> None:
        closest = self.separation.closest
        pair = " and ".join(closest.pair) if closest.pair else ""
        values = {"mode": "lockstep" if self.in_lockstep else "real time", "sim_time_s": f"{t_ns / 1e9:.3f}",
                  "real_time_factor": f"{t_ns / 1e9 / max(time.monotonic() - self._wall_start, 1e-9):.3f}",
                  "vehicles": " ".join(link.name for link in self.links),
                  "closest_approach_m": f"{closest.distance_m:.3f}" if pair else "", "closest_pair": pair,
                  "closest_at_s": f"{closest.at_s:.3f}", "min_separation_m": f"{self.fleet.min_separation:g}",
                  "separation_breach": self.breach,
                  "rejected_commands": str(sum(link.rejected_commands for link in self.links)),
                  **{k: str(v) for k, v in self.stats.items()}, **self.latency.diagnostics()}
        level = DiagnosticStatus.ERROR if self.breach else DiagnosticStatus.OK
        publish_status(self, self.diag_pub, level, f"separation breached: {self.breach}" if self.breach
                       else values["mode"], values, "fleet", stamp(self.stamp_offset_ns + t_ns))

    _executor = None

    def drive(self, executor) -> None:
        """The fleet's loop on ``executor``: its own, or a container's that holds the vehicles' nodes too."""
        self._executor = executor
        spin_flight(self, executor)


def main(args=None) -> int:
    return run_node("fleet_simulator", FleetSimulator, (__doc__, SCHEMA, TOPICS), argv=args)


if __name__ == "__main__":
    raise SystemExit(main())
