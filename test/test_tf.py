"""tf on /tf and /tf_static: RViz and Foxglove place the vehicle and its sonar from them (REP-105)."""
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from ros_harness import graph, probe, standard_stack

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "interfaces"))
import build as interfaces  # noqa: E402


def stamp_ns(h) -> int:
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def need_tf2_msgs() -> None:
    """tf2_msgs, built by make (conftest.tf2_msgs: skipped with the reason where it cannot be, failed under CI)."""
    from conftest import tf2_msgs
    tf2_msgs()


@pytest.mark.graph
def test_tf_carries_the_odometry_pose_at_its_rate_and_tf_static_the_sonar_frame_latched(tmp_path):
    need_tf2_msgs()
    from nav_msgs.msg import Odometry
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from tf2_msgs.msg import TFMessage

    with graph(tmp_path) as g:
        standard_stack(g, trk={"mission": "hover"})
        with probe(g.domain) as p:
            tf, odom, static = [], {}, []
            p.node.create_subscription(TFMessage, "/tf", lambda m: tf.extend(m.transforms), 1000)
            reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
            p.node.create_subscription(Odometry, "/quad/odom", lambda m: odom.__setitem__(
                stamp_ns(m.header), m.pose.pose.position), reliable)
            assert p.spin_until(lambda: len(tf) > 400, 120.0), g.log("simulator")
            # A subscriber that joins late still gets the static transform (transient local, as tf2's).
            p.node.create_subscription(TFMessage, "/tf_static", lambda m: static.extend(m.transforms),
                                       QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
            assert p.spin_until(lambda: static, 30.0)
    assert {(t.header.frame_id, t.child_frame_id) for t in tf} == {("odom", "base_link")}
    stamps = sorted(stamp_ns(t.header) for t in tf)
    rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e9)
    assert abs(rate / 100.0 - 1.0) <= 0.05, rate
    matched = [(t.transform.translation, odom[stamp_ns(t.header)]) for t in tf if stamp_ns(t.header) in odom]
    assert len(matched) > 300
    assert all((a.x, a.y, a.z) == (b.x, b.y, b.z) for a, b in matched)      # the odometry's pose, same stamp
    (sonar,) = static
    assert (sonar.header.frame_id, sonar.child_frame_id) == ("base_link", "sonar_link")
    r = sonar.transform.rotation
    assert math.isclose(r.w, math.sqrt(0.5)) and math.isclose(r.y, math.sqrt(0.5))   # the beam along -z


@pytest.mark.unit
def test_the_cmake_repair_rewrites_the_build_machines_paths_once(tmp_path):
    share = tmp_path / "share"
    venv_share = Path(sys.prefix) / "share"
    originals = sorted(venv_share.glob("geometry_msgs/cmake/*.cmake"))
    assert originals, "no geometry_msgs CMake files in the venv"
    (share / "geometry_msgs" / "cmake").mkdir(parents=True)
    foreign = "/opt/python/cp311-cp311/include/python3.11;/opt/python/cp311-cp311/lib/python3.11/site-packages/" \
              "numpy/_core/include"
    for path in originals:                  # the files as the wheel ships them (this venv's may be repaired)
        (share / "geometry_msgs" / "cmake" / path.name).write_text(path.read_text() + f'\n# "{foreign}"\n')
    first = interfaces.repair(share, "/venv/include/python3.x", "/venv/numpy/include")
    assert first and all("/opt/python/" not in p.read_text() for p in first)
    assert all("/venv/include/python3.x;/venv/numpy/include" in p.read_text() for p in first)
    assert interfaces.repair(share, "/venv/include/python3.x", "/venv/numpy/include") == []   # idempotent


@pytest.mark.unit
def test_the_interfaces_build_is_skipped_where_tf2_msgs_is_found_and_names_a_missing_compiler(tmp_path):
    need_tf2_msgs()
    venv = Path(sys.prefix)
    out = subprocess.run([sys.executable, str(ROOT / "interfaces" / "build.py"), str(venv)], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0 and "nothing to build" in out.stdout, out.stdout + out.stderr
    fake = tmp_path / "venv"
    (fake / "bin").mkdir(parents=True)
    (fake / "bin" / "python").symlink_to(Path(sys.executable).resolve())     # a Python without tf2_msgs ...
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in ("cmake",):                                                  # ... and a PATH without a compiler
        os.symlink(shutil.which(tool), bin_dir / tool)
    out = subprocess.run([sys.executable, str(ROOT / "interfaces" / "build.py"), str(fake)], capture_output=True,
                         text=True, timeout=120, env={**os.environ, "PATH": str(bin_dir)})
    assert out.returncode == interfaces.NO_TOOLS and "needs 'cc'" in out.stderr, out.stderr
    assert "Traceback" not in out.stderr and "needs 'cc'" in (fake / interfaces.MISSING).read_text()


@pytest.mark.unit
def test_the_built_tfmessage_has_the_real_tf2_msgs_type_hash():
    """A subscriber on a real ROS install matches our /tf only if the types hash alike (RIHS01)."""
    import json
    need_tf2_msgs()
    import tf2_msgs

    from quad_smc.bags.writer import typestore
    described = Path(tf2_msgs.__file__).parents[4] / "share" / "tf2_msgs" / "msg" / "TFMessage.json"
    if not described.exists():                         # a real install: its own share directory
        from conftest import optional
        optional("tf2_msgs built here", f"tf2_msgs comes from {tf2_msgs.__file__}, a ROS install's")
    hashes = {h["type_name"]: h["hash_string"] for h in json.loads(described.read_text())["type_hashes"]}
    assert hashes["tf2_msgs/msg/TFMessage"] == typestore().hash_rihs01("tf2_msgs/msg/TFMessage")
