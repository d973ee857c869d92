"""A bag whose recorder died: recovered whole up to its last complete chunk, or refused with a clear message."""
import json
import os
import random
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ros_harness import arming_of, next_domain, probe

from quad_sim.config import ConfigError
from quad_smc.bags.flights import read_flight
from quad_smc.bags.recovery import recover, salvage
from quad_smc.bags.writer import BagWriter, typestore

STORE = typestore()


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "quad_smc.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def imu_bytes(i: int) -> bytes:
    t = STORE.types
    stamp = t["builtin_interfaces/msg/Time"](sec=i // 500, nanosec=i % 500 * 2_000_000)
    msg = t["sensor_msgs/msg/Imu"](
        header=t["std_msgs/msg/Header"](stamp=stamp, frame_id="base_link"),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=np.zeros(9),
        angular_velocity=t["geometry_msgs/msg/Vector3"](x=i * 1e-6, y=0.0, z=0.0),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=9.81),
        linear_acceleration_covariance=np.zeros(9))
    return STORE.serialize_cdr(msg, "sensor_msgs/msg/Imu")


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A whole bag of 6 s of IMU samples at 500 Hz, chunks of 0.5 s of bag time."""
    bag = tmp_path_factory.mktemp("bags") / "whole"
    writer = BagWriter(bag, chunk_duration=0.5)
    writer.add("/quad/imu/data", "sensor_msgs/msg/Imu")
    for i in range(3000):
        assert writer.write("/quad/imu/data", i * 2_000_000, imu_bytes(i))
    writer.close()
    return bag


def chunk_ends(mcap_path: Path) -> list[tuple[int, int]]:
    """(end offset, last log time) of each chunk, from the mcap library's summary of the whole file."""
    from mcap.reader import make_reader
    with open(mcap_path, "rb") as f:
        summary = make_reader(f).get_summary()
    return sorted((c.chunk_start_offset + c.chunk_length, c.message_end_time) for c in summary.chunk_indexes)


@pytest.mark.unit
def test_the_recorder_writes_chunks_of_its_chunk_duration(finished):
    ends = chunk_ends(finished / "whole.mcap")
    assert len(ends) == 12                               # 6 s in chunks of 0.5 s of bag time
    assert salvage(finished / "whole.mcap").complete


@pytest.mark.unit
def test_truncated_bags_are_recovered_to_their_last_complete_chunk_or_refused(finished, tmp_path):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    whole = (finished / "whole.mcap").read_bytes()
    ends = chunk_ends(finished / "whole.mcap")
    rng = random.Random(7)
    # Ten random cuts, then one inside the summary and one inside the footer (the last bytes).
    cuts = sorted(rng.sample(range(100, len(whole)), 10)) + [ends[-1][0] + 200, len(whole) - 10]
    for n, cut in enumerate(cuts):
        bag = tmp_path / f"cut{n}"
        bag.mkdir()
        (bag / f"cut{n}.mcap").write_bytes(whole[:cut])        # and no metadata.yaml, as a killed recorder leaves
        complete = [t for end, t in ends if end <= cut]
        out = cli("bag", "recover", bag, "--json")
        if not complete:
            assert out.returncode == 2 and "nothing to recover" in out.stderr and "Traceback" not in out.stderr, \
                (cut, out.stderr)
            continue
        assert out.returncode == 0, (cut, out.stderr)
        report = json.loads(out.stdout)
        expected = [i for i in range(3000) if i * 2_000_000 <= complete[-1]]     # every message of those chunks
        with AnyReader([Path(report["bag"])], default_typestore=STORE) as reader:
            times = [t for _, t, _ in reader.messages()]
        assert times == [i * 2_000_000 for i in expected], cut
        with open(next(Path(report["bag"]).glob("*.mcap")), "rb") as f:
            assert sum(1 for _ in make_reader(f).iter_messages()) == len(expected)
        assert report["messages"] == len(expected) and not report["was_whole"]


@pytest.mark.unit
def test_a_damaged_bag_is_named_with_its_remedy_and_can_be_read_as_it_is(finished, tmp_path):
    bag = tmp_path / "damaged"
    bag.mkdir()
    (bag / "damaged.mcap").write_bytes((finished / "whole.mcap").read_bytes()[:300_000])
    with pytest.raises(ConfigError, match="quad-smc bag recover"):
        read_flight(bag)
    out = cli("replay", bag)
    assert out.returncode == 2 and "quad-smc bag recover" in out.stderr and "Traceback" not in out.stderr
    data = read_flight(bag, salvage=True)                        # --salvage: read directly, nothing rewritten
    assert data.counts["/quad/imu/data"] > 0 and not (tmp_path / "damaged.recovered").exists()
    assert cli("bag", "recover", tmp_path / "nothing").returncode == 2
    before = sorted(p.name for p in bag.iterdir())
    assert cli("bag", "recover", bag, "--in-place").returncode == 0       # rewritten, the damaged file kept beside
    assert sorted(p.name for p in bag.iterdir()) == sorted(before + ["damaged.mcap.damaged", "metadata.yaml"])
    assert recover(bag, tmp_path / "again")["was_whole"]


def recorder_of(domain: int) -> int:
    """The pid of the recorder process running in ROS domain ``domain``."""
    for entry in Path("/proc").iterdir():
        try:
            cmd = (entry / "cmdline").read_bytes().split(b"\0")
            env = (entry / "environ").read_bytes().split(b"\0")
        except (OSError, ValueError):
            continue
        if b"quad_smc.nodes.recorder" in cmd and f"ROS_DOMAIN_ID={domain}".encode() in env:
            return int(entry.name)
    raise AssertionError(f"no recorder running in domain {domain}")


@pytest.mark.flight
def test_a_recorder_killed_mid_flight_leaves_a_bag_recovered_to_the_second_before(tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosbags.highlevel import AnyReader
    from rosgraph_msgs.msg import Clock

    domain, bag = next_domain(), tmp_path / "flight"
    # The flight's own figures over 5-9 s after arming: a window the recovered bag still holds whole. In real
    # time, as a vehicle computer records: in lockstep the stack runs at 3-4x and on a busy 2-core machine the
    # recorder's backlog alone (seen: 2.4 s of simulated time, 0.7 s of wall time) exceeds the 1 s bar,
    # which is about what the bag keeps of what the recorder had taken.
    fly = subprocess.Popen([sys.executable, "-m", "quad_smc.cli", "fly", "--duration", "14", "--steady-until", "9",
                            "--real-time", "--json", "--record", str(bag), "--domain", str(domain)],
                           stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        clock = []
        with probe(domain) as p:
            p.node.create_subscription(Clock, "/clock", lambda m: clock.append(m.clock.sec + m.clock.nanosec * 1e-9),
                                       QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
            armed = arming_of(p.node)
            # Killed 10.5 s after arming: 3.5 s before the flight ends, 1.5 s after the window it is judged on.
            assert p.spin_until(lambda: armed and clock and clock[-1] > armed[0] + 10.5, 180.0), (armed, clock[-1:])
            pid = recorder_of(domain)
            p.spin_until(lambda: False, 0.05)
            killed_at = clock[-1]
            os.kill(pid, signal.SIGKILL)
        out, err = fly.communicate(timeout=300)
    finally:
        if fly.poll() is None:          # Ctrl-C: fly stops its nodes (each in a session of its own) first
            fly.send_signal(signal.SIGINT)
            try:
                fly.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(fly.pid, signal.SIGKILL)
                fly.wait()
    summary = json.loads(out.strip().splitlines()[-1])
    # Failed twice on a slow host ("did not land in time"): then say how fast it flew and what the stack logged.
    why = {k: summary.get(k) for k in ("failure", "rtf", "latency", "final_position_error_m", "recorder")}
    assert summary["ok"] and "recorder" in summary and "exited with status -9" in summary["recorder"], (
        json.dumps(why), {log.name: log.read_text()[-2000:] for log in Path(summary.get("logs", ".")).glob("*.log")}
        or err)
    report = json.loads(cli("bag", "recover", bag, "--json").stdout)
    from mcap.reader import make_reader
    with open(next(Path(report["bag"]).glob("*.mcap")), "rb") as f:      # a second reader reads it whole too
        assert sum(1 for _ in make_reader(f).iter_messages()) == report["messages"]
    with AnyReader([Path(report["bag"])], default_typestore=STORE) as reader:
        imu = [c for c in reader.connections if c.topic == "/quad/imu/data"]
        stamps = [reader.deserialize(raw, c.msgtype).header.stamp for c, _, raw in reader.messages(connections=imu)]
    t = np.array([s.sec + s.nanosec * 1e-9 for s in stamps])
    assert t[-1] >= killed_at - 1.0, (t[-1], killed_at)                  # at most 1 s lost (chunk_duration)
    assert np.allclose(np.diff(t[t > 2.0]), 0.002, atol=1e-6)            # every sample before it kept
    # The flight's own figures and the recovered bag's over the same window: the bag holds it whole.
    assert summary["armed_at_s"] == armed[0] and t[-1] - armed[0] > 9.0, (t[-1], armed)
    figures = json.loads(cli("analyze", report["bag"], "--json", "--until", "9").stdout)
    print(f"killed at {killed_at:.3f} s; recovered up to {t[-1]:.3f} s, {report['messages']} messages; "
          + ", ".join(f"{k} {figures[k]:+.4f} (flight {summary[k]:+.4f})" for k in ("roll_mean_deg", "pitch_mean_deg")))
    for key in ("roll_mean_deg", "pitch_mean_deg"):
        assert abs(figures[key] - summary[key]) <= 0.05, (key, figures[key], summary[key])


@pytest.mark.unit
@pytest.mark.parametrize("how", ["off", "untested rosbags"])
def test_rosbags_own_chunks_when_bounded_chunks_are_off_or_untested(tmp_path, monkeypatch, how):
    from quad_smc.bags import writer as bags
    if how == "untested rosbags":
        monkeypatch.setattr(bags, "CHUNKING_ROSBAGS", ("9.",))
    writer = BagWriter(tmp_path / "bag", chunk_duration=0.0 if how == "off" else 0.5)
    assert writer.chunking == "off" if how == "off" else "need rosbags 9.x" in writer.chunking
    writer.add("/quad/imu/data", "sensor_msgs/msg/Imu")
    for i in range(1000):
        writer.write("/quad/imu/data", i * 2_000_000, imu_bytes(i))
    writer.close()
    assert len(chunk_ends(tmp_path / "bag" / "bag.mcap")) == 1        # 2 s of data in one chunk of < 1 MiB
    assert read_flight(tmp_path / "bag").counts["/quad/imu/data"] == 1000
