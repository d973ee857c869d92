"""Bad input on every subcommand: one line on stderr naming the option or file, exit 2, nothing written.

Each case runs the real entry point in a fresh interpreter, in a folder holding only the fixtures below;
after it the folder holds exactly those fixtures again.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit
ROOT = Path(__file__).resolve().parents[1]

# (arguments, what the one line must contain)
CASES = [
    # files that are not UTF-8 text
    ("identify bin.csv -o out.yaml", "bin.csv:1: not UTF-8 text"),
    ("vehicle bin.yaml", "bin.yaml:1: not UTF-8 text"),
    ("simulate --gains bin.yaml", "bin.yaml:1: not UTF-8 text"),
    ("simulate --truth bin.yaml", "bin.yaml:1: not UTF-8 text"),
    ("simulate --model bin.csv", "bin.csv:1: not UTF-8 text"),
    ("compare rotors --vehicle bin.yaml", "bin.yaml:1: not UTF-8 text"),
    ("check-driver --gains bin.yaml", "bin.yaml:1: not UTF-8 text"),
    ("fly --gains bin.yaml", "bin.yaml:1: not UTF-8 text"),
    ("fly --truth bin.yaml", "bin.yaml:1: not UTF-8 text"),
    ("fly --vehicle bin.yaml", "bin.yaml:1: not UTF-8 text"),
    ("tune -o t.yaml --gains bin.yaml", "bin.yaml:1: not UTF-8 text"),
    # a seed numpy would refuse, checked as the simulator node checks it
    ("simulate --seed -1", "argument --seed: expected 0 to 2147483647, got -1"),
    ("compare rotors --seed -1", "argument --seed: expected 0 to 2147483647"),
    ("stand -o s.csv --seed -1", "argument --seed: expected 0 to 2147483647"),
    ("sweep --out sw --seed -1", "argument --seed"),
    ("fly --seed 2147483648", "argument --seed"),
    ("simulate --seed x", "argument --seed: expected an integer, got 'x'"),
    # outputs that cannot be written where they are asked for
    ("identify stand.csv -o out.yaml --plot afile", "argument --plot: afile exists and is not a folder"),
    ("sweep --out afile", "argument --out: afile exists and is not a folder"),
    ("compare rotors --out afile", "argument --out: afile exists and is not a folder"),
    ("analyze nobag --plot afile", "argument --plot: afile exists and is not a folder"),
    ("analyze nobag --html adir", "argument --html: adir is a folder"),
    ("simulate --timeseries adir", "argument --timeseries: adir is a folder"),
    ("compare rotors --timeseries afile/x.csv", "afile is a file, not a folder"),
    ("stand -o adir", "argument -o/--output: adir is a folder"),
    ("tune -o afile/x.yaml", "afile is a file, not a folder"),
    ("identify stand.csv -o afile/x.yaml", "afile is a file, not a folder"),
    ("fly --record afile", "argument --record: afile already exists"),
    # names rclpy would refuse
    ("arm --namespace 'bad ns'", "argument --namespace: expected a ROS namespace"),
    ("land --namespace /quad//x", "argument --namespace: expected a ROS namespace"),
    ("check-driver --namespace 'bad ns'", "argument --namespace: expected a ROS namespace"),
    ("fly --namespace 'bad ns'", "argument --namespace: expected a ROS namespace"),
    ("fly --namespace /9quad", "argument --namespace: expected a ROS namespace"),
    ("analyze nobag --namespace quad", "argument --namespace: expected a ROS namespace"),
    # values out of their range, or nonsense
    ("check-driver --seconds -1", "argument --seconds: expected 1 to 3600 s, got -1"),
    ("arm --timeout -1", "argument --timeout: expected more than 0 to 86400 s, got -1"),
    ("estop --domain 233", "argument --domain: expected 0 to 232, got 233"),
    ("disarm --timeout 0", "argument --timeout"),
    ("fly --domain -1", "argument --domain"),
    ("fly --duration 7", "argument --duration: expected 8 to 3600 s"),
    ("fly --arm-at -1", "argument --arm-at"),
    ("fly --plant external --arm-at 1", "--arm-at: with --plant external the driver's clock is the wall clock"),
    ("fly --fault 'wobble start=1'", "fault 'wobble start=1': unknown kind 'wobble'"),
    ("fly --plant external --fault 'dropout start=1 sensor=imu'", "--fault: the simulator takes faults"),
    ("fly --real-time --timeseries t.csv", "--timeseries: needs the simulator in lockstep"),
    ("fly --param simulator:lockstep=false --timeseries t.csv", "--timeseries: needs the simulator in lockstep"),
    ("simulate --arm-at 5000", "argument --arm-at: expected 0 to 3600 s"),
    ("simulate --duration nan", "argument --duration: expected a finite number"),
    ("simulate --land-at 40", "--land-at: expected a time after 0 s and before the end (30 s), got 40"),
    ("simulate --land-at -2", "argument --land-at"),
    ("compare montecarlo --draws 0", "argument --draws: expected 1 to 100000, got 0"),
    ("compare rotors --spread 80", "argument --spread: expected 0 to 50"),
    ("replay nobag --rate 0", "argument --rate: expected more than 0 to 1000"),
    ("replay nobag", "nobag: no such bag"),
    ("identify stand.csv -o out.yaml --efficiency 2", "argument --efficiency: expected 0.05 to 1, got 2"),
    ("identify stand.csv -o out.yaml --vehicle nothere", "no vehicle named 'nothere'"),
    ("identify adir -o out.yaml", "adir: cannot read file"),
    ("identify missing.csv -o out.yaml", "missing.csv: cannot read file"),
    ("analyze adir", "adir: not a readable rosbag2 bag"),
    ("bag recover nothere", "nothere"),
    ("sweep --out sw --axis bogus=1", "--axis 'bogus=1'"),
    ("sweep --out sw --seeds 0", "argument --seeds: expected 1 to 100000"),
    ("tune -o t.yaml --population 1", "argument --population: expected 2 to 1000"),
    ("vehicle nothere", "no vehicle named 'nothere'"),
    ("simulate --param bogus", "--param 'bogus': expected NODE:NAME=VALUE"),
    ("simulate --fault 'wobble start=1'", "unknown kind 'wobble'"),
    ("fly --param attitude_controller:max_tilt_deg=500", "max_tilt_deg"),
    ("simulate --controller nope", "argument --controller: invalid choice: 'nope'"),
    ("nosuchcommand", "invalid choice: 'nosuchcommand'"),
    ("takeoff 0", "argument HEIGHT: expected 0.01 to 10000 m, got 0"),
    ("goto 1 0 1 --frame base_link", "argument --frame: invalid choice: 'base_link'"),
    ("goto 1 0", "the following arguments are required: Z"),
    ("land --descent-speed 30", "argument --descent-speed: expected 0 to 20 m/s, got 30"),
    ("follow nothere.yaml", "nothere.yaml: no such file"),
    ("follow path.yaml", "path.yaml:4: pose 2: unknown key 'z2' (known: id, x, y, z)"),
    ("follow bin.yaml", "bin.yaml:1: not UTF-8 text"),
    ("simulate --fleet nothere", "no fleet named 'nothere' (shipped: four, pair"),
    ("simulate --fleet fleet.yaml", "fleet.yaml:5: vehicle 2: parameter 'controller': expected one of"),
    ("simulate --fleet bin.yaml", "bin.yaml:1: not UTF-8 text"),
    ("simulate --fleet pair --rotors identical", "--fleet: the fleet file gives each vehicle its own; drop --rotors"),
    ("fly --fleet nothere", "no fleet named 'nothere' (shipped: four, pair"),
    ("fly --fleet pair --seed 3", "--fleet: the fleet file gives each vehicle its own; drop --seed"),
    ("fly --fleet cross.yaml", "cross.yaml: missions would cross: a takeoff->A and b takeoff->hover come within"),
    ("fly --fleet pair --plant external", "--fleet: a fleet flies in the fleet's simulator (plant sim)"),
]


@pytest.fixture(scope="module")
def fixtures(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("bad_input")
    (folder / "bin.csv").write_bytes(b"\xb8\x00\x93PNG\r\n" + bytes(range(256)))
    (folder / "bin.yaml").write_bytes(b"\xff\xfe\x00bad")
    (folder / "afile").write_text("a file where a folder is expected\n")
    (folder / "path.yaml").write_text("poses:\n  - {id: A, x: 1, y: 0, z: 1}\n  - {id: B, x: 1, y: 1,\n     z2: 1}\n")
    (folder / "fleet.yaml").write_text("fleet:\n  vehicles:\n    - {name: a, vehicle: large}\n"
                                       "    - name: b\n      controller: lqr\n      vehicle: small\n")
    (folder / "cross.yaml").write_text("fleet:\n  vehicles:\n    - {name: a, vehicle: large}\n    - {name: b, "
                                       "vehicle: large, start: [0.75, -0.75, 0], mission: hover, hover: [0, 1.5, 1]}\n")
    (folder / "adir").mkdir()
    (folder / "stand.csv").write_text("rotor,speed_rad_s,thrust_n,power_w\n" +
                                      "".join(f"{r},{w},{1.5e-5 * w * w},{2.5e-7 * w ** 3}\n"
                                              for r in range(1, 5) for w in range(300, 800, 50)))
    return folder


def listing(folder: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None) for p in folder.rglob("*")}


@pytest.mark.parametrize("command,needle", CASES, ids=[c for c, _ in CASES])
def test_bad_input_is_one_line_exit_2_and_nothing_written(fixtures, command, needle):
    import shlex
    before = listing(fixtures)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "ROS_DOMAIN_ID": "231", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", *shlex.split(command)], cwd=fixtures, env=env,
                         capture_output=True, text=True, timeout=120)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2, (out.returncode, out.stdout, out.stderr)
    assert "Traceback" not in out.stderr and len(lines) == 1, out.stderr
    assert needle in lines[0] and lines[0].startswith("quad-smc"), lines[0]
    assert out.stdout == ""
    assert listing(fixtures) == before, "something was written"


def test_every_subcommand_has_a_bad_input_case():
    from quad_smc.cli import build_parser
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    covered = {shlex_first(c) for c, _ in CASES}
    assert set(sub.choices) <= covered, set(sub.choices) - covered


def shlex_first(command: str) -> str:
    return command.split()[0]
