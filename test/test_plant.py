"""Physics of the plant core: tests that fail when the model is wrong."""
from dataclasses import replace

import numpy as np
import pytest

from quad_sim.dynamics import POS, QUAT, RATE, ROTOR, VEL, Plant
from quad_sim.rotation import quat_to_matrix
from quad_sim.vehicle import RotorSet, load_vehicle

pytestmark = pytest.mark.unit

@pytest.fixture(scope="module")
def large():
    return load_vehicle("large")


def weightless(vehicle, inertia=None):
    """The same vehicle with no gravity (and optionally other inertias), for torque-free tests."""
    return replace(vehicle, gravity=0.0, inertia=np.asarray(inertia if inertia is not None else vehicle.inertia))


def fly(plant, x, cmd, seconds):
    for _ in range(int(round(seconds / plant.dt))):
        x = plant.step(x, cmd)
    return x


def test_hover_equilibrium_identical_rotors(large):
    plant = Plant(large, large.rotor_set("identical"))
    w = large.hover_speed()
    x0 = plant.initial_state(position=(0, 0, 1.0), rotor_speed=w)
    x = fly(plant, x0, np.full((1, 4), w), 10.0)
    assert np.abs(x[0, POS] - x0[0, POS]).max() < 1e-6
    assert np.abs(x[0, VEL]).max() < 1e-6
    assert np.abs(x[0, RATE]).max() < 1e-9
    assert np.allclose(x[0, QUAT], [1, 0, 0, 0], atol=1e-9)


def test_rotor_mismatch_torque_sign_and_size(large):
    rotors = large.rotor_set("nonidentical")
    plant = Plant(large, rotors)
    w = large.hover_speed()
    x = plant.initial_state(position=(0, 0, 1.0), rotor_speed=w)
    arm, w2 = large.arm_length, w * w
    # "+" frame, rotor 2 on +y and rotor 4 on -y: roll torque l (k2 - k4) w^2 (positive: k2 > k4)
    tau_x = arm * (rotors.k[1] - rotors.k[3]) * w2
    tau_y = arm * (rotors.k[2] - rotors.k[0]) * w2
    assert tau_x > 0 and tau_y < 0
    wrench = plant.wrench(x)[0]
    assert wrench[1] == pytest.approx(tau_x, rel=1e-12)
    assert wrench[2] == pytest.approx(tau_y, rel=1e-12)
    x1 = plant.step(x, np.full((1, 4), w))
    p_dot, q_dot = x1[0, RATE][:2] / plant.dt
    assert p_dot == pytest.approx(tau_x / large.inertia[0], rel=1e-3)
    assert q_dot == pytest.approx(tau_y / large.inertia[1], rel=1e-3)


def test_free_fall(large):
    plant = Plant(large)
    x = fly(plant, plant.initial_state(position=(0, 0, 100.0)), np.zeros((1, 4)), 2.0)
    g = large.gravity
    assert x[0, 2] == pytest.approx(100.0 - 0.5 * g * 4.0, abs=1e-9)
    assert x[0, 5] == pytest.approx(-g * 2.0, abs=1e-9)
    assert plant.accel[0, 2] == pytest.approx(-g, abs=1e-9)


def test_never_falls_through_ground(large):
    plant = Plant(large)
    x = plant.initial_state(position=(0, 0, 0.5))
    lowest = np.inf
    for _ in range(3000):
        x = plant.step(x, np.zeros((1, 4)))
        lowest = min(lowest, x[0, 2])
    assert lowest == 0.0 and x[0, 5] == 0.0
    assert np.all(x[0, RATE] == 0.0)


def angular_momentum_world(vehicle, x):
    rot = quat_to_matrix(x[:, QUAT])
    return np.einsum("nij,nj->ni", rot, vehicle.inertia * x[:, RATE])


def test_torque_free_body_conserves_momentum_and_energy(large):
    v = weightless(large, inertia=(0.02, 0.03, 0.05))
    plant = Plant(v)
    x = plant.initial_state(position=(0, 0, 10.0), rates=(1.0, 0.3, 2.0))
    h0, e0 = angular_momentum_world(v, x), 0.5 * np.sum(v.inertia * x[:, RATE] ** 2)
    x = fly(plant, x, np.zeros((1, 4)), 5.0)
    h1, e1 = angular_momentum_world(v, x), 0.5 * np.sum(v.inertia * x[:, RATE] ** 2)
    assert np.linalg.norm(h1 - h0) / np.linalg.norm(h0) < 1e-7
    assert abs(e1 - e0) / e0 < 1e-7


def test_intermediate_axis_spin_is_unstable(large):
    v = weightless(large, inertia=(0.02, 0.03, 0.05))   # y is the intermediate axis
    plant = Plant(v, batch=3)
    spin = np.array([[5.0, 1e-3, 1e-3], [1e-3, 5.0, 1e-3], [1e-3, 1e-3, 5.0]])
    x = plant.initial_state(position=(0, 0, 10.0), rates=spin)
    deviation = np.zeros(3)
    for _ in range(8000):
        x = plant.step(x, np.zeros((3, 4)))
        deviation = np.maximum(deviation, np.abs(x[:, RATE][np.arange(3), [0, 1, 2]] - 5.0))
    assert deviation[1] > 4.0            # the intermediate-axis spin flips over
    assert deviation[0] < 0.01 and deviation[2] < 0.01


def test_rk4_error_falls_16x_when_step_halves(large):
    v = replace(large, motor_time_constant=0.05)
    rotors = large.rotor_set("nonidentical")
    cmd = np.array([[480.0, 530.0, 505.0, 470.0]])
    start = dict(position=(0, 0, 50.0), rates=(2.0, -1.0, 3.0), rotor_speed=300.0)

    def final(dt):
        plant = Plant(v, rotors, dt=dt)
        return fly(plant, plant.initial_state(**start), cmd, 0.4)

    ref = final(1e-4)
    err = [np.abs(final(dt) - ref)[0, :13].max() for dt in (8e-3, 4e-3)]
    assert 12.0 < err[0] / err[1] < 20.0


def test_gyroscopic_torque_sign(large):
    v = weightless(large)
    plant = Plant(v)
    w = 500.0
    # only the counter-clockwise rotors (1 and 3) spin: Omega_r = +2w, angular momentum along +z
    x = plant.initial_state(position=(0, 0, 10.0), rates=(1.0, 0.0, 0.0), rotor_speed=(w, 0.0, w, 0.0))
    x1 = plant.step(x, np.array([[w, 0.0, w, 0.0]]))
    q_dot = x1[0, RATE][1] / plant.dt
    # I_y q' = +J Omega_r p (a roll rate tips the rotor momentum towards +pitch)
    assert q_dot == pytest.approx(v.rotor_inertia * 2 * w * 1.0 / v.inertia[1], rel=1e-2)


def test_yaw_reaction_to_rotor_acceleration(large):
    v = weightless(replace(large, motor_time_constant=0.05))
    plant = Plant(v)
    x = plant.initial_state(position=(0, 0, 10.0))
    x1 = plant.step(x, np.array([[400.0, 0.0, 0.0, 0.0]]))     # spin up rotor 1 (counter-clockwise)
    r_dot = x1[0, RATE][2] / plant.dt
    expected = -v.rotor_inertia * (400.0 / 0.05) / v.inertia[2]  # body reacts clockwise
    assert r_dot == pytest.approx(expected, rel=0.05)


def test_plus_and_x_frames_give_same_thrust(large):
    x_frame = replace(large, frame="x", positions=large.positions @ np.array(
        [[np.cos(np.pi / 4), np.sin(np.pi / 4), 0], [-np.sin(np.pi / 4), np.cos(np.pi / 4), 0], [0, 0, 1]]))
    speeds = np.full((1, 4), 520.0)
    out = []
    for v in (large, x_frame):
        plant = Plant(v)
        x = plant.initial_state(rotor_speed=520.0)
        out.append((plant.wrench(x)[0, 0], fly(plant, x, speeds, 1.0)[0, 2]))
    assert out[0][0] == pytest.approx(out[1][0], rel=1e-12)
    assert out[0][1] == pytest.approx(out[1][1], rel=1e-9) and out[0][1] > 0.1


def test_batch_equals_single_runs(large):
    rng = np.random.default_rng(1)
    n = 5
    k = large.nominal.k * rng.uniform(0.95, 1.05, (n, 4))
    alpha = large.nominal.alpha * rng.uniform(0.95, 1.05, (n, 4))
    cmds = rng.uniform(400, 600, (200, n, 4))
    batch = Plant(large, batch=n, k=k, alpha=alpha)
    xb = batch.initial_state(position=(0, 0, 1.0))
    for c in cmds:
        xb = batch.step(xb, c)
    for i in range(n):
        single = Plant(large, RotorSet(k[i], alpha[i]))
        xs = single.initial_state(position=(0, 0, 1.0))
        for c in cmds:
            xs = single.step(xs, c[i:i + 1])
        assert np.array_equal(xs[0], xb[i])


def test_rotor_speed_limits_and_motor_lag(large):
    plant = Plant(large)
    x = plant.initial_state()
    x = fly(plant, x, np.full((1, 4), 5000.0), 1.0)
    assert np.allclose(x[0, ROTOR], large.rotor_speed_max)
    plant2 = Plant(large)
    x = plant2.step(plant2.initial_state(), np.full((1, 4), 500.0))
    tau = large.motor_time_constant
    assert x[0, 13] == pytest.approx(500.0 * (1 - np.exp(-plant2.dt / tau)), rel=1e-4)


def test_an_imu_period_in_one_call_is_the_same_state_bit_for_bit(large):
    """``step(..., steps=n)`` (the simulator steps an IMU period so) equals n calls of one step."""
    rng = np.random.default_rng(4)
    plant = Plant(large, batch=3)
    x_one = plant.initial_state(position=(0, 0, 1.0))
    x_many = x_one.copy()
    for c in rng.uniform(300, 700, (50, 3, 4)):
        for _ in range(4):
            x_one = plant.step(x_one, c)
        accel_one = plant.accel.copy()
        x_many = plant.step(x_many, c, steps=4)
        assert np.array_equal(x_one, x_many) and np.array_equal(plant.accel, accel_one)
    assert np.array_equal(plant.step(x_many, c, steps=2), plant.step(plant.step(x_many, c), c))
