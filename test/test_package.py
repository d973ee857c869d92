"""What a real Jazzy install and a reader of the repository rely on: package.xml declares every import,
the licence and citation are there, every relative link in the docs resolves, every docs table is whole."""
import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]

# Python module -> rosdep key, where the key is not the module's own name (a ROS package is: rclpy, std_msgs).
# Keys as rosdistro's rosdep/python.yaml has them; "-pip" keys where Debian and Ubuntu have no package.
MODULE_KEYS = {
    "numpy": "python3-numpy", "numba": "python3-numba", "yaml": "python3-yaml", "matplotlib": "python3-matplotlib",
    "rosbags": "python3-rosbags-pip",
    "lz4": "python3-rosbags-pip", "zstandard": "python3-rosbags-pip",      # rosbags' own dependencies
    "pytest": "python3-pytest", "hypothesis": "python3-hypothesis", "mcap": "mcap-ros2-support",
}
# The cluster extra (requirements-cluster.txt): imported only inside the functions that need it, so the
# package runs without; a ROS install's rosdep does not pull it in.
OPTIONAL = {"dask", "distributed", "cma", "pyarrow"}
OWN = {"quad_smc", "quad_sim", "build", *(p.stem for p in (ROOT / "test").glob("*.py")),
       *(p.stem for p in (ROOT / "scripts").glob("*.py"))}   # build: interfaces/


def imported_modules(paths) -> dict[str, str]:
    """Top-level third-party modules imported anywhere in ``paths`` (inside functions too) -> a file using it."""
    found = {}
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module else []
            for name in names:
                top = name.split(".")[0]
                if top not in sys.stdlib_module_names and top not in OWN:
                    found.setdefault(top, str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path))
    return found


def declared(kind: str) -> set[str]:
    return {e.text.strip() for e in ET.parse(ROOT / "package.xml").getroot() if e.tag in (kind, "depend")}


def missing_keys(modules: dict[str, str], keys: set[str]) -> list[str]:
    return [f"{file} imports {m}: add <{{kind}}>{MODULE_KEYS.get(m, m)}</{{kind}}> to package.xml"
            for m, file in sorted(modules.items()) if MODULE_KEYS.get(m, m) not in keys and m not in OPTIONAL]


def test_the_optional_extra_is_imported_only_where_it_is_used():
    sources = [*ROOT.glob("quad_smc/**/*.py"), *ROOT.glob("quad_sim/**/*.py")]
    used = set(imported_modules(sources)) & OPTIONAL
    assert used >= {"dask", "cma", "pyarrow"}, used              # the scan sees them (distributed: via dask)
    pinned = {line.split("==")[0] for line in (ROOT / "requirements-cluster.txt").read_text().splitlines()
              if line and not line.startswith("#")}
    assert OPTIONAL <= pinned, OPTIONAL - pinned
    for path in sources:
        for node in ast.parse(path.read_text()).body:          # module level: every import of the module
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not {n.split(".")[0] for n in names} & OPTIONAL, f"{path} imports {names} at module level"


def test_every_runtime_import_has_its_rosdep_key_in_package_xml():
    sources = [*ROOT.glob("quad_smc/**/*.py"), *ROOT.glob("quad_sim/**/*.py"), *ROOT.glob("launch/*.py")]
    modules = imported_modules(sources)
    assert {"rclpy", "numpy", "numba", "rosbags", "launch"} <= set(modules)     # the scan sees imports at all
    problems = missing_keys(modules, declared("exec_depend"))
    assert not problems, "\n".join(p.format(kind="exec_depend") for p in problems)


def test_every_test_import_has_its_key_as_a_test_or_runtime_dependency():
    modules = imported_modules(ROOT.glob("test/*.py"))
    problems = missing_keys(modules, declared("test_depend") | declared("exec_depend"))
    assert not problems, "\n".join(p.format(kind="test_depend") for p in problems)


def test_an_import_without_its_key_is_named(tmp_path):
    """The check itself: a module the package does not declare is reported with the line to add."""
    (tmp_path / "new.py").write_text("import numpy\n\n\ndef f():\n    import scipy.signal\n")
    found = imported_modules([tmp_path / "new.py"])
    assert set(found) == {"numpy", "scipy"}
    assert [p.format(kind="exec_depend") for p in missing_keys(found, declared("exec_depend"))] == [
        f"{tmp_path / 'new.py'} imports scipy: add <exec_depend>scipy</exec_depend> to package.xml"]


def test_licence_and_citation():
    licence = (ROOT / "LICENSE").read_text()
    assert "Apache License" in licence and "Version 2.0, January 2004" in licence
    assert ET.parse(ROOT / "package.xml").getroot().findtext("license") == "Apache-2.0"
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"].startswith("1.2") and cff["license"] == "Apache-2.0"
    assert {"message", "title", "authors", "type"} <= set(cff)
    paper = cff["preferred-citation"] if "preferred-citation" in cff else cff["references"][0]
    assert paper["doi"] == "10.1177/1729881417753554" and paper["type"] == "article"


# ------------------------------------------------------------------ the docs

DOCS = sorted([*ROOT.glob("*.md"), *ROOT.glob("docs/*.md")])
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def fenced_out(text: str) -> str:
    """The text without its code blocks: a shell line in a block is not a link."""
    return re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves_inside_the_repository(doc):
    bad = []
    for target in LINK.findall(fenced_out(doc.read_text())):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue                                         # http(s), mailto: not ours to check offline
        path = (doc.parent / target.split("#")[0]).resolve()
        if not path.is_relative_to(ROOT) or not path.exists():
            bad.append(target)
    assert not bad, f"{doc.relative_to(ROOT)}: links that do not resolve inside the repository: {bad}"
    # Paths written as code that point outside the checkout (the paper's notes are not shipped).
    assert "../shared" not in doc.read_text(), f"{doc.relative_to(ROOT)} names a file outside the repository"


def cells(row: str) -> list[str]:
    """A table row's cells: split on | outside code spans and not escaped."""
    out, cell, code, k = [], "", False, 0
    row = row.strip()
    while k < len(row):
        ch = row[k]
        if ch == "\\" and row[k + 1:k + 2] == "|":
            cell, k = cell + "|", k + 2
            continue
        if ch == "`":
            code = not code
        if ch == "|" and not code:
            out.append(cell.strip())
            cell = ""
        else:
            cell += ch
        k += 1
    out.append(cell.strip())
    return out[1:-1] if row.startswith("|") and row.endswith("|") else out[1:]


def tables(text: str):
    """Each markdown table as (first line number, rows of cells); a table is a run of lines starting with |."""
    lines, out, start = fenced_out(text).splitlines(), [], None
    for i, line in enumerate([*lines, ""]):
        if line.startswith("|") and start is None:
            start = i
        elif not line.startswith("|") and start is not None:
            out.append((start + 1, [cells(row) for row in lines[start:i]]))
            start = None
    return out


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_table_is_whole(doc):
    """A header, its separator, then rows of the header's width: a blank line inside a table cuts the rows
    after it off (they render as text), which shows here as a run without header and separator."""
    for line, rows in tables(doc.read_text()):
        where = f"{doc.relative_to(ROOT)}:{line}"
        assert len(rows) >= 2 and all(re.fullmatch(r":?-+:?", c) for c in rows[1]), \
            f"{where}: a table without header and separator line (a blank line inside a table?)"
        width = len(rows[0])
        wrong = [line + k for k, r in enumerate(rows) if len(r) != width]
        assert not wrong, f"{where}: rows at lines {wrong} have not the header's {width} cells"


