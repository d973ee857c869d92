"""Mixer, filter and the four control laws on the plant."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from quad_sim.dynamics import Plant
from quad_sim.rotation import euler_to_quat, quat_to_matrix
from quad_sim.sensors import SensorConfig
from quad_sim.vehicle import RotorSet, load_vehicle, rotor_positions
from quad_smc.control.filters import LowPass
from quad_smc.control.gains import load_gains
from quad_smc.control.laws import CONTROLLERS
from quad_smc.control.mixer import Mixer
from quad_smc.mission.tracker import TRACKER_SCHEMA, PositionTracker
from quad_smc.offline.simulation import Scenario, run

pytestmark = pytest.mark.unit

@pytest.fixture(scope="module")
def large():
    return load_vehicle("large")


@pytest.fixture(scope="module")
def gains():
    return load_gains("large")


# ------------------------------------------------------------------ mixer

def layouts(large):
    asym = replace(large, frame="custom", positions=rotor_positions("custom", 0.25, (10.0, 100.0, 170.0, 280.0)))
    return [large, load_vehicle("small"), asym]


@pytest.mark.parametrize("which", [0, 1, 2], ids=["plus", "x", "asymmetric"])
def test_mixer_inverts_layout_exactly(large, which):
    v = layouts(large)[which]
    model = RotorSet(v.nominal.k * [1.02, 0.97, 1.01, 0.99], v.nominal.alpha * [0.98, 1.03, 1.0, 1.01])
    mixer = Mixer(v, model)
    hover = v.mass * v.gravity
    wrench = np.array([[hover, 0.05, -0.04, 0.01], [hover * 1.2, -0.02, 0.03, -0.005]])
    speeds, saturated = mixer.mix(wrench)
    assert not saturated.any()
    # The plant with the same coefficients produces exactly the requested wrench.
    plant = Plant(v, model, batch=2)
    x = plant.initial_state(rotor_speed=speeds)
    assert np.allclose(plant.wrench(x), wrench, rtol=1e-10, atol=1e-12)


def test_mixer_saturation_keeps_roll_pitch_then_thrust_then_yaw(large):
    mixer = Mixer(large)
    hover = large.mass * large.gravity
    # A yaw demand beyond reach: thrust and roll kept exactly, yaw cut.
    speeds, sat = mixer.mix(np.array([[hover, 0.2, 0.0, 5.0]]))
    got = mixer.wrench(speeds)[0]
    assert sat[0] and got[0] == pytest.approx(hover) and got[1] == pytest.approx(0.2)
    assert 0 < got[3] < 5.0
    # Full thrust and a roll torque within reach: the whole torque, the collective gives way for it.
    speeds, sat = mixer.mix(np.array([[mixer.thrust_max, 1.0, 0.0, 0.0]]))
    got = mixer.wrench(speeds)[0]
    assert sat[0] and got[1] == pytest.approx(1.0) and got[0] < mixer.thrust_max
    # A roll/pitch demand beyond any reach: direction of (tau_x, tau_y) kept, yaw gets what is left.
    speeds, sat = mixer.mix(np.array([[hover, 30.0, 10.0, 0.1]]))
    got = mixer.wrench(speeds)[0]
    assert sat[0] and mixer.thrust_min <= got[0] <= mixer.thrust_max
    assert got[1] / got[2] == pytest.approx(3.0) and got[1] < 30.0
    assert 0.0 <= got[3] < 0.1
    # Thrust beyond the rotors: clipped to the maximum, every rotor within its limits.
    speeds, sat = mixer.mix(np.array([[1e3, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]]))
    assert sat.all()
    assert np.allclose(speeds[0], large.rotor_speed_max) and np.allclose(speeds[1], large.rotor_speed_min)


# ------------------------------------------------------------------ filter

@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("cutoff", [10.0, 25.0, 60.0])
def test_filter_minus_3db_point_within_5_percent_of_cutoff(order, cutoff):
    fs = 500.0
    t = np.arange(int(fs * 4)) / fs

    def measured_gain(f):
        lp = LowPass(cutoff, fs, order, (1,))
        lp.reset(np.zeros(1))
        y = np.array([lp(np.array([np.sin(2 * np.pi * f * ti)]))[0] for ti in t])
        tail = int(len(t) / 2)
        return np.sqrt(2) * np.sqrt(np.mean(y[tail:] ** 2))

    lo, hi = 0.3 * cutoff, min(3 * cutoff, 0.49 * fs)
    for _ in range(30):                       # bisection on the measured -3 dB crossing
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if measured_gain(mid) > 1 / np.sqrt(2) else (lo, mid)
    assert abs(0.5 * (lo + hi) / cutoff - 1) < 0.05


# ------------------------------------------------------------------ closed loop

def hover_scenario(v, g, law, rotors, **kw):
    return Scenario(v, g, law, truth=v.rotor_set(rotors), initial_altitude=1.0, **kw)


@pytest.mark.parametrize("law", CONTROLLERS)
def test_each_controller_recovers_from_15_deg_roll(large, gains, law):
    scn = hover_scenario(large, gains, law, "identical", duration=8.0, initial_euler=(np.radians(15), 0, 0))
    out = run(scn, record=True)
    roll = np.degrees(out.trace.euler[:, 0, 0])
    t = out.trace.t
    assert out.results[0]["stable"]
    assert np.abs(roll[t > 3.0]).max() < 1.0
    assert abs(out.results[0]["alt_mean_m"]) < 0.05


def mismatch_torque_per_inertia(v, gains):
    """Roll/pitch disturbance d/I when the nominal mixer commands hover on the nonidentical rotors."""
    speeds, _ = Mixer(v).mix(np.array([[v.mass * v.gravity, 0.0, 0.0, 0.0]]))
    plant = Plant(v, v.rotor_set("nonidentical"))
    actual = plant.wrench(plant.initial_state(rotor_speed=speeds))[0]
    return actual[1:3] / v.inertia[:2]


def test_smc_steady_offset_matches_boundary_layer_prediction(large, gains):
    d = mismatch_torque_per_inertia(large, gains)
    lam, M, phi = (np.array(gains[f"gains.smc.{k}"][:2]) for k in ("lambda", "M", "boundary_layer"))
    predicted_deg = np.degrees(phi * d / (lam * M))           # roll, pitch of the vehicle
    scn = hover_scenario(large, gains, "smc", "nonidentical", sensors=SensorConfig().noiseless())
    r = run(scn).results[0]
    measured_deg = -np.array([r["roll_mean_deg"], r["pitch_mean_deg"]])   # error = 0 - angle
    assert np.all(np.abs(predicted_deg) > 1.0)
    assert np.allclose(measured_deg, predicted_deg, rtol=0.3)


def test_offset_cancellation_integral_converges_to_mismatch(large, gains):
    d = mismatch_torque_per_inertia(large, gains)
    scn = hover_scenario(large, gains, "smc_oc", "nonidentical", duration=20.0)
    out = run(scn, record=True)
    tail = out.trace.t > 12.0
    integral = out.trace.integral[tail, 0, :2].mean(axis=0)      # C int(e) for roll, pitch [rad/s^2]
    assert np.allclose(integral, -d, rtol=0.1)
    assert abs(out.results[0]["roll_mean_deg"]) < 0.1 and abs(out.results[0]["pitch_mean_deg"]) < 0.1


def roll_rms_after(out, t0, t1=np.inf):
    t = out.trace.t
    roll = np.degrees(out.trace.euler[(t > t0) & (t < t1), 0, 0])
    return float(np.sqrt(np.mean(roll ** 2)))


def test_too_large_C_destabilises_the_linear_loop_and_anti_windup_bounds_it(large, gains):
    lam, M, phi = (gains[f"gains.smc.{k}"][0] for k in ("lambda", "M", "boundary_layer"))
    K = M / phi
    # Inside the boundary layer the error obeys e''' + (lambda + K) e'' + K lambda e' + C e = 0:
    # stable iff C < (lambda + K) K lambda (Routh).
    limit = (lam + K) * K * lam
    assert gains["gains.smc_oc.C"][0] < 0.25 * limit
    runs = {}
    for factor in (1.0, 12.0):
        g = dict(gains)
        g["gains.smc_oc.C"] = [c * factor for c in g["gains.smc_oc.C"][:2]] + g["gains.smc_oc.C"][2:]
        assert (g["gains.smc_oc.C"][0] > limit) == (factor > 1)
        runs[factor] = run(hover_scenario(large, g, "smc_oc", "nonidentical", duration=10.0,
                                          initial_euler=(np.radians(5), 0, 0)), record=True)
    calm, shaky = runs[1.0], runs[12.0]
    assert roll_rms_after(shaky, 5.0) > 10 * roll_rms_after(calm, 5.0)
    assert roll_rms_after(shaky, 8.0) > 0.5 * roll_rms_after(shaky, 5.0, 7.0)   # sustained, not decaying
    assert shaky.results[0]["stable"]          # bounded by the integral clamp: a limit cycle, no divergence


def test_tracker_takes_a_new_goal_at_run_time():
    from quad_sim.config import validate
    params = validate(TRACKER_SCHEMA, {"mission": "waypoints"})
    tracker = PositionTracker(params, np.zeros((1, 3)))
    level = np.array([[1.0, 0.0, 0.0, 0.0]])
    tracker.update(0.0, np.zeros((1, 3)), level, np.zeros((1, 3)))
    tracker.set_goal([2.0, -1.0, 1.5], yaw_deg=90.0)
    assert np.allclose(tracker.target, [[2.0, -1.0, 1.5]]) and not tracker.done[0] and not tracker.finished(0)
    yawed = np.array([[np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]])
    to_body = quat_to_matrix(yawed)[0].T
    for i in range(1, 2000):                       # a vehicle that sits exactly on the reference point
        sp = tracker.update(i * 0.01, tracker.carrot.copy(), yawed, tracker.carrot_velocity @ to_body.T)[0]
    assert np.allclose(tracker.carrot, [[2.0, -1.0, 1.5]]) and sp[3] == pytest.approx(1.5)
    assert sp[2] == pytest.approx(np.radians(90.0))
    assert np.allclose(tracker.setpoint_orientation, yawed)
    assert tracker.mission.arrivals[0][-1].name == "goal" and tracker.done[0] and tracker.finished(0)
    # Facing +y and moving forward (body x) at 1 m/s, on the goal: brake by pitching back (nose up).
    sp = tracker.update(20.0, tracker.carrot.copy(), yawed, np.array([[1.0, 0.0, 0.0]]))[0]
    assert sp[0] == pytest.approx(0.0, abs=1e-12) and sp[1] == pytest.approx(-params["kd"] / 9.81)


def _one_by_one(params, starts, odometry):
    """Each vehicle on its own tracker, for comparison with one tracker over the batch."""
    trackers = [PositionTracker(params, s[None]) for s in starts]
    out = []
    for t, pos, q, v in odometry:
        out.append(np.vstack([tr.update(t, pos[i:i + 1], q[i:i + 1], v[i:i + 1]) for i, tr in enumerate(trackers)]))
    return np.array(out), trackers


def test_a_batch_of_vehicles_is_tracked_as_each_on_its_own():
    from quad_sim.config import validate
    params = validate(TRACKER_SCHEMA, {"mission": "waypoints", "hold_time": 0.2, "acceptance_radius": 0.3})
    rng = np.random.default_rng(3)
    starts = rng.uniform(-1.0, 1.0, (5, 3)) * [1.0, 1.0, 0.0]
    batch = PositionTracker(params, starts)
    odometry, pos = [], starts.copy()
    for k in range(1500):                  # vehicles that follow their carrots, each with its own lag and yaw
        q = euler_to_quat(np.column_stack([rng.normal(0, 0.05, (5, 2)), np.linspace(-3.0, 3.0, 5)]))
        v = rng.normal(0.0, 0.2, (5, 3))
        odometry.append((k * 0.01, pos.copy(), q, v))
        batch.update(*odometry[-1])
        pos += (batch.carrot - pos) * np.linspace(0.05, 0.3, 5)[:, None]
    batch = PositionTracker(params, starts)
    together = np.array([batch.update(*o) for o in odometry])
    alone, trackers = _one_by_one(params, starts, odometry)
    assert np.allclose(together, alone, rtol=0, atol=1e-12)
    for i, tr in enumerate(trackers):
        assert batch.mission.arrivals[i] == tr.mission.arrivals[0]
        assert batch.index[i] == tr.index[0] and batch.done[i] == tr.done[0]
    reached = [len(a) for a in batch.mission.arrivals]
    assert max(reached) == 4 and min(reached) < 4      # the vehicles differ: some finished, some not yet


@pytest.mark.parametrize("q, w, a, valid", [
    ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81), True),
    ((0.7071, 0.7071, 0.0, 0.0), (34.0, -34.0, 0.0), (0.0, 0.0, -159.0), True),
    ((1.0, 0.0, 0.0, 0.0), (0.0, float("nan"), 0.0), (0.0, 0.0, 9.81), False),
    ((1.0, 0.0, 0.0, float("nan")), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81), False),
    ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (float("-inf"), 0.0, 9.81), False),
    ((float("inf"), 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81), False),
    ((1.02, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81), False),     # not a unit quaternion
    ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, -36.0), (0.0, 0.0, 9.81), False),    # beyond MAX_RATE
    ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 161.0, 9.81), False),    # beyond MAX_SPECIFIC_FORCE
])
def test_imu_sample_validity(q, w, a, valid):
    from quad_smc.control.safety import imu_sample_valid
    assert imu_sample_valid(q, w, a) is valid
    assert imu_sample_valid(np.array([q]), np.array([w]), np.array([a])) is valid    # as arrays, batch of one


def test_tilt_check_takes_the_larger_of_roll_and_pitch(large, gains):
    from quad_smc.control.safety import Supervisor
    sup = Supervisor({**gains, "max_tilt_deg": 35.0})
    sup.arm()
    assert sup.check_tilt(np.radians([10.0, -34.0, 170.0])) == ""                     # yaw does not count
    assert "tilt 36.0 deg" in sup.check_tilt(np.radians([-36.0, 5.0, 0.0]))
    assert "tilt 40.0 deg" in sup.check_tilt(np.radians([1.0, -40.0, 0.0]))


def test_a_mission_flies_a_batch_of_vehicles_offline():
    from quad_sim.config import read_param_file, validate
    from quad_sim.sensors import load_sensor_config
    v = load_vehicle("large")
    pf = read_param_file(Path(__file__).resolve().parents[1] / "config" / "tracker.yaml", ["position_tracker"])
    tracker = validate(TRACKER_SCHEMA, pf.values, pf.where, allow_unknown=True)
    scn = Scenario(v, load_gains("large"), "smc_oc", truth=v.rotor_set("nonidentical"), sensors=load_sensor_config(),
                   duration=12.0, seed=1, batch=16, tracker={**tracker, "mission": "hover"})
    out = run(scn)
    arrivals = out.tracker.mission.arrivals
    assert len(arrivals) == 16 and all(len(a) == 1 and a[0].name == "hover" for a in arrivals)
    times = [a[0].arrival_s for a in arrivals]
    assert 2.0 < min(times) and max(times) < 10.0 and len(set(times)) > 1     # each vehicle its own noise
    assert out.tracker.done.all()


def test_the_tracker_takes_new_gains_at_run_time():
    from quad_sim.config import validate
    params = validate(TRACKER_SCHEMA, {"mission": "hover"})
    level, still = np.array([[1.0, 0.0, 0.0, 0.0]]), np.zeros((1, 3))
    trackers = [PositionTracker(params, np.zeros((1, 3))) for _ in range(2)]
    for tr in trackers:
        tr.update(0.0, np.zeros((1, 3)), level, still)
    trackers[1].p = {**params, "kp": 2 * params["kp"], "yaw_deg": 30.0}     # what the node's retune does
    off = np.array([[-0.1, 0.0, 0.0]])                  # behind the reference point in x
    sp = [tr.update(0.01, off, level, still)[0] for tr in trackers]
    assert sp[1][1] > sp[0][1] > 0                       # pitch forward, more with the larger gain
    assert sp[0][2] == 0.0 and sp[1][2] == pytest.approx(np.radians(30.0))


@pytest.mark.parametrize("law", CONTROLLERS)
def test_a_control_step_allocates_no_new_arrays_and_matches_a_fresh_controller(large, gains, law):
    """The estimator and the controller write their outputs in place (issue: performance): the arrays a
    caller holds are the ones updated, and a step gives what a fresh controller gives on the same state."""
    from quad_smc.control.controller import FlightController
    ctrl = FlightController(large, {**gains, "filter.enabled": True}, law, batch=2)
    est = ctrl.new_estimator({**gains, "filter.enabled": True}, 500.0)
    held = (est.euler, est.rates, est.euler_rate, est.altitude, est.climb_rate, ctrl.speeds, ctrl.saturated)
    q = euler_to_quat(np.array([[0.05, -0.02, 0.3], [0.0, 0.01, -0.2]]))
    ref = np.array([[0.0, 0.0, 0.0, 1.0], [0.02, 0.0, 0.1, 1.5]])
    outputs = []
    for i in range(50):
        est.imu_update(q, np.full((2, 3), 0.01 * i), np.tile([0.0, 0.0, 9.81], (2, 1)))
        est.sonar_update(i * 0.002, np.array([0.5, np.inf]), 0.02)
        speeds = ctrl.update(i * 0.002, est, ref)
        assert speeds is held[5]
        outputs.append(speeds.copy())
    now = (est.euler, est.rates, est.euler_rate, est.altitude, est.climb_rate, ctrl.speeds, ctrl.saturated)
    assert all(a is b for a, b in zip(now, held))
    assert not np.allclose(outputs[0], outputs[-1])            # the outputs do move, in place
    # The same 50 samples through a fresh controller, batch of one each: the same commands.
    for n in range(2):
        c1 = FlightController(large, {**gains, "filter.enabled": True}, law, batch=1)
        e1 = c1.new_estimator({**gains, "filter.enabled": True}, 500.0)
        for i in range(50):
            e1.imu_update(q[n:n + 1], np.full((1, 3), 0.01 * i), np.array([[0.0, 0.0, 9.81]]))
            e1.sonar_update(i * 0.002, np.array([[0.5, np.inf][n]]), 0.02)
            np.testing.assert_allclose(c1.update(i * 0.002, e1, ref[n:n + 1])[0], outputs[i][n], rtol=1e-12)
