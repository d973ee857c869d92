"""The tracker's fused odometry sample (quad_smc.mission.tracker._tracked): the same numbers as its stages."""
import collections
import os
import subprocess
import sys

import numpy as np
import pytest

from quad_sim.config import validate
from quad_smc.mission.geofence import FENCE_SCHEMA
from quad_smc.mission.runtime import TrackerRuntime
from quad_smc.mission.tracker import FLOWN, HOLD_COMPLETE, REFUSED, TRACKER_SCHEMA, PositionTracker

PARAMS = {**validate(TRACKER_SCHEMA, {"mission": "waypoints", "hold_time": 0.3, "speed_limit": 2.0,
                                      "accel_limit": 2.0}),
          **validate(FENCE_SCHEMA, {"fence.radius": 2.2})}      # waypoint B (1.5, 1.5) 2.12 m out


def flown(fused: bool, batch: int = 3, samples: int = 1500, seed: int = 4) -> tuple[dict, collections.Counter]:
    """A flight of random odometry about the carrot (some samples refused: NaN, not a unit quaternion; some
    vehicles outside the fence, some on its edge), a go-to midway; with the fused sample (``fused``) or stage
    by stage. What the runtime returned and holds, per sample; and what the fused calls did."""
    rt, rng, codes = TrackerRuntime(PARAMS, 9.81, batch=batch), np.random.default_rng(seed), collections.Counter()
    if not fused:
        rt._fused = lambda *sample: False
    inner = PositionTracker.track_into

    def counted(self, *args):
        code, outside = inner(self, *args)
        codes[code] += 1
        codes["outside"] += outside
        return code, outside
    rt.controller_mode("armed")
    seen, position = [], np.zeros((batch, 3))
    PositionTracker.track_into = counted
    try:
        for i in range(samples):
            q = np.tile([1.0, 0.0, 0.0, 0.0], (batch, 1)) + rng.normal(0.0, 0.002, (batch, 4))
            velocity = rng.normal(0.0, 0.1, (batch, 3))
            if i % 97 == 13:
                position[0, 0] = np.nan                       # refused
            elif i % 89 == 5:
                q[1] *= 1.5                                    # refused: not a unit quaternion
            elif i % 50 == 7:
                position[2, :2] = 2.2 / np.sqrt(2.0)           # on the fence's edge
            elif i % 60 == 11:
                position[1, 0] = 2.5                           # outside
            if i == 900:
                rt.go_to([0.5, 0.0, 1.0], "odom")
            out = rt.odometry(i * 0.01, position.copy(), q, velocity)
            seen.append(None if out is None else (out.copy(), rt.position.copy(), rt.orientation.copy(),
                                                  list(rt.breaches), rt.last_position.copy(), rt.rejected))
            position = rt.position + rng.normal(0.0, 0.03, (batch, 3))     # the vehicles near their carrots
    finally:
        PositionTracker.track_into = inner
    trk, op = rt.tracker, rt.operation
    held = {"arrivals": [[(a.name, a.arrival_s, a.error_m, a.max_error_m) for a in row]
                         for row in trk.mission.arrivals],
            "index": trk.index.tolist(), "holds": trk.holds.tolist(), "hold_n": trk.hold_n.tolist(),
            "carrot": trk.carrot.tolist(), "carrot_velocity": trk.carrot_velocity.tolist(),
            "operation": (op.kind, op.status, op.position.tolist()), "samples": seen}
    return held, codes


@pytest.mark.unit
def test_the_fused_sample_gives_the_stages_numbers_bit_for_bit():
    """Sample by sample the setpoints, the reference point and attitude, the geofence verdicts and what the
    mission keeps are the stages' own, through refusals, holds completed, vehicles outside the fence and on
    its edge, and a go-to; and every path of the fused call ran."""
    fused, codes = flown(True)
    staged, none = flown(False)
    assert not none
    assert codes[FLOWN] > 1000 and codes[HOLD_COMPLETE] >= 3 and codes[REFUSED] >= 20 and codes["outside"] >= 25, codes
    samples = fused.pop("samples")
    assert any(s is not None and any(s[3]) for s in samples)          # a vehicle outside, in words
    for i, (a, b) in enumerate(zip(samples, staged.pop("samples"))):
        assert (a is None) == (b is None), i
        if a is not None:
            for x, y in zip(a, b):
                assert np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y, (i, x, y)
    assert fused == staged
    assert any(fused["arrivals"]) and fused["operation"][:2] == ("goto", "succeeded")


@pytest.mark.unit
def test_a_refused_sample_leaves_the_tracker_as_it_was():
    """A refused sample between two good ones: the next one's time step runs from the good one before."""
    rt = TrackerRuntime(PARAMS, 9.81)
    rt.controller_mode("armed")
    level = [[1.0, 0.0, 0.0, 0.0]]
    rt.odometry(0.00, [[0.0, 0.0, 0.0]], level, [[0.0] * 3])
    rt.odometry(0.01, [[0.0, 0.0, 0.0]], level, [[0.0] * 3])
    carrot = rt.tracker.carrot.copy()
    assert rt.odometry(0.02, [[np.inf, 0.0, 0.0]], level, [[0.0] * 3]) is None and rt.rejected == 1
    assert np.array_equal(rt.tracker.carrot, carrot) and rt.tracker._last_t == 0.01
    rt.odometry(0.03, [[0.0, 0.0, 0.0]], level, [[0.0] * 3])
    moved = np.linalg.norm(rt.tracker.carrot - carrot)
    assert moved == pytest.approx(np.sqrt(2 * PARAMS["accel_limit"] * 0.99) * 0.02, rel=0.05)   # two steps


_ALLOCATIONS = """
import numpy as np
from numba.core.runtime import rtsys
from quad_smc.mission.runtime import TrackerRuntime
from quad_smc.mission.tracker import TRACKER_SCHEMA
from quad_smc.mission.geofence import FENCE_SCHEMA
from quad_sim.config import validate
rt = TrackerRuntime({**validate(TRACKER_SCHEMA, {"mission": "waypoints"}), **validate(FENCE_SCHEMA, {})}, 9.81)
rt.controller_mode("armed")
p, q, v = np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0, 0.0]]), np.zeros((1, 3))
rt.odometry(0.0, p, q, v)            # the mission starts (stage by stage)
rt.odometry(0.005, p, q, v)
trk = rt.tracker
owners = [rt.position, rt.orientation, rt.last_position, trk.carrot, trk.carrot_velocity, trk.holds]
for i in range(1, 301):
    p[0, 0] = p[0, 2] = i * 1e-3
    out = rt.odometry(i * 0.01, p, q, v)
    if i == 100:
        before = rtsys.get_allocation_stats().alloc
after = rtsys.get_allocation_stats().alloc
same = [a is b for a, b in zip(owners, [rt.position, rt.orientation, rt.last_position, trk.carrot,
                                        trk.carrot_velocity, trk.holds])]
print((after - before) / 200, all(same), out is rt._setpoint)
"""


@pytest.mark.unit
def test_a_mission_sample_allocates_only_its_arguments_records_and_writes_the_same_buffers():
    """200 samples of a mission: numba's runtime allocates (its own count, NUMBA_NRT_STATS) only the 23
    records that hand the fused call its arrays, nothing inside it (the reference's rotation and angles are
    work space the tracker keeps); the setpoint, the reference, the last position and the mission's state
    stay the same arrays."""
    out = subprocess.run([sys.executable, "-c", _ALLOCATIONS], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "NUMBA_NRT_STATS": "1"})
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split() == ["23.0", "True", "True"], out.stdout


_NO_COMPILING_ONCE_UP = """
import sys
import numpy as np, rclpy
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from quad_smc.nodes.position_tracker import PositionTrackerNode

rclpy.init(domain_id=%d)
node = PositionTrackerNode(cli_args=["--ros-args", "--params-file", "%s", "-p", "mission:=waypoints"])
node.pub.publish = lambda raw: None
ready = kernels()
for i in range(1, 400):
    if i == 20:
        node._on_mode(String(data="armed"))
    odometry = Odometry(child_frame_id="base_link")
    odometry.header.frame_id = "odom"
    odometry.header.stamp.sec, odometry.header.stamp.nanosec = divmod(i * 10_000_000, 1_000_000_000)
    odometry.pose.pose.orientation.w, odometry.pose.pose.position.x = 1.0, 1e-3 * i
    node._on_odom(serialize_message(odometry))
late = {k: n - ready.get(k, 0) for k, n in kernels().items() if n > ready.get(k, 0)}
print(node.tracker is not None, late)
node.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.node
def test_the_tracker_node_compiles_nothing_once_it_is_up():
    """In a fresh interpreter: once the tracker node is up, its held samples and a mission's (the fused call)
    compile nothing and load nothing from numba's cache (a load in flight stalls the stack)."""
    from ros_harness import CONFIG, KERNELS, next_domain
    script = KERNELS + _NO_COMPILING_ONCE_UP % (next_domain(), CONFIG / "tracker.yaml")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().splitlines()[-1] == "True {}", out.stdout
