"""House rules that code review alone would miss: a ROS-free core, truth kept from the controller."""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Modules that form the flight stack's control path: they must not see the plant's truth.
CONTROL_PATH = ("controller", "laws", "mixer", "estimator", "filters", "gains")


def imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = "." * node.level + (node.module or "")
            names.add(base)
            names |= {f"{base}.{a.name}" for a in node.names}
    return names


def core_modules():
    for pkg in ("quad_sim", "quad_smc"):
        for path in sorted((ROOT / pkg).glob("*.py")):
            yield path


def test_core_never_imports_rclpy():
    offenders = [p.name for p in core_modules() if any(n.split(".")[0] == "rclpy" for n in imports(p))]
    assert not offenders, f"core modules importing rclpy: {offenders}"


def test_control_path_never_imports_the_plant_or_its_sensors():
    for name in CONTROL_PATH:
        names = imports(ROOT / "quad_smc" / f"{name}.py")
        bad = [n for n in names if n.startswith(("quad_sim.dynamics", "quad_sim.sensors"))]
        assert not bad, f"quad_smc/{name}.py imports the plant's truth: {bad}"
