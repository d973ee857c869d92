"""The nodes' own work per message, in-process, with no middleware: what lockstep spends outside DDS.

    python bench/callbacks.py            # microseconds per sample, best of a few windows
    python bench/callbacks.py --json

* ``controller_imu_callback_us``: the attitude controller's IMU callback, armed and flying a hover
  setpoint (sample decoded from CDR bytes, checked, estimator, smc_oc, mixer, command encoded); the
  command's publish is replaced by nothing. ``controller_clock_read_us``: what keeping the node's time
  costs each /clock update (100 Hz; the callback reads the kept time). The node clock's consumers share
  one jump callback (``ClockJumps``), which keeps the time for all of them: NodeTime's own share is
  a call that does nothing, so this is about zero, within the host's noise either way.
* ``simulator_sample_step_us``: one 2 ms step of the simulator node in lockstep (the IMU sample and,
  at their rates, sonar, odometry, motor speeds and /clock, all encoded; then two 1 ms RK4 steps); its
  publishes replaced by nothing.
* ``tracker_odom_callback_us``: the position tracker's odometry callback flying the waypoints (sample
  decoded from CDR bytes, checked, the tracker core, setpoint encoded); its publish replaced by nothing.

The nodes are real :mod:`rclpy` nodes (in a domain of their own, talking to nobody). Beside the
ping-pong bound (``bench/pingpong.py``), these say how much of a lockstep cycle is Python in the
nodes and how much is the middleware.
"""
from __future__ import annotations

import os
import time
from contextlib import contextmanager
from pathlib import Path

import report

ROOT = Path(__file__).resolve().parents[1]


def _best_us(fn, samples: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        fn(samples)
        best = min(best, (time.perf_counter() - started) / samples * 1e6)
    return best


def _stamped(msg, count: int, period_ns: int, vary) -> list[bytes]:
    """``count`` CDR copies of ``msg``, stamped every ``period_ns`` from one period on; ``vary(msg, i)`` sets
    the rest of sample ``i``."""
    from rclpy.serialization import serialize_message
    raws = []
    for i in range(1, count + 1):
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * period_ns, 1_000_000_000)
        vary(msg, i)
        raws.append(serialize_message(msg))
    return raws


@contextmanager
def _node(make, params_file: str, *arguments: str):
    """A node of ours made by ``make()`` in a context of its own (a domain of its own, quiet), torn down after."""
    import rclpy
    domain = int(os.environ.get("ROS_DOMAIN_ID", "79"))
    rclpy.init(args=["bench", "--ros-args", "--params-file", str(ROOT / "config" / params_file), *arguments,
                     "-p", "cpu_wake_latency_us:=-1", "--log-level", "warn"], domain_id=domain)
    try:
        node = make()
        yield node
        node.destroy_node()
    finally:
        rclpy.try_shutdown()


def _clock_read_us(ctl, samples: int, repeats: int) -> float:
    """What the controller's NodeTime adds to each /clock update (the shared jump callback keeps the time the
    IMU callback reads): a /clock update's cost with it, less without it. Left out of the IMU callback's figure,
    which reads the kept time; /clock comes at 100 Hz against 500 IMU samples, so a fifth of this belongs
    to each sample."""
    from rclpy.time import Time
    clock, ticks = ctl.get_clock(), iter(range(1, 10 ** 9))

    def update(n: int) -> None:
        for _ in range(n):
            clock.set_ros_time_override(Time(nanoseconds=next(ticks) * 10_000_000))
    with_it = _best_us(update, samples, repeats)
    ctl._time.destroy()
    return with_it - _best_us(update, samples, repeats)


def measure(samples: int = 5000, repeats: int = 3) -> dict:
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu, Range
    from std_msgs.msg import String
    from std_srvs.srv import SetBool

    from quad_smc.nodes.attitude_controller import AttitudeController
    from quad_smc.nodes.position_tracker import PositionTrackerNode
    from quad_smc.nodes.simulator import Simulator

    out = {}
    with _node(AttitudeController, "controllers/large.yaml", "-p", "use_sim_time:=true") as ctl:
        ctl.command_pub.publish = lambda raw: None
        setpoint = PoseStamped()
        setpoint.pose.orientation.w, setpoint.pose.position.z = 1.0, 1.0
        ctl._on_setpoint(serialize_message(setpoint))
        imu, sonar = Imu(), Range()
        imu.orientation.w, imu.linear_acceleration.z, sonar.range = 1.0, 9.81, 1.0
        total = samples * (repeats + 1) + 20
        # 500 Hz; a live sensor never repeats a sample exactly
        raws = _stamped(imu, total, 2_000_000, lambda m, i: setattr(m.angular_velocity, "x", i * 1e-9))
        fed = iter(range(total))

        def fly(n: int) -> None:
            for _ in range(n):
                i = next(fed)
                if i % 10 == 0:                          # sonar at 50 Hz keeps the failsafe away
                    sonar.header.stamp.sec, sonar.header.stamp.nanosec = divmod(i * 2_000_000, 1_000_000_000)
                    ctl._on_sonar(sonar)
                ctl._on_imu(raws[i])
        fly(20)                                          # the pre-arm checks' samples: IMU, range, setpoint
        answer = ctl._on_arm(SetBool.Request(data=True), SetBool.Response())
        assert answer.success, answer.message
        fly(samples)                                     # warm-up
        out["controller_imu_callback_us"] = _best_us(fly, samples, repeats)
        out["controller_mode_after"] = ctl.runtime.mode
    with _node(AttitudeController, "controllers/large.yaml", "-p", "use_sim_time:=true") as ctl:
        out["controller_clock_read_us"] = _clock_read_us(ctl, samples, repeats)     # disarmed: no failsafe

    with _node(Simulator, "simulator.yaml", "-p", "lockstep:=true") as sim:
        for name in ("imu_pub", "sonar_pub", "odom_pub", "motor_pub", "clock_pub", "diag_pub"):
            getattr(sim, name).publish = lambda msg: None

        def step(n: int) -> None:
            for _ in range(n):
                sim.publish_due()
                sim.publish_after()
                sim.integrate()
        step(samples)
        out["simulator_sample_step_us"] = _best_us(step, samples, repeats)

    with _node(PositionTrackerNode, "tracker.yaml", "-p", "mission:=waypoints") as trk:
        trk.pub.publish = lambda raw: None
        trk._on_mode(String(data="armed"))         # the mission runs (held until the controller is armed)
        odom = Odometry()
        odom.pose.pose.orientation.w = 1.0
        odom.twist.twist.linear.x = 0.1
        total = samples * (repeats + 1) + 20

        def on_its_way(m, i: int) -> None:          # the distance to the target moves
            m.pose.pose.position.x = m.pose.pose.position.z = (i % 1000) * 1e-3
        raws = _stamped(odom, total, 10_000_000, on_its_way)          # 100 Hz
        fed = iter(range(total))

        def track(n: int) -> None:
            for _ in range(n):
                trk._on_odom(raws[next(fed)])
        track(samples)
        if trk.tracker is None:
            raise RuntimeError("the tracker flies no mission: its callback would be timed holding the vehicle")
        out["tracker_odom_callback_us"] = _best_us(track, samples, repeats)
    return out


def show(r: dict) -> None:
    print(f"controller IMU callback: {r['controller_imu_callback_us']:.1f} us per sample "
          f"(mode {r['controller_mode_after']}, publish excluded)")
    print(f"simulator step (2 ms, lockstep): {r['simulator_sample_step_us']:.1f} us per sample (publishes excluded)")
    print(f"tracker odometry callback: {r['tracker_odom_callback_us']:.1f} us per sample (publish excluded)")


if __name__ == "__main__":
    report.main(__doc__, lambda args: measure(args.samples), show, lambda parser: parser.add_argument(
        "--samples", type=int, default=5000, help="samples per timed window (default 5000)"))
