"""`quad-smc check-driver`: a live driver against the hardware contract (docs/hardware.md).

Each check prints PASS, FAIL or SKIP (what could not be verified, and why) with
the figure it measured. The IMU's rate is the controller's ``imu_rate`` (from
the gains file the stack will fly with); the frames are options, so a second
vehicle's ``quad1/base_link`` passes. A driver that is a lifecycle node
(managed_driver.py) has its transitions checked too: configure, activate
(streams begin), deactivate (motors to zero); it is left in the state it was
found in. Exit status 0 when no check failed, 1 otherwise.
"""
from __future__ import annotations

import json
import math
import os
import time

import numpy as np

from .messages import ROTOR_NAMES
from .qos import SENSOR_QOS

RATE_TOLERANCE = 0.05
MIN_ODOM_RATE = 20.0      # the tracker's outer loop: a setpoint per odometry sample [Hz]
RANGE_SAMPLES_PER_TIMEOUT = 5   # a range rate that feeds the sonar failsafe several samples per sonar_timeout
STAMP_TOLERANCE_S = 0.5
WATCHDOG_S = 0.1          # the contract's command_timeout
SPIN_DOWN_S = 0.15        # allowance for the motors to spin down after the stop, at least 3 motor time constants


def watchdog_figures(vehicle) -> tuple[float, float]:
    """The speed the watchdog check commands (the vehicle's idle) and the spin-down it allows [rad/s, s]:
    from the vehicle file, so a micro vehicle's slow motor and high idle are judged as what they are."""
    return vehicle.rotor_speed_min or 0.1 * vehicle.rotor_speed_max, max(SPIN_DOWN_S, 3.0 * vehicle.motor_time_constant)


def contract(args) -> dict:
    """topic: (rate [Hz], exact (True: within RATE_TOLERANCE) or a minimum, frame, child frame), from the
    controller's parameters (imu_rate, sonar_timeout) in its gains file and the frame options."""
    from quad_sim.config import config_path, read_param_file
    from quad_sim.vehicle import load_vehicle

    from ..control.gains import gains_file
    from ..stack.parameters import CONTROLLER_SCHEMA
    schema = {p.name: p for p in CONTROLLER_SCHEMA}
    path = args.gains or gains_file(load_vehicle(args.vehicle).name)
    values = read_param_file(config_path("controllers", str(path)), ["attitude_controller"]).values
    imu_rate = schema["imu_rate"].check(values.get("imu_rate", schema["imu_rate"].default))
    sonar_timeout = schema["sonar_timeout"].check(values.get("sonar_timeout", schema["sonar_timeout"].default))
    return {"imu/data": (imu_rate, True, args.base_frame, None),
            "sonar/range": (RANGE_SAMPLES_PER_TIMEOUT / sonar_timeout, False, args.range_frame, None),
            "odom": (MIN_ODOM_RATE, False, args.odom_frame, args.base_frame),
            "motor_speeds": (None, False, None, None)}


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def check_driver(args) -> int:
    import rclpy
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu, JointState, Range

    domain = args.domain if args.domain is not None else int(os.environ.get("ROS_DOMAIN_ID", "0"))
    if args.discovery_range:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = args.discovery_range     # read when rclpy starts
    ns = args.namespace.rstrip("/")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("check_driver", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    types = {"imu/data": Imu, "sonar/range": Range, "odom": Odometry, "motor_speeds": JointState}
    got = {name: [] for name in types}
    for name, cls in types.items():
        node.create_subscription(cls, f"{ns}/{name}", lambda m, n=name: got[n].append((time.time(), m)), SENSOR_QOS)
    results, wanted = [], contract(args)

    def check(name, ok, figure):
        results.append({"check": name, "pass": bool(ok), "measured": figure})

    def skip(name, why):
        results.append({"check": name, "pass": True, "skipped": True, "measured": why})

    spin = lambda seconds: executor.spin_once(timeout_sec=seconds)     # noqa: E731
    try:
        driver, found = _bring_up(node, ns, spin, got, check, skip)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not all(v for k, v in got.items() if k != "motor_speeds"):
            executor.spin_once(timeout_sec=0.05)
        for v in got.values():
            v.clear()
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        listened = args.seconds
        for name, (rate, exact, frame, child) in wanted.items():
            msgs = got[name]
            if name == "motor_speeds" and not msgs:
                skip("motor_speeds: measured rotor speeds (optional)", "not published: the names and the "
                     "watchdog's spin-down cannot be verified (the controller does not read them)")
                continue
            rule = (f"{rate:g} Hz +-{RATE_TOLERANCE:.0%}" if exact else
                    f"at least {rate:g} Hz -{RATE_TOLERANCE:.0%}" if rate else "any")
            if len(msgs) < 3:
                check(f"{name}: rate {rule}", False, f"{len(msgs)} messages in {listened:g} s")
                continue
            # The driver's rate from its stamps' spacing (a loaded listener may miss samples, which would
            # bias a count); the received rate is reported beside it.
            measured = 1.0 / float(np.median(np.diff([_stamp(m) for _, m in msgs])))
            ok = rate is None or (abs(measured / rate - 1) <= RATE_TOLERANCE if exact else
                                  measured >= rate * (1 - RATE_TOLERANCE))
            check(f"{name}: rate {rule}", ok, f"{measured:.1f} Hz by stamps, {len(msgs) / listened:.1f} Hz received")
            if frame:
                frames = sorted({m.header.frame_id for _, m in msgs})
                check(f"{name}: frame_id '{frame}'", frames == [frame], ", ".join(frames))
            if child:
                children = sorted({m.child_frame_id for _, m in msgs})
                check(f"{name}: child_frame_id '{child}'", children == [child], ", ".join(children))
            stamps = np.array([_stamp(m) for _, m in msgs])
            check(f"{name}: stamps increase", bool(np.all(np.diff(stamps) > 0)),
                  f"{int(np.sum(np.diff(stamps) <= 0))} out of order")
            lag = np.array([r for r, _ in msgs]) - stamps
            check(f"{name}: stamped with ROS time (within {STAMP_TOLERANCE_S:g} s of reception)",
                  bool(np.all(np.abs(lag) < STAMP_TOLERANCE_S)), f"median offset {np.median(lag) * 1e3:.1f} ms")
        if got["imu/data"]:
            a = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                          for _, m in got["imu/data"]])
            q = np.array([[m.orientation.w, m.orientation.x, m.orientation.y, m.orientation.z]
                          for _, m in got["imu/data"]])
            check("imu/data: specific force includes gravity, +z up at rest (REP-145)",
                  abs(np.median(a[:, 2]) - 9.81) < 0.5, f"median a_z {np.median(a[:, 2]):.2f} m/s^2")
            check("imu/data: orientation is a unit quaternion",
                  bool(np.all(np.abs(np.linalg.norm(q, axis=1) - 1) < 0.01)),
                  f"max |q| error {np.abs(np.linalg.norm(q, axis=1) - 1).max():.2e}")
        if got["sonar/range"]:
            m = got["sonar/range"][-1][1]
            kind = {Range.ULTRASOUND: "ULTRASOUND", Range.INFRARED: "INFRARED"}.get(m.radiation_type,
                                                                                   str(m.radiation_type))
            check("sonar/range: min_range < max_range (any radiation_type)", 0 <= m.min_range < m.max_range,
                  f"{kind}, {m.min_range:g} .. {m.max_range:g} m")
            bad = [r.range for _, r in got["sonar/range"]
                   if not (math.isinf(r.range) or r.min_range <= r.range <= r.max_range)]
            check("sonar/range: readings within range or +-inf (REP-117)", not bad, f"{len(bad)} outside")
        if got["motor_speeds"]:
            names = sorted({tuple(m.name) for _, m in got["motor_speeds"]})
            check("motor_speeds: names rotor_1..rotor_4", names == [ROTOR_NAMES], str(names))
        clocks = node.count_publishers("/clock")
        check("never publishes /clock", clocks == 0, f"{clocks} publisher(s) on /clock")
        subs = node.count_subscribers(f"{ns}/command/motor_speed")
        check("subscribes command/motor_speed", subs > 0, f"{subs} subscriber(s)")
        if args.spin_motors and not got["motor_speeds"]:
            skip("command watchdog", "no motor_speeds to see the motors stop: check it on the bench (docs/hardware.md)")
        elif args.spin_motors:
            from quad_sim.vehicle import load_vehicle
            results.append(_watchdog(node, executor, ns, got, *watchdog_figures(load_vehicle(args.vehicle))))
        if driver is not None:
            idle = None
            if args.spin_motors and got["motor_speeds"]:
                from quad_sim.vehicle import load_vehicle
                idle = _idle_commands(node, ns, watchdog_figures(load_vehicle(args.vehicle))[0])
            _stand_down(driver, found, spin, got, check, idle)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    failed = [r for r in results if not r["pass"]]
    if args.json:
        print(json.dumps({"pass": not failed, "checks": results}))
    else:
        for r in results:
            print(f"{'SKIP' if r.get('skipped') else 'PASS' if r['pass'] else 'FAIL'}  {r['check']}: {r['measured']}")
        skipped = sum(bool(r.get("skipped")) for r in results)
        print(f"{len(results) - len(failed) - skipped} passed, {len(failed)} failed, {skipped} not verified")
    return 0 if not failed else 1


SAME_CLOCK_S = 0.01       # a driver whose stamps are this close to reception (median) shares this clock


def stamp_lag(received: list) -> float | None:
    """The median of reception time less stamp [s] over ``received`` ((reception time, message) pairs); None
    for none."""
    return float(np.median([r - _stamp(m) for r, m in received])) if received else None


def watchdog_delay(received: list, stopped_at: float, last_stamp: float,
                   idle_speed: float) -> tuple[float, float, bool]:
    """How long after the last command the rotors were below 10 % of ``idle_speed``: (the delay judged, the
    delay as received, whether the driver's stamps gave the first) [s]; inf when they never were.

    ``received``: (reception time, JointState) of the motor speeds after the stop, ``stopped_at`` when the last
    command went out (the same clock), ``last_stamp`` that command's stamp. As received the delay holds this
    process's own delays too (a host stall of a tenth of a second fails the check); a driver whose stamps are
    on this clock (median within SAME_CLOCK_S of reception: on this machine, or synchronized) is judged by them,
    the stamp of its first slow sample less the last command's, when that is the shorter.
    """
    low = [(r, m) for r, m in received if max(m.velocity) < 0.1 * idle_speed]
    if not low:
        return math.inf, math.inf, False
    as_received = low[0][0] - stopped_at
    if abs(stamp_lag(received)) >= SAME_CLOCK_S:
        return as_received, as_received, False
    by_stamps = _stamp(low[0][1]) - last_stamp
    return (by_stamps, as_received, True) if by_stamps < as_received else (as_received, as_received, False)


def _watchdog(node, executor, ns, got, idle_speed: float, spin_down: float) -> dict:
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    pub = node.create_publisher(JointState, f"{ns}/command/motor_speed", QoSProfile(depth=1))
    cmd = JointState(name=list(ROTOR_NAMES), velocity=[idle_speed] * 4)
    got["motor_speeds"].clear()
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        cmd.header.stamp = node.get_clock().now().to_msg()
        pub.publish(cmd)
        executor.spin_once(timeout_sec=0.002)
    spun = max((max(m.velocity) for _, m in got["motor_speeds"]), default=0.0)
    stopped_at, last_stamp = time.time(), _stamp(cmd)
    got["motor_speeds"].clear()
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
    delay, as_received, stamped = watchdog_delay(got["motor_speeds"], stopped_at, last_stamp, idle_speed)
    limit = WATCHDOG_S + spin_down
    ok = spun > 0.5 * idle_speed and delay <= limit
    lag_s = stamp_lag(got["motor_speeds"])
    lag = f"; its stamps {lag_s * 1e3:.1f} ms before reception" if lag_s is not None else ""
    how = (f" by the driver's stamps ({as_received:.3f} s as received{lag})" if stamped else
           f" as received{lag}")
    figure = (f"rotors reached {spun:.0f} rad/s; below 10 % {delay:.3f} s after the last command{how}"
              if delay < math.inf else f"rotors reached {spun:.0f} rad/s; still spinning 1 s after the last command")
    return {"check": f"command watchdog: motors stop within {WATCHDOG_S:g} s (+{spin_down:g} s spin-down)",
            "pass": ok, "measured": figure}


DRIVER_DISCOVERY_S = 10.0       # how long the check waits for a driver: its streams, or its lifecycle services [s]


def _bring_up(node, ns, spin, got, check, skip):
    """A lifecycle driver: configured and activated, each transition checked (inactive, it must stream
    nothing); (the driver, the state it was found in), or (None, "") for a plain node."""
    from .managed_driver import ManagedDriver, find_managed
    end, name = time.monotonic() + DRIVER_DISCOVERY_S, ""
    streaming = lambda: all(v for k, v in got.items() if k != "motor_speeds")     # noqa: E731
    while not name and not streaming() and time.monotonic() < end:      # a plain driver streams from its start
        spin(0.05)
        name = find_managed(node, ns)
    grace = time.monotonic() + 0.5           # an active managed driver: its services, seen just after its streams
    while not name and time.monotonic() < grace:
        spin(0.05)
        name = find_managed(node, ns)
    if not name:
        skip("lifecycle transitions (optional)", f"a plain node: no lifecycle change_state service in {ns or '/'}; "
             "fly drives no transitions")
        return None, ""
    driver = ManagedDriver(node, name, spin)
    found = state = driver.state()
    if state == "unconfigured":
        ok = driver.change("configure")
        state = driver.state()
        check(f"lifecycle {name}: configure (open the link) -> inactive", ok and state == "inactive", state)
    if state == "inactive":
        for v in got.values():
            v.clear()
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            spin(0.01)
        check(f"lifecycle {name}: inactive, no sensor stream", not got["imu/data"],
              f"{len(got['imu/data'])} IMU samples in 0.5 s")
        ok = driver.change("activate")
        state = driver.state()
        check(f"lifecycle {name}: activate (stream sensors, take commands) -> active", ok and state == "active",
              f"{state} (found {found})")
    elif state != "active":
        check(f"lifecycle {name}: can be activated", False, f"found {found}")
    return driver, found


def _idle_commands(node, ns: str, speed: float):
    """A function that sends one command of ``speed`` [rad/s] on every rotor."""
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    pub = node.create_publisher(JointState, f"{ns}/command/motor_speed", QoSProfile(depth=1))

    def send() -> None:
        cmd = JointState(name=list(ROTOR_NAMES), velocity=[speed] * 4)
        cmd.header.stamp = node.get_clock().now().to_msg()
        pub.publish(cmd)
    return send


def _stand_down(driver, found: str, spin, got, check, idle=None) -> None:
    """Deactivate (motors to zero) checked, then the driver back in the state it was found in. ``idle``
    (--spin-motors): the motors spin at idle before, and are still commanded after: an inactive driver takes
    no command."""
    def serve(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if idle is not None:
                idle()
            spin(0.005)
    serve(0.3)
    spun = max((max(m.velocity, default=0.0) for _, m in got["motor_speeds"][-10:]), default=0.0)
    got["motor_speeds"].clear()
    ok = driver.change("deactivate")
    serve(0.3)
    state = driver.state()
    speeds = [max(m.velocity, default=0.0) for _, m in got["motor_speeds"]]
    motors = (f"spun at {spun:.0f} rad/s before, " if idle is not None else "") + (
        f"last motor speed {speeds[-1]:.0f} rad/s" if speeds else "no motor_speeds after it")
    check(f"lifecycle {driver.name}: deactivate (motors to zero) -> inactive",
          ok and state == "inactive" and (not speeds or speeds[-1] == 0.0), f"{state}, {motors}")
    if found == "active":
        driver.change("activate")
    elif found == "unconfigured":
        driver.change("cleanup")
