"""House rules that code review alone would miss: one room per concern, a ROS-free core, truth kept from the
controller, no import circle, thin nodes. docs/architecture.md draws the same map."""
import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "quad_smc"
NODES = PACKAGE / "nodes"
# What each folder of quad_smc may import of the others: the core at the bottom, the command line on top.
MAY_IMPORT = {
    "rotors": set(),
    "control": {"rotors"},
    "mission": {"control"},
    "stack": {"control", "mission", "rotors"},
    "offline": {"control", "mission", "rotors", "stack"},
    "bags": {"offline"},
    "plots": {"offline", "bags"},
    "ros": {"control", "mission", "rotors", "stack", "offline"},
    "nodes": {"control", "mission", "rotors", "stack", "offline", "bags", "plots", "ros"},
    "cli": {"control", "mission", "rotors", "stack", "offline", "bags", "plots", "ros", "nodes"},
}
ROS_FOLDERS = ("ros", "nodes")                 # the only folders that may import rclpy
ROOT_FILES = {"__init__.py", "__main__.py"}     # all that stands directly in quad_smc/
# The flight stack's control path: it must not see the plant's truth, nor lean on the offline tools.
CONTROL_PATH = sorted((PACKAGE / "control").glob("*.py")) + [NODES / "attitude_controller.py"]
TRUTH = ("quad_sim.dynamics", "quad_sim.sensors", "quad_sim.runtime", "quad_smc.offline")
MAX_NODE_LINES = 300


def imports(path: Path, package: str | None = None) -> set[str]:
    """Every module a file imports, anywhere in it, relative imports resolved (``quad_smc.nodes.x``) from
    ``package`` (default: where the file is). ``from . import x`` gives ``pkg.x``, not the package itself."""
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
            if node.module:
                names.add(base)
            names |= {f"{base}.{a.name}" for a in node.names}
    return names


def product_files() -> list[Path]:
    return sorted(p for pkg in ("quad_sim", "quad_smc") for p in (ROOT / pkg).rglob("*.py"))


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def folder_of(path: Path) -> str:
    """The folder of quad_smc a file stands in ("" for quad_smc/ itself)."""
    parts = path.relative_to(PACKAGE).parts
    return parts[0] if len(parts) > 1 else ""


def import_graph() -> dict[str, set[str]]:
    """Module -> the product modules it imports (a name imported from a module counts as that module)."""
    modules = {module_name(p): p for p in product_files()}
    graph = {}
    for name, path in modules.items():
        targets = set()
        for imported in imports(path):
            parts = imported.split(".")
            for n in range(len(parts), 0, -1):
                if ".".join(parts[:n]) in modules:
                    targets.add(".".join(parts[:n]))
                    break
        graph[name] = targets - {name}
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected groups of more than one module (Tarjan), each sorted."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                found.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def node_modules(folder: Path = NODES) -> list[Path]:
    """Modules of the nodes folder that are nodes (a ``main``)."""
    return [p for p in sorted(folder.glob("*.py"))
            if any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in ast.parse(p.read_text()).body)]


def cross_node_imports(folder: Path = NODES) -> list[str]:
    nodes = {f"quad_smc.nodes.{p.stem}" for p in node_modules(folder)}
    return [f"{p.name} imports {name}" for p in node_modules(folder)
            for name in sorted(imports(p, "quad_smc.nodes"))
            if any(name == n or name.startswith(n + ".") for n in nodes - {f"quad_smc.nodes.{p.stem}"})]


def test_quad_smc_holds_only_its_face_and_the_folders_of_the_map():
    loose = {p.name for p in PACKAGE.glob("*.py")} - ROOT_FILES
    assert not loose, f"modules directly in quad_smc/ (each belongs in a folder of the map): {sorted(loose)}"
    folders = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert folders == set(MAY_IMPORT), f"folders not in the map, or the map's not on disk: {folders ^ set(MAY_IMPORT)}"


def test_each_folder_imports_only_what_the_map_allows():
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        here = folder_of(path)
        if not here:
            continue
        used = {n.split(".")[1] for n in imports(path) if n.startswith("quad_smc.") and len(n.split(".")) > 1}
        bad += [f"{path.relative_to(ROOT)} imports quad_smc.{f}" for f in sorted(used - MAY_IMPORT[here] - {here})]
    assert not bad, bad


def test_rclpy_only_under_the_ros_folders():
    offenders = [str(p.relative_to(ROOT)) for p in product_files()
                 if not (p.is_relative_to(PACKAGE) and folder_of(p) in ROS_FOLDERS)
                 and any(n.split(".")[0] == "rclpy" for n in imports(p))]
    assert not offenders, f"modules outside {ROS_FOLDERS} importing rclpy: {offenders}"


def test_control_path_never_imports_the_plant_or_the_offline_tools():
    assert len(CONTROL_PATH) > 5                  # the check sees the control folder
    for path in CONTROL_PATH:
        bad = [n for n in imports(path) if n.startswith(TRUTH)]
        assert not bad, f"{path.relative_to(ROOT)} imports the plant's truth or the offline tools: {bad}"


def test_no_import_circle_between_files():
    graph = import_graph()
    assert "quad_smc.control.runtime" in graph["quad_smc.offline.simulation"]    # the graph sees relative imports
    assert not circles(graph)


def test_the_circle_check_catches_one():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert circles(graph) == [["a", "b", "c"]]


def test_no_private_name_is_imported_across_folders():
    def room(module: str) -> str:
        return ".".join(module.split(".")[:2]) if module.startswith("quad_smc.") else module.split(".")[0]
    bad = []
    for path in product_files():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith(("quad_s",))):
                source = imports_of_node(path, node)
                private = [a.name for a in node.names if a.name.startswith("_") and not a.name.startswith("__")]
                if private and room(source) != room(module_name(path)):
                    bad.append(f"{path.relative_to(ROOT)} takes {private} from {source}")
    assert not bad, bad


def imports_of_node(path: Path, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module
    package = ".".join(path.relative_to(ROOT).parent.parts).split(".")
    return ".".join(package[:len(package) - node.level + 1] + ([node.module] if node.module else []))


def test_the_nodes_folder_holds_only_nodes():
    files = {p.name for p in NODES.glob("*.py")} - {"__init__.py"}
    assert files == {p.name for p in node_modules()}, \
        f"files under quad_smc/nodes/ without a node's main: {sorted(files - {p.name for p in node_modules()})}"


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
    own = "from ..ros.executors import own_executor\n"
    target.write_text(target.read_text().replace(own, own + "from .simulator import stamp\n"))
    assert cross_node_imports(tmp_path) == ["attitude_controller.py imports quad_smc.nodes.simulator",
                                            "attitude_controller.py imports quad_smc.nodes.simulator.stamp"]
