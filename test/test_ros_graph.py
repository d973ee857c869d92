"""The nodes over real DDS: the documented contract, stamps, arming and the emergency stop."""
import os
import re
import signal
from pathlib import Path

import numpy as np
import pytest
from ros_harness import graph, may_raise_priority, probe, standard_stack, start_simulator

pytestmark = pytest.mark.graph

DOC = Path(__file__).resolve().parents[1] / "docs" / "interfaces.md"


def documented_topics():
    """Rows of the topic table in docs/interfaces.md: name -> (type, publisher, rate_hz, frame, qos)."""
    rows = {}
    for line in DOC.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 7 and cells[0].startswith("`"):
            name = cells[0].strip("`")
            rate = float(cells[3]) if re.fullmatch(r"[0-9.]+", cells[3]) else None
            rows[name] = (cells[1], cells[2], rate, None if cells[4] == "-" else cells[4], cells[5])
    return rows


def msg_type_name(cls) -> str:
    module = cls.__module__.split(".")
    return f"{module[0]}/msg/{cls.__name__}"


def stamp_s(msg):
    h = msg.clock if hasattr(msg, "clock") else msg.header.stamp
    return h.sec + h.nanosec * 1e-9


STACK_NODES = ("simulator", "attitude_controller", "position_tracker")


def split_periodic(reports, period_s, tol_s=0.01):
    """A node's /diagnostics reports, ``[(stamp_s, values), ...]`` in arrival order, split into the stamps on
    its timer's grid (every ``period_s`` from a phase of its own) and the reports off it, each with the report
    before it. The grid's phase is the one most stamps share."""
    stamps = np.array([t for t, _ in reports])

    def on_grid(phase):
        return np.abs((stamps - phase + period_s / 2) % period_s - period_s / 2) <= tol_s

    grid = max((on_grid(t) for t in stamps), key=np.sum)
    events = [(reports[i - 1][1], reports[i][1]) for i in range(1, len(reports)) if not grid[i]]
    return np.unique(stamps[grid]), events


def test_topics_types_frames_and_rates_match_the_doc(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState, Range
    from std_msgs.msg import String

    doc = documented_topics()
    assert {"/clock", "imu/data", "sonar/range", "odom", "motor_speeds", "command/motor_speed", "setpoint",
            "/diagnostics", "mode"} <= set(doc)
    types = {"/clock": Clock, "imu/data": Imu, "sonar/range": Range, "odom": Odometry,
             "motor_speeds": JointState, "command/motor_speed": JointState, "setpoint": PoseStamped,
             "/diagnostics": DiagnosticArray, "mode": String}
    with graph(tmp_path) as g:
        # Real-time pacing, and no busy-waiting in the nodes, leave the probe CPU to keep up with every
        # message (2 cores here; the probe is an ordinary rclpy node with eight subscriptions).
        standard_stack(g, sim={"lockstep": False, "command_poll": 0.0, "real_time_spin": 0.0},
                       ctl={"imu_poll": 0.0}, trk={"mission": "hover"})
        with probe(g.domain) as p:
            seen = {name: [] for name in types}
            for name, cls in types.items():
                topic = name if name.startswith("/") else f"/quad/{name}"
                best_effort = doc[name][4].startswith("best effort") if len(doc[name]) > 4 else False
                qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                                 else ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
                                 if "transient local" in doc[name][4] else DurabilityPolicy.VOLATILE)
                p.node.create_subscription(cls, topic, lambda m, n=name: seen[n].append(m), qos)
            # Armed once the probe sees the IMU: its first samples are then of the vehicle on the ground.
            assert p.spin_until(lambda: seen["imu/data"], 60.0)
            assert p.arm("/quad/arm").success
            # Six simulated seconds, and four reports from each node (the probe may have joined late).
            assert p.spin_until(lambda: len(seen["/clock"]) and stamp_s(seen["/clock"][-1]) > 6.0
                                and all(sum(s.name == f"/quad/{node}" for m in seen["/diagnostics"]
                                            for s in m.status) >= 4 for node in STACK_NODES), 120.0)
            graph_types = dict(p.node.get_topic_names_and_types())
            # By default no node takes a real-time priority (thread_priority 0): they share the CPU.
            for node in STACK_NODES:
                assert os.SCHED_FIFO not in g.policies(node), node
    for name, (doc_type, _publisher, rate, frame, _qos) in doc.items():
        if name not in types:
            continue
        topic = name if name.startswith("/") else f"/quad/{name}"
        assert graph_types[topic] == [doc_type] == [msg_type_name(types[name])], name
        msgs = seen[name]
        if name == "mode":                # on change, no rate
            assert [m.data for m in msgs][-1:] == ["armed"], msgs
            continue
        if name == "/diagnostics":
            by_node = {}
            for m in msgs:
                for s in m.status:
                    by_node.setdefault(s.name, []).append((stamp_s(m), {v.key: v.value for v in s.values}))
            assert {"/quad/attitude_controller", "/quad/position_tracker", "/quad/simulator"} <= set(by_node)
            for node, reports in by_node.items():
                periodic, events = split_periodic(reports, 1.0 / rate)
                assert len(periodic) >= 3, (node, periodic)
                assert 1.0 / np.median(np.diff(periodic)) == pytest.approx(rate, rel=0.05), (node, periodic)
                # Off the period's grid only the tracker, and only on an event it documents: the controller's
                # mode changed or a waypoint was reached.
                for before, report in events:
                    assert node == "/quad/position_tracker", (node, report)
                    assert (report.get("controller_mode") != before.get("controller_mode")
                            or sorted(report) != sorted(before)), (before, report)
            continue
        stamps = np.array([stamp_s(m) for m in msgs])
        window = stamps[(stamps >= 2.0) & (stamps < 6.0)]
        # The publish rate from the spacing of the stamps: a Python reader on a loaded 2-core machine
        # misses samples, which would bias a count but not the median spacing.
        assert len(window) > 0.5 * 4.0 * rate, (name, len(window))
        measured = 1.0 / np.median(np.diff(np.unique(window)))
        assert measured == pytest.approx(rate, rel=0.05), (name, measured, rate)
        if frame and name != "setpoint":
            frames = {m.header.frame_id for m in msgs}
            assert frames == {frame}, (name, frames)
        if name == "odom":
            assert {m.child_frame_id for m in msgs} == {"base_link"}
        if name == "setpoint":
            assert {m.header.frame_id for m in msgs} == {"odom"}
    rng = seen["sonar/range"][-1]
    assert rng.radiation_type == Range.ULTRASOUND and rng.min_range == pytest.approx(0.02)
    imu = seen["imu/data"][0]
    assert imu.linear_acceleration.z == pytest.approx(9.81, abs=0.5)   # on the ground: +g (REP-145)


def test_each_command_answers_an_imu_sample_with_its_stamp(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu, JointState

    from quad_smc.ros.messages import stamp_ns

    with graph(tmp_path) as g:
        with probe(g.domain) as p:
            # Subscribed before the nodes start: both streams are seen from their beginning, not from
            # whenever discovery completes (seconds of simulated time at lockstep speed).
            imu, cmd, sim = set(), [], []
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
            p.node.create_subscription(Imu, "/quad/imu/data", lambda m: imu.add(stamp_ns(m.header.stamp)), qos)
            p.node.create_subscription(JointState, "/quad/command/motor_speed", lambda m: cmd.append(m), qos)
            p.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: sim.extend(
                {v.key: v.value for v in s.values} for s in m.status if s.name.endswith("simulator")), 10)
            # Raised priorities asked of all: a lockstep simulator declines (it busy-waits on each answer).
            standard_stack(g, sim={"thread_priority": 50}, ctl={"thread_priority": 50},
                           trk={"mission": "hover", "thread_priority": 40})
            assert p.arm("/quad/arm").success
            # Until 8 s of simulated time and 2 s of both streams seen by the probe: its subscriptions may be
            # matched seconds of simulated time late when the machine is busy (a fresh clone compiling; the
            # controller and tracker at SCHED_FIFO here), each at its own moment (seen: the command one 9 s
            # of simulated time after the IMU one).
            assert p.spin_until(lambda: sim and float(sim[-1]["sim_time_s"]) >= 8.0 and len(imu) > 1000
                                and len(cmd) > 1000, 120.0), (len(imu), len(cmd))
            if may_raise_priority():       # a lockstep simulator stays at ordinary priority, the others not
                assert os.SCHED_FIFO not in g.policies("simulator"), g.log("simulator")[-2000:]
                assert g.policies("attitude_controller") == g.policies("position_tracker") == {os.SCHED_FIFO}, (
                    g.policies("attitude_controller"), g.policies("position_tracker"))
    # The simulator's own count: in lockstep every IMU sample got its answer, none timed out.
    first, last = next(d for d in sim if d["mode"] == "lockstep"), sim[-1]
    assert last["mode"] == "lockstep" and last["lockstep_timeouts"] == "0", (last, g.log("simulator")[-2000:])
    answered = int(last["answered"]) - int(first["answered"])
    samples = int(last["imu_samples"]) - int(first["imu_samples"])
    assert answered >= samples - 1 and samples >= 500 * (float(last["sim_time_s"]) - float(first["sim_time_s"])), \
        (first, last)
    # What the probe saw: every command carries the stamp of an IMU sample. The IMU stamps it saw lie on the
    # 2 ms grid of the 500 Hz schedule, and so do the commands' (the physics steps 0.5 ms: a command stamped
    # with the clock rather than its sample would fall between). Each stamp is answered once. Which samples the
    # probe itself received is not asked: its reader loses samples under load, isolated ones as well as bursts
    # (seen in CI: a quarter of them while the stack ran at lockstep speed).
    on_grid = lambda t_ns: t_ns % 2_000_000 == 0  # noqa: E731
    stamps = [stamp_ns(m.header.stamp) for m in cmd]
    assert len(imu) > 100 and all(on_grid(t) for t in imu), sorted(t for t in imu if not on_grid(t))[:5]
    assert stamps and all(on_grid(t) for t in stamps), [t for t in stamps if not on_grid(t)][:5]
    assert len(set(stamps)) == len(stamps), f"{len(stamps) - len(set(stamps))} samples answered twice"
    assert all(list(m.name) == ["rotor_1", "rotor_2", "rotor_3", "rotor_4"] for m in cmd)


def test_arm_forced_disarm_and_emergency_stop_cut_the_motors_within_one_period(tmp_path):
    """... and the tracker flies its mission only while armed (the controller's latched `mode`); in the air a
    disarm is refused and a second arming changes nothing, force_disarm stops the motors."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from std_srvs.srv import SetBool, Trigger

    def level(m):
        return m.pose.orientation.x == 0.0 and m.pose.orientation.y == 0.0

    with graph(tmp_path) as g:
        standard_stack(g, trk={"mission": "hover"})
        with probe(g.domain) as p:
            cmd, modes, setpoints = [], [], []
            qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)
            p.node.create_subscription(JointState, "/quad/command/motor_speed",
                                       lambda m: cmd.append((stamp_s(m), max(m.velocity))), qos)
            p.node.create_subscription(PoseStamped, "/quad/setpoint",
                                       lambda m: setpoints.append((stamp_s(m), m.pose.position.z, level(m))), qos)
            p.node.create_subscription(String, "/quad/mode", lambda m: modes.append(m.data),
                                       QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))
            diag, tracker = {}, {}

            def on_diag(m):
                for s in m.status:
                    kv = {v.key: v.value for v in s.values}
                    (diag if s.name.endswith("attitude_controller") else tracker).update(kv)
            p.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
            assert p.spin_until(lambda: cmd and cmd[-1][0] > 0.5 and setpoints and modes, 60.0)
            assert all(v == 0.0 for _, v in cmd)                          # starts disarmed
            assert modes == ["disarmed"]                                  # latched: published before we joined
            assert all(abs(z) < 0.05 and flat for _, z, flat in setpoints)   # held on the ground, level
            for name, request, expect_spin, mode in (("arm", SetBool.Request(data=True), True, "armed"),
                                                     ("force_disarm", Trigger.Request(), False, "disarmed"),
                                                     ("arm", SetBool.Request(data=True), True, "armed"),
                                                     ("emergency_stop", Trigger.Request(), False, "emergency_stop")):
                if name == "force_disarm":      # a second after the take-off began: in the air, a disarm is refused
                    refused = p.call(SetBool, "/quad/arm", SetBool.Request(data=False))
                    assert not refused.success and "in the air" in refused.message, refused.message
                    assert p.call(SetBool, "/quad/arm", SetBool.Request(data=True)).message == "already armed"
                srv = SetBool if name == "arm" else Trigger
                assert p.call(srv, f"/quad/{name}", request).success
                # The controller says after which sample it acted (/diagnostics); the next one must obey.
                assert p.spin_until(lambda: diag.get("mode") == mode, 60.0), (mode, diag)  # noqa: B023
                t_answer = float(diag["mode_after_sample_s"])
                assert p.spin_until(lambda: cmd[-1][0] > t_answer + 1.0 and setpoints[-1][0] > t_answer + 1.0,  # noqa: B023
                                    60.0)
                after = [v for t, v in cmd if t > t_answer + 0.002 + 1e-9]     # one control period
                assert all(v > 0 for v in after) if expect_spin else all(v == 0.0 for v in after), request
                assert modes[-1] == mode
                # Armed, the mission climbs from the ground; otherwise the setpoint holds the vehicle, level.
                late = [(z, flat) for t, z, flat in setpoints if t > t_answer + 0.1]
                if expect_spin:
                    assert late[-1][0] > 0.2 and not all(flat for _, flat in late), request
                else:
                    assert all(flat for _, flat in late), request
            assert p.spin_until(lambda: cmd[-1][0] > t_answer + 2.0 and "missions_started" in tracker, 60.0)
            assert all(v == 0.0 for t, v in cmd if t > t_answer + 0.002)  # latched
            assert tracker["missions_started"] == "2"                      # restarted on re-arming


def test_tilt_beyond_limit_latches_the_emergency_stop(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    with graph(tmp_path) as g:
        # conventional SMC on nonidentical rotors settles ~4 deg off level: beyond a 2 deg limit
        standard_stack(g, ctl={"controller": "smc", "max_tilt_deg": 2.0}, trk={"mission": "hover"})
        with probe(g.domain) as p:
            modes, cmd = [], []
            armed = []

            def on_diag(m):
                for s in m.status:
                    if s.name.endswith("attitude_controller"):
                        kv = {v.key: v.value for v in s.values}
                        modes.append(kv["mode"])
                        if kv["armed_at_s"] and not armed:
                            armed.append(kv["armed_at_s"])
            p.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
            p.node.create_subscription(JointState, "/quad/command/motor_speed",
                                       lambda m: cmd.append((stamp_s(m), max(m.velocity))),
                                       QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT))
            # Take the commands (zeros while disarmed) before arming: the stop may latch a few ms of wall
            # time after arming, before a probe matched late would see a spinning command.
            assert p.spin_until(lambda: cmd, 30.0), g.log("attitude_controller")
            assert p.arm("/quad/arm").success
            assert p.spin_until(lambda: "emergency_stop" in modes and armed, 120.0)
            armed_t = float(armed[0])

            def stopped_for() -> float:
                """Simulated time of zero commands after the last spinning one (or after arming, when the
                stop latched before a command spun), in stamp order (the probe may take the diagnostics
                before commands stamped earlier)."""
                ordered = sorted(cmd)
                spins = [t for t, v in ordered if v > 0.0]
                return ordered[-1][0] - (spins[-1] if spins else armed_t)
            # Stopped for good (latched): a second of zero commands after the last spinning one. (A fresh
            # clone's stop latched 3 ms of wall time after arming, at a tilt of 2.3 deg: no command spun.)
            assert p.spin_until(lambda: stopped_for() > 1.0, 60.0), f"stopped for {stopped_for():.3f} s"
    assert "EMERGENCY STOP: tilt" in g.log("attitude_controller")


@pytest.mark.parametrize("node,param,value,needle", [
    ("simulator", "physics_rate", "5.0", "physics_rate"),
    ("attitude_controller", "max_tilt_deg", "500.0", "max_tilt_deg"),
    ("attitude_controller", "controller", "lqr", "'controller'"),
    ("position_tracker", "acceptance_radius", "-1.0", "acceptance_radius"),
    ("param_identifier", "min_samples", "2", "min_samples"),
    ("simulator", "faults", "['wobble start=1']", "unknown kind 'wobble'"),
])
def test_a_bad_parameter_stops_the_node_with_a_message_naming_it(tmp_path, node, param, value, needle):
    import subprocess
    import sys

    from ros_harness import next_domain, ros_env
    out = subprocess.run([sys.executable, "-m", f"quad_smc.nodes.{node}", "--ros-args", "-p",
                          f"{param}:={value}"], env=ros_env(next_domain()), capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2, out.stdout + out.stderr
    assert needle in out.stderr and "Traceback" not in out.stderr


def test_in_lockstep_simulated_time_holds_at_the_first_sample_until_a_controller_answers(tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu, Range

    stamps = {"imu": [], "sonar": []}
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    with graph(tmp_path) as g:
        with probe(g.domain) as p:
            for name, cls, topic in (("imu", Imu, "/quad/imu/data"), ("sonar", Range, "/quad/sonar/range")):
                p.node.create_subscription(cls, topic, lambda m, n=name: stamps[n].append(
                    m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec), qos)
            start_simulator(g, {"wait_for_subscribers": ["imu/data", "sonar/range"], "lockstep_timeout": 0.1})
            # No controller: the first step's inputs (lockstep_inputs), sent again every lockstep_timeout, and
            # time does not move: no IMU sample goes out before they are acknowledged.
            assert p.spin_until(lambda: len(stamps["sonar"]) >= 5, 60.0), g.log("simulator")
            assert set(stamps["sonar"]) == {0} and stamps["imu"] == [], stamps
            standard_stack(g, trk={"mission": "hover"}, simulator=False)   # the controller and the tracker come
            assert p.spin_until(lambda: stamps["imu"] and stamps["imu"][-1] >= 1_000_000_000, 60.0), \
                "\n".join(g.log(n) for n in ("simulator", "attitude_controller", "position_tracker"))
    # Then time runs from the first sample on (this probe may miss samples at lockstep speed: it is no part
    # of the barrier).
    after = sorted(set(stamps["imu"]))
    assert after[:3] == [0, 2_000_000, 4_000_000], after[:10]


def test_a_tracker_killed_in_lockstep_is_said_counted_and_no_longer_waited_for(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    sim, clock = {}, []
    with graph(tmp_path) as g:
        standard_stack(g, ctl={"arm_at": 0.5}, trk={"mission": "hover"}, sim={"lockstep_timeout": 0.2})
        with probe(g.domain) as p:
            p.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: sim.update(
                {v.key: v.value for s in m.status if s.name.endswith("simulator") for v in s.values}), 50)
            p.node.create_subscription(Clock, "/clock", lambda m: clock.append(m.clock.sec + m.clock.nanosec * 1e-9),
                                       QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
            assert p.spin_until(lambda: clock and clock[-1] > 2.0 and "input_timeouts" in sim, 60.0), \
                g.log("simulator")
            assert sim["input_timeouts"] == "0", sim
            g.stop("position_tracker", sig=signal.SIGKILL)
            t_killed = clock[-1]
            assert p.spin_until(lambda: int(sim.get("input_timeouts", 0)) >= 1 and clock[-1] > t_killed + 2.0,
                                60.0), g.log("simulator")
        log = g.log("simulator")
    # Said once, with the input it waited for; then that input is no longer waited for and time runs on.
    # (`silent` names the last wait given up: the setpoint, or a command the controller was late with after it.)
    assert sim["input_timeouts"] == "1" and sim["silent"], sim
    assert log.count("did not acknowledge") == 1 and "setpoint no longer waited for" in log, log
