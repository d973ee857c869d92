"""The PM QoS request and the SCHED_FIFO priority a real-time node holds, and `quad-smc fly --param`."""
import os
import struct
import subprocess
import sys

import pytest

from quad_sim.config import ConfigError
from quad_smc.ros import realtime
from quad_smc.ros.realtime import CpuLatencyRequest, set_fifo_priority

pytestmark = pytest.mark.unit

def test_cpu_latency_request_writes_the_bound_and_releases_it(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with CpuLatencyRequest(0, device=str(device)) as request:
        assert request.held and not request.error
        assert struct.unpack("i", device.read_bytes()) == (0,)     # a binary s32, as the kernel expects
    assert not request.held


def test_cpu_latency_request_says_why_it_was_not_held(tmp_path):
    request = CpuLatencyRequest(0, device=str(tmp_path / "missing"))
    assert not request.open() and "cannot open" in request.error and "missing" in request.error
    off = CpuLatencyRequest(-1, device=str(tmp_path / "missing"))
    assert not off.open() and off.error == ""                         # -1: nothing asked, nothing to say


@pytest.mark.skipif(not os.access("/dev/cpu_dma_latency", os.W_OK), reason="needs write access to PM QoS")
def test_cpu_latency_request_on_this_machine():
    with CpuLatencyRequest(0) as request:
        assert request.held


def test_fifo_priority_is_all_or_none(tmp_path, monkeypatch):
    for tid in (11, 12, 13):
        (tmp_path / str(tid)).mkdir()
    policy = {11: os.SCHED_OTHER, 12: os.SCHED_OTHER, 13: os.SCHED_OTHER}

    def setscheduler(tid, new_policy, param):
        if tid == 13 and new_policy == os.SCHED_FIFO:
            raise PermissionError(1, "Operation not permitted")
        policy[tid] = new_policy
    monkeypatch.setattr(realtime.os, "sched_getscheduler", lambda tid: policy[tid])
    monkeypatch.setattr(realtime.os, "sched_getparam", lambda tid: os.sched_param(0))
    monkeypatch.setattr(realtime.os, "sched_setscheduler", setscheduler)
    error = set_fifo_priority(50, tasks_dir=str(tmp_path))
    assert "priority 50" in error and "not permitted" in error
    assert set(policy.values()) == {os.SCHED_OTHER}          # the threads moved before are back
    assert set_fifo_priority(0, tasks_dir=str(tmp_path)) == ""  # 0: nothing asked


@pytest.mark.skipif(os.geteuid() != 0, reason="needs CAP_SYS_NICE")
def test_fifo_priority_moves_every_thread_and_later_ones_inherit_it():
    code = """
import os, threading
from quad_smc.ros.realtime import set_fifo_priority
early = threading.Thread(target=threading.Event().wait, args=(5,), daemon=True); early.start()
assert set_fifo_priority(1) == ""
later = []
t = threading.Thread(target=lambda: later.append(os.sched_getscheduler(0))); t.start(); t.join()
policies = set()
for tid in os.listdir("/proc/self/task"):
    try:
        policies.add(os.sched_getscheduler(int(tid)))
    except ProcessLookupError:      # a thread just ended (the one joined above, still listed)
        pass
print(policies == {os.SCHED_FIFO} and later == [os.SCHED_FIFO])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "True", out.stderr


def test_fly_param_overrides_are_parsed_and_checked():
    from quad_smc.stack.description import parse_overrides
    out = parse_overrides(["simulator:command_poll=0", "attitude_controller:controller=smc",
                           "position_tracker:hover_position=[0, 0, 2]"])
    assert out["simulator"]["command_poll"] == 0.0 and isinstance(out["simulator"]["command_poll"], float)
    assert out["attitude_controller"]["controller"] == "smc"
    assert out["position_tracker"]["hover_position"] == [0, 0, 2]
    for bad in ("command_poll=0", "planner:x=1", "simulator:=1", "simulator:seed=[1"):
        with pytest.raises(ConfigError, match="--param"):
            parse_overrides([bad])
