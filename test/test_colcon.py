"""The package builds with colcon as on a ROS 2 install, and resolves like `ros2 run` does."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_ITEMS = ("package.xml", "setup.py", "setup.cfg", "resource", "config", "quad_sim", "quad_smc", "launch")


def build_workspace(tmp: Path) -> Path:
    src = tmp / "src" / "quad_smc"
    src.mkdir(parents=True)
    for item in PACKAGE_ITEMS:
        path = ROOT / item
        if path.is_dir():
            shutil.copytree(path, src / item, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
        elif path.exists():
            shutil.copy2(path, src / item)
    proc = subprocess.run([sys.executable, "-m", "colcon", "build", "--base-paths", "src"], cwd=tmp,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return tmp / "install" / "quad_smc"


@pytest.fixture(scope="session")
def colcon_install(tmp_path_factory):
    return build_workspace(tmp_path_factory.mktemp("colcon_ws"))


def ros2_run_env(prefix: Path) -> dict:
    """The environment `source install/setup.bash` would give, enough for `ros2 run`."""
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = f"{prefix}{os.pathsep}{env.get('AMENT_PREFIX_PATH', '')}".rstrip(os.pathsep)
    site = prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    env["PYTHONPATH"] = f"{site}{os.pathsep}{env.get('PYTHONPATH', '')}".rstrip(os.pathsep)
    return env


def resolve_executable(env: dict, executable: str) -> Path:
    """What `ros2 run quad_smc <executable>` does: package prefix from the ament index, then lib/<pkg>."""
    code = ("import sys; from ament_index_python.packages import get_package_prefix; "
            "print(get_package_prefix('quad_smc'))")
    prefix = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    path = Path(prefix.stdout.strip()) / "lib" / "quad_smc" / executable
    assert path.is_file() and os.access(path, os.X_OK), f"{path} is not an executable"
    return path


@pytest.mark.unit
def test_colcon_build_installs_manifest_and_resource_marker(colcon_install):
    assert (colcon_install / "share" / "quad_smc" / "package.xml").is_file()
    assert (colcon_install / "share" / "ament_index" / "resource_index" / "packages" / "quad_smc").is_file()
    for name in ("large", "small", "micro", "heavy"):
        assert (colcon_install / "share" / "quad_smc" / "config" / "vehicles" / f"{name}.yaml").is_file()
    for name in ("large", "small", "default"):
        assert (colcon_install / "share" / "quad_smc" / "config" / "controllers" / f"{name}.yaml").is_file()


@pytest.mark.unit
def test_installed_cli_resolves_and_finds_its_config_through_the_ament_index(colcon_install):
    env = ros2_run_env(colcon_install)
    exe = resolve_executable(env, "quad-smc")
    code = "from quad_sim.vehicle import load_vehicle; print(load_vehicle('large').source)"
    where = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                           cwd=colcon_install)
    assert where.stdout.strip().startswith(str(colcon_install / "share" / "quad_smc" / "config"))
    out = subprocess.run([sys.executable, str(exe), "compare", "--help"], env=env, capture_output=True,
                         text=True, timeout=60, cwd=colcon_install)
    assert out.returncode == 0 and "montecarlo" in out.stdout


@pytest.mark.parametrize("executable,params", [
    ("simulator", "simulator.yaml"),
    ("test_stand", "simulator.yaml"),         # any file: the node takes the parameters meant for it only
    ("attitude_controller", "controllers/large.yaml"),
    ("position_tracker", "tracker.yaml"),
    ("param_identifier", "tracker.yaml"),     # any file: the node takes the parameters meant for it only
    ("visualizer", "tracker.yaml"),
    ("recorder", "tracker.yaml"),
    ("stack", "controllers/large.yaml"),      # the container, hosting the controller
])
@pytest.mark.graph
def test_ros2_run_resolves_each_node_which_starts_with_a_params_file_and_stops_on_sigint(
        colcon_install, tmp_path, executable, params):
    import signal
    import time

    from ros_harness import next_domain
    env = ros2_run_env(colcon_install)
    env.update(ROS_DOMAIN_ID=str(next_domain()), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    exe = resolve_executable(env, executable)
    params_file = colcon_install / "share" / "quad_smc" / "config" / params
    log = tmp_path / "node.log"
    with open(log, "w") as out:
        hosted = ["attitude_controller"] if executable == "stack" else []
        proc = subprocess.Popen([str(exe), *hosted, "--ros-args", "-r", "__ns:=/quad", "--params-file",
                                 str(params_file)], env=env, stdout=out, stderr=subprocess.STDOUT, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 60
        while "[INFO]" not in log.read_text() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert proc.poll() is None, log.read_text()
        assert f"[quad.{hosted[0] if hosted else executable}]" in log.read_text()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0, log.read_text()
        assert "Traceback" not in log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.unit
def test_launch_file_is_installed_and_starts_the_shipped_executables(colcon_install):
    import launch_stub
    path = colcon_install / "share" / "quad_smc" / "launch" / "flight.launch.py"
    # launch itself is not on PyPI: the file runs on stand-ins that record the nodes it asks for
    assert {node["executable"] for node in launch_stub.nodes(path)} == {"stack"}      # one process with the sim
    executables = {node["executable"] for node in launch_stub.nodes(path, processes="separate")}
    assert executables == {"simulator", "attitude_controller", "position_tracker"}
    lib = colcon_install / "lib" / "quad_smc"
    assert all((lib / name).is_file() for name in executables | {"test_stand", "recorder", "stack"})
