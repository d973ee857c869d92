"""The benchmark commands run and print what BENCHMARKS.md says they print (no figure is asserted)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from ros_harness import next_domain, ros_env

BENCH = Path(__file__).resolve().parents[1] / "bench"


@pytest.mark.unit
@pytest.mark.parametrize("script", ["run", "plant_speed", "closed_loop", "callbacks", "pingpong", "floor",
                                    "sweep_speed", "step_cost", "touchdown", "ab_rtf", "trace_digest", "fleet_speed",
                                    "python_calls"])
def test_each_benchmark_explains_itself(script):
    out = subprocess.run([sys.executable, str(BENCH / f"{script}.py"), "--help"], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0 and "--json" in out.stdout and "python bench/" in out.stdout, out.stderr


@pytest.mark.graph
def test_the_callback_benchmark_flies_the_controller_armed():
    out = subprocess.run([sys.executable, str(BENCH / "callbacks.py"), "--samples", "300", "--json"],
                         capture_output=True, text=True, timeout=300, env=ros_env(next_domain()))
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert r["controller_mode_after"] == "armed"        # the flying path was timed, not a failsafe
    assert r["controller_imu_callback_us"] > 0 and r["simulator_sample_step_us"] > 0


@pytest.mark.graph
def test_the_floor_benchmark_answers_every_sample_of_the_stack_topics():
    out = subprocess.run([sys.executable, str(BENCH / "floor.py"), "--seconds", "1", "--json"],
                         capture_output=True, text=True, timeout=120, env=ros_env(next_domain()))
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout)
    assert r["steps"] > 100 and r["lost"] == 0 and len(r["parts"]) == 5, r


@pytest.mark.graph
def test_the_floor_with_the_lockstep_inputs_awaits_an_acknowledgement_of_each():
    """Every sonar sample and every setpoint answering an odometry sample acknowledged, each before its IMU
    sample went out (awaited: none lost)."""
    out = subprocess.run([sys.executable, str(BENCH / "floor.py"), "--seconds", "1", "--json", "--lockstep-inputs"],
                         capture_output=True, text=True, timeout=120, env=ros_env(next_domain()))
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout)
    every = r["every"]
    assert r["steps"] > 100 and r["lost"] == 0 and r["lockstep_inputs"], r
    assert r["acknowledged"] == r["steps"] // every["sonar"] + r["steps"] // every["odom"], r


@pytest.mark.flight
def test_the_step_cost_benchmark_times_every_stage_of_a_composed_flight():
    out = subprocess.run([sys.executable, str(BENCH / "step_cost.py"), "--seconds", "8", "--json"],
                         capture_output=True, text=True, timeout=300, env=ros_env(next_domain()))
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout)
    assert r["steps"] > 3000 and r["rtf"] > 0                  # 8 s after arming at 500 Hz, and the start
    assert {"AttitudeController._on_imu", "Simulator._on_command", "SimRuntime.advance_into"} <= set(r["us_per_step"])
    assert r["us_per_step"]["PublicExecutor.poll"] > r["us_per_step"]["AttitudeController._on_imu"]


@pytest.mark.flight
def test_the_python_call_count_finds_the_stack_running_more_python_than_its_floor():
    """Counted in steady steps of both (the start-up drops out): some in each, more in the stack, whose nodes
    compute, than in the floor, whose callbacks only read stamps."""
    out = subprocess.run([sys.executable, str(BENCH / "python_calls.py"), "--json"],
                         capture_output=True, text=True, timeout=600, env=ros_env(next_domain()))
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout)
    assert 0 < r["floor_python_calls_per_step"] < r["stack_python_calls_per_step"], r
    assert r["floor_c_calls_per_step"] > 0 and r["stack_c_calls_per_step"] > 0, r


@pytest.mark.flight
def test_the_added_python_calls_run_in_every_other_block_of_one_flight():
    out = subprocess.run([sys.executable, str(BENCH / "python_calls.py"), "--added", "30", "--seconds", "30",
                          "--json"], capture_output=True, text=True, timeout=600, env=ros_env(next_domain()))
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout)
    # 20 s after the first 10 s at 500 Hz: ten blocks of 1000 steps, half with the calls, less a step a block
    assert r["steps_with"] >= 4 * 999 and r["steps_without"] >= 4 * 999, r
    assert r["added_calls_own_us"] > 0 and r["step_us_with_added"] > 0 and r["step_us_without"] > 0, r


@pytest.mark.unit
def test_python_calls_refuses_a_flight_too_short_to_leave_its_start_out():
    out = subprocess.run([sys.executable, str(BENCH / "python_calls.py"), "--added", "30", "--seconds", "20"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode != 0 and "--seconds 20: expected at least 30" in out.stderr, out.stderr


@pytest.mark.unit
def test_the_benchmarks_measure_this_checkout_not_an_installed_copy(tmp_path):
    code = f"import sys; sys.path.insert(0, {str(BENCH)!r}); import report, quad_smc; print(quad_smc.__file__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert out.returncode == 0 and Path(out.stdout.strip()) == BENCH.parent / "quad_smc" / "__init__.py", \
        out.stdout + out.stderr


@pytest.mark.unit
def test_the_suite_reads_how_much_one_busy_cpu_slows_the_other():
    # In a process of its own: importing bench/run.py puts the checkout first on sys.path.
    code = f"import json, sys; sys.path.insert(0, {str(BENCH)!r}); import run; print(json.dumps(run.cpu_sharing(1)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    slowdown = json.loads(out.stdout)["cpu_slowdown_beside_busy_cpu"]
    if len(os.sched_getaffinity(0)) < 2:         # one CPU: there is no other to be busy beside it
        assert slowdown is None, out.stdout
    else:
        assert slowdown is not None and 0.5 < slowdown < 10.0, out.stdout
