"""The middleware's bound: a bare two-process ping-pong of the stack's messages (Imu out, JointState back).

    python bench/pingpong.py --seconds 10          # both variants: round trips/s and real-time factor at 500 Hz

Two variants, each in its own pair of processes:

* ``stack`` (the bound the stack is held to): what the nodes do, and nothing
  else. Both sides spin the nodes' default executor (rclpy's EventsExecutor,
  ``quad_smc.ros.executors``), take and publish CDR bytes through
  :mod:`quad_smc.ros.cdr_codecs`; the driver busy-takes the answer for up to
  2 ms as the simulator does (``command_poll``).
* ``rclpy`` (the issue's anchor): rclpy's SingleThreadedExecutor and message
  objects on both sides, the driver spinning once per message.

Both run with idle CPUs held to wake at once (PM QoS), as the stack's nodes
hold them by default.

The driver publishes an Imu, waits for the JointState that answers it (matched
by stamp), and sends the next.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROTORS = ["rotor_1", "rotor_2", "rotor_3", "rotor_4"]
POLL_S = 0.002
SPIN_S = 0.0003          # as the simulator's real_time_spin
PRIORITY = 50            # as bench/run.py raises the nodes (thread_priority)


def _node(name: str, variant: str):
    import rclpy
    rclpy.init()
    node = rclpy.create_node(name)
    if variant == "stack":
        from quad_smc.ros.executors import make_executor
        return rclpy, node, make_executor("events", [node])
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    return rclpy, node, executor


def echo(variant: str, priority: bool = False) -> None:
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import Imu, JointState
    rclpy, node, executor = _node("pong", variant)
    pub = node.create_publisher(JointState, "pong", 1)
    if variant == "stack":
        from quad_smc.ros.cdr_codecs import JointStateWire, decode_imu
        wire = JointStateWire(ROTORS)

        def answer(raw):
            sec, nanosec, *_ = decode_imu(raw)
            pub.publish(wire.pack(sec, nanosec, (0.0, 0.0, 0.0, 0.0)))
    else:
        out = JointState(name=ROTORS, velocity=[0.0] * 4)

        def answer(msg):
            out.header.stamp = msg.header.stamp
            pub.publish(out)
    node.create_subscription(Imu, "ping", answer, 10, raw=variant == "stack")
    if priority:
        _real_time_priority()
    try:
        while rclpy.ok():
            executor.spin_once(1.0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()


def drive(seconds: float, variant: str) -> dict:
    from sensor_msgs.msg import Imu, JointState
    rclpy, node, executor = _node("ping", variant)
    state = {"last": -1}
    pub = node.create_publisher(Imu, "ping", 10)
    if variant == "stack":
        from quad_smc.ros.cdr_codecs import ImuWire, decode_joint_state
        wire = ImuWire(Imu())
        node.create_subscription(JointState, "pong", lambda raw: state.__setitem__(
            "last", decode_joint_state(raw)[1]), 1, raw=True)
    else:
        node.create_subscription(JointState, "pong", lambda m: state.__setitem__("last", m.header.stamp.nanosec), 1)
        msg = Imu()
    _wait_for_peer(node, executor)
    i, lost, t0 = 0, 0, time.monotonic()
    while time.monotonic() - t0 < seconds:
        i += 1
        stamp = i % 1_000_000_000
        if variant == "stack":
            pub.publish(wire.pack(0, stamp, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81)))
            executor.poll(lambda: state["last"] == stamp, time.monotonic() + POLL_S)  # noqa: B023 - called here
        else:
            msg.header.stamp.nanosec = stamp
            pub.publish(msg)
        wait_until = time.monotonic() + 0.5
        while state["last"] != stamp and time.monotonic() < wait_until:
            executor.spin_once(timeout_sec=0.5)
        lost += state["last"] != stamp
    elapsed = time.monotonic() - t0
    rclpy.try_shutdown()
    return {"roundtrips_per_s": i / elapsed, "rtf": i / elapsed / 500.0, "lost": lost}


def one_process(seconds: float, executor_kind: str = "events", wire: bool = True) -> dict:
    """Both ends in ONE process on one executor (the `stack` container's), nothing computed.

    The driver publishes an Imu, serves the executor until the JointState answering it has come,
    and sends the next: the bound of the composed stack. ``wire``: CDR bytes through
    :mod:`quad_smc.ros.cdr_codecs`, as the nodes send them; else message objects.
    """
    import rclpy
    from sensor_msgs.msg import Imu, JointState

    from quad_smc.ros.cdr_codecs import ImuWire, JointStateWire, decode_imu, decode_joint_state
    from quad_smc.ros.executors import make_executor
    rclpy.init()
    ping, pong = rclpy.create_node("ping"), rclpy.create_node("pong")
    state = {"last": -1}
    imu_pub, js_pub = ping.create_publisher(Imu, "ping", 10), pong.create_publisher(JointState, "pong", 1)
    if wire:
        imu_wire, js_wire = ImuWire(Imu()), JointStateWire(ROTORS)

        def answer(raw):
            sec, nanosec, *_ = decode_imu(raw)
            js_pub.publish(js_wire.pack(sec, nanosec, (0.0, 0.0, 0.0, 0.0)))

        def arrived(raw):
            state["last"] = decode_joint_state(raw)[1]
    else:
        out, msg = JointState(name=ROTORS, velocity=[0.0] * 4), Imu()

        def answer(m):
            out.header.stamp = m.header.stamp
            js_pub.publish(out)

        def arrived(m):
            state["last"] = m.header.stamp.nanosec
    pong.create_subscription(Imu, "ping", answer, 10, raw=wire)
    ping.create_subscription(JointState, "pong", arrived, 1, raw=wire)
    executor = make_executor(executor_kind, [ping, pong])
    i, lost, t0 = 0, 0, time.monotonic()
    try:
        while time.monotonic() - t0 < seconds:
            i += 1
            stamp = i % 1_000_000_000
            if wire:
                imu_pub.publish(imu_wire.pack(0, stamp, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81)))
            else:
                msg.header.stamp.nanosec = stamp
                imu_pub.publish(msg)
            lost += not executor.poll(lambda: state["last"] == stamp, time.monotonic() + 0.5)  # noqa: B023
        elapsed = time.monotonic() - t0
    finally:
        executor.shutdown()
        rclpy.try_shutdown()
    return {"roundtrips_per_s": i / elapsed, "rtf": i / elapsed / 500.0, "lost": lost}


def measure_one_process(seconds: float = 10.0, executor_kind: str = "events") -> dict:
    """The one-process ping-pong, in a process of its own, with the stack's CDR bytes and with messages."""
    domain = int(os.environ.get("ROS_DOMAIN_ID", "77"))
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    out = {}
    for variant in ("wire", "messages"):
        run = subprocess.run([sys.executable, __file__, "--role", "oneprocess", "--variant", variant,
                              "--executor", executor_kind, "--seconds", str(seconds)], env=env,
                             capture_output=True, text=True, timeout=seconds + 60)
        out[variant] = json.loads(run.stdout.strip().splitlines()[-1])
    return {"dds_roundtrip_rtf_oneprocess": out["wire"]["rtf"],
            "dds_roundtrip_rtf_oneprocess_messages": out["messages"]["rtf"],
            "dds_roundtrip_oneprocess_lost": out["wire"]["lost"] + out["messages"]["lost"]}


def drive_real_time(seconds: float) -> dict:
    """The real-time floor: an Imu every 2 ms on the wall clock, timed as the simulator times its samples.

    Sleep to each sample's time (the last ``SPIN_S`` busy), send, busy-take the answer for up to
    ``POLL_S``, then sleep on it until the next sample is near. Latency runs from the sample's time
    to the answer's arrival; an answer that never comes counts as late.
    """
    from sensor_msgs.msg import Imu, JointState

    from quad_smc.ros.cdr_codecs import ImuWire, decode_joint_state
    rclpy, node, executor = _node("ping", "stack")
    arrived: dict[int, float] = {}
    pub = node.create_publisher(Imu, "ping", 10)
    node.create_subscription(JointState, "pong", lambda raw: arrived.setdefault(
        decode_joint_state(raw)[1], time.monotonic()), 1, raw=True)
    wire = ImuWire(Imu())
    _wait_for_peer(node, executor)
    _real_time_priority()
    period, due, n = 0.002, time.monotonic() + 0.5, int(seconds / 0.002)
    dues = []
    for i in range(1, n + 1):
        while (left := due - time.monotonic()) > SPIN_S:
            executor.spin_once(timeout_sec=left - SPIN_S)
        while time.monotonic() < due:
            pass
        pub.publish(wire.pack(0, i, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81)))
        dues.append(due)
        due += period
        executor.poll(lambda: i in arrived, min(time.monotonic() + POLL_S, due - SPIN_S))  # noqa: B023
    end = time.monotonic() + 0.1
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=end - time.monotonic())
    rclpy.try_shutdown()
    lat = sorted((arrived[i] - d) * 1e3 if i in arrived else float("inf") for i, d in enumerate(dues, 1))
    return {"samples": n, "median_ms": lat[n // 2], "p99_ms": lat[int(0.99 * n)],
            "late_share": sum(x > 2.0 for x in lat) / n, "missing": n - len(arrived)}


def _wait_for_peer(node, executor) -> None:
    deadline = time.monotonic() + 20
    while not (node.count_subscribers("ping") and node.count_publishers("pong")) and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    time.sleep(0.5)


def _real_time_priority() -> None:
    from quad_smc.ros.realtime import set_fifo_priority
    error = set_fifo_priority(PRIORITY)
    if error:
        print(f"pingpong: {error}", file=sys.stderr)


def _run_pair(role: str, variant: str, seconds: float, domain: int, priority: bool) -> dict:
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    extra = ["--priority"] if priority else []
    pong = subprocess.Popen([sys.executable, __file__, "--role", "echo", "--variant", variant, *extra], env=env)
    try:
        out = subprocess.run([sys.executable, __file__, "--role", role, "--variant", variant,
                              "--seconds", str(seconds)], env=env, capture_output=True, text=True,
                             timeout=seconds + 60)
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        pong.terminate()
        pong.wait(timeout=10)


def measure_variant(seconds: float, variant: str, domain: int) -> dict:
    return _run_pair("drive", variant, seconds, domain, priority=False)


def measure_real_time(seconds: float = 30.0) -> dict:
    """The real-time floor: SCHED_FIFO both sides (as bench/run.py raises the nodes), idle CPUs held awake."""
    from quad_smc.ros.realtime import CpuLatencyRequest
    domain = int(os.environ.get("ROS_DOMAIN_ID", "77"))
    with CpuLatencyRequest(0):
        r = _run_pair("realtime", "stack", seconds, domain, priority=True)
    return {"floor_latency_median_ms": r["median_ms"], "floor_latency_p99_ms": r["p99_ms"],
            "floor_late_command_share": r["late_share"], "floor_missing": r["missing"]}


def measure(seconds: float = 10.0) -> dict:
    """Both variants; ``dds_roundtrip_rtf`` is the stack's own path.

    Idle CPUs are held to wake at once (PM QoS, as the simulator and the controller do by default,
    ``cpu_wake_latency_us``), so the bound sees the system the stack sees.
    """
    from quad_smc.ros.realtime import CpuLatencyRequest
    domain = int(os.environ.get("ROS_DOMAIN_ID", "77"))
    with CpuLatencyRequest(0) as request:
        held = request.held
        stack = measure_variant(seconds, "stack", domain)
        anchor = measure_variant(seconds, "rclpy", domain)
    if not held:
        print(f"pingpong: {request.error}: measured with the system's idle states", file=sys.stderr)
    return {"dds_roundtrip_rtf": stack["rtf"], "dds_roundtrips_per_s": stack["roundtrips_per_s"],
            "cpu_wake_latency_held": held,
            "dds_roundtrip_lost": stack["lost"], "dds_roundtrip_rtf_rclpy_executor": anchor["rtf"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--role", choices=("measure", "echo", "drive", "realtime", "oneprocess"), default="measure")
    parser.add_argument("--executor", choices=("events", "single"), default="events",
                        help="oneprocess: the executor both ends share")
    parser.add_argument("--priority", action="store_true", help="echo: at SCHED_FIFO, as the nodes run")
    parser.add_argument("--variant", choices=("stack", "rclpy", "wire", "messages"), default="stack",
                        help="two processes: stack or rclpy; one process: wire (CDR bytes) or messages")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    sys.path.insert(0, os.path.dirname(HERE))
    if args.role == "echo":
        return echo(args.variant, args.priority)
    if args.role == "drive":
        print(json.dumps(drive(args.seconds, args.variant)))
        return
    if args.role == "oneprocess":
        print(json.dumps(one_process(args.seconds, args.executor, args.variant != "messages")))
        return
    if args.role == "realtime":
        print(json.dumps(drive_real_time(args.seconds)))
        return
    r = measure(args.seconds)
    r.update(measure_real_time(args.seconds))
    print(json.dumps(r) if args.json else
          f"ping-pong, EventsExecutor + CDR bytes (the stack's path): {r['dds_roundtrip_rtf']:.2f}x real time "
          f"at 500 Hz ({r['dds_roundtrips_per_s']:.0f} round trips/s, {r['dds_roundtrip_lost']} lost)\n"
          f"ping-pong, rclpy SingleThreadedExecutor + message objects: "
          f"{r['dds_roundtrip_rtf_rclpy_executor']:.2f}x real time at 500 Hz\n"
          f"real-time floor at 500 Hz (SCHED_FIFO, no computation): median {r['floor_latency_median_ms']:.2f} ms, "
          f"p99 {r['floor_latency_p99_ms']:.2f} ms, later than 2 ms {r['floor_late_command_share']:.2%}")


if __name__ == "__main__":
    main()
