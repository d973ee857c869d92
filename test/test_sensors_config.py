"""Sensor models, vehicle files and their error messages, determinism."""
import numpy as np
import pytest

from quad_sim.config import ConfigError, read_param_file
from quad_sim.dynamics import Plant
from quad_sim.rotation import euler_to_quat, quat_to_euler
from quad_sim.sensors import SensorConfig, Sensors, load_sensor_config
from quad_sim.vehicle import load_vehicle

pytestmark = pytest.mark.unit

@pytest.fixture(scope="module")
def large():
    return load_vehicle("large")


def test_imu_at_rest_reads_gravity_up(large):
    plant = Plant(large)
    x = plant.step(plant.initial_state(), np.zeros((1, 4)))   # standing on the ground
    q, rates, f = Sensors(SensorConfig().noiseless(), large.gravity, np.random.default_rng(0)).imu(x, plant.accel)
    assert np.allclose(f[0], [0, 0, large.gravity])
    assert np.allclose(q[0], [1, 0, 0, 0]) and np.allclose(rates[0], 0)


def test_imu_in_free_fall_reads_zero_specific_force(large):
    plant = Plant(large)
    x = plant.step(plant.initial_state(position=(0, 0, 10)), np.zeros((1, 4)))
    _, _, f = Sensors(SensorConfig().noiseless(), large.gravity, np.random.default_rng(0)).imu(x, plant.accel)
    assert np.allclose(f[0], 0, atol=1e-9)


def test_angle_noise_has_paper_variance(large):
    plant = Plant(large, batch=20000)
    x = plant.initial_state(position=(0, 0, 1))
    q, _, _ = Sensors(SensorConfig(), large.gravity, np.random.default_rng(0)).imu(x, plant.accel)
    var = np.degrees(quat_to_euler(q)).var(axis=0)
    assert np.allclose(var, 0.34, rtol=0.05)


def test_sonar_grows_with_tilt_and_reports_out_of_range_as_rep117(large):
    plant = Plant(large, batch=4)
    tilt = np.radians(20.0)
    x = plant.initial_state(position=[[0, 0, 1.0], [0, 0, 1.0], [0, 0, 0.0], [0, 0, 9.0]],
                            euler=[[0, 0, 0], [tilt, 0, 0], [0, 0, 0], [0, 0, 0]])
    r = Sensors(SensorConfig().noiseless(), large.gravity, np.random.default_rng(0)).sonar(x)
    assert r[0] == pytest.approx(1.0)
    assert r[1] == pytest.approx(1.0 / np.cos(tilt))
    assert r[2] == -np.inf and r[3] == np.inf


def test_same_seed_same_run_different_seed_different_run(large):
    from quad_smc.control.gains import load_gains
    from quad_smc.offline.simulation import Scenario, run
    scn = Scenario(large, load_gains("large"), "smc_oc", truth=large.rotor_set("nonidentical"), duration=6.0)
    a, b = run(scn, record=True), run(scn, record=True)
    c = run(scn.with_(seed=1), record=True)
    assert np.array_equal(a.trace.command, b.trace.command) and a.results == b.results
    assert not np.array_equal(a.trace.command, c.trace.command)


def test_shipped_configs_load():
    for name in ("large", "small", "micro", "heavy"):
        v = load_vehicle(name)
        assert set(v.rotor_sets) >= {"identical", "nonidentical"}
        spread = v.rotor_sets["nonidentical"].k / v.nominal.k - 1
        assert 0.005 < np.abs(spread).max() < 0.1        # "a few percent apart"
    assert load_vehicle("large").frame == "plus" and load_vehicle("small").frame == "x"
    assert load_sensor_config().angle_noise_deg ** 2 == pytest.approx(0.34, rel=1e-5)


GOOD = (load_vehicle("large").source)


def broken(tmp_path, old, new):
    text = open(GOOD).read()
    assert old in text
    path = tmp_path / "vehicle.yaml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize("old,new,needles", [
    ("      mass: 1.5", "      # no mass", ["'vehicle.mass'", "missing", "> 0"]),
    ("      mass: 1.5", "      mass: -1.5", ["'vehicle.mass'", "> 0", "-1.5", ":15"]),
    ("inertia: [0.019, 0.019, 0.036]", "inertia: [0.019, 0.036]", ["'vehicle.inertia'", "length 3"]),
    ("frame: plus", "frame: hexa", ["'vehicle.frame'", "plus, x, custom", "'hexa'"]),
    ("spin: [1, -1, 1, -1]", "spin: [1, 1, 1, -1]", ["'vehicle.spin'", "two +1 and two -1"]),
    ("          k: [1.4965e-5, 1.52145e-5, 1.44795e-5, 1.43325e-5]", "          k: [1.4965e-5, 1.52145e-5]",
     ["'vehicle.rotor_sets.nonidentical.k'", "length 4"]),
    ("      h_force: 0.0", "      h_force: 0.0\n      wings: 2", ["unknown parameter 'vehicle.wings'"]),
    ("      mass: 1.5", "      mass: [1.5", ["malformed YAML"]),
])
def test_malformed_vehicle_file_names_file_key_and_expectation(tmp_path, old, new, needles):
    path = broken(tmp_path, old, new)
    with pytest.raises(ConfigError) as err:
        load_vehicle(path)
    msg = str(err.value)
    assert str(path) in msg
    for needle in needles:
        assert needle in msg, msg


def test_param_file_merges_wildcard_and_node_sections(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    a: 1\n    b: {c: 2}\n"
                    "/quad/node:\n  ros__parameters:\n    a: 3\n")
    pf = read_param_file(path, ["node"])
    assert pf.values == {"a": 3, "b.c": 2}
    assert pf.where("b.c") == f"{path}:4"


def test_quaternion_euler_round_trip():
    e = np.array([[0.3, -0.2, 2.5], [-1.0, 0.5, -3.0]])
    assert np.allclose(quat_to_euler(euler_to_quat(e)), e)


@pytest.mark.parametrize("config", [SensorConfig(), SensorConfig(angle_noise_deg=0.0, odom_velocity_noise=0.0),
                                    SensorConfig().noiseless()], ids=["noisy", "some channels noiseless", "noiseless"])
def test_the_noise_is_one_draw_per_noisy_channel_in_channel_order(large, config):
    """Each noisy channel adds its own (N, 3) standard-normal draw times its standard deviation, drawn in
    channel order (sonar (N,), odometry, IMU); a noiseless channel draws nothing. Held against the
    formulas with a second generator of the same seed."""
    from quad_sim.rotation import quat_to_matrix
    rng = np.random.default_rng(9)
    n = 6
    plant = Plant(large, batch=n)
    x = plant.initial_state(position=rng.uniform(-1, 3, (n, 3)), euler=rng.uniform(-0.5, 0.5, (n, 3)),
                            velocity=rng.uniform(-1, 1, (n, 3)), rates=rng.uniform(-1, 1, (n, 3)))
    accel = rng.uniform(-2, 2, (n, 3))
    sensors, ref = Sensors(config, large.gravity, np.random.default_rng(5)), np.random.default_rng(5)

    def noise(std, shape=(n, 3)):
        return ref.standard_normal(shape) * std if std > 0 else np.zeros(shape)
    c = config
    for _ in range(3):
        r = sensors.sonar(x)
        cos_tilt = quat_to_matrix(x[:, 6:10])[:, 2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            true = np.where(cos_tilt > 1e-3, x[:, 2] / cos_tilt, np.inf)
        expected = np.where(true > c.sonar_max_range, np.inf,
                            np.where(true < c.sonar_min_range, -np.inf, true + noise(c.sonar_noise, (n,))))
        assert np.array_equal(r, expected)
        pos, q, v, w = sensors.odometry(x)
        d_pos, d_att, d_vel, d_rate = (noise(s) for s in (c.odom_position_noise, np.radians(c.odom_angle_noise_deg),
                                                          c.odom_velocity_noise, np.radians(c.odom_rate_noise_deg_s)))
        rot = quat_to_matrix(x[:, 6:10])
        assert np.array_equal(pos, x[:, 0:3] + d_pos) and np.array_equal(w, x[:, 10:13] + d_rate)
        assert np.allclose(v, np.einsum("nji,nj->ni", rot, x[:, 3:6]) + d_vel, rtol=0, atol=1e-12)
        assert np.allclose(quat_to_euler(q), quat_to_euler(x[:, 6:10]) + d_att, rtol=0, atol=1e-9)
        q, rates, f = sensors.imu(x, accel)
        d_att, d_rate, d_f = (noise(s) for s in (np.radians(c.angle_noise_deg), np.radians(c.gyro_noise_deg_s),
                                                 c.accel_noise))
        assert np.array_equal(rates, x[:, 10:13] + np.radians(c.gyro_bias_deg_s) + d_rate)
        f_body = np.einsum("nji,nj->ni", rot, accel + [0.0, 0.0, large.gravity])
        assert np.allclose(f, f_body + d_f, rtol=0, atol=1e-12)
        assert np.allclose(quat_to_euler(q), quat_to_euler(x[:, 6:10]) + d_att, rtol=0, atol=1e-9)
    assert sensors.stream.take(1)[0] == ref.standard_normal()      # the same number of draws in all


def test_the_noise_stream_hands_out_the_generator_draws_in_order():
    """Takes of any size (within a block, across its end, larger than it) and a move to another block give
    the numbers one generator of the same seed draws one after another."""
    from quad_sim.sensors import NormalStream
    stream, ref = NormalStream(np.random.default_rng(11), size=16), np.random.default_rng(11)
    taken = [stream.take(k).copy() for k in (3, 9, 5, 1, 40, 16, 2)]
    stream.adopt(np.empty(32))
    taken += [stream.take(k).copy() for k in (7, 30, 33)]
    assert np.array_equal(np.concatenate(taken), ref.standard_normal(sum(t.size for t in taken)))
