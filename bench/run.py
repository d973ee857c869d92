"""The benchmark suite: every figure of BENCHMARKS.md in one run, so ratios hold on a noisy machine.

    python bench/run.py            # a table
    python bench/run.py --json     # one JSON object
    python bench/run.py --quick    # shorter windows (a smoke run; figures less steady)

Figures: the plant core against RotorPy; the closed-loop core at N = 1, 64,
1024; the nodes' own Python work per IMU sample, in-process without the
middleware (``controller_imu_callback_us``, ``simulator_sample_step_us``, ``tracker_odom_callback_us``,
``bench/callbacks.py``); the busy topics encoded and decoded by our CDR codec, by rclpy's
messages and by the rosbags typestore, per message and per lockstep step (``codec_*``,
``bench/wire_codecs.py``); the full ROS stack (three processes) in lockstep
against the bare ping-pong bound of the same messages, executor and wire path
(``lockstep_rtf`` watched on /diagnostics only, as the bound has no observer;
``lockstep_rtf_monitored`` with `quad-smc fly`'s default monitor taking
odometry and setpoints); the
stack composed in one process (``lockstep_rtf_composed``, with ordinary
messages instead of the CDR codec ``lockstep_rtf_composed_messages``) against
the one-process ping-pong on the same executor (``dds_roundtrip_rtf_oneprocess``) and against its
floor, the stack's own topics, rates, QoS and timers in one process with nothing computed
(``lockstep_floor_rtf_composed``, ``bench/floor.py``), and against that floor with the stack's lockstep
inputs acknowledged before each IMU sample (``lockstep_floor_rtf_composed_inputs``,
``lockstep_composed_vs_floor_inputs``: the share of the gap the protocol, not node work, takes); fleets of 4
and 8 vehicles composed in lockstep
(``fleet_lockstep_rtf_4``, ``_8``, and a vehicle-step's cost against one vehicle's composed,
``fleet_vehicle_step_cost_vs_one_4``, ``_8``); the stack in
real time at 500 Hz (latency from the IMU sample's stamp, i.e. its place on the
wall clock, to the command's arrival at the simulator; share later than 2 ms;
CPU per node) beside its floor on this machine (``floor_*``: the bare
ping-pong paced the same way at 500 Hz, both ends at SCHED_FIFO, nothing
computed); `compare montecarlo --draws 1000` wall time; the same sweep's flights per second in one
process and on a Dask LocalCluster of 2 workers (``bench/sweep_speed.py``); and how often this
machine itself stalls a busy loop (``vm_stalls_*``) and how much a busy CPU
slows the other (``cpu_slowdown_beside_busy_cpu``). The ROS figures run as the
nodes do by default: idle CPUs held to wake at once (PM QoS,
``cpu_wake_latency_us``; ``cpu_wake_latency_held`` says whether this machine
let them). The real-time flight runs with the nodes' ``thread_priority``
raised (SCHED_FIFO 50, the tracker 40; opt-in), and again at the defaults
(``ordinary_*``), both as `fly` starts it by default (``processes_default``), and raised
in the other arrangement (``separate_processes_*`` or ``one_process_*``).
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import callbacks  # noqa: E402
import closed_loop  # noqa: E402
import wire_codecs  # noqa: E402
import fleet_speed  # noqa: E402
import floor  # noqa: E402
import pingpong  # noqa: E402
import plant_speed  # noqa: E402
import report  # noqa: E402
import sweep_speed  # noqa: E402

from quad_smc.stack.description import StackArgs  # noqa: E402


def fly(*args, timeout=900) -> dict:
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "fly", "--json", *args], capture_output=True,
                         text=True, timeout=timeout)
    return json.loads(out.stdout.strip().splitlines()[-1])


def vm_stalls(seconds: float) -> dict:
    """Gaps in a bare busy loop: time the (virtual) machine did not run this process."""
    gaps, end = [], time.monotonic() + seconds
    last = time.monotonic()
    while (now := time.monotonic()) < end:
        if now - last > 0.001:
            gaps.append(now - last)
        last = now
    return {"vm_stalls_over_2ms_per_min": sum(g > 0.002 for g in gaps) * 60.0 / seconds,
            "vm_stall_max_ms": max(gaps, default=0.0) * 1e3,
            "vm_stalled_share": sum(gaps) / seconds}


_LOOP = """
import os, sys, time
os.sched_setaffinity(0, {int(sys.argv[1])})
def loop(n=2_000_000):
    t = time.perf_counter(); s = 0
    for i in range(n): s += i * i
    return time.perf_counter() - t
print(min(loop() for _ in range(int(sys.argv[2]))))
"""
_SPIN = """
import os, sys, time
os.sched_setaffinity(0, {int(sys.argv[1])})
end = time.monotonic() + float(sys.argv[2])
while time.monotonic() < end:
    pass
"""


def cpu_sharing(repeats: int) -> dict:
    """How much slower a busy loop on CPU 0 runs while CPU 1 is busy too (1.0: independent cores).

    The nodes' work per message in flight is 3-5 times their work in-process; part of that is
    this: on a virtual machine the two CPUs may share a physical core or its clock.
    """
    if len(os.sched_getaffinity(0)) < 2:
        return {"cpu_slowdown_beside_busy_cpu": None}

    def timed() -> float:
        return float(subprocess.run([sys.executable, "-c", _LOOP, "0", str(repeats)], capture_output=True,
                                    text=True, check=True).stdout)
    alone, beside = [], []
    for _ in range(3):
        alone.append(timed())
        spinner = subprocess.Popen([sys.executable, "-c", _SPIN, "1", "30"])
        try:
            time.sleep(0.2)
            beside.append(timed())
        finally:
            spinner.kill()
            spinner.wait()
    return {"cpu_slowdown_beside_busy_cpu": min(beside) / min(alone)}


# The real-time figures are taken with the nodes at SCHED_FIFO (thread_priority, opt-in: on two cores
# it starves ordinary processes beside them); ``ordinary_*`` are the same flight at the defaults.
# The composed stack with ordinary messages instead of the CDR codec (quad_smc/ros/cdr_codecs.py).
MESSAGES = tuple(x for node in ("simulator", "attitude_controller", "position_tracker")
                 for x in ("--param", f"{node}:cdr_codec=false"))
RAISED = ("--param", "simulator:thread_priority=50", "--param", "attitude_controller:thread_priority=50",
          "--param", "position_tracker:thread_priority=40")


def _latency(rt: dict) -> dict:
    lat = rt.get("latency", {})
    return dict(latency_median_ms=lat.get("latency_median_ms"), latency_p99_ms=lat.get("latency_p99_ms"),
                latency_max_ms=lat.get("latency_max_ms"), late_command_share=lat.get("late_command_share"),
                latency_missing=lat.get("latency_missing"), latency_samples=lat.get("latency_samples"),
                latency_from_publish_median_ms=lat.get("latency_from_publish_median_ms"),
                latency_from_publish_p99_ms=lat.get("latency_from_publish_p99_ms"),
                realtime_cpu_share={k: v / rt["wall_s"] for k, v in rt.get("cpu_s", {}).items()},
                realtime_flight_ok=rt["ok"])


def measure(quick: bool) -> dict:
    r = {"machine": f"{platform.machine()}, {platform.python_implementation()} {platform.python_version()}",
         "date": time.strftime("%Y-%m-%d"), "processes_default": StackArgs().processes,
         "executor_default": StackArgs().executor}
    plant = plant_speed.measure(repeats=2 if quick else 3)
    r.update(plant_steps_per_s_n1=plant["plant_steps_per_s_n1"], rotorpy_steps_per_s=plant["rotorpy_steps_per_s"],
             plant_speedup_vs_rotorpy=plant["plant_speedup_vs_rotorpy"],
             plant_vehicle_steps_per_s_n1024=plant["plant_vehicle_steps_per_s_n1024"])
    r.update(closed_loop.measure(montecarlo=not quick))
    r.update(sweep_speed.measure(quick))
    r.update({k: v for k, v in callbacks.measure(2000 if quick else 5000).items() if k.endswith("_us")})
    r.update(wire_codecs.measure(5000 if quick else 20000))
    r.update(vm_stalls(5.0 if quick else 20.0))
    r.update(cpu_sharing(3 if quick else 5))
    r.update(pingpong.measure(5.0 if quick else 10.0))
    # Lockstep straight after its bound, the real-time flights straight after their floor: the host's
    # speed drifts over minutes, and each pair is read as a ratio.
    # The stack's speed is read with a monitor on /diagnostics only, as the bound has no observer; the
    # flight with `quad-smc fly`'s default monitor (odometry and setpoints, 100 Hz each) comes beside it.
    seconds = "10" if quick else "30"
    lock = fly("--mission", "hover", "--duration", seconds, "--domain", "71", "--monitor", "diagnostics",
               "--processes", "separate")
    r["lockstep_rtf"] = lock["rtf"]
    r["lockstep_flight_ok"] = lock["ok"]
    r["lockstep_cpu_s"] = lock.get("cpu_s", {})
    r["lockstep_rtf_monitored"] = fly("--mission", "hover", "--duration", seconds, "--domain", "74",
                                      "--processes", "separate")["rtf"]
    # The composed stack straight after its own bound, the one-process ping-pong on the same executor, and
    # after its floor: the stack's own topics, rates, QoS and timers with nothing computed (bench/floor.py).
    r.update(pingpong.measure_one_process(5.0 if quick else 10.0))
    r.update(floor.measure(5.0 if quick else 10.0))
    composed = fly("--mission", "hover", "--duration", seconds, "--domain", "76", "--monitor", "diagnostics",
                   "--processes", "one")
    r["lockstep_rtf_composed"] = composed["rtf"]
    r["lockstep_composed_flight_ok"] = composed["ok"]
    r["lockstep_composed_cpu_s"] = composed.get("cpu_s", {})
    r.update(floor.measure(5.0 if quick else 10.0, lockstep_inputs=True))
    r["lockstep_rtf_composed_messages"] = fly(
        "--mission", "hover", "--duration", seconds, "--domain", "77", "--monitor", "diagnostics", "--processes",
        "one", *MESSAGES)["rtf"]
    r.update(fleet_speed.measure(r["lockstep_rtf_composed"], seconds))
    r["lockstep_composed_vs_roundtrip"] = r["lockstep_rtf_composed"] / r["dds_roundtrip_rtf_oneprocess"]
    r["lockstep_composed_vs_floor"] = r["lockstep_rtf_composed"] / r["lockstep_floor_rtf_composed"]
    r["lockstep_composed_vs_floor_inputs"] = r["lockstep_rtf_composed"] / r["lockstep_floor_rtf_composed_inputs"]
    r["lockstep_floor_vs_roundtrip"] = r["lockstep_floor_rtf_composed"] / r["dds_roundtrip_rtf_oneprocess"]
    r.update(pingpong.measure_real_time(10.0 if quick else 30.0))
    seconds = "15" if quick else "60"
    rt = fly("--mission", "hover", "--real-time", "--duration", seconds, "--domain", "72", *RAISED)
    r.update(_latency(rt))
    ordinary = fly("--mission", "hover", "--real-time", "--duration", seconds, "--domain", "73")
    r.update({f"ordinary_{k}": v for k, v in _latency(ordinary).items()})
    other = "separate" if StackArgs().one_process else "one"         # the default flew above: now the other
    rt = fly("--mission", "hover", "--real-time", "--duration", seconds, "--domain", "78", "--processes", other,
             *RAISED)
    r.update({f"{other}_process{'es' if other == 'separate' else ''}_{k}": v for k, v in _latency(rt).items()})
    r["lockstep_vs_roundtrip"] = r["lockstep_rtf"] / r["dds_roundtrip_rtf"]
    return r


def show(r: dict) -> None:
    for k, v in r.items():
        print(f"  {k:<36} {v:,.4g}" if isinstance(v, float) else f"  {k:<36} {v}")


if __name__ == "__main__":
    report.main(__doc__, lambda args: measure(args.quick), show, lambda parser: parser.add_argument(
        "--quick", action="store_true", help="shorter windows (a smoke run; figures less steady)"))
