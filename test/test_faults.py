"""One test per fault, each with an asserted outcome (docs/reliability.md lists the figures)."""
import signal
from pathlib import Path

import numpy as np
import pytest
from ros_harness import graph, probe, standard_stack, start_simulator

from quad_sim.config import ConfigError
from quad_sim.faults import FaultSchedule, parse_fault
from quad_sim.sensors import load_sensor_config
from quad_sim.vehicle import load_vehicle
from quad_smc.control.gains import load_gains
from quad_smc.offline.simulation import Scenario, run

# ------------------------------------------------------------------ offline: plant faults

def faulty(vehicle, law, faults, duration=25.0):
    v = load_vehicle(vehicle)
    scn = Scenario(v, load_gains(vehicle), law, truth=v.rotor_set("nonidentical"), sensors=load_sensor_config(),
                   initial_altitude=1.0, duration=duration, faults=tuple(faults))
    out = run(scn, record=True)
    return out.trace.t, np.degrees(out.trace.euler[:, 0]), out


def window_mean(t, e, a, b):
    m = (t >= a) & (t < b)
    return e[m].mean(axis=0)


# The figures docs/reliability.md states for the offline rows (deterministic runs), and the factor the tests allow
# around them: 1.5, room for a numpy or platform change in the last digits, not for a change of behaviour.
FACTOR = 1.5
ARM_AT = 0.5      # the ROS and offline fault flights arm after the IMU sample at this simulated time (arm_at)
DOC = {   # row: (vehicle or case) -> figures
    "rotor_loss smc_oc mean": {"large": (0.006, 0.010), "small": (0.006, 0.009)},
    "rotor_loss smc_oc worst": {"large": 14.0, "small": 7.4},
    "rotor_loss smc mean": {"large": (-13.1, -2.3), "small": (-9.1, -6.3)},
    "gust worst roll": 2.7,
    "gust mean": (-0.012, 0.008),
}


def within(value: float, figure: float) -> bool:
    """``value`` within FACTOR of the documented ``figure`` (same sign, magnitude between /FACTOR and xFACTOR)."""
    return figure * value > 0 and abs(figure) / FACTOR <= abs(value) <= abs(figure) * FACTOR


@pytest.mark.unit
@pytest.mark.parametrize("vehicle", ["large", "small"])
def test_rotor_2_at_minus_20_percent_smc_oc_recovers_within_5_s_smc_keeps_an_offset(vehicle):
    fault = ["rotor_loss start=10 rotor=2 effectiveness=0.8"]
    t, e, _ = faulty(vehicle, "smc_oc", fault)
    # Means this small carry the noise: bounded from above at FACTOR x the figure, not from below.
    bound = FACTOR * np.array(DOC["rotor_loss smc_oc mean"][vehicle])
    assert np.all(np.abs(window_mean(t, e, 15.0, 25.0)[:2]) <= bound)
    assert within(np.abs(e[t > 10.0, :2]).max(), DOC["rotor_loss smc_oc worst"][vehicle])     # the fault did bite
    t, e, _ = faulty(vehicle, "smc", fault)
    for value, figure in zip(window_mean(t, e, 15.0, 25.0)[:2], DOC["rotor_loss smc mean"][vehicle]):
        assert within(value, figure), (value, figure)


@pytest.mark.unit
def test_dead_rotor_cannot_be_flown_it_flips_and_supervised_the_tilt_stop_latches():
    """docs/reliability.md: it flips (tilt reaches 180 deg), reported unstable; with the node's safety logic
    the tilt limit latches the emergency stop."""
    t, e, out = faulty("large", "smc_oc", ["dead_rotor start=5 rotor=1"], duration=10.0)
    assert not out.results[0]["stable"] and np.abs(e[t > 5, :2]).max() > 170.0
    v = load_vehicle("large")
    scn = Scenario(v, load_gains("large"), "smc_oc", truth=v.rotor_set("nonidentical"), sensors=load_sensor_config(),
                   initial_altitude=1.0, duration=10.0, safety={}, faults=("dead_rotor start=5 rotor=1",))
    diag = run(scn).runtime.diagnostics(10e9)
    assert diag["mode"] == "emergency_stop" and diag["reason"].startswith("tilt "), diag


@pytest.mark.unit
def test_a_dead_rotor_while_landing_ends_in_the_tilt_stop_offline():
    """Landing from 1 m at 8 s; rotor 1 dies at 9 s, half-way down: it flips, and the tilt stop cuts the motors
    in the landing as in any mode in which they turn."""
    v = load_vehicle("large")
    scn = Scenario(v, load_gains("large"), "smc_oc", truth=v.rotor_set("nonidentical"), sensors=load_sensor_config(),
                   initial_altitude=1.0, duration=15.0, land_at=8.0, faults=("dead_rotor start=9 rotor=1",))
    out = run(scn, record=True)
    diag = out.runtime.diagnostics(15e9)
    assert diag["mode"] == "emergency_stop" and diag["reason"].startswith("tilt "), diag
    assert diag["reason"].endswith("deg beyond max_tilt_deg 35") and diag["landed_at_s"] == ""
    t, speeds = out.trace.t, out.trace.command[:, 0]
    stop = t[np.flatnonzero(~speeds.any(axis=1))[0]]                   # the first step with every motor at zero
    assert 9.0 < stop < 9.5, stop                                      # within half a second of the fault
    assert not speeds[t >= stop].any()                                 # and latched


@pytest.mark.unit
def test_the_offline_cli_lands_at_a_time_and_reports_the_tilt_stop():
    import json
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "simulate", "--land-at", "8", "--duration", "15",
                          "--fault", "dead_rotor start=9 rotor=1", "--json"], capture_output=True, text=True,
                         timeout=300)
    state = json.loads(out.stdout)["controller_state"]
    assert state["mode"] == "emergency_stop" and state["reason"].startswith("tilt "), state
    assert out.returncode == 1                                         # a flight that fell is no stable flight
    landed = subprocess.run([sys.executable, "-m", "quad_smc.cli", "simulate", "--land-at", "8", "--duration", "15",
                             "--json"], capture_output=True, text=True, timeout=300)
    assert json.loads(landed.stdout)["controller_state"]["reason"] == "landed", landed.stdout


@pytest.mark.unit
def test_gust_force_and_torque_are_rejected():
    t, e, out = faulty("large", "smc_oc", ["gust start=8 duration=1 fx=3 tx=0.05"], duration=20.0)
    assert within(np.abs(e[(t > 8) & (t < 9), 0]).max(), DOC["gust worst roll"])   # the torque gust tilts it
    assert np.abs(e[t > 8, :2]).max() <= FACTOR * DOC["gust worst roll"]           # and nothing tilts it more
    assert np.all(np.abs(window_mean(t, e, 14.0, 20.0)[:2]) <= FACTOR * np.abs(DOC["gust mean"]))
    assert out.results[0]["stable"]


@pytest.mark.unit
def test_the_documented_offline_figures_are_the_ones_the_tests_hold():
    """Each figure of DOC stands in docs/reliability.md as the tests hold it: a doc and its test change together."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "reliability.md").read_text()
    rows = {line.split("|")[1]: line for line in text.splitlines() if line.startswith("| ")}
    rotor_loss = next(r for k, r in rows.items() if "rotor 2 at -20 %" in k)
    smc = next(r for k, r in rows.items() if "the same, conventional" in k)
    gust = next(r for k, r in rows.items() if k.strip().startswith("gust"))
    for vehicle in ("large", "small"):
        roll, pitch = DOC["rotor_loss smc_oc mean"][vehicle]
        assert f"+{roll:.3f} / +{pitch:.3f} deg ({vehicle})" in rotor_loss
        assert f"{DOC['rotor_loss smc_oc worst'][vehicle]:.1f} deg ({vehicle})" in rotor_loss
        roll, pitch = DOC["rotor_loss smc mean"][vehicle]
        assert f"{roll:.1f} / {pitch:.1f} deg ({vehicle})" in smc
    assert f"worst roll {DOC['gust worst roll']:.1f} deg" in gust
    assert f"{DOC['gust mean'][0]:+.3f} / {DOC['gust mean'][1]:+.3f} deg" in gust


@pytest.mark.parametrize("line,needle", [
    ("wobble start=1", "unknown kind 'wobble'"),
    ("dropout sensor=imu", "missing ['start']"),
    ("dropout start=1 sensor=gps", "sensor=gps"),
    ("rotor_loss start=1 rotor=5 effectiveness=0.5", "rotor=5"),
    ("rotor_loss start=1 rotor=2 effectiveness=1.5", "effectiveness=1.5 outside [0, 1]"),
    ("delay start=x sensor=imu delay=0.1", "start=x is not a number"),
    ("nan start=1 sensor=imu colour=red", "unknown key(s) ['colour']"),
])
@pytest.mark.unit
def test_bad_fault_lines_say_what_is_wrong(line, needle):
    with pytest.raises(ConfigError) as err:
        parse_fault(line)
    assert needle in str(err.value)


@pytest.mark.unit
def test_schedule_windows():
    s = FaultSchedule(["rotor_loss start=1 duration=2 rotor=2 effectiveness=0.8", "dead_rotor start=2 rotor=4",
                       "gust start=0 duration=1 fz=-2"])
    assert np.allclose(s.rotor_effectiveness(0.5), 1) and np.allclose(s.wrench(0.5), [0, 0, -2, 0, 0, 0])
    assert np.allclose(s.rotor_effectiveness(2.5), [1, 0.8, 1, 0]) and np.allclose(s.rotor_effectiveness(3.5),
                                                                                   [1, 1, 1, 0])


# ------------------------------------------------------------------ over ROS: what depends on the processes

def fly_with_faults(tmp_path, faults, seconds, kill_controller_at=None, land_at=None):
    """Hover mission with the simulator's fault schedule, armed after the IMU sample at ARM_AT s and landed
    after the one at ``land_at`` (the controller's arm_at and land_at: stated ticks, whatever the host's
    load); returns what a probe saw."""
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    seen = {"z": [], "modes": [], "ctl": {}, "sim": {}, "motor": []}
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)

    def on_odom(m):
        seen["z"].append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.pose.pose.position.z))

    def on_diag(m):
        for s in m.status:
            kv = {v.key: v.value for v in s.values}
            if s.name.endswith("attitude_controller"):
                seen["ctl"] = kv
                seen["modes"].append(kv["mode"])
            elif s.name.endswith("simulator"):
                seen["sim"] = kv

    schedule = {"arm_at": ARM_AT, **({"land_at": land_at} if land_at is not None else {})}
    with graph(tmp_path) as g:
        standard_stack(g, ctl=schedule, trk={"mission": "hover"}, simulator=False)
        with probe(g.domain) as p:
            p.node.create_subscription(Odometry, "/quad/odom", on_odom, qos)
            diagnostics = p.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
            p.node.create_subscription(JointState, "/quad/motor_speeds", lambda m: seen["motor"].append(
                (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, max(m.velocity))), qos)
            # The controller's and the tracker's reports matched before time starts: a lockstep flight many
            # times faster than real time may be through a mode before a late match would see it.
            assert p.spin_until(lambda: diagnostics.get_publisher_count() >= 2, 60.0)
            # Time starts once the controller, the tracker and this probe listen.
            start_simulator(g, {"wait_for_subscribers": ["imu/data", "odom:2", "motor_speeds"],
                                **({"faults": faults} if faults else {})})
            if kill_controller_at is not None:
                assert p.spin_until(lambda: seen["z"] and seen["z"][-1][0] > kill_controller_at, 120.0)
                g.stop("attitude_controller", sig=signal.SIGKILL)
            assert p.spin_until(lambda: seen["z"] and seen["z"][-1][0] > seconds, 180.0), g.log("simulator")
            p.spin_until(lambda: False, 1.5)                # the last diagnostics
        seen["logs"] = {name: g.log(name) for name in g.procs}
    return seen


def offline_with_faults(faults, seconds):
    """The hover mission offline, with the simulator's fault schedule: the runtimes the nodes run."""
    from quad_sim.config import package_share, read_param_file, validate
    from quad_smc.mission.tracker import TRACKER_SCHEMA
    v = load_vehicle("large")
    pf = read_param_file(package_share() / "config" / "tracker.yaml", ["position_tracker"])
    mission = validate(TRACKER_SCHEMA, {**pf.values, "mission": "hover"}, pf.where, allow_unknown=True)
    scn = Scenario(v, load_gains("large"), "smc_oc", truth=v.rotor_set("nonidentical"), sensors=load_sensor_config(),
                   duration=seconds, tracker=mission, faults=tuple(faults), arm_at=ARM_AT)
    return run(scn, record=True)


@pytest.mark.unit
def test_offline_an_imu_dropout_of_200_ms_fails_safe_and_lands():
    out = offline_with_faults(["dropout start=8 duration=0.2 sensor=imu"], 16.0)
    diag = out.runtime.diagnostics(16e9)
    assert diag["mode"] == "disarmed" and diag["reason"] == "landed after failsafe: IMU silent for 0.062 s"
    # The last sample at 7.998 s; on the 10 ms watch the silence shows at 8.05 s, confirmed at 8.06 s.
    assert float(diag["failsafe_at_s"]) == pytest.approx(8.06)
    assert 9.0 < float(diag["landed_at_s"]) < 16.0 and np.degrees(np.abs(out.trace.euler[:, 0, :2])).max() < 35.0
    with pytest.raises(ValueError):          # a Scenario takes no fault it cannot fly
        offline_with_faults(["dropout start=8 sensor=gps"], 1.0)


# The same flights over ROS are the offline ones to the last bit (test_fly.py: a flight through every kind of
# fault, an IMU dropout's failsafe): what each fault does is judged here, offline, on the runtimes the nodes run.

@pytest.mark.unit
def test_nan_bursts_are_rejected_without_a_crash_or_a_nan_command():
    # Bursts shorter than sensor_timeout (50 ms): rejected, and the flight goes on. (Longer ones are a
    # silent IMU: the failsafe, as test_offline_an_imu_dropout shows.)
    out = offline_with_faults(["nan start=6 duration=0.03 sensor=imu", "nan start=7 duration=0.03 sensor=imu",
                               "inf start=8 duration=0.1 sensor=sonar", "nan start=9 duration=0.1 sensor=odom"], 12.0)
    diag = out.runtime.diagnostics(12e9)
    assert int(diag["rejected_imu"]) == 30 and diag["mode"] == "armed", diag     # 15 samples a burst
    tr = out.trace
    assert np.isfinite(tr.command).all() and (tr.command >= 0).all()
    assert abs(tr.position[-1, 0, 2] - 1.0) < 0.1 and np.degrees(np.abs(tr.euler[tr.t > 5, 0, :2])).max() < 10.0


@pytest.mark.unit
def test_sonar_silent_carries_on_then_descends():
    out = offline_with_faults(["dropout start=8 sensor=sonar"], 16.0)
    diag, tr = out.runtime.diagnostics(16e9), out.trace
    assert diag["mode"] == "disarmed" and diag["reason"].startswith("landed after failsafe: no valid sonar echo"), diag
    z = tr.position[:, 0, 2]
    assert abs(z[np.searchsorted(tr.t, 8.4)] - 1.0) < 0.1          # carried on from the accelerometer
    # Then came down and landed, the motors stopped by the touchdown, not by a stop.
    assert abs(z[-1]) < 0.01 and float(diag["landed_at_s"]) > float(diag["failsafe_at_s"]) > 8.0, diag


@pytest.mark.unit
def test_stuck_imu_is_treated_as_silent():
    out = offline_with_faults(["stuck start=8 duration=0.3 sensor=imu"], 12.0)
    diag, tr = out.runtime.diagnostics(12e9), out.trace
    # 150 samples in 300 ms at 500 Hz, the first the stuck value and 149 exact repeats of it: from the 5th
    # repeat on (imu_stuck_samples) each is rejected.
    assert int(diag["rejected_imu_stuck"]) == 145, diag
    assert diag["mode"] == "disarmed" and diag["reason"].startswith("landed after failsafe: IMU silent"), diag
    assert abs(tr.position[-1, 0, 2]) < 0.01 and np.degrees(np.abs(tr.euler[tr.t > 6.0, 0, :2])).max() <= 1.0


@pytest.mark.unit
def test_delayed_and_noisy_imu_and_an_odometry_gap_are_flown_through():
    out = offline_with_faults(["delay start=7 duration=1 sensor=imu delay=0.02",
                               "noise_burst start=10 duration=1 sensor=imu scale=10",
                               "dropout start=11.5 duration=0.5 sensor=odom"], 13.5)
    diag, tr = out.runtime.diagnostics(13.5e9), out.trace
    assert diag["mode"] == "armed" and diag["failsafe_at_s"] == "", diag
    assert np.degrees(np.abs(tr.euler[tr.t > 6, 0, :2])).max() < 10.0 and abs(tr.position[-1, 0, 2] - 1.0) < 0.1


@pytest.mark.flight
def test_a_dead_rotor_while_landing_ends_in_the_tilt_stop_over_ros(tmp_path):
    """Landing at 7 s of simulated time (land_at); rotor 1 dies at 9 s, while the landing from 1 m at 0.3 m/s
    still has more than a second to go: the modes go landing, then the emergency stop on the tilt."""
    seen = fly_with_faults(tmp_path, ["dead_rotor start=9 rotor=1"], 11.0, land_at=7.0)
    assert "LANDING from" in seen["logs"]["attitude_controller"]
    modes = [m for i, m in enumerate(seen["modes"]) if i == 0 or m != seen["modes"][i - 1]]
    assert modes[-2:] == ["landing", "emergency_stop"], modes
    ctl = seen["ctl"]
    assert ctl["reason"].startswith("tilt ") and ctl["reason"].endswith("deg beyond max_tilt_deg 35"), ctl
    assert "EMERGENCY STOP: tilt" in seen["logs"]["attitude_controller"]
    assert seen["motor"][-1][1] < 1.0                                  # the rotors spun down


@pytest.mark.flight
def test_killing_the_controller_stops_the_motors_within_the_command_timeout(tmp_path):
    seen = fly_with_faults(tmp_path, [], 5.0, kill_controller_at=3.0)
    sim = seen["sim"]
    assert int(sim["watchdog_stops"]) == 1
    gap = float(sim["watchdog_stop_at_s"]) - float(sim["last_command_at_s"])
    assert gap <= 0.1 + 0.002 + 1e-9                                 # command_timeout plus one step
    assert seen["motor"][-1][1] < 1.0                                  # rotors spun down


@pytest.mark.unit
def test_the_offline_cli_takes_a_sensor_fault_and_reports_the_failsafe():
    import json
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "simulate", "--json", "--duration", "14", "--fault",
                          "dropout start=8 duration=0.2 sensor=imu"], capture_output=True, text=True, timeout=300)
    state = json.loads(out.stdout)["controller_state"]
    assert state["reason"] == "landed after failsafe: IMU silent for 0.062 s" and state["failsafe_at_s"] == "8.060"
    bad = subprocess.run([sys.executable, "-m", "quad_smc.cli", "simulate", "--fault", "dropout start=8 sensor=gps"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "sensor=gps" in bad.stderr and "Traceback" not in bad.stderr
