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


def test_colcon_build_installs_manifest_and_resource_marker(colcon_install):
    assert (colcon_install / "share" / "quad_smc" / "package.xml").is_file()
    assert (colcon_install / "share" / "ament_index" / "resource_index" / "packages" / "quad_smc").is_file()
    for name in ("large", "small"):
        assert (colcon_install / "share" / "quad_smc" / "config" / "vehicles" / f"{name}.yaml").is_file()
        assert (colcon_install / "share" / "quad_smc" / "config" / "controllers" / f"{name}.yaml").is_file()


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
