"""The composed stack's middleware floor: its topics, rates, QoS and timers in one process, nothing computed.

    python bench/floor.py                   # lockstep at 500 Hz for 10 s: real-time factor and us per step
    python bench/floor.py --without timers  # one part left out: what it costs (repeatable)
    python bench/floor.py --without all     # the IMU and the command alone: dds_roundtrip_rtf_oneprocess's pattern
    python bench/floor.py --rclpy-timers    # the timers as rclpy timers, as the nodes had them before
    python bench/floor.py --lockstep-inputs # with the stack's lockstep inputs: acknowledged before the IMU
    python bench/floor.py --json

Three nodes on one EventsExecutor, named and namespaced as the stack's, with the stack's publishers,
subscriptions and timers (``config/simulator.yaml``'s rates, the nodes' QoS from
``quad_smc.ros.qos``, the controller's and the tracker's node clocks on ``/clock``):

* a "simulator" that each 2 ms step publishes an IMU sample, then odometry, motor speeds, ``/tf``
  and ``/clock`` when they fall due (100 Hz), a sonar Range (50 Hz), all as the stack's codecs
  encode them (``quad_smc.ros.message_codecs.codecs``), and serves the executor until the command
  answering the sample has come;
* an "attitude_controller" answering each IMU sample with a command (CDR bytes), taking the sonar and
  the setpoint, with its two timers on simulated time (the sensor watch every 10 ms, diagnostics);
* a "position_tracker" answering each odometry sample with a setpoint, with its diagnostics timer.

The timers are the stack's :class:`quad_smc.ros.timers.ClockTimer`; ``--rclpy-timers`` makes them
rclpy timers on the node clocks, which the EventsExecutor updates on every ``/clock``.

``--lockstep-inputs`` adds what the stack's lockstep does to be a function of its inputs (the simulator's
``lockstep_inputs``, ``quad_smc.ros.lockstep``): a step's sonar and odometry go out before its IMU sample,
the controller acknowledges the sonar and the setpoint answering the odometry on ``input_ack``, and the
IMU sample waits for both. That is a protocol of the stack, not its nodes' work; the default floor
(``lockstep_floor_rtf_composed``) has no acknowledgements, and what they cost is the difference.

Every callback only reads the stamp it needs. What the stack spends beyond this is its nodes' own
work; what this spends beyond the bare ping-pong of the IMU and the command (``--without all``,
the pattern of ``bench/pingpong.py --role oneprocess``) is the stack's other topics.
"""
from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import time

import report

_STAMP = struct.Struct("<iI")


PARTS = ("sonar", "odometry", "motors_tf", "clock", "timers")    # what the stack adds to the ping-pong


def run(seconds: float, parts=PARTS, rclpy_timers: bool = False, lockstep_inputs: bool = False) -> dict:
    """``parts``: which of PARTS to add to the IMU and the command (all: the stack's pattern); ``rclpy_timers``:
    the timers as rclpy's on the node clocks instead of the stack's ClockTimer; ``lockstep_inputs``: the sonar
    and the setpoint acknowledged before the IMU sample goes out, as the stack's lockstep has it (needs
    the sonar and the odometry among ``parts``)."""
    import rclpy
    from geometry_msgs.msg import PoseStamped, TransformStamped
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState, Range

    from quad_sim.config import package_share, read_param_file
    from quad_smc.control.runtime import WATCH_PERIOD_S
    from quad_smc.ros.executors import make_executor
    from quad_smc.ros.message_codecs import codecs
    from quad_smc.ros.messages import ROTOR_NAMES
    from quad_smc.ros.qos import CLOCK_QOS, COMMAND_QOS, SENSOR_BURST_QOS, SENSOR_QOS
    from quad_smc.ros.realtime import settle_for_real_time

    sim = read_param_file(package_share() / "config" / "simulator.yaml", ["simulator"]).values
    imu_rate = sim.get("sensors.imu_rate", 500.0)
    every = {k: int(round(imu_rate / sim.get(f"sensors.{k}_rate", 100.0))) for k in ("sonar", "odom")}
    every["clock"] = int(round(imu_rate / sim.get("clock_rate", 100.0)))
    period_ns = int(round(1e9 / imu_rate))

    rclpy.init()
    sim_time = [Parameter("use_sim_time", value=True)]
    plant = rclpy.create_node("simulator", namespace="/quad")
    ctl = rclpy.create_node("attitude_controller", namespace="/quad", parameter_overrides=sim_time)
    trk = rclpy.create_node("position_tracker", namespace="/quad", parameter_overrides=sim_time)
    codec = codecs(True)           # the stack's: CDR bytes (cdr_codec true, the default)
    imu_wire, command_wire = codec["imu"](Imu()), codec["joint_state"](ROTOR_NAMES)
    odom_wire, motor_wire = codec["odometry"](Odometry()), codec["joint_state"](ROTOR_NAMES, "base_link")
    setpoint_wire, range_wire, clock_wire = codec["pose"]("odom"), codec["range"](Range()), codec["clock"]()
    imu_pub = plant.create_publisher(Imu, "imu/data", 10)
    command_pub = ctl.create_publisher(JointState, "command/motor_speed", COMMAND_QOS)
    answered = [-1]

    def on_imu(raw):
        command_pub.publish(command_wire.pack(*_STAMP.unpack_from(raw, 4), (0.0, 0.0, 0.0, 0.0)))

    def on_command(raw):
        answered[0] = _STAMP.unpack_from(raw, 4)[1]

    ctl.create_subscription(Imu, "imu/data", on_imu, SENSOR_QOS, raw=True)
    plant.create_subscription(JointState, "command/motor_speed", on_command, SENSOR_QOS, raw=True)
    after = []                                 # (every n steps, publish(t_ns))
    from tf2_msgs.msg import TFMessage
    ahead, awaited, acks = after, set(), [0]   # lockstep_inputs: sent before the IMU, (topic, stamp) awaited

    def taken(topic):                          # the controller's InputAcks.acknowledge (the default floor: nothing)
        if not lockstep_inputs:
            return lambda raw: None
        wire = Template(Header(frame_id=topic), [], stamp="stamp")
        return lambda raw: ack_pub.publish(wire.pack(*_STAMP.unpack_from(raw, 4)))

    def entry(n, publish, *topics):            # what ``ahead`` holds: with lockstep_inputs, the topics awaited too
        return (n, publish, topics) if lockstep_inputs else (n, publish)
    if lockstep_inputs:
        if not {"sonar", "odometry"} <= set(parts):
            raise SystemExit("floor: --lockstep-inputs needs the sonar and the odometry")
        from std_msgs.msg import Header

        from quad_smc.ros.cdr import Template
        from quad_smc.ros.cdr_codecs import decode_header
        from quad_smc.ros.lockstep import ACK_QOS
        ahead, ack_pub = [], ctl.create_publisher(Header, "input_ack", ACK_QOS)

        def acknowledged(raw):                 # the simulator's _on_ack
            sec, nanosec, topic = decode_header(raw)
            awaited.discard((topic, sec * 1_000_000_000 + nanosec))
            acks[0] += 1
        plant.create_subscription(Header, "input_ack", acknowledged, ACK_QOS, raw=True)
    if "sonar" in parts:
        sonar_pub = plant.create_publisher(Range, "sonar/range", 10)
        ctl.create_subscription(Range, "sonar/range", taken("sonar/range"), SENSOR_QOS, raw=True)
        ahead.append(entry(every["sonar"], lambda t_ns: sonar_pub.publish(range_wire.pack(*divmod(t_ns, 10**9), 1.0)),
                           "sonar/range"))
    if "odometry" in parts:                    # and the tracker's setpoint answering each sample
        setpoint_pub = trk.create_publisher(PoseStamped, "setpoint", 10)
        odom_pub = plant.create_publisher(Odometry, "odom", 10)

        def on_odom(raw):
            setpoint_pub.publish(setpoint_wire.pack(*_STAMP.unpack_from(raw, 4), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0)))

        trk.create_subscription(Odometry, "odom", on_odom, SENSOR_BURST_QOS, raw=True)
        ctl.create_subscription(PoseStamped, "setpoint", taken("setpoint"), 10, raw=True)
        ahead.append(entry(every["odom"], lambda t_ns: odom_pub.publish(odom_wire.pack(
            *divmod(t_ns, 10**9), (0.0,) * 3, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)), "setpoint"))
    if "motors_tf" in parts:                   # published, taken by nobody in the stack
        motor_pub = plant.create_publisher(JointState, "motor_speeds", 10)
        tf_pub = plant.create_publisher(TFMessage, "/tf", 100)
        tf_wire = codec["transform"](TFMessage(transforms=[TransformStamped()]))

        def motors_tf(t_ns):
            motor_pub.publish(motor_wire.pack(*divmod(t_ns, 10**9), (0.0,) * 4))
            tf_pub.publish(tf_wire.pack(*divmod(t_ns, 10**9), (0.0,) * 3, (1.0, 0.0, 0.0, 0.0)))
        ahead.append(entry(every["odom"], motors_tf))
    if "clock" in parts:                       # the controller's and the tracker's node clocks take it
        clock_pub = plant.create_publisher(Clock, "/clock", CLOCK_QOS)
        after.append((every["clock"], lambda t_ns: clock_pub.publish(clock_wire.pack(*divmod(t_ns, 10**9)))))
    timers = []
    if "timers" in parts:                      # on the node clocks: they run when /clock moves them
        from quad_smc.ros.timers import ClockTimer
        for node, period in ((ctl, WATCH_PERIOD_S), (ctl, 1.0), (trk, 1.0)):
            timers.append(node.create_timer(period, lambda: None) if rclpy_timers else
                          ClockTimer(node, period, lambda: None))
    executor = make_executor("events", [plant, ctl, trk])
    settle_for_real_time()
    steps, lost, start = 0, 0, time.monotonic()
    try:
        while time.monotonic() - start < seconds:
            steps += 1
            t_ns = steps * period_ns
            sec, nanosec = divmod(t_ns, 1_000_000_000)
            if ahead is not after:             # the stack's send_inputs, then await_inputs
                for n, publish, topics in ahead:
                    if steps % n == 0:
                        publish(t_ns)
                        awaited.update((topic, t_ns) for topic in topics)
                if awaited:
                    lost += not executor.poll(lambda: not awaited, time.monotonic() + 0.5)
            imu_pub.publish(imu_wire.pack(sec, nanosec, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81)))
            for n, publish in after:
                if steps % n == 0:
                    publish(t_ns)
            lost += not executor.poll(lambda: answered[0] == nanosec, time.monotonic() + 0.5)  # noqa: B023
        elapsed = time.monotonic() - start
    finally:
        executor.shutdown()
        rclpy.try_shutdown()
    return {"rtf": steps * period_ns / 1e9 / elapsed, "us_per_step": elapsed / steps * 1e6, "steps": steps,
            "lost": lost, "parts": sorted(parts), "rclpy_timers": rclpy_timers, "lockstep_inputs": lockstep_inputs,
            "every": every, "acknowledged": acks[0]}


def measure(seconds: float = 10.0, lockstep_inputs: bool = False) -> dict:
    """The floor of the composed stack, in a process of its own (``lockstep_floor_rtf_composed``); with
    ``lockstep_inputs``, the floor with the stack's acknowledgements (``lockstep_floor_rtf_composed_inputs``)."""
    env = {**os.environ, "ROS_DOMAIN_ID": os.environ.get("ROS_DOMAIN_ID", "79"),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    out = subprocess.run([sys.executable, __file__, "--json", "--seconds", str(seconds),
                          *["--lockstep-inputs"] * lockstep_inputs], env=env,
                         capture_output=True, text=True, timeout=seconds + 120)
    if out.returncode != 0:
        raise RuntimeError(f"bench/floor.py failed (exit {out.returncode}):\n{out.stderr[-2000:]}")
    r = json.loads(out.stdout.strip().splitlines()[-1])
    if lockstep_inputs:
        return {"lockstep_floor_rtf_composed_inputs": r["rtf"], "lockstep_floor_inputs_us_per_step": r["us_per_step"],
                "lockstep_floor_inputs_lost": r["lost"]}
    return {"lockstep_floor_rtf_composed": r["rtf"], "lockstep_floor_us_per_step": r["us_per_step"],
            "lockstep_floor_lost": r["lost"]}


def show(r: dict) -> None:
    without = [p for p in PARTS if p not in r["parts"]]
    what = "the stack's topics and timers" + (f" without {', '.join(without)}" if without else "") + (
        " (rclpy's timers)" if r["rclpy_timers"] and "timers" in r["parts"] else "") + (
        ", its lockstep inputs acknowledged" if r["lockstep_inputs"] else "")
    print(f"{what}, nothing computed: {r['rtf']:.2f} x real time, {r['us_per_step']:.1f} us per 2 ms step "
          f"({r['steps']} steps, {r['lost']} unanswered)")


if __name__ == "__main__":
    def options(parser) -> None:
        parser.add_argument("--seconds", type=float, default=10.0, help="wall time to fly (default 10)")
        parser.add_argument("--without", action="append", default=[], choices=PARTS + ("all",),
                            help="leave this part out (repeatable; all: the IMU and the command alone, the "
                                 "pattern of bench/pingpong.py --role oneprocess)")
        parser.add_argument("--rclpy-timers", action="store_true",
                            help="the timers as rclpy timers on the node clocks, not ClockTimer (what they cost)")
        parser.add_argument("--lockstep-inputs", action="store_true",
                            help="the sonar and the setpoint acknowledged before each IMU sample, as the stack's "
                                 "lockstep has them (what that protocol costs)")
    report.main(__doc__, lambda args: run(args.seconds, () if "all" in args.without else
                                          tuple(p for p in PARTS if p not in args.without), args.rclpy_timers,
                                          args.lockstep_inputs),
                show, options)
