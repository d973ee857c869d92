"""The simulator's fused sampling (quad_sim.fused): the readings SimRuntime.samples gives, bit for bit."""
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from quad_sim import fused
from quad_sim.runtime import SimRuntime
from quad_sim.sensors import SensorConfig
from quad_sim.vehicle import load_vehicle

pytestmark = pytest.mark.unit

VEHICLE = load_vehicle("large")
COLUMNS = {fused.IMU_Q: 4, fused.IMU_RATES: 3, fused.IMU_FORCE: 3, fused.ODOM_POSITION: 3, fused.ODOM_Q: 4,
           fused.ODOM_VELOCITY: 3, fused.ODOM_RATES: 3, fused.TF_POSITION: 3, fused.TF_Q: 4, fused.MOTOR_SPEEDS: 4}
STAMPS = (fused.IMU_STAMP, fused.SONAR_STAMP, fused.ODOM_STAMP, fused.TF_STAMP, fused.MOTOR_STAMP)


def _runtime(batch: int, config: SensorConfig, seed: int = 5, odometry: bool = True) -> SimRuntime:
    sim = SimRuntime(VEHICLE, VEHICLE.rotor_set("nonidentical"), config, np.random.default_rng(seed), batch=batch,
                     initial_position=(0.0, 0.0, 0.3), initial_euler=(0.05, -0.03, 0.4), odometry=odometry)
    sim.command_timeout = 10.0
    return sim


def _layout(batch: int):
    """A wire with every reading of every vehicle in a slot of its own: (wire, slots, float64 index of each
    column's first reading per vehicle)."""
    slots, place = fused.blank_slots(batch), 1              # float64 word 0 stays unwritten
    for b in range(batch):
        for column, count in COLUMNS.items():
            slots[b, column:column + count] = np.arange(place, place + count)
            place += count
        for column in STAMPS + (fused.RANGE,):      # an int32 pair / a float32 in a float64 word of its own
            slots[b, column] = 2 * place
            place += 1
    return np.zeros(8 * place, np.uint8), slots


def _fly_both(batch: int, config: SensorConfig, steps: int = 60, odometry: bool = True, offset: int = 7,
              advance_into: bool = True):
    """Two runtimes of one seed, one sampled by samples() and stepped by advance(), the other by sample_into()
    and advance_into() (or advance() then sample_into()): every reading, the state and the trace the same."""
    staged, fast = _runtime(batch, config, odometry=odometry), _runtime(batch, config, odometry=odometry)
    staged.trace, fast.trace = [], []
    wire, slots = _layout(batch)
    f8, f4, i4 = wire.view(np.float64), wire.view(np.float32), wire.view(np.int32)
    hover = np.sqrt(VEHICLE.mass * VEHICLE.gravity / VEHICLE.nominal.k.sum())
    compared = set()
    due = fast.sample_into(wire, slots, offset)
    for step in range(steps):
        assert due & fused.IMU
        for sample in staged.samples():
            compared.add(sample.sensor)
            sec, nanosec = divmod(offset + sample.stamp_ns, 1_000_000_000)
            for b in range(batch):
                s = slots[b]
                if sample.sensor == "imu":
                    assert tuple(i4[s[fused.IMU_STAMP]:s[fused.IMU_STAMP] + 2]) == (sec, nanosec)
                    for column, values in zip((fused.IMU_Q, fused.IMU_RATES, fused.IMU_FORCE), sample.values):
                        assert f8[s[column]:s[column] + values.shape[1]].tolist() == values[b].tolist()
                elif sample.sensor == "sonar":
                    assert due & fused.SONAR
                    assert f4[s[fused.RANGE]] == np.float32(sample.values[b])
                    assert tuple(i4[s[fused.SONAR_STAMP]:s[fused.SONAR_STAMP] + 2]) == (sec, nanosec)
                elif sample.sensor == "odom":
                    assert due & fused.ODOMETRY
                    for column, values in zip((fused.ODOM_POSITION, fused.ODOM_Q, fused.ODOM_VELOCITY,
                                               fused.ODOM_RATES), sample.values):
                        assert f8[s[column]:s[column] + values.shape[1]].tolist() == values[b].tolist()
                    assert f8[s[fused.TF_POSITION]:s[fused.TF_POSITION] + 7].tolist() == \
                        sample.values[0][b].tolist() + sample.values[1][b].tolist()
                    for column in (fused.ODOM_STAMP, fused.TF_STAMP, fused.MOTOR_STAMP):
                        assert tuple(i4[s[column]:s[column] + 2]) == (sec, nanosec)
                else:
                    assert f8[s[fused.MOTOR_SPEEDS]:s[fused.MOTOR_SPEEDS] + 4].tolist() == sample.values[b].tolist()
        command = np.full((batch, 4), hover * (1.02 + 0.01 * np.sin(step)))
        command[:, 0] *= 1.03
        for sim in (staged, fast):
            sim.set_command(command)
        assert staged.advance() is False
        if advance_into:
            stopped, due = fast.advance_into(wire, slots, offset)
            assert stopped is False
        else:
            assert fast.advance() is False
            due = fast.sample_into(wire, slots, offset)
        assert np.array_equal(staged.state, fast.state) and np.array_equal(staged.plant.accel, fast.plant.accel)
    for key, value in staged.trace_arrays().items():
        assert np.array_equal(fast.trace_arrays()[key], value), key
    return compared


@pytest.mark.parametrize("batch", [1, 3])
@pytest.mark.parametrize("advance_into", [True, False])
def test_the_fused_samples_are_those_of_the_stages_bit_for_bit(batch, advance_into):
    assert _fly_both(batch, SensorConfig(), advance_into=advance_into) == {"imu", "sonar", "odom", "motors"}


def test_a_fault_leaves_the_step_to_the_stages_and_the_next_one_fused_again():
    """advance_into with a fault scheduled only advances (0: nothing sampled); once cleared it samples again."""
    sim, wire = _runtime(1, SensorConfig()), _layout(1)
    sim.add_fault("dropout start=0.01 duration=0.002 sensor=imu")
    state, at = sim.sensors.rng.bit_generator.state, sim.sensors.stream.at
    assert sim.advance_into(*wire) == (False, 0) and sim.step == sim.imu_every
    assert sim.sensors.rng.bit_generator.state == state and sim.sensors.stream.at == at
    sim.clear_faults()
    assert sim.advance_into(*wire)[1] & fused.IMU


def test_noiseless_channels_and_biases_too():
    """Channels without noise draw nothing (and leave zeros in the draws); biases are added."""
    config = replace(SensorConfig(), angle_noise_deg=0.0, accel_noise=0.0, odom_velocity_noise=0.0,
                     sonar_noise=0.0, gyro_bias_deg_s=(0.5, -0.2, 0.1), accel_bias=(0.03, 0.0, -0.02))
    _fly_both(2, config)


def test_without_odometry_no_odometry_is_due():
    compared = _fly_both(1, SensorConfig(), steps=12, odometry=False)
    assert compared == {"imu", "sonar"}


def test_a_step_with_faults_is_left_to_the_stages_and_draws_nothing():
    sim = _runtime(1, SensorConfig())
    sim.add_fault("noise_burst start=5 duration=1 sensor=imu scale=3")
    wire, slots = _layout(1)
    state, at = sim.sensors.rng.bit_generator.state, sim.sensors.stream.at
    assert sim.sample_into(wire, slots) == 0
    assert sim.sensors.rng.bit_generator.state == state and sim.sensors.stream.at == at and not wire.any()


_ALLOCATIONS = """
import numpy as np
from numba.core.runtime import rtsys
from quad_sim import fused
from quad_sim.runtime import SimRuntime
from quad_sim.sensors import SensorConfig
from quad_sim.vehicle import load_vehicle

v = load_vehicle("large")
sim = SimRuntime(v, v.rotor_set("nonidentical"), SensorConfig(), np.random.default_rng(1))
sim.warm_up()
wire, slots = np.zeros(4096, np.uint8), fused.blank_slots(1)
slots[0, :] = np.arange(fused.SLOTS) * 2 + 2
sim.sample_into(wire, slots)
draws = sim.sensors._imu_noise.buffer(1)
before = None
for i in range(300):
    sim.set_command(np.full((1, 4), 400.0))
    assert sim.advance_into(wire, slots)[1]
    if i == 99:
        before = rtsys.get_allocation_stats().alloc
after = rtsys.get_allocation_stats().alloc
print((after - before) / 200, sim.sensors._imu_noise.buffer(1) is draws,
      np.shares_memory(draws, sim._arena.fb))
"""


def test_a_steady_step_allocates_only_the_records_of_its_arguments():
    """200 steps of integrating and sampling: numba's runtime allocates (NUMBA_NRT_STATS) only the records
    that hand the one call its three arrays (the arena, the wire, the slots), nothing inside it; the draws
    stay views of the arena."""
    out = subprocess.run([sys.executable, "-c", _ALLOCATIONS], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "NUMBA_NRT_STATS": "1"})
    assert out.returncode == 0, out.stderr[-3000:]
    count, same, shared = out.stdout.split()
    assert (same, shared) == ("True", "True")
    assert float(count) == 3, out.stdout


def test_an_offline_flight_fused_is_the_flight_stage_by_stage(monkeypatch):
    """A waypoints flight with odometry, sonar and the tracker, offline: its trace and metrics with the fused
    step are those of samples() and advance() alone, bit for bit."""
    from quad_sim.config import validate
    from quad_sim.sensors import load_sensor_config
    from quad_smc.control.gains import load_gains
    from quad_smc.mission.tracker import TRACKER_SCHEMA
    from quad_smc.offline.simulation import Scenario, run

    def fly():
        return run(Scenario(VEHICLE, load_gains("large"), "smc_oc", truth=VEHICLE.rotor_set("nonidentical"),
                            sensors=load_sensor_config(), duration=3.0, seed=4,
                            tracker=validate(TRACKER_SCHEMA, {"mission": "waypoints"})), record=True)
    fast = fly()
    monkeypatch.setattr(SimRuntime, "sample_into", lambda self, wire, slots, offset=0: 0)
    monkeypatch.setattr(SimRuntime, "advance_into", lambda self, wire, slots, offset=0: (self.advance(), 0))
    staged = fly()
    assert fast.results == staged.results
    compared = 0
    for name, value in vars(fast.trace).items():
        if isinstance(value, np.ndarray):
            assert np.array_equal(value, getattr(staged.trace, name)), name
            compared += 1
    assert compared >= 10 and fast.tracker.mission.arrivals == staged.tracker.mission.arrivals


def test_a_command_written_into_its_row_is_set_command_of_that_row():
    """A row written in place and command_written (the node's command) are what set_command does: the same
    command, and the watchdog fed."""
    by_row, whole = _runtime(3, SensorConfig()), _runtime(3, SensorConfig())
    for sim in (by_row, whole):
        sim.set_command(np.full((3, 4), 100.0))
        sim.advance()
    by_row.command[1] = [1.0, 2.0, 3.0, 4.0]
    by_row.command_written()
    whole.set_command([[100.0] * 4, [1.0, 2.0, 3.0, 4.0], [100.0] * 4])
    assert by_row.command.tolist() == whole.command.tolist()
    assert by_row.last_command_ns == whole.last_command_ns == by_row.t_ns > 0
