"""Recording, replaying and analysing flights; the hardware-driver contract."""
import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ros_harness import graph, next_domain, node_cmd, params_file, probe, ros_env, standard_stack

DOC_RATES = {"/quad/imu/data": 500, "/quad/sonar/range": 50, "/quad/odom": 100, "/quad/motor_speeds": 100,
             "/quad/command/motor_speed": 500, "/quad/setpoint": 100}


def cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "quad_smc.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One recorded waypoint flight, its fly summary and its bag. In real time: in lockstep (3-4x) on a busy
    2-core machine the recorder and fly's monitor each lose best-effort samples of their own (seen: their
    pitch means 0.16 deg apart), and the tests here compare what the two saw."""
    bag = tmp_path_factory.mktemp("rec") / "flight"
    out = cli("fly", "--mission", "waypoints", "--real-time", "--record", bag, "--json", "--domain", next_domain())
    assert out.returncode == 0, out.stdout + out.stderr
    return json.loads(out.stdout), bag


@pytest.mark.flight
def test_recorded_bag_opens_with_rosbags_alone_and_counts_match_the_documented_rates(recorded):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    summary, bag = recorded
    assert (bag / "metadata.yaml").exists() and list(bag.glob("*.mcap"))
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        topics = {c.topic: c for c in reader.connections}
        assert set(DOC_RATES) | {"/clock", "/diagnostics"} <= set(topics)
        stamps = {t: [] for t in DOC_RATES}
        for conn, _, raw in reader.messages(connections=[topics[t] for t in DOC_RATES]):
            msg = reader.deserialize(raw, conn.msgtype)
            stamps[conn.topic].append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
        clock = [reader.deserialize(raw, c.msgtype).clock.sec for c, _, raw in
                 reader.messages(connections=[topics["/clock"]])]
    for topic, rate in DOC_RATES.items():
        s = np.array(stamps[topic])
        window = (s > s[0] + 1.0) & (s < s[-1] - 1.0)              # whole seconds inside the recording
        measured = window.sum() / (s[window][-1] - s[window][0])
        assert measured == pytest.approx(rate, rel=0.05), (topic, measured)
    assert len(clock) > 0.95 * 100 * (summary["flown_s"])      # clock_rate 100 Hz
    meta = (bag / "metadata.yaml").read_text()
    assert "offered_qos_profiles" in meta and "sensor_msgs/msg/Imu" in meta


@pytest.mark.flight
def test_analyze_agrees_with_the_fly_summary(recorded, tmp_path):
    summary, bag = recorded
    out = cli("analyze", bag, "--json", "--plot", tmp_path, "--until", summary["flown_s"])  # the same span
    assert out.returncode == 0, out.stderr
    a = json.loads(out.stdout)
    assert a["armed_at_s"] == pytest.approx(summary["armed_at_s"], abs=0.1)     # arming seen alike
    assert a["roll_mean_deg"] == pytest.approx(summary["roll_mean_deg"], abs=0.05)
    assert a["pitch_mean_deg"] == pytest.approx(summary["pitch_mean_deg"], abs=0.05)
    assert [w["name"] for w in a["waypoints"]] == ["A", "B", "C", "D"]
    # Recorded on simulated time: receive times are /clock steps, not a latency.
    assert a["receive_clock"] == "simulated" and a["latency_median_ms"] is None
    assert a["chattering"] > 0 and a["path_error_rms_m"] < 0.3
    assert {Path(p).name for p in a["plots"]} == {"flight_attitude.png", "flight_path.png"}
    bad = cli("analyze", bag, "--until", "3")
    assert bad.returncode == 2 and "--until" in bad.stderr and "Traceback" not in bad.stderr
    both = cli("analyze", bag, bag, "--json")
    pair = json.loads(both.stdout)["bags"]
    assert both.returncode == 0 and len(pair) == 2 and pair[0]["roll_mean_deg"] == pair[1]["roll_mean_deg"]


@pytest.mark.flight
def test_analyze_html_writes_one_page_that_shows_every_plot_offline(recorded, tmp_path):
    import re

    import browser
    import matplotlib.image

    from quad_smc.plots.html_report import PLOTS
    _, bag = recorded
    page = tmp_path / "report" / "flight.html"
    out = cli("analyze", bag, "--html", page, "--json")
    assert out.returncode == 0, out.stderr
    assert str(page) in json.loads(out.stdout)["plots"]
    text = page.read_text()
    # Self-contained: nothing fetched from anywhere (each plot a data URI, the style inline).
    assert not re.findall(r'(?:src|href)="(?!data:)', text), re.findall(r'(?:src|href)="[^"]{0,60}', text)
    assert "roll_mean_deg" not in text and "mean roll error [deg]" in text and "waypoint D" in text
    chrome = browser.chromium()
    boxes = browser.image_boxes(chrome, page, 1100, tmp_path)
    assert [b["id"] for b in boxes] == [f"plot-{i}" for i in range(len(PLOTS))]
    assert all(b["decoded"] and b["height"] > 150 and b["width"] > 500 for b in boxes), boxes
    shot = browser.screenshot(chrome, page, 1100, int(max(b["top"] + b["height"] for b in boxes)) + 40, tmp_path)
    pixels = matplotlib.image.imread(shot)[:, :, :3]
    for b in boxes:
        region = pixels[int(b["top"]) + 2:int(b["top"] + b["height"]) - 2, int(b["left"]) + 2:
                        int(b["left"] + b["width"]) - 2]
        inked = (region.min(axis=2) < 0.85).mean()        # share of pixels that are not white or near it
        assert region.size and inked > 0.01 and region.std() > 0.05, (b, inked, region.std())
    bad = cli("analyze", bag, bag, "--html", page)
    assert bad.returncode == 2 and "one bag" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.flight
def test_replay_publishes_the_same_messages_in_order_with_the_same_stamps(recorded, tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    from sensor_msgs.msg import Imu
    _, bag = recorded
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conn = [c for c in reader.connections if c.topic == "/quad/imu/data"]
        expected = [(m.header.stamp.sec, m.header.stamp.nanosec) for m in
                    (reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conn))]
    domain = next_domain()
    with probe(domain) as p:
        got = []
        p.node.create_subscription(Imu, "/replayed/imu", lambda m: got.append((m.header.stamp.sec,
                                                                                m.header.stamp.nanosec)),
                                   QoSProfile(depth=20000, reliability=ReliabilityPolicy.RELIABLE))
        # The player starts once it sees the probe, and a second later: the probe's side of the match may
        # lag its own (it had, by 2.7 s, on a fresh clone).
        player = subprocess.Popen([sys.executable, "-m", "quad_smc.cli", "replay", str(bag), "--rate", "4",
                                   "--topics", "/quad/imu/data", "--remap", "/quad/imu/data:=/replayed/imu",
                                   "--wait-for-subscribers", "30", "--delay", "1"],
                                  env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            assert p.spin_until(lambda: player.poll() is not None, 120.0)
            p.spin_until(lambda: len(got) >= len(expected), 5.0)
        finally:
            if player.poll() is None:
                player.kill()
    assert player.returncode == 0, player.stdout.read()
    # Discovery may miss the very first messages; from the first one received on, every one in order.
    first = expected.index(got[0])
    assert got == expected[first:] and first < 50


@pytest.mark.graph
def test_recorder_sigterm_mid_flight_leaves_a_readable_bag_with_every_message(tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    bag = tmp_path / "bag"
    with graph(tmp_path) as g:
        standard_stack(g, trk={"mission": "hover"})
        g.start("recorder", node_cmd("recorder", params_file(tmp_path, "rec", {
            "output": str(bag), "use_sim_time": True, "topics": ["/quad/odom"]})))
        with probe(g.domain) as p:
            seen = []
            from nav_msgs.msg import Odometry
            p.node.create_subscription(Odometry, "/quad/odom", lambda m: seen.append(m.header.stamp.sec * 10**9 +
                                                                                       m.header.stamp.nanosec),
                                       QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
            assert p.arm("/quad/arm").success
            assert p.spin_until(lambda: seen and seen[-1] > 6e9, 120.0)
            codes = g.stop("recorder", sig=signal.SIGTERM)
            sent_before = [t for t in seen]
    assert codes["recorder"] == 0, g.log("recorder")
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        stamps = [reader.deserialize(raw, c.msgtype).header.stamp for c, _, raw in reader.messages()]
    recorded = [s.sec * 10**9 + s.nanosec for s in stamps]
    assert recorded == sorted(recorded) and len(recorded) > 400
    # Every message the recorder got before the signal is in the bag: no gap in the 100 Hz stream. The first
    # step's odometry may be there more than once: a lockstep start sends it again until it is acknowledged.
    steps = np.diff(recorded)
    again = int(np.argmax(steps != 0))
    assert np.all(steps[:again] == 0) and np.all(steps[again:] == 10_000_000), steps[:again + 5]
    assert recorded[-1] >= sent_before[-1] - 0.5e9


def start_driver(g, script: str, namespace: str = "/quad"):
    """One of this folder's stand-in drivers (``script``.py) in ``namespace``."""
    return g.start("driver", [sys.executable, str(Path(__file__).parent / f"{script}.py"), "--ros-args", "-r",
                              f"__ns:={namespace}"])


@pytest.mark.graph
def test_check_driver_names_the_broken_points_of_a_broken_driver(tmp_path):
    with graph(tmp_path) as g:
        start_driver(g, "broken_driver")
        out = cli("check-driver", "--seconds", "3", "--spin-motors", "--json", "--domain", g.domain, timeout=120)
    doc = json.loads(out.stdout)
    assert out.returncode == 1 and not doc["pass"]
    failed = {c["check"].split(":")[0] + ":" + c["check"].split(":")[1][:6] for c in doc["checks"] if not c["pass"]}
    names = " | ".join(c["check"] for c in doc["checks"] if not c["pass"])
    assert "imu/data: frame_id" in names and "imu/data: rate" in names and "command watchdog" in names, names
    assert "odom: rate" not in names and failed


@pytest.mark.graph
def test_check_driver_fits_a_real_platform_by_the_controllers_parameters_and_frame_options(tmp_path):
    """250 Hz IMU with the controller's imu_rate at 250, INFRARED ranges, prefixed frames, no motor telemetry:
    passes, saying what it could not verify."""
    import yaml
    gains = yaml.safe_load((Path(__file__).parents[1] / "config" / "controllers" / "large.yaml").read_text())
    next(iter(gains.values()))["ros__parameters"]["imu_rate"] = 250.0
    (tmp_path / "gains.yaml").write_text(yaml.safe_dump(gains))
    with graph(tmp_path) as g:
        start_driver(g, "platform_driver", "/quad1")
        out = cli("check-driver", "--namespace", "/quad1", "--seconds", "3", "--spin-motors", "--json",
                  "--gains", tmp_path / "gains.yaml", "--base-frame", "quad1/base_link", "--odom-frame",
                  "quad1/odom", "--range-frame", "quad1/range_link", "--domain", g.domain, timeout=120)
        at_500 = cli("check-driver", "--namespace", "/quad1", "--seconds", "2", "--json", "--base-frame",
                     "quad1/base_link", "--odom-frame", "quad1/odom", "--range-frame", "quad1/range_link",
                     "--domain", g.domain, timeout=120)
    doc = json.loads(out.stdout)
    assert out.returncode == 0 and doc["pass"], json.dumps([c for c in doc["checks"] if not c["pass"]])
    skipped = {c["check"].split(":")[0] for c in doc["checks"] if c.get("skipped")}
    assert skipped == {"motor_speeds", "command watchdog", "lifecycle transitions (optional)"}, doc["checks"]
    assert any("INFRARED" in c["measured"] for c in doc["checks"])
    # The same driver against the default controller (imu_rate 500): the IMU rate fails, nothing else.
    failed = [c["check"] for c in json.loads(at_500.stdout)["checks"] if not c["pass"]]
    assert at_500.returncode == 1 and failed == ["imu/data: rate 500 Hz +-5%"], failed


@pytest.mark.graph
def test_check_driver_drives_and_checks_a_managed_drivers_transitions_and_leaves_it_as_found(tmp_path):
    with graph(tmp_path) as g:
        start_driver(g, "managed_driver")
        out = cli("check-driver", "--seconds", "2", "--spin-motors", "--json", "--domain", g.domain, timeout=120)
        log = g.log("driver")
    doc = json.loads(out.stdout)
    assert out.returncode == 0 and doc["pass"], json.dumps([c for c in doc["checks"] if not c["pass"]])
    lifecycle = [c["check"].split(": ", 1)[1] for c in doc["checks"] if c["check"].startswith("lifecycle")]
    assert [c.split(" (")[0].split(",")[0] for c in lifecycle] == ["configure", "inactive", "activate", "deactivate"]
    deactivate = next(c for c in doc["checks"] if "deactivate" in c["check"])
    assert "spun at" in deactivate["measured"] and deactivate["measured"].endswith("last motor speed 0 rad/s")
    # Found unconfigured: cleaned up again at the end.
    assert re.findall(r"transition: (\w+)", log) == ["configure", "activate", "deactivate", "cleanup"], log


@pytest.mark.flight
def test_fly_on_an_external_managed_driver_configures_and_activates_it_and_deactivates_it_after(tmp_path):
    """A lifecycle driver (no physics: it stands on the ground) flown with `--mission none`: fly brings it up
    before arming, the flight arms and lands, and the motors go to zero by its deactivate at the end."""
    with graph(tmp_path) as g:
        start_driver(g, "managed_driver")
        out = cli("fly", "--plant", "external", "--mission", "none", "--duration", "8", "--json", "--domain",
                  g.domain, timeout=300)
        log = g.log("driver")
    s = json.loads(out.stdout)
    assert out.returncode == 0 and s["ok"] and s["landed"], s
    assert s["driver_lifecycle"] == {"node": "/quad/managed_driver",
                                     "transitions": ["configure", "activate", "deactivate"]}, s
    assert re.findall(r"transition: (\w+)", log) == ["configure", "activate", "deactivate"], log
    assert s["armed_at_s"] is not None and s["waypoints"] == [] and len(s["final_position_m"]) == 3


def hardware_commands() -> list[str]:
    """The `quad-smc` lines of docs/hardware.md's first code block, comments cut."""
    block = (Path(__file__).parents[1] / "docs" / "hardware.md").read_text().split("```sh\n", 1)[1].split("```")[0]
    return [line.split("  #")[0].strip() for line in block.splitlines() if line.startswith(".venv/bin/quad-smc")]


@pytest.mark.flight
def test_the_hardware_commands_run_as_written_with_the_simulator_as_the_driver(tmp_path):
    """docs/hardware.md's commands, the simulator started as a driver in their domain: both checks pass and
    the flight on the external plant hovers and ends on the ground."""
    import shlex

    import yaml
    commands = hardware_commands()
    assert [c.split()[1] for c in commands] == ["check-driver", "check-driver", "fly"], commands
    # In real time on a shared VM the host stops a virtual CPU now and then: the IMU stream here shows
    # gaps of up to ~80 ms, beyond the 50 ms default. A CI run with 0.15 s here ended in a failsafe,
    # disarmed. This flight tests the driver contract, not the failsafe (test_faults does): room up to half
    # the IMU-loss timeout, the one thing added to the documented command.
    gains = yaml.safe_load((Path(__file__).parents[1] / "config" / "controllers" / "large.yaml").read_text())
    next(iter(gains.values()))["ros__parameters"]["sensor_timeout"] = 0.5
    (tmp_path / "gains.yaml").write_text(yaml.safe_dump(gains))
    results = []
    with graph(tmp_path) as g:
        g.start("simulator", node_cmd("simulator", params_file(tmp_path, "sim", {"publish_clock": False,
                                                                                 "lockstep": False})))
        time.sleep(1.0)
        for command in commands:
            argv = [str(g.domain) if word == "42" else word for word in shlex.split(command)[1:]]
            if argv[0] == "fly":
                argv += ["--json", "--gains", str(tmp_path / "gains.yaml")]
            elif "--json" not in argv:
                argv.append("--json")
            results.append(cli(*argv, timeout=300))
    for out in results[:2]:
        doc = json.loads(out.stdout)
        assert out.returncode == 0 and doc["pass"], json.dumps([c for c in doc["checks"] if not c["pass"]])
    assert any(c["check"].startswith("command watchdog") and c["pass"] and not c.get("skipped")
               for c in json.loads(results[1].stdout)["checks"])
    s = json.loads(results[2].stdout)
    controller_log = (Path(s["logs"]) / "attitude_controller.log").read_text()[-2000:]
    assert results[2].returncode == 0 and s["ok"], (s, controller_log)
    assert s["rotors"] == "external" and abs(s["roll_mean_deg"]) <= 0.3 and s["domain_id"] == g.domain
    # The driver's clock sets the time: the stack armed on the system clock its stamps carry (use_sim_time off).
    assert abs(s["armed_at_s"] - s["armed_at_wall"]) < 1.0, s
    # The flight ends on the ground: landed by the controller before fly stopped it (the driver's watchdog
    # would otherwise have cut the motors in the air).
    assert s["landed"] and s["final_altitude_m"] <= 0.05 and s["stack"]["controller_reason"] == "landed", s


@pytest.mark.flight
def test_a_recorded_flight_replayed_into_a_fresh_controller(recorded, tmp_path):
    """Testing a controller on a recorded flight: the bag's /clock, sensors and setpoints go in, commands come out."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosbags.highlevel import AnyReader
    from sensor_msgs.msg import JointState
    summary, bag = recorded
    with AnyReader([bag]) as reader:
        bag_start_s = reader.start_time / 1e9
    offset = summary["armed_at_s"] + 3.0 - bag_start_s       # the recorded vehicle in the air, on its mission
    with graph(tmp_path) as g:
        g.start("attitude_controller", node_cmd("attitude_controller", Path(__file__).parents[1] / "config" /
                                                "controllers" / "large.yaml",
                                                params_file(tmp_path, "ctl", {"use_sim_time": True}),
                                                ns="/replay"))
        with probe(g.domain) as p:
            cmds = []
            p.node.create_subscription(JointState, "/replay/command/motor_speed", lambda m: cmds.append(m),
                                       QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
            player = subprocess.Popen(
                [sys.executable, "-m", "quad_smc.cli", "replay", str(bag), "--topics", "/clock", "/quad/imu/data",
                 "/quad/sonar/range", "/quad/setpoint", "--remap", "/quad/imu/data:=/replay/imu/data",
                 "/quad/sonar/range:=/replay/sonar/range", "/quad/setpoint:=/replay/setpoint",
                 "--start-offset", str(offset),
                 "--rate", "1"], env=ros_env(g.domain), stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
            try:
                # Arm once the replayed samples flow and the altitude estimate has caught up with them.
                assert p.spin_until(lambda: len(cmds) > 500, 60.0)
                assert p.arm("/replay/arm").success
                p.spin_until(lambda: len(cmds) > 3500, 60.0)
            finally:
                player.terminate()
                player.wait(timeout=10)
    flying = [m for m in cmds if max(m.velocity) > 0]
    assert len(flying) > 2000
    speeds = np.array([m.velocity for m in flying[-1000:]])
    assert np.all(np.isfinite(speeds)) and 400 < speeds.mean() < 600      # hover speeds of the large vehicle


@pytest.mark.unit
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_writer_storages_open_with_rosbags_alone(tmp_path, storage):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from quad_smc.bags.writer import BagWriter
    store = get_typestore(Stores.ROS2_JAZZY)
    Range = store.types["sensor_msgs/msg/Range"]
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    bag = BagWriter(tmp_path / "bag", storage)
    bag.add("/quad/sonar/range", "sensor_msgs/msg/Range")
    for i in range(10):
        msg = Range(header=Header(stamp=Time(sec=i, nanosec=0), frame_id="sonar_link"), radiation_type=0,
                    field_of_view=0.5, min_range=0.02, max_range=4.0, range=1.0 + i, variance=0.0)
        bag.write("/quad/sonar/range", i * 10**9, bytes(store.serialize_cdr(msg, "sensor_msgs/msg/Range")))
    bag.close()
    with AnyReader([tmp_path / "bag"], default_typestore=store) as reader:
        ranges = [reader.deserialize(raw, c.msgtype).range for c, _, raw in reader.messages()]
    assert ranges == [1.0 + i for i in range(10)]
    from quad_sim.config import ConfigError
    with pytest.raises(ConfigError, match="already exists"):
        BagWriter(tmp_path / "bag", storage)          # an existing bag is never overwritten


def _clock_bag(path, offset_ns, receive_clock=None):
    """/clock every 10 ms for 1 s, received ``offset_ns`` after the time it carries; with our writer's
    metadata when ``receive_clock`` is given, else as a plain rosbag2 bag (``ros2 bag record``)."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from quad_smc.bags.writer import BagWriter
    store = get_typestore(Stores.ROS2_JAZZY)
    Clock, Time = store.types["rosgraph_msgs/msg/Clock"], store.types["builtin_interfaces/msg/Time"]
    if receive_clock:
        bag = BagWriter(path, "mcap", receive_clock=receive_clock)
        bag.add("/clock", "rosgraph_msgs/msg/Clock")
        write, close = (lambda t, raw: bag.write("/clock", t, raw)), bag.close
    else:
        writer = Writer(path, version=9)
        writer.open()
        conn = writer.add_connection("/clock", "rosgraph_msgs/msg/Clock", typestore=store)
        write, close = (lambda t, raw: writer.write(conn, t, raw)), writer.close
    for i in range(100):
        t = i * 10_000_000
        write(t + offset_ns, bytes(store.serialize_cdr(Clock(clock=Time(sec=t // 10**9, nanosec=t % 10**9)),
                                                        "rosgraph_msgs/msg/Clock")))
    close()
    return path


@pytest.mark.unit
@pytest.mark.parametrize("written, offset_ns, expected", [
    ("simulated", 0, "simulated"), ("system", 1_765_000_000 * 10**9, "system"),
    ("system", 0, "system"),                      # the recorder's word beats the guess
    (None, 2_000_000, "simulated"),               # ros2 bag record --use-sim-time: a step behind
    (None, 1_765_000_000 * 10**9, "system")])
def test_a_bag_says_on_which_clock_it_was_received(tmp_path, written, offset_ns, expected):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from quad_smc.bags.flights import _custom_data, _receive_clock
    bag = _clock_bag(tmp_path / "bag", offset_ns, written)
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert _receive_clock(reader, _custom_data(bag)) == expected


@pytest.mark.unit
@pytest.mark.parametrize("receive_clock", ["system", "simulated"])
def test_analyze_gives_command_latency_only_on_system_receive_times(receive_clock):
    from quad_smc.bags.flights import FlightData, analyze
    t = np.arange(0.0, 10.0, 0.01)
    data = FlightData(odom_t=list(t), position=[(0.0, 0.0, 1.0)] * len(t), euler=[(0.0, 0.0, 0.0)] * len(t),
                      setpoint_t=[0.0], setpoint=[(0.0, 0.0, 0.0, 1.0)], setpoint_pos=[(0.0, 0.0, 1.0)],
                      command_t=list(t), command=[[500.0] * 4] * len(t), command_latency=[0.0012] * len(t),
                      receive_clock=receive_clock)
    out = analyze(data)
    assert out["receive_clock"] == receive_clock
    if receive_clock == "system":
        assert out["latency_median_ms"] == pytest.approx(1.2) and out["latency_p99_ms"] == pytest.approx(1.2)
    else:
        assert out["latency_median_ms"] is None and out["latency_p99_ms"] is None
