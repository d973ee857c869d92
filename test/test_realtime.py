"""The PM QoS request a real-time node holds, and `quad-smc fly --param`."""
import os
import struct

import pytest

from quad_sim.config import ConfigError
from quad_smc.realtime import CpuLatencyRequest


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


def test_fly_param_overrides_are_parsed_and_checked():
    from quad_smc.nodes.fly import parse_overrides
    out = parse_overrides(["simulator:command_poll=0", "attitude_controller:controller=smc",
                           "position_tracker:hover_position=[0, 0, 2]"])
    assert out["simulator"]["command_poll"] == 0.0 and isinstance(out["simulator"]["command_poll"], float)
    assert out["attitude_controller"]["controller"] == "smc"
    assert out["position_tracker"]["hover_position"] == [0, 0, 2]
    for bad in ("command_poll=0", "planner:x=1", "simulator:=1", "simulator:seed=[1"):
        with pytest.raises(ConfigError, match="--param"):
            parse_overrides([bad])
