"""The runtimes the nodes wrap, without ROS: sample gating, silence on a lagging clock, modes, the mission."""
import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from quad_sim.config import validate
from quad_sim.runtime import SimRuntime, parse_command
from quad_sim.sensors import load_sensor_config
from quad_sim.vehicle import load_vehicle
from quad_smc.control.gains import load_gains
from quad_smc.control.runtime import ControllerRuntime, seen_at
from quad_smc.control.safety import SAFETY_SCHEMA
from quad_smc.mission.geofence import FENCE_SCHEMA
from quad_smc.mission.runtime import TrackerRuntime
from quad_smc.mission.tracker import TRACKER_SCHEMA
from quad_smc.offline.metrics import AnswerLatency

pytestmark = pytest.mark.unit

VEHICLE = load_vehicle("large")
PARAMS = {**load_gains("large"), **validate(SAFETY_SCHEMA, {})}
CLOCK_STEP_NS = 10_000_000          # /clock at 100 Hz
SAMPLE_NS = 2_000_000               # IMU at 500 Hz
floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e6, 1e6),
                   st.sampled_from([0.0, -0.0, 1e308, -1e308, math.nan, math.inf, -math.inf]))
# Quaternions: any four floats (almost never a unit one), or a unit one (so that acceptance is tried too).
unit_quaternions = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda q: math.hypot(*q) > 0.1).map(lambda q: [x / math.hypot(*q) for x in q])
quaternions = st.one_of(st.lists(floats, min_size=4, max_size=4), unit_quaternions)


def is_unit(q) -> bool:
    """The runtimes' rule for an orientation they accept: finite, and of norm 1 within 1 %."""
    return all(map(math.isfinite, q)) and abs(math.hypot(*q) - 1.0) <= 0.01
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def armed(**params) -> ControllerRuntime:
    rt = ControllerRuntime(VEHICLE, {**PARAMS, **params}, 500.0)
    rt.arm(0)
    return rt


# ------------------------------------------------------------------ the controller's runtime

def fly(rt, until_ns: int, silent: range = range(0), lag_steps=lambda stamp: 1, stamp_offset_ns: int = 0) -> list:
    """IMU samples every 2 ms, except those stamped in ``silent``; the node's clock steps at 100 Hz and runs
    ``lag_steps(stamp)`` steps behind them (/clock goes out after the sample it belongs to), and the watch
    runs on every clock step, as the node's timer does. Returns (clock, silence by the clock, imu_age_s,
    mode) per tick."""
    ticks, clock_ns, last_ns = [], None, None
    q, f = np.array([[1.0, 0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 9.81]])
    for stamp in range(SAMPLE_NS, until_ns, SAMPLE_NS):
        lagged = max(stamp // CLOCK_STEP_NS - lag_steps(stamp), 0) * CLOCK_STEP_NS
        if lagged != clock_ns:
            clock_ns = lagged
            rt.watch(clock_ns)
            if last_ns is not None:
                ticks.append((clock_ns, (clock_ns - last_ns) / 1e9, float(rt.diagnostics(clock_ns)["imu_age_s"]),
                              rt.mode))
        if stamp not in silent:
            w = np.array([[stamp * 1e-12, 0.0, 0.0]])         # a live sensor: never the same sample twice
            stamped = stamp + stamp_offset_ns
            rt.imu(stamped * 1e-9, seen_at(clock_ns, stamped, rt.p["sensor_timeout"], True), q, w, f)
            last_ns = stamp
    return ticks


def test_imu_age_on_a_lagging_clock_never_exceeds_the_true_silence():
    ticks = fly(armed(), 300_000_000, lag_steps=lambda stamp: 1 + stamp // 50_000_000 % 3)
    assert len(ticks) > 20
    for clock_ns, silence, age, _ in ticks:
        assert age <= max(silence, 0.0) + 1e-9, (clock_ns, silence, age)
    assert all(mode == "armed" for *_, mode in ticks)


def test_a_gap_shorter_than_sensor_timeout_is_not_silence_on_a_lagging_clock():
    # 48 ms without a sample (the timeout is 50 ms); the last one before the gap arrived on a clock three
    # steps behind, which then caught up (/clock held up): counted from that arrival, the gap would
    # read 80-90 ms on two ticks.
    ticks = fly(armed(), 400_000_000, silent=range(100_000_000, 150_000_000),
                lag_steps=lambda stamp: 3 if stamp < 100_000_000 else 0)
    assert all(mode == "armed" for *_, mode in ticks), ticks


def test_a_long_gap_is_caught_once_the_clock_shows_it():
    rt = armed()
    ticks = fly(rt, 400_000_000, silent=range(100_000_000, 400_000_000))
    failed = [(clock_ns, silence) for clock_ns, silence, _, mode in ticks if mode == "failsafe"]
    assert failed, ticks
    clock_ns, silence = failed[0]
    # Never before the timeout (50 ms) has passed on the clock; at the latest on the tick after the
    # first that shows it (the confirming one).
    assert 0.05 < silence <= 0.05 + 2 * CLOCK_STEP_NS / 1e9 + 1e-9, failed[0]
    diag = rt.diagnostics(clock_ns)
    assert float(diag["failsafe_at_s"]) == pytest.approx(clock_ns / 1e9)
    assert diag["reason"].startswith("IMU silent for") and ("error", f"FAILSAFE: {diag['reason']}; holding the "
                                                            "rotors, then descending level") in rt.events


def test_stamps_on_another_timeline_do_not_hide_a_silence():
    # A driver stamping the system clock in a graph on simulated time: its stamps are years ahead of
    # the clock. Were they taken as the samples' times, no silence would ever show.
    ticks = fly(armed(), 400_000_000, silent=range(100_000_000, 400_000_000), stamp_offset_ns=1_765_000_000 * 10**9)
    assert any(mode == "failsafe" for *_, mode in ticks), ticks


def test_a_silence_longer_than_imu_loss_timeout_stops_the_motors():
    rt = armed()
    fly(rt, 1_500_000_000, silent=range(100_000_000, 1_500_000_000))
    assert rt.mode == "emergency_stop" and rt.reason.startswith("IMU silent") and not rt.command.any()


def test_a_stuck_imu_is_rejected_and_keeps_the_last_command():
    rt = armed()
    rt.set_reference(np.array([[0.0, 0.0, 0.0, 1.0]]))
    q, w, f = np.array([[1.0, 0.0, 0.0, 0.0]]), np.array([[0.01, 0.0, 0.0]]), np.array([[0.0, 0.0, 9.81]])
    for i in range(1, 11):
        rt.imu(i * 0.002, i * SAMPLE_NS, q, w, f)
        if i == 5:
            held = rt.command.copy()
    assert rt.rejected["imu_stuck"] == 5 and np.array_equal(rt.command, held)     # the 6th to the 10th


def test_armed_without_a_setpoint_the_rotors_idle_and_the_law_waits():
    rt = armed()
    q, f = np.array([[1.0, 0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 9.81]])
    for i in range(1, 50):
        rt.imu(i * 0.002, i * SAMPLE_NS, q, np.array([[i * 1e-6, 0.0, 0.0]]), f)
    assert np.all(rt.command == VEHICLE.rotor_speed_min) and not rt.ctrl.law.integrator.value.any()
    assert rt.diagnostics(0)["armed_at_s"] == "0.002"         # the first sample's time: the clock ran from it


def test_disarmed_the_command_is_zero_and_arming_records_both_clocks():
    rt = ControllerRuntime(VEHICLE, PARAMS, 500.0)
    q, f = np.array([[1.0, 0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 9.81]])
    rt.imu(0.002, SAMPLE_NS, q, np.array([[0.001, 0.0, 0.0]]), f)
    assert rt.mode == "disarmed" and not rt.command.any()
    rt.arm(5_000_000_000, wall=1_765_000_000.25)
    diag = rt.diagnostics(5_000_000_000)
    assert (diag["mode"], diag["armed_at_s"], diag["armed_at_wall"]) == ("armed", "5.000", "1765000000.250")


@SETTINGS
@given(q=st.lists(floats, min_size=4, max_size=4), w=st.lists(floats, min_size=3, max_size=3),
       a=st.lists(floats, min_size=3, max_size=3), r=floats, z=floats, sq=quaternions)
def test_any_sample_gives_a_finite_command_within_the_rotors_range(q, w, a, r, z, sq):
    rt = armed()
    rt.sonar(SAMPLE_NS, SAMPLE_NS, np.array([r]))
    accepted = rt.setpoint(0.0, SAMPLE_NS, z, sq)
    assert accepted == (is_unit(sq) and math.isfinite(z)), (sq, z)
    assert (rt.reference is not None) == accepted and (not accepted or np.all(np.isfinite(rt.reference)))
    cmd = rt.imu(0.004, 2 * SAMPLE_NS, np.array([q]), np.array([w]), np.array([a]))
    assert cmd.shape == (1, 4) and np.all(np.isfinite(cmd)) and np.all((cmd >= 0) & (cmd <= VEHICLE.rotor_speed_max))
    assert np.all(np.isfinite(rt.estimator.altitude))


def test_a_batch_rejects_a_sample_per_vehicle_and_holds_only_that_vehicles_state():
    rt = ControllerRuntime(VEHICLE, PARAMS, 500.0, batch=2)
    rt.arm(0)
    rt.set_reference(np.array([[0.0, 0.0, 0.0, 1.0]] * 2))
    q, f = np.array([[1.0, 0.0, 0.0, 0.0]] * 2), np.array([[0.0, 0.0, 9.81]] * 2)
    rt.imu(0.002, SAMPLE_NS, q, np.array([[0.01, 0.0, 0.0]] * 2), f)
    before = rt.command.copy(), rt.ctrl.law.integrator.value.copy(), rt.estimator.euler_rate.copy()
    rt.imu(0.004, 2 * SAMPLE_NS, q, np.array([[0.02, 0.0, 0.0], [math.nan, 0.0, 0.0]]), f)
    assert rt.rejected["imu"] == 1
    assert np.array_equal(rt.command[1], before[0][1]) and not np.array_equal(rt.command[0], before[0][0])
    assert np.array_equal(rt.ctrl.law.integrator.value[1], before[1][1])
    assert np.array_equal(rt.estimator.euler_rate[1], before[2][1]) and rt.estimator.euler_rate[0, 0] > before[2][0, 0]


def every_row_array(obj, batch: int, seen=None) -> list[np.ndarray]:
    """Every array with one row per vehicle that ``obj`` holds, through the quad_smc objects it holds."""
    seen = set() if seen is None else seen
    if id(obj) in seen or not hasattr(obj, "__dict__"):
        return []
    seen.add(id(obj))
    out = []
    for value in vars(obj).values():
        if isinstance(value, np.ndarray) and value.ndim and value.shape[0] == batch and value.dtype != object:
            out.append(value)
        elif hasattr(value, "__dict__") and type(value).__module__.startswith("quad_smc"):
            out += every_row_array(value, batch, seen)
    return out


@pytest.mark.parametrize("law", ["pid", "smc", "adaptive_smc", "smc_oc"])
def test_the_row_state_a_rejected_sample_restores_is_every_per_row_array_a_sample_changes(law):
    """A rejected sample leaves its vehicle's rows of what the estimator and the controller name in
    ``row_state()``. Every other array with a row per vehicle must stay as it was through a flight."""
    batch = 5            # not 3: the work spaces of the estimator (3,) and the mixer (3, 4) are no vehicle's rows
    rt = ControllerRuntime(VEHICLE, {**PARAMS, "controller": law}, 500.0, batch=batch)
    rt.arm(0)
    rt.set_reference(np.array([[0.02, -0.01, 0.1, 1.0]] * batch))
    named = {id(a) for obj in (rt.estimator, rt.ctrl) for a in obj.row_state()}
    every = [a for obj in (rt.estimator, rt.ctrl) for a in every_row_array(obj, batch)]
    assert named <= {id(a) for a in every}
    left_out = [(a, a.copy()) for a in every if id(a) not in named]
    rng = np.random.default_rng(1)
    for i in range(1, 400):
        q = np.array([[1.0, 0.0, 0.0, 0.0]] * batch) + rng.normal(0, 0.01, (batch, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        rt.sonar(i * SAMPLE_NS, i * SAMPLE_NS, np.full(batch, 0.5 + i / 400))
        rt.imu(i * 0.002, i * SAMPLE_NS, q, rng.normal(0, 0.1, (batch, 3)), [[0.0, 0.0, 9.81]] * batch)
    changed = [a.shape for a, before in left_out if not np.array_equal(a, before)]
    assert not changed, f"arrays with a row per vehicle that change but no row_state() names: {changed}"


# ------------------------------------------------------------------ the tracker's runtime

def tracker_params(**extra) -> dict:
    return {**validate(TRACKER_SCHEMA, {}), **validate(FENCE_SCHEMA, {}), **extra}


@pytest.mark.parametrize("start_on_arming", [True, False])
def test_the_tracker_runs_its_mission_only_while_the_controller_is_armed(start_on_arming):
    """Odometry at rest on the ground: a setpoint holding the vehicle until the mode says armed (or at once
    with ``start_on_arming`` off); a mission from the first sample after, restarted on re-arming."""
    rt = TrackerRuntime(tracker_params(), 9.81, start_on_arming=start_on_arming)
    tick = iter(range(1, 10_000))

    def feed(count: int) -> list:
        return [float(rt.odometry(next(tick) * 0.01, [[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0, 0.0]], [[0.0] * 3])[0, 3])
                for _ in range(count)]
    before = feed(200)                                 # 2 s on the ground, no mode yet
    if not start_on_arming:
        assert rt.tracker is not None and before[0] < 0.01 and before[-1] > 0.6
        return
    assert before == [0.0] * 200 and rt.tracker is None
    rt.controller_mode("disarmed")
    assert feed(100) == [0.0] * 100
    rt.controller_mode("armed")
    climb = feed(100)
    assert rt.tracker is not None and climb[0] < 0.01 and 0.3 < climb[-1] < 0.6     # from the ground
    rt.controller_mode("emergency_stop")
    assert rt.tracker is None and feed(50) == [0.0] * 50
    rt.controller_mode("armed")
    assert feed(1)[0] < 0.01                           # restarted from the ground (was at 0.4 m)


def test_a_failsafe_outside_the_fence_flies_back_inside():
    rt = TrackerRuntime(tracker_params(**{"fence.radius": 2.0}), 9.81)
    rt.controller_mode("armed")
    rt.odometry(0.01, [[3.0, 0.0, 1.0]], [[1.0, 0.0, 0.0, 0.0]], [[0.0] * 3])
    assert rt.breaches[0].startswith("geofence: 3.00 m from the take-off point")
    rt.controller_mode("failsafe")
    assert rt.returning and rt.returns[0].mission.points[0, -1, 0] == pytest.approx(1.5)
    message, values = rt.progress()
    assert values["controller_mode"] == "failsafe" and message.startswith("target takeoff")


@settings(max_examples=150, deadline=None)
@given(p=st.lists(floats, min_size=3, max_size=3), q=quaternions,
       v=st.lists(floats, min_size=3, max_size=3), goal=st.lists(floats, min_size=3, max_size=3))
@example(p=[0.0, 0.0, 0.0], q=[0.0, 1.0, 0.0, 0.0], v=[0.0, 8e307, 0.0], goal=[0.0] * 3)   # once inf * 0
@example(p=[1e308, 0.0, 0.0], q=[1.0, 0.0, 0.0, 0.0], v=[-1e308, 0.0, 0.0], goal=[0.0] * 3)  # once inf - inf
def test_any_odometry_or_goal_gives_a_finite_setpoint_or_none(p, q, v, goal):
    """Refused (None) exactly when not finite or not a unit quaternion; else a finite setpoint."""
    rt = TrackerRuntime(tracker_params(mission="waypoints"), 9.81)
    rt.controller_mode("armed")
    out = rt.odometry(0.01, [p], [q], [v])
    valid = is_unit(q) and all(map(math.isfinite, p + v))
    assert (out is not None) == valid, (p, q, v)
    if valid:
        assert np.all(np.isfinite(out)) and np.all(np.isfinite(rt.position)) and np.all(np.isfinite(rt.orientation))
    refusal = rt.goal(goal, [1.0, 0.0, 0.0, 0.0], "odom", "odom")
    assert isinstance(refusal, str)


# ------------------------------------------------------------------ the simulator's runtime

names = st.lists(st.sampled_from(["rotor_1", "rotor_2", "rotor_3", "rotor_4", "", "rotor_9", "x"]), max_size=6)


@settings(max_examples=300, deadline=None)
@given(vel=st.lists(floats, max_size=6), names=names)
def test_a_command_is_four_finite_speeds_capped_or_refused(vel, names):
    """Refused (None) exactly when it is not four finite speeds >= 0, unnamed or named rotor_1..4 in any order;
    else those speeds in rotor order, capped."""
    out = parse_command(names, vel, 1000.0)
    rotors = ["rotor_1", "rotor_2", "rotor_3", "rotor_4"]
    named = not names or sorted(names) == rotors
    valid = len(vel) == 4 and named and all(0.0 <= v < math.inf for v in vel)
    assert (out is not None) == valid, (vel, names)
    if valid:
        ordered = vel if not names else [vel[names.index(r)] for r in rotors]
        assert out == [min(v, 1000.0) for v in ordered]


def sim_runtime(**kw) -> SimRuntime:
    return SimRuntime(VEHICLE, VEHICLE.rotor_set("nonidentical"), load_sensor_config(), np.random.default_rng(0),
                      **kw)


def test_faults_injected_at_run_time_change_the_plant_and_clear_restores_it():
    sim = sim_runtime()
    k = sim.plant.k[0, 1]
    sim.add_fault("rotor_loss start=0 rotor=2 effectiveness=0.5")
    sim.samples()
    assert sim.plant.k[0, 1] == pytest.approx(0.5 * k)
    sim.clear_faults()
    assert not sim.faults.faults and sim.plant.k[0, 1] == k


def test_sensor_faults_drop_blank_hold_and_delay_samples():
    sim = sim_runtime(faults=("dropout start=0.01 duration=0.01 sensor=imu", "nan start=0 duration=0.004 sensor=sonar",
                              "stuck start=0.02 duration=0.01 sensor=imu", "delay start=0.04 duration=0.01 "
                              "sensor=odom delay=0.02"))
    seen = []
    while sim.t_ns < 100_000_000:
        seen += [(sim.t_ns, s.sensor, s.stamp_ns, s.values) for s in sim.samples()]
        sim.advance()
    imu = [(t, v) for t, kind, _, v in seen if kind == "imu"]
    assert not [t for t, _ in imu if 10_000_000 <= t < 20_000_000]                       # dropped
    stuck = [v for t, v in imu if 20_000_000 <= t < 30_000_000]
    assert len(stuck) == 5 and all(np.array_equal(v[1], stuck[0][1]) for v in stuck)     # held, restamped
    assert math.isnan([v for t, kind, _, v in seen if kind == "sonar"][0][0])            # blanked
    late = [(t, stamp) for t, kind, stamp, _ in seen if kind == "odom" and stamp == 40_000_000]
    assert late == [(60_000_000, 40_000_000)]                                            # out 20 ms late


def test_the_watchdog_stops_the_motors_once_after_the_command_timeout():
    sim = sim_runtime(command_timeout=0.1)
    sim.advance()
    sim.set_command([[500.0] * 4])                   # at 2 ms
    stops = [sim.advance() for _ in range(100)]
    # The first step more than 0.1 s after the command: at 104 ms, the 52nd advance.
    assert stops.count(True) == 1 and stops.index(True) == 51 and not sim.command.any()


def test_samples_sent_before_the_controller_listened_are_not_its_misses():
    latency = AnswerLatency()
    for i in range(5):                          # five samples; the controller's first answer is to the last
        latency.sent(i, float(i), float(i))
    assert latency.answered_by(4, 4.001) and latency.from_due.n == 1
    latency.sent(5, 5.0, 5.0)                   # the next one goes unanswered: that one is a miss
    latency.sent(6, 10.0, 10.0)
    assert latency.from_due.summary()["missing"] == 1


# ------------------------------------------------------------------ pre-arm checks and landing

def ready(rt, now_ns: int, roll_deg: float = 0.0, imu=True, sonar=True, setpoint=True) -> None:
    """Feed what the pre-arm checks look at, seen at ``now_ns``: an IMU sample (tilted by ``roll_deg``), a
    range sample (on the ground: closer than the minimum) and a setpoint."""
    half = math.radians(roll_deg) / 2
    q = np.array([[math.cos(half), math.sin(half), 0.0, 0.0]])
    f = 9.81 * np.array([[0.0, math.sin(2 * half), math.cos(2 * half)]])
    if imu:
        for k in range(400):               # the estimator's attitude settles on the tilt
            rt.imu(now_ns * 1e-9, now_ns, q, np.array([[1e-9 * k, 0.0, 0.0]]), f)
    if sonar:
        rt.sonar(now_ns, now_ns, np.array([-math.inf]))
    if setpoint:
        rt.setpoint(now_ns * 1e-9, now_ns, 0.0, (1.0, 0.0, 0.0, 0.0))


@pytest.mark.parametrize("missing,reason", [
    ({"imu": False}, "no IMU sample yet"),
    ({"sonar": False}, "no valid range sample yet"),
    ({"roll_deg": 20.0}, "tilted 20.0 deg (pre-arm check: within arm_max_tilt_deg 15 of level)"),
    ({"setpoint": False}, "no setpoint yet"),
])
def test_arming_is_refused_without_each_pre_arm_condition_naming_it(missing, reason):
    rt = ControllerRuntime(VEHICLE, PARAMS, 500.0)
    now = 1_000_000_000
    ready(rt, now, **missing)
    assert rt.arm_refusal(now).startswith(reason), rt.arm_refusal(now)
    ok = ControllerRuntime(VEHICLE, PARAMS, 500.0)
    ready(ok, now)
    assert ok.arm_refusal(now) == ""
    # Old samples do not count: 0.1 s after the last IMU sample (sensor_timeout 0.05 s).
    assert ok.arm_refusal(now + 100_000_000).startswith("the last IMU sample is 0.100 s old")


def test_land_descends_at_the_descent_rate_and_disarms_on_touchdown():
    rt = armed()
    rt.set_reference(np.array([[0.0, 0.0, 0.0, 1.0]]))
    rt.estimator.altitude[:] = 1.0                  # in the air, as the estimate has it
    assert rt.land() and rt.mode == "landing"
    assert not rt.land()                            # once
    t0 = rt.last_sample_t
    ref = [rt._reference()[0, 3] for rt.last_sample_t in (t0, t0 + 1.0, t0 + 2.0)]
    assert ref == pytest.approx([1.0, 1.0 - PARAMS["descent_rate"], 1.0 - 2 * PARAMS["descent_rate"]])
    sup, hold = rt.supervisors[0], PARAMS["landed_hold"]
    # On the ground for landed_hold without a break: one sample under landed_altitude is not a touchdown;
    # the sonar below its minimum range counts as the ground too.
    assert not sup.landed(t0 + 3.0, 0.03, False) and not sup.landed(t0 + 3.0 + 0.9 * hold, 0.03, False)
    assert not sup.landed(t0 + 3.0 + 0.95 * hold, 0.06, False)         # noise above it: the hold starts again
    assert not sup.landed(t0 + 3.0 + hold, 0.03, False) and not sup.landed(t0 + 3.0 + 1.9 * hold, 0.06, True)
    assert sup.landed(t0 + 3.0 + 2.01 * hold, 0.03, False) and rt.mode == "disarmed" and rt.reason == "landed"
    assert not armed().supervisors[0].landed(t0 + 9.0, 0.03, False)   # armed, not landing: no touchdown to see


def sample(rt, stamp_ns: int, sonar: bool = True, setpoint: bool = True) -> None:
    """One tick, as the node sees it in lockstep: a range sample and a setpoint, then the IMU sample."""
    if sonar:
        rt.sonar(stamp_ns, stamp_ns, np.array([-math.inf]))
    if setpoint:
        rt.setpoint(stamp_ns / 1e9, stamp_ns, 1.0, (1.0, 0.0, 0.0, 0.0))
    rt.imu(stamp_ns / 1e9, stamp_ns, np.array([[1.0, 0.0, 0.0, 0.0]]), np.array([[stamp_ns * 1e-12, 0.0, 0.0]]),
           np.array([[0.0, 0.0, 9.81]]))


def test_a_scheduled_arming_takes_effect_after_the_sample_at_its_stamp_through_the_pre_arm_checks():
    rt = ControllerRuntime(VEHICLE, PARAMS, 500.0)
    rt.schedule(arm_at=0.5, land_at=3.0)
    modes = {}
    for stamp in range(0, 600_000_000, SAMPLE_NS):
        sample(rt, stamp)
        modes[stamp] = rt.mode
    assert modes[498_000_000] == "disarmed" and modes[500_000_000] == "armed"
    assert rt.armed_at_ns == 500_000_000 and ("info", "armed after the IMU sample at t = 0.500 s") in rt.events
    # The command answering the sample at arm_at is still a disarmed one; the next is the first armed one.
    rt.estimator.altitude[:] = 1.0
    for stamp in range(600_000_000, 3_002_000_000, SAMPLE_NS):
        sample(rt, stamp)
        modes[stamp] = rt.mode
    assert modes[2_998_000_000] == "armed" and modes[3_000_000_000] == "landing"


def test_a_refused_scheduled_arming_is_tried_after_each_sample_and_said_once():
    rt = ControllerRuntime(VEHICLE, PARAMS, 500.0)
    rt.schedule(arm_at=0.1)
    for stamp in range(0, 200_000_000, SAMPLE_NS):           # no range sample: refused
        sample(rt, stamp, sonar=False)
    refusals = [text for level, text in rt.events if level == "warning"]
    assert rt.mode == "disarmed" and len(refusals) == 1, refusals
    assert refusals[0].startswith("arming at t = 0.100 s refused: no valid range sample yet")
    sample(rt, 200_000_000)                                   # the sonar comes: armed after this sample
    assert rt.mode == "armed" and rt.armed_at_ns == 200_000_000


def test_a_landing_scheduled_before_the_arming_cancels_it():
    rt = ControllerRuntime(VEHICLE, PARAMS, 500.0)
    rt.schedule(arm_at=0.1, land_at=0.05)
    for stamp in range(0, 200_000_000, SAMPLE_NS):
        sample(rt, stamp)
    assert rt.mode == "disarmed" and any("the arming is cancelled" in text for _, text in rt.events)


def _in_mode(mode: str) -> ControllerRuntime:
    """A runtime flying vehicle 0 in ``mode``, level at 1 m on a setpoint."""
    rt = armed()
    ready(rt, 1_000_000_000)
    rt.estimator.altitude[:] = 1.0
    if mode == "landing":
        assert rt.land()
    elif mode == "failsafe":
        assert rt.supervisors[0].failsafe(rt.last_sample_t, 1.0, "a test's failsafe")
    elif mode == "disarmed":
        rt.disarm()
    elif mode == "emergency_stop":
        rt.stop("a test's stop")
    assert rt.mode == mode
    return rt


@pytest.mark.parametrize("mode", ["armed", "landing", "failsafe"])
def test_the_tilt_stop_latches_in_every_mode_in_which_the_motors_turn(mode):
    """Tilted 60 deg: whatever the vehicle was doing, landing and failing safe included, the motors stop."""
    rt = _in_mode(mode)
    assert rt.command.any()                                  # the motors turn
    ready(rt, 2_000_000_000, roll_deg=60.0, sonar=False, setpoint=False)
    # The estimate crosses the limit on its way to 60 deg: the stop latches at the first sample beyond it.
    assert rt.mode == "emergency_stop" and re.fullmatch(r"tilt 3[5-9]\.\d deg beyond max_tilt_deg 35", rt.reason), \
        rt.reason
    assert not rt.command.any()
    assert ("error", f"EMERGENCY STOP: {rt.reason}; motors off until re-armed") in rt.events


@pytest.mark.parametrize("mode", ["disarmed", "emergency_stop"])
def test_with_the_motors_stopped_a_tilt_changes_nothing(mode):
    """On its side with the motors off (carried, or after a stop): no stop to latch, no new reason."""
    rt = _in_mode(mode)
    reason = rt.reason
    ready(rt, 2_000_000_000, roll_deg=60.0, sonar=False, setpoint=False)
    assert (rt.mode, rt.reason) == (mode, reason) and not rt.command.any()


def test_offline_landings_stop_the_motors_only_once_truly_below_landed_altitude():
    """32 vehicles hover at 1 m and land at 6 s (the land service, offline). The estimate carries the sonar's
    1 cm of noise: stopped on the first sample under landed_altitude, about half stopped above it; held for
    landed_hold, every one stops below it."""
    from quad_smc.offline.simulation import Scenario, run
    scn = Scenario(VEHICLE, load_gains("large"), "smc_oc", truth=VEHICLE.rotor_set("nonidentical"),
                   sensors=load_sensor_config(), duration=11.0, batch=32, seed=3, land_at=6.0)
    held, at_once = (run(scn.with_(safety=safety)).touchdown_altitude for safety in ({}, {"landed_hold": 0.0}))
    assert not np.isnan(held).any() and held.max() < PARAMS["landed_altitude"], held
    assert not np.isnan(at_once).any() and (at_once > PARAMS["landed_altitude"]).sum() >= 4, at_once


@pytest.mark.parametrize("source,fails_safe", [("sonar", True), ("odometry", False), ("fused", False)])
def test_above_the_rangers_reach_odometry_carries_the_altitude(source, fails_safe):
    """A ranger that reaches 0.6 m, a hover at 1 m: on the sonar alone the echo is lost on the climb and
    the vehicle fails safe; with odometry as the altitude's source (alone or fused) it hovers."""
    from dataclasses import replace

    from quad_sim.sensors import load_sensor_config
    from quad_smc.offline.simulation import Scenario, run
    gains = {**load_gains("large"), "altitude_source": source}
    sensors = replace(load_sensor_config(), sonar_max_range=0.6)
    out = run(Scenario(VEHICLE, gains, "smc_oc", sensors=sensors, duration=12.0, safety={}))
    sup = out.supervisors[0]
    if fails_safe:
        assert sup.mode == "disarmed" and "no valid sonar echo" in sup.reason, (sup.mode, sup.reason)
    else:
        r = out.results[0]
        assert sup.mode == "armed" and abs(r["alt_mean_m"]) < 0.02 and r["stable"], (sup.mode, sup.reason, r)


def test_without_the_altitudes_source_arming_is_refused_naming_it():
    rt = ControllerRuntime(VEHICLE, {**PARAMS, "altitude_source": "odometry"}, 500.0)
    ready(rt, 1_000_000_000)                              # IMU, a range sample, a setpoint: no odometry
    assert rt.arm_refusal(1_000_000_000).startswith("no odometry sample yet"), rt.arm_refusal(1_000_000_000)
    rt.odometry(1_000_000_000, 1_000_000_000, np.array([0.0]))
    assert rt.arm_refusal(1_000_000_000) == ""


@SETTINGS
@given(st.lists(st.tuples(floats, floats, floats), min_size=1, max_size=12), st.booleans(),
       st.sampled_from(["sonar", "odometry", "fused"]))
def test_range_and_height_samples_do_what_the_array_formulas_did(samples, supervised, source):
    """The sonar's gating and the altitude observer's correction run as kernels; held against the array
    formulas they replaced, sample by sample, over a batch of three (NaN, +-inf, absurd values included)."""
    rt = ControllerRuntime(VEHICLE, {**PARAMS, "altitude_source": source}, 500.0, batch=3, supervised=supervised)
    est = rt.estimator
    est._cos_tilt[:] = [1.0, 0.9, 0.5]
    ref = {"altitude": est.altitude.copy(), "climb": est.climb_rate.copy(), "last_t": est._last_sonar_t.copy(),
           "last_sonar": rt.last_sonar.copy(), "last_echo": rt.last_echo.copy(), "below": rt.sonar_below_min.copy(),
           "last_odom": rt.last_odom.copy()}
    rejected, stamps = 0, {"sonar": None, "odom": None}

    def period(kind, stamp, first):
        last, stamps[kind] = stamps[kind], stamp
        return first if last is None else min(max((stamp - last) / 1e9, 0.001), 0.1)

    def correct(t, z, valid, dt):
        innovation = np.where(valid, z - ref["altitude"], 0.0)
        ref["altitude"] += est.l1 * dt * innovation
        ref["climb"] += est.l2 * dt * innovation
        ref["last_t"] = np.where(valid, t, ref["last_t"])

    for i, ranges in enumerate(samples):
        stamp, seen, ranges = (i + 1) * 20_000_000, (i + 1) * 20_000_000 + 7, np.array(ranges)
        rt.sonar(stamp, seen, ranges)
        with np.errstate(invalid="ignore"):
            valid = (~np.isnan(ranges) & (np.isinf(ranges) | ((ranges >= 0.0) & (ranges <= 1e3)))
                     if supervised else np.ones(3, dtype=bool))
        if not valid.any():
            rejected += 3
        else:
            rejected += int((~valid).sum())
            dt = period("sonar", stamp, 0.02)
            ref["last_sonar"][valid] = seen
            ref["below"] = np.where(valid, ranges == -math.inf, ref["below"])
            if source != "odometry":
                ref["last_echo"][valid & (ranges != math.inf)] = seen
                d = np.where(valid, ranges, np.nan)
                too_close = np.isneginf(d)
                ok = np.isfinite(d) | too_close
                correct(stamp / 1e9, np.where(too_close, 0.0, np.where(ok, d, 0.0) * est._cos_tilt), ok, dt)
        height = ranges[::-1].copy()                  # odometry's altitude, when it is a source
        rt.odometry(stamp + 1, seen + 1, height)
        ok = np.isfinite(height) & (np.abs(height) < 1e4)
        if source != "sonar" and ok.any():
            dt = period("odom", stamp + 1, 0.01)
            ref["last_odom"][ok] = ref["last_echo"][ok] = seen + 1
            z = np.where(ok, height, np.nan)
            correct((stamp + 1) / 1e9, np.where(np.isfinite(z), z, 0.0), np.isfinite(z), dt)
        ours = {"altitude": est.altitude, "climb": est.climb_rate, "last_t": est._last_sonar_t,
                "last_sonar": rt.last_sonar, "last_echo": rt.last_echo, "below": rt.sonar_below_min,
                "last_odom": rt.last_odom}
        for key, value in ours.items():
            assert np.array_equal(ref[key], value, equal_nan=True), (i, key, ref[key], value)
    assert rt.rejected["sonar"] == rejected


_NO_COMPILING_IN_FLIGHT = """
import sys
import numpy as np
from quad_sim.config import validate
from quad_sim.runtime import SimRuntime
from quad_sim.sensors import SensorConfig
from quad_sim.vehicle import load_vehicle
from quad_smc.control.runtime import ControllerRuntime
from quad_smc.control.gains import load_gains
from quad_smc.stack.parameters import CONTROLLER_NODE_SCHEMA
from quad_smc.control.safety import SAFETY_SCHEMA

vehicle = load_vehicle("large")
params = {**validate(CONTROLLER_NODE_SCHEMA, {}), **load_gains("large"), "controller": "%s"}
ctl = ControllerRuntime(vehicle, params, 500.0)
sim = SimRuntime(vehicle, vehicle.rotor_set("nonidentical"), SensorConfig(), np.random.default_rng(0), 1000.0)
ctl.warm_up()
sim.warm_up()
ready = kernels()
q, w, f, r = np.zeros((1, 4)), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1)
for i in range(1500):            # what the nodes call, with the types they pass
    t_ns = sim.t_ns
    for s in sim.samples():
        if s.sensor == "imu":
            q[0], w[0], f[0] = s.values[0][0], s.values[1][0], s.values[2][0]
            ctl.imu(t_ns / 1e9, t_ns, q, w, f)
        elif s.sensor == "sonar":
            r[0] = s.values[0]
            ctl.sonar(t_ns, t_ns, r)
        elif s.sensor == "odom":
            ctl.odometry(t_ns, t_ns, s.values[0][:, 2].copy())
            ctl.setpoint(t_ns / 1e9, t_ns, 1.0, (1.0, 0.0, 0.0, 0.0))
    if i %% 5 == 0:
        ctl.watch(t_ns)
    if i == 100:
        ctl.arm(t_ns)
    if i == 1400:
        ctl.land()
    sim.set_command(ctl.command)
    sim.advance()
late = {k: n - ready.get(k, 0) for k, n in kernels().items() if n > ready.get(k, 0)}
print("armed" if ctl.mode in ("armed", "landing") else ctl.mode, late)
"""


@pytest.mark.parametrize("law", ["smc_oc", "pid", "adaptive_smc", "smc"])
def test_no_kernel_compiles_or_loads_once_a_flight_has_begun(law):
    """In a fresh interpreter: after the runtimes' warm-up, a flight's calls compile nothing and load nothing
    from numba's cache (each took tens of milliseconds at the first sample of its kind: a stall in real
    time)."""
    import subprocess
    import sys
    from ros_harness import KERNELS
    out = subprocess.run([sys.executable, "-c", KERNELS + _NO_COMPILING_IN_FLIGHT % law], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip() == "armed {}", out.stdout


@pytest.mark.unit
def test_a_table_step_without_an_imu_sample_holds_the_controller_s_last_state():
    """`trace_of` joins the plant's steps and the controller's samples, offline as for `fly --timeseries`."""
    from quad_smc.offline.simulation import trace_of
    state = np.zeros((4, 1, 17))
    state[:, 0, 6], state[:, 0, 2] = 1.0, [0.0, 0.1, 0.2, 0.3]
    ms = 1_000_000
    plant = {"t_ns": np.array([0, 2, 4, 6]) * ms, "imu_ns": np.array([0, -1, 4 * ms, 6 * ms]), "state": state,
             "command": np.arange(16.0).reshape(4, 1, 4)}
    control = {"stamp_ns": np.array([0, 4 * ms]), "control": np.stack([np.full((1, 13), 1.0), np.full((1, 13), 0.0)])}
    tr = trace_of(plant, control)
    assert tr.t.tolist() == [0.0, 0.002, 0.004, 0.006] and tr.altitude[:, 0].tolist() == [0.0, 0.1, 0.2, 0.3]
    # No sample in the second step, none answered in the fourth: the last state the controller had, held.
    assert tr.measured_altitude[:, 0].tolist() == [1.0, 1.0, 0.0, 0.0]
    assert tr.saturated[:, 0].tolist() == [True, True, False, False]
    assert tr.command[1, 0].tolist() == [4.0, 5.0, 6.0, 7.0]              # what the plant integrated
    assert trace_of(plant, control, end_ns=4 * ms).t.size == 2


# ------------------------------------------------------------------ the setpoint heartbeat, arm and disarm

def tilted(deg: float) -> tuple[float, float, float, float]:
    """A quaternion pitched by ``deg``, as a setpoint's."""
    half = math.radians(deg) / 2
    return (math.cos(half), 0.0, math.sin(half), 0.0)


def heartbeat_flight(rt, until_s: float, setpoints_until_s: float, again_at_s: float = math.inf) -> list:
    """IMU samples every 2 ms with a sonar echo, a setpoint (pitched 3 deg, 1.2 m) with each until
    ``setpoints_until_s`` and again from ``again_at_s``, the watch every 10 ms as the node's timer:
    (t, mode, reference, setpoint_lost_at) after each watch."""
    out, q, f = [], np.array([[1.0, 0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 9.81]])
    for k in range(1, int(round(until_s / 0.002)) + 1):
        stamp = k * SAMPLE_NS
        rt.sonar(stamp, stamp, np.array([1.0]))
        if stamp / 1e9 <= setpoints_until_s or stamp / 1e9 >= again_at_s:
            rt.setpoint(stamp / 1e9, stamp, 1.2, tilted(3.0))
        rt.imu(stamp / 1e9, stamp, q, np.array([[1e-9 * k, 0.0, 0.0]]), f)
        if k % 5 == 0:
            rt.watch(stamp)
            out.append((stamp / 1e9, rt.mode, rt.reference[0].copy(), rt.setpoint_lost_at[0]))
    return out


def test_without_setpoints_the_controller_holds_level_at_the_last_yaw_and_altitude_then_lands():
    rt = armed()
    timeout, land_after = PARAMS["setpoint_timeout"], PARAMS["setpoint_lost_land"]
    ticks = heartbeat_flight(rt, 2.0 + timeout + land_after + 0.1, setpoints_until_s=2.0)
    by_time = {round(t, 3): (mode, ref, lost) for t, mode, ref, lost in ticks}
    mode, ref, lost = by_time[round(2.0 + timeout, 3)]        # exactly setpoint_timeout old: still flown
    assert mode == "armed" and math.isnan(lost) and ref[1] == pytest.approx(math.radians(3.0))
    mode, ref, lost = by_time[round(2.0 + timeout + 0.01, 3)]  # the first watch after it: held level
    assert mode == "armed" and lost == pytest.approx(2.0 + timeout + 0.01)
    assert ref[0] == ref[1] == 0.0 and ref[3] == pytest.approx(1.2) and ref[2] == pytest.approx(0.0, abs=1e-12)
    assert by_time[round(2.0 + timeout + land_after, 3)][0] == "armed"
    assert by_time[round(2.0 + timeout + land_after + 0.01, 3)][0] == "landing"
    assert rt.reason.startswith("no setpoint for 5.0") and rt.reason.endswith(": landing")
    assert not rt.supervisors[0].steered                       # a level descent, not the stale attitude
    assert rt.diagnostics(rt.last_sample_t * 1e9)["setpoint_lost_at_s"] == f"{2.0 + timeout + 0.01:.3f}"
    said = [text for level, text in rt.events if level == "warning"]
    assert said[0].startswith("no setpoint for 1.01 s (setpoint_timeout 1 s): holding level at 1.20 m")
    assert said[1].startswith("LANDING: no setpoint for 5.01 s")


def test_setpoints_back_during_the_hold_are_flown_again():
    rt = armed()
    ticks = heartbeat_flight(rt, 4.0, setpoints_until_s=1.0, again_at_s=3.0)
    lost = [t for t, _, _, at in ticks if not math.isnan(at)]
    assert lost and lost[0] == pytest.approx(1.0 + PARAMS["setpoint_timeout"] + 0.01) and lost[-1] < 3.0
    t, mode, ref, at = ticks[-1]
    assert mode == "armed" and math.isnan(at) and ref[1] == pytest.approx(math.radians(3.0))
    assert any(text.startswith("setpoints again at t = 3.000 s") for _, text in rt.events)


def test_a_fixed_reference_has_no_heartbeat():
    rt = armed()
    rt.set_reference(np.array([[0.0, 0.0, 0.0, 1.0]]), standing=True)
    for k in range(1, 4000):                      # 8 s: beyond setpoint_timeout + setpoint_lost_land
        rt.sonar(k * SAMPLE_NS, k * SAMPLE_NS, np.array([1.0]))
        rt.imu(k * 0.002, k * SAMPLE_NS, np.array([[1.0, 0.0, 0.0, 0.0]]), [[1e-9 * k, 0.0, 0.0]], [[0.0, 0.0, 9.81]])
        rt.watch(k * SAMPLE_NS)
    assert rt.mode == "armed" and math.isnan(rt.setpoint_lost_at[0]) and not rt.events


def test_arming_twice_succeeds_and_resets_nothing():
    rt = ControllerRuntime(VEHICLE, PARAMS, 500.0)
    now = 1_000_000_000
    ready(rt, now)
    ok, message = rt.request_arm(now)
    assert ok and message.startswith("armed after the IMU sample at t = 1.000 s")
    rt.ctrl.law.integrator.value[:] = 0.25                   # as a flight leaves it
    law = rt.ctrl
    assert rt.request_arm(now + 1) == (True, "already armed")
    assert rt.ctrl is law and np.all(law.law.integrator.value == 0.25) and rt.mode == "armed"


def test_a_disarm_in_the_air_is_refused_unless_forced_and_on_the_ground_it_is_not():
    rt = armed()
    rt.estimator.altitude[:] = 0.8
    ok, message = rt.request_disarm()
    assert not ok and rt.mode == "armed"
    assert message == ("disarm refused: armed in the air at 0.80 m; land first (the land service), or force it "
                       "(force_disarm: motors off at once)")
    ok, message = rt.request_disarm(force=True)
    assert ok and rt.mode == "disarmed" and message.startswith("disarmed in the air at 0.80 m (forced) after")
    grounded = armed()
    grounded.estimator.altitude[:] = 0.01
    assert grounded.request_disarm()[0] and grounded.mode == "disarmed"
    assert rt.request_disarm() == (True, "already disarmed")
