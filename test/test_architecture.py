"""House rules that code review alone would miss: a ROS-free core, truth kept from the controller, thin nodes."""
import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
NODES = ROOT / "quad_smc" / "nodes"
# Modules that form the flight stack's control path: they must not see the plant's truth.
CONTROL_PATH = ("quad_smc/controller.py", "quad_smc/laws.py", "quad_smc/mixer.py", "quad_smc/estimator.py",
                "quad_smc/filters.py", "quad_smc/gains.py", "quad_smc/control_runtime.py",
                "quad_smc/nodes/attitude_controller.py")
TRUTH = ("quad_sim.dynamics", "quad_sim.sensors", "quad_sim.runtime")
MAX_NODE_LINES = 300


def imports(path: Path, package: str | None = None) -> set[str]:
    """Every module a file imports, anywhere in it, relative imports resolved (``quad_smc.nodes.x``) from
    ``package`` (default: where the file is)."""
    package = package or ".".join(path.relative_to(ROOT).parent.parts)
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([node.module] if node.module else []))
            else:
                base = node.module
            names.add(base)
            names |= {f"{base}.{a.name}" for a in node.names}
    return names


def node_modules(folder: Path = NODES) -> list[Path]:
    """Modules of the nodes folder that are nodes (a ``main``), not the helpers they share."""
    return [p for p in sorted(folder.glob("*.py"))
            if any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in ast.parse(p.read_text()).body)]


def cross_node_imports(folder: Path = NODES) -> list[str]:
    nodes = {f"quad_smc.nodes.{p.stem}" for p in node_modules(folder)}
    return [f"{p.name} imports {name}" for p in node_modules(folder)
            for name in sorted(imports(p, "quad_smc.nodes"))
            if any(name == n or name.startswith(n + ".") for n in nodes - {f"quad_smc.nodes.{p.stem}"})]


def test_core_never_imports_rclpy():
    core = [p for pkg in ("quad_sim", "quad_smc") for p in sorted((ROOT / pkg).glob("*.py"))]
    offenders = [p.name for p in core if any(n.split(".")[0] == "rclpy" for n in imports(p))]
    assert not offenders, f"core modules importing rclpy: {offenders}"


def test_control_path_never_imports_the_plant_or_its_sensors():
    for name in CONTROL_PATH:
        bad = [n for n in imports(ROOT / name) if n.startswith(TRUTH)]
        assert not bad, f"{name} imports the plant's truth: {bad}"


def test_node_files_stay_short():
    long = {p.name: n for p in sorted(NODES.glob("*.py")) if (n := len(p.read_text().splitlines())) >= MAX_NODE_LINES}
    assert not long, f"files under quad_smc/nodes/ of {MAX_NODE_LINES} lines or more: {long}"


def test_no_node_imports_another_nodes_module():
    assert node_modules()                        # the check sees the nodes
    assert not cross_node_imports()


def test_the_cross_node_check_catches_one(tmp_path):
    for p in NODES.glob("*.py"):
        (tmp_path / p.name).write_text(p.read_text())
    target = tmp_path / "attitude_controller.py"
    target.write_text(target.read_text().replace("from .hosting import own_executor\n",
                                                 "from .hosting import own_executor\nfrom .simulator import stamp\n"))
    assert cross_node_imports(tmp_path) == ["attitude_controller.py imports quad_smc.nodes.simulator",
                                            "attitude_controller.py imports quad_smc.nodes.simulator.stamp"]
