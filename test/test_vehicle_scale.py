"""Any size of vehicle: nothing in the stack assumes the paper's two quadrotors' scale.

The shipped vehicles span 33 g (``micro``, Crazyflie class) to 10 kg (``heavy``); the checks that
once refused a small vehicle (an absolute threshold on the allocation matrix's determinant) are
scale-free, and the tools that drive a vehicle take their figures from its file.
"""
import json
import subprocess
import sys

import numpy as np
import pytest
from ros_harness import next_domain

from quad_sim.config import ConfigError
from quad_sim.vehicle import RotorSet, Vehicle, load_vehicle, rotor_positions
from quad_smc.control.gains import gains_file, uses_default_gains
from quad_smc.control.mixer import Mixer, equilibrated_condition
from quad_smc.ros.check_driver import watchdog_figures
from quad_smc.rotors.identification import identify, read_stand_csv, stand_log

SHIPPED = ("large", "small", "micro", "heavy")


def crazyflie(k=1.986e-8, alpha=1.398e-10, frame="x", angles=()) -> Vehicle:
    """The issue's micro quadrotor, built from its figures (not from the shipped file)."""
    rotors = RotorSet(np.full(4, k), np.full(4, alpha))
    return Vehicle(name="cf", mass=0.0328, inertia=np.array([1.68e-5, 1.68e-5, 2.98e-5]), gravity=9.81,
                   frame=frame, arm_length=0.046, positions=rotor_positions(frame, 0.046, angles),
                   spin=np.array([1.0, -1.0, 1.0, -1.0]), rotor_inertia=1e-8, motor_time_constant=0.13,
                   rotor_speed_min=879.0, rotor_speed_max=2431.0, body_drag=np.zeros(3), h_force=0.0,
                   nominal=rotors)


@pytest.mark.unit
def test_the_mixer_takes_a_micro_vehicle_whose_determinant_is_tiny():
    v = crazyflie()
    mixer = Mixer(v)                         # refused before: |det| = 1.85e-35 < 1e-30
    assert abs(np.linalg.det(mixer.matrix)) < 1e-30 and np.linalg.cond(mixer.matrix) < 200
    hover = v.mass * v.gravity
    wrench = np.array([[hover, 1e-4, -5e-5, 1e-6]])
    speeds, saturated = mixer.mix(wrench)
    assert not saturated[0]
    assert mixer.wrench(speeds) == pytest.approx(wrench, rel=1e-9, abs=1e-15)
    assert speeds[0] == pytest.approx(np.full(4, v.hover_speed()), rel=0.05)


@pytest.mark.unit
def test_the_singularity_check_ignores_units_and_size():
    for scale in (1e-6, 1.0, 1e6):
        Mixer(crazyflie(k=1.986e-8 * scale, alpha=1.398e-10 * scale))    # accepted at every scale
    # All four arms on one line: no roll torque at all, at any size.
    line = crazyflie(frame="custom", angles=(0.0, 180.0, 0.0, 180.0))
    with pytest.raises(ConfigError, match="condition number"):
        Mixer(line)
    assert equilibrated_condition(np.eye(4) * 1e-20) == pytest.approx(1.0)


@pytest.mark.unit
def test_roll_and_pitch_keep_priority_over_thrust_when_the_rotors_saturate():
    v = crazyflie()
    mixer = Mixer(v)
    roll = 2e-4                                                  # N m, within the rotors' range
    speeds, saturated = mixer.mix(np.array([[mixer.thrust_max, roll, 0.0, 0.0]]))
    got = mixer.wrench(speeds)[0]
    assert saturated[0]
    assert got[1] == pytest.approx(roll, rel=1e-6)              # the whole torque
    assert got[0] < mixer.thrust_max                            # the collective gave way for it
    assert np.all(speeds <= v.rotor_speed_max + 1e-9)


@pytest.mark.unit
@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_vehicle_loads_with_gains_and_an_invertible_layout(name):
    v = load_vehicle(name)
    assert set(v.rotor_sets) >= {"identical", "nonidentical"}
    Mixer(v, v.rotor_set("nonidentical"))
    thrust_to_weight = 4 * float(np.min(v.nominal.k)) * v.rotor_speed_max ** 2 / (v.mass * v.gravity)
    assert thrust_to_weight > 1.3
    assert gains_file(name).is_file()
    assert uses_default_gains(name) == (name in ("micro", "heavy"))
    assert load_vehicle("micro").mass < 0.05 and load_vehicle("heavy").mass >= 10.0


@pytest.mark.unit
@pytest.mark.parametrize("name", SHIPPED)
def test_the_thrust_stand_sweeps_each_vehicle_over_its_own_range(name, tmp_path):
    v = load_vehicle(name)
    truth = v.rotor_set("nonidentical")
    csv = tmp_path / "stand.csv"
    csv.write_text(stand_log(v, truth, seed=1))
    samples = read_stand_csv(csv)
    speeds = np.concatenate([s[0] for s in samples.values()])
    assert 0.19 * v.rotor_speed_max < speeds.min() and speeds.max() < 0.95 * v.rotor_speed_max
    fits = identify(samples)
    assert [f.k.coefficient for f in fits] == pytest.approx(list(truth.k), rel=0.005)
    assert [f.alpha.coefficient for f in fits] == pytest.approx(list(truth.alpha), rel=0.005)


@pytest.mark.unit
def test_the_driver_check_takes_its_motor_figures_from_the_vehicle():
    assert watchdog_figures(load_vehicle("large")) == (80.0, 0.15)
    idle, spin_down = watchdog_figures(load_vehicle("micro"))
    assert idle == 879.0 and spin_down == pytest.approx(0.39)       # three 0.13 s time constants


@pytest.mark.flight
@pytest.mark.parametrize("name", ["small", "micro", "heavy"])     # large: test_fly.py and most others
def test_every_shipped_vehicle_hovers_over_ros(name):
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "fly", "--json", "--vehicle", name, "--duration",
                          "20", "--domain", str(next_domain())], capture_output=True, text=True, timeout=600)
    s = json.loads(out.stdout.strip().splitlines()[-1])
    assert out.returncode == 0 and s["ok"] and s["vehicle"] == name, s
    assert s["waypoints"][0]["reached"]
    assert abs(s["roll_mean_deg"]) <= 0.05 and abs(s["pitch_mean_deg"]) <= 0.05, s


def _speeds(stamp: float, speed: float):
    from sensor_msgs.msg import JointState
    m = JointState(name=["rotor_1", "rotor_2", "rotor_3", "rotor_4"], velocity=[speed] * 4)
    m.header.stamp.sec, m.header.stamp.nanosec = int(stamp), int(round((stamp % 1) * 1e9))
    return m


@pytest.mark.unit
def test_the_watchdog_delay_is_judged_by_the_driver_s_stamps_when_they_are_on_this_clock():
    """check-driver's watchdog: the motors stop 0.2 s after the last command (at 1000 s). Received 0.1 s late
    (this process stalled), a driver on this clock is judged by its stamps; one on another clock (stamped
    5 s off) as received; one that never stops, never; one that stops late, late by both."""
    from quad_smc.ros.check_driver import watchdog_delay
    stream = [(1000.0 + k * 0.01, _speeds(1000.0 + k * 0.01, 80.0 if k < 20 else 0.0)) for k in range(1, 60)]
    stalled = [(r + (0.1 if 15 <= k <= 25 else 0.0), m) for k, (r, m) in enumerate(stream, 1)]
    delay, as_received, stamped = watchdog_delay(stalled, 1000.0, 1000.0, 80.0)
    assert stamped and abs(delay - 0.2) < 1e-6 and abs(as_received - 0.3) < 1e-6
    elsewhere = [(r, _speeds(1005.0 + (r - 1000.0), m.velocity[0])) for r, m in stalled]
    delay, as_received, stamped = watchdog_delay(elsewhere, 1000.0, 1000.0, 80.0)
    assert not stamped and delay == as_received and abs(delay - 0.3) < 1e-6
    spinning = [(r, _speeds(r, 80.0)) for r, _ in stream]
    assert watchdog_delay(spinning, 1000.0, 1000.0, 80.0) == (float("inf"), float("inf"), False)
    late = [(r, _speeds(r, 80.0 if r < 1000.6 else 0.0)) for r, _ in stream]
    delay, _, _ = watchdog_delay(late, 1000.0, 1000.0, 80.0)
    assert delay > 0.5
