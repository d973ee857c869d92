"""`quad-smc fly`: the full stack as separate processes, against the acceptance bars."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ros_harness import CONFIG, fly, next_domain, same_table

from quad_sim.config import read_param_file, validate
from quad_sim.sensors import load_sensor_config
from quad_sim.vehicle import load_vehicle
from quad_smc.control.gains import load_gains
from quad_smc.mission.tracker import TRACKER_SCHEMA
from quad_smc.offline.simulation import Scenario, run
from quad_smc.ros.fly_monitor import FlightLog, waiting_for


@pytest.mark.flight
def test_waypoints_with_offset_cancellation(tmp_path):
    differ, s, offline, _ = same_table(tmp_path, ("--vehicle", "large", "--rotors", "nonidentical"), "--controller",
                                    "smc_oc", "--mission", "waypoints", "--duration", "40", prefix=True)
    # Offline is this flight to the last bit, up to the end of the mission, where the offline run ends.
    assert not differ, differ
    assert s["code"] == 0 and s["ok"], s
    assert [w["name"] for w in s["waypoints"]] == ["A", "B", "C", "D"]
    arrivals = [w["arrival_s"] for w in s["waypoints"]]
    assert all(w["reached"] and w["max_error_m"] <= 0.15 for w in s["waypoints"])
    hold = validate(TRACKER_SCHEMA, read_param_file(CONFIG / "tracker.yaml", ["position_tracker"]).values,
                    allow_unknown=True)["hold_time"]
    assert arrivals == sorted(arrivals)
    assert all(b - a >= hold for a, b in zip(arrivals, arrivals[1:]))     # each held for hold_time
    # Armed at the stated tick, landed at --arm-at + --duration, the mission done before.
    assert s["armed_at_s"] == 0.5 and s["flown_s"] == 40.0 and arrivals[-1] + hold < 40.0, s
    assert s["landed"] and s["final_altitude_m"] <= 0.05, s
    assert abs(s["roll_mean_deg"]) <= 0.2 and abs(s["pitch_mean_deg"]) <= 0.2
    assert {"ok", "waypoints", "roll_mean_deg", "pitch_mean_deg", "alt_mean_m", "rtf"} <= set(s)
    # The config the nodes were given, named: the stack description, each node's files, the vehicle.
    named = [Path(f).relative_to(CONFIG).as_posix() for f in s["config_files"]]
    assert {"stack.yaml", "simulator.yaml", "controllers/large.yaml", "tracker.yaml", "vehicles/large.yaml"} \
        <= set(named), named
    # The converged offset-cancellation terms estimate the rotors' lift asymmetry (issue: identification).
    for axis in ("roll", "pitch"):
        assert s["lift_asymmetry_estimate"][axis] == pytest.approx(s["lift_asymmetry_truth"][axis], rel=0.15)


@pytest.mark.flight
def test_the_conventional_smc_over_ros_is_the_offline_run_offset_and_all(tmp_path):
    from quad_smc.offline.timeseries import read
    differ, ros, offline, _ = same_table(tmp_path, (), "--controller", "smc", "--mission", "hover", "--duration", "12")
    assert not differ, differ
    table = read(offline)
    steady = table["t_s"] > 6.5
    assert abs(table["roll_error_deg"][steady].mean()) > 1.0                # the conventional SMC's offset
    assert ros["code"] == 1 and not ros["ok"]     # offset too large to hold the hover point within 0.15 m


@pytest.mark.unit
def test_bad_input_fails_before_starting_anything():
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "fly", "--rotors", "bent"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 2 and "no rotor set 'bent'" in out.stderr
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "fly", "--plant", "external", "--monitor",
                          "diagnostics"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--monitor diagnostics" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.flight
def test_a_monitor_on_diagnostics_only_still_judges_the_flight():
    code, s = fly("--mission", "hover", "--duration", "12", "--monitor", "diagnostics")
    assert code == 0 and s["ok"] and s["monitor"] == "diagnostics", s
    hover = s["waypoints"][0]
    assert hover["reached"] and 1.0 < hover["arrival_s"] < 10.0 and hover["max_error_m"] <= 0.15
    assert s["roll_mean_deg"] is None and s["final_position_error_m"] is None and s["steady_samples"] == 0
    assert s["rtf"] > 0.0                  # computed from the simulator's reports, dated on arrival (no speed bar)


@pytest.mark.unit
def test_without_odometry_the_monitor_reads_the_tilt_from_the_controller():
    log = FlightLog(steady_from=5.0)
    log.check_tilt({"roll_deg": "-12.0", "pitch_deg": "3.0"})
    assert not log.diverged
    log.check_tilt({"roll_deg": "2.0", "pitch_deg": "-61.0"})
    assert "61.0 deg" in log.diverged
    log = FlightLog(steady_from=5.0)
    log.check_tilt({"roll_deg": "nan", "pitch_deg": "0.0"})
    assert log.diverged


@pytest.mark.flight
def test_conventional_smc_flies_level_with_identified_rotor_coefficients(tmp_path):
    csv, model = tmp_path / "stand.csv", tmp_path / "rotors.yaml"
    for cmd in (["stand", "-o", str(csv)], ["identify", str(csv), "-o", str(model)]):
        assert subprocess.run([sys.executable, "-m", "quad_smc.cli", *cmd], capture_output=True,
                              timeout=120).returncode == 0
    differ, s, _, offline = same_table(tmp_path, (), "--controller", "smc", "--mission", "hover", "--model",
                                       str(model), "--duration", "12")
    assert not differ, differ                     # the model file reaches the controller node as offline
    assert s["code"] == 0 and s["ok"], s
    assert abs(offline["roll_mean_deg"]) <= 0.2 and abs(offline["pitch_mean_deg"]) <= 0.2, offline


@pytest.mark.unit
def test_a_flight_is_armed_once_the_stack_has_settled():
    ready = dict(service_ready=True, sim_time=0.5, tracker_up=True, lockstep=True, stepping_in_lockstep=True)
    assert waiting_for(**ready) == []
    assert waiting_for(**{**ready, "lockstep": False, "stepping_in_lockstep": False}) == []   # real time, a driver
    assert waiting_for(**{**ready, "stepping_in_lockstep": False}) == ["the simulator stepping in lockstep"]
    assert waiting_for(**{**ready, "service_ready": False}) == ["the controller's arm service"]
    assert waiting_for(**{**ready, "sim_time": 0.0}) == ["odometry"]                 # nothing published yet
    assert waiting_for(**{**ready, "tracker_up": False}) == ["the tracker's setpoints"]   # the tracker still starting
    assert len(waiting_for(False, 0.0, False, True, False)) == 4


@pytest.mark.unit
def test_offline_an_arming_at_a_stated_tick_leaves_the_vehicle_on_the_ground_until_then():
    v = load_vehicle("large")
    scn = Scenario(v, load_gains("large"), "smc_oc", truth=v.rotor_set("nonidentical"), sensors=load_sensor_config(),
                   duration=3.0, arm_at=0.5)
    out = run(scn, record=True)
    tr = out.trace
    first = int(np.flatnonzero(np.abs(tr.command[:, 0]).sum(axis=1) > 0)[0])
    # The command answering the sample at 0.5 s is the last one at rest; the next is the first armed one.
    assert tr.t[first] == pytest.approx(0.502) and np.all(tr.position[tr.t <= 0.5, 0, 2] == 0.0)
    assert out.runtime.diagnostics(3e9)["armed_at_s"] == "0.500" and tr.altitude[-1, 0] > 0.5


@pytest.mark.unit
def test_simulate_arm_at_counts_the_duration_and_the_window_from_the_arming():
    # As `fly --arm-at` flies it: the tracker takes off to its hover point and holds it; the window after it.
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "simulate", "--arm-at", "1", "--duration", "12",
                          "--json"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    assert s["controller_state"]["mode"] == "armed" and s["stable"] and abs(s["roll_mean_deg"]) < 0.05, s
    assert s["flown_s"] == 13.0 and [w["name"] for w in s["waypoints"]] == ["hover"], s
    bad = subprocess.run([sys.executable, "-m", "quad_smc.cli", "simulate", "--arm-at", "1", "--duration", "6",
                          "--land-at", "0.5"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--land-at: expected a time after 1 s" in bad.stderr, bad.stderr


def first_zero_command_altitude(bag, armed_at: float) -> float:
    """The odometry's altitude when the motors were first commanded to zero after arming."""
    from quad_smc.bags.flights import read_flight
    d = read_flight(bag)
    t_cmd, cmd = np.array(d.command_t), np.array(d.command)
    stopped = t_cmd[(t_cmd > armed_at + 1.0) & (cmd.max(axis=1) == 0.0)]
    assert stopped.size, "the motors were never commanded to zero"
    t, z = np.array(d.odom_t), np.array(d.position)[:, 2]
    return float(z[np.searchsorted(t, stopped[0]) - 1])


@pytest.mark.flight
def test_a_flight_ends_landed_with_the_motors_stopped_only_on_the_ground(tmp_path):
    code, s = fly("--duration", "8", "--record", str(tmp_path / "bag"))
    assert code == 0 and s["ok"] and s["landed"] and not s["interrupted"], s
    assert s["final_altitude_m"] <= 0.05 and s["stack"]["controller_mode"] == "disarmed", s
    assert first_zero_command_altitude(tmp_path / "bag", s["armed_at_s"]) <= 0.06
    assert abs(s["roll_mean_deg"]) < 0.2 and s["final_position_error_m"] < 0.1    # the window ends before landing


@pytest.mark.flight
def test_the_first_ctrl_c_lands_mid_mission_then_stops(tmp_path):
    import signal

    from diagnostic_msgs.msg import DiagnosticArray
    from ros_harness import probe
    domain, ctl = next_domain(), {}
    with probe(domain) as p:
        p.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: ctl.update(
            *({v.key: v.value for v in s.values} for s in m.status if s.name.endswith("attitude_controller"))), 10)
        # On the wall clock (--real-time): a lockstep flight may be done before this probe sees it climb.
        proc = subprocess.Popen([sys.executable, "-m", "quad_smc.cli", "fly", "--json", "--mission", "waypoints",
                                 "--real-time", "--domain", str(domain), "--record", str(tmp_path / "bag")],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            # Mid-mission: armed, in the air (the controller's estimate above 0.8 m) on the way to A.
            assert p.spin_until(lambda: ctl.get("armed_at_s") and float(ctl["altitude_m"]) > 0.8, 120.0), ctl
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    s = json.loads(out.strip().splitlines()[-1])
    assert proc.returncode == 130 and s["interrupted"] and s["landed"], (s, err[-1500:])
    assert s["final_altitude_m"] <= 0.05 and "Ctrl-C: landing" in err, s
    assert first_zero_command_altitude(tmp_path / "bag", s["armed_at_s"]) <= 0.06
    assert not all(w["reached"] for w in s["waypoints"])          # stopped mid-mission


@pytest.mark.flight
@pytest.mark.parametrize("processes", ["separate", "one"])
def test_a_lockstep_flight_writes_the_offline_run_s_table_byte_for_byte(processes, tmp_path):
    """Same seed, files and stamped commands (arming at 0.3 s, a gust at 6 s): `fly --timeseries` writes the
    file `simulate --timeseries` writes, every column of every step (truth, estimates, setpoints, commands,
    integrals), through the arming, the tracker's mission and the gust, in one process or three, on any host."""
    differ, s, _, _ = same_table(tmp_path, ("--processes", processes), "--mission", "waypoints", "--seed", "3",
                                 "--duration", "10", "--fault", "gust start=6 duration=0.5 fx=3", arm_at="0.3")
    assert not differ, differ
    assert s["landed"] and s["failure"] == "not every waypoint was reached", s     # A-D take 40 s
    assert s["armed_at_s"] == 0.3 and s["flown_s"] == 10.0, s       # armed and landed at the stated ticks
    assert set(s["cpu_s"]) == ({"stack"} if processes == "one" else
                               {"simulator", "attitude_controller", "position_tracker"}), s["cpu_s"]


@pytest.mark.flight
def test_a_hover_with_an_imu_dropout_writes_the_offline_run_s_table_byte_for_byte(tmp_path):
    """The failsafe of an IMU dropout comes from the controller's watch of its clock, and the tracker hears of
    it on `mode`: the step's /clock is acknowledged (lockstep_inputs), so the tracker holds from the same
    odometry sample as offline. The failsafe fails the flight, named, and the vehicle lands as offline."""
    fault = "dropout start=8 duration=0.2 sensor=imu"
    differ, s, _, offline = same_table(tmp_path, (), "--mission", "hover", "--seed", "3", "--duration", "10",
                                       "--fault", fault)
    assert not differ, differ
    assert s["code"] == 1 and not s["ok"] and s["faults"] == [fault], s
    assert s["failure"].startswith("the controller went to failsafe (IMU silent"), s
    state = offline["controller_state"]
    assert state == {"mode": "failsafe", "reason": "IMU silent for 0.062 s", "failsafe_at_s": "8.060",
                     "landed_at_s": ""}, state                        # at the table's end, still descending
    assert s["landed"] and s["stack"]["controller_reason"] == f"landed after failsafe: {state['reason']}", s["stack"]


# Every kind of fault of docs/safety.md in one flight, one after the other: NaN and inf bursts, a noise burst,
# stuck odometry and a stuck IMU (shorter than a failsafe), delays, dropouts, a rotor's loss, a gust, and at the
# end a dead rotor and its tilt stop.
EVERY_FAULT = ["nan start=2 duration=0.03 sensor=imu", "inf start=2.5 duration=0.1 sensor=sonar",
               "nan start=3 duration=0.2 sensor=odom", "noise_burst start=3.5 duration=1 sensor=imu scale=5",
               "stuck start=5 duration=0.5 sensor=odom", "stuck start=5.6 duration=0.02 sensor=imu",
               "delay start=6 duration=1 sensor=imu delay=0.004", "delay start=7 duration=1 sensor=sonar delay=0.03",
               "dropout start=8.1 duration=0.2 sensor=sonar", "dropout start=8.4 duration=0.5 sensor=odom",
               "rotor_loss start=9 rotor=2 effectiveness=0.8", "gust start=9.2 duration=0.3 fx=3",
               "dead_rotor start=10 rotor=1"]


@pytest.mark.flight
def test_every_fault_kind_flies_over_ros_as_offline_byte_for_byte(tmp_path):
    """docs/safety.md's fault kinds over ROS (three processes) and offline: the same table to the last bit,
    the rejected samples, the held commands and the tilt stop included (what each fault does: test_faults.py)."""
    from quad_sim.faults import KINDS
    assert {line.split()[0] for line in EVERY_FAULT} == set(KINDS)
    differ, s, _, offline = same_table(tmp_path, ("--processes", "separate"), "--mission", "waypoints", "--seed",
                                       "3", "--duration", "10", *(a for f in EVERY_FAULT for a in ("--fault", f)))
    assert not differ, differ
    state = offline["controller_state"]
    assert state["mode"] == "emergency_stop" and state["reason"].startswith("tilt ") and not state["failsafe_at_s"]
    assert s["code"] == 1 and s["stack"]["controller_reason"] == state["reason"], (s["stack"], state)


@pytest.mark.unit
def test_a_lockstep_broken_fails_the_flight_naming_what_fell_silent():
    from quad_smc.ros.fly_monitor import lockstep_broken
    assert lockstep_broken({"lockstep_timeouts": "0", "input_timeouts": "0"}) == ""
    assert lockstep_broken({}) == ""
    why = lockstep_broken({"lockstep_timeouts": "0", "input_timeouts": "1", "silent": "setpoint at 3.210 s"})
    assert why.startswith("lockstep broken: an input went unacknowledged within lockstep_timeout (1 times)")
    assert "last setpoint at 3.210 s" in why


@pytest.mark.unit
def test_a_parquet_table_without_pyarrow_is_refused_before_the_flight(tmp_path, monkeypatch):
    from types import SimpleNamespace

    from quad_sim.config import ConfigError
    from quad_smc.offline.timeseries import flight_files
    args = SimpleNamespace(plant="sim", real_time=False, overrides={}, timeseries=str(tmp_path / "t.parquet"))
    monkeypatch.setitem(sys.modules, "pyarrow", None)             # as if it were not installed
    with pytest.raises(ConfigError, match="Parquet needs pyarrow"):
        flight_files(args)
    assert args.overrides == {}                                   # nothing set, nothing started
    monkeypatch.undo()
    assert flight_files(args)[0].name == ".t.parquet.simulator.npz"
