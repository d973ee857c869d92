"""The middleware's bound: a bare two-process ping-pong of the stack's messages (Imu out, JointState back).

    python bench/pingpong.py --seconds 10          # prints round trips/s and the real-time factor at 500 Hz

Both sides use rclpy's SingleThreadedExecutor, as the nodes do; the driver
publishes an Imu, waits for the JointState that answers it, and sends the next.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def echo() -> None:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import Imu, JointState
    rclpy.init()
    node = rclpy.create_node("pong")
    out = JointState(name=["rotor_1", "rotor_2", "rotor_3", "rotor_4"], velocity=[0.0] * 4)
    pub = node.create_publisher(JointState, "pong", 1)

    def answer(msg):
        out.header.stamp = msg.header.stamp
        pub.publish(out)
    node.create_subscription(Imu, "ping", answer, 10)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()


def drive(seconds: float) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Imu, JointState
    rclpy.init()
    node = rclpy.create_node("ping")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    state = {"last": -1}
    pub = node.create_publisher(Imu, "ping", 10)
    node.create_subscription(JointState, "pong", lambda m: state.__setitem__("last", m.header.stamp.nanosec), 1)
    msg = Imu()
    deadline = time.monotonic() + 20
    while node.count_subscribers("ping") == 0 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    time.sleep(0.5)
    i, lost, t0 = 0, 0, time.monotonic()
    while time.monotonic() - t0 < seconds:
        i += 1
        msg.header.stamp.nanosec = i % 1_000_000_000
        pub.publish(msg)
        wait_until = time.monotonic() + 0.5
        while state["last"] != msg.header.stamp.nanosec and time.monotonic() < wait_until:
            executor.spin_once(timeout_sec=0.5)
        lost += state["last"] != msg.header.stamp.nanosec
    elapsed = time.monotonic() - t0
    rclpy.try_shutdown()
    return {"roundtrips_per_s": i / elapsed, "dds_roundtrip_rtf": i / elapsed / 500.0, "lost": lost}


def measure(seconds: float = 10.0) -> dict:
    env = {**os.environ, "ROS_DOMAIN_ID": os.environ.get("ROS_DOMAIN_ID", "77"),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    pong = subprocess.Popen([sys.executable, __file__, "--role", "echo"], env=env)
    try:
        out = subprocess.run([sys.executable, __file__, "--role", "drive", "--seconds", str(seconds), "--json"],
                             env=env, capture_output=True, text=True, timeout=seconds + 60)
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        pong.terminate()
        pong.wait(timeout=10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--role", choices=("measure", "echo", "drive"), default="measure")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.role == "echo":
        return echo()
    r = drive(args.seconds) if args.role == "drive" else measure(args.seconds)
    print(json.dumps(r) if args.json or args.role == "drive" else
          f"ping-pong: {r['roundtrips_per_s']:.0f} round trips/s = {r['dds_roundtrip_rtf']:.2f}x real time at 500 Hz")


if __name__ == "__main__":
    main()
