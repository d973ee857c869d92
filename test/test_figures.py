"""The figures and tables the README and docs show are what the commands give (`make figures` writes them)."""
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import make_figures  # noqa: E402


def block(path: Path, name: str) -> str:
    m = re.search(rf"<!-- figures: {name} -->\n(.*?)<!-- /figures -->", path.read_text(), re.S)
    assert m, f"{path}: no figures block {name}"
    return m.group(1)


def number(cell: str) -> float:
    return float(cell.strip().strip("*"))


def test_the_readme_controller_table_is_what_compare_prints_within_its_rounding():
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "compare", "controllers", "--json"],
                         capture_output=True, text=True, timeout=280, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    rows = {r["controller"]: r for r in json.loads(out.stdout)["results"]}
    table = [line.split("|")[1:-1] for line in block(ROOT / "README.md", "controllers_large").splitlines()[2:]]
    assert len(table) == 4
    labels = {v: k for k, v in make_figures.README_LABELS.items()}
    for label, roll, pitch, alt, stable in table:
        r = rows[labels[label.strip()]]
        assert number(roll) == pytest.approx(r["roll_mean_deg"], abs=0.0005 + 1e-9), label
        assert number(pitch) == pytest.approx(r["pitch_mean_deg"], abs=0.0005 + 1e-9), label
        assert number(alt) == pytest.approx(r["alt_mean_m"], abs=0.00005 + 1e-9), label
        assert (stable.strip() == "yes") == r["stable"]
    # The script writes exactly this table from these rows.
    assert make_figures.readme_table(list(rows.values())) == block(ROOT / "README.md", "controllers_large")


@pytest.mark.parametrize("vehicle", ["large", "small"])
def test_the_controller_tables_of_the_docs_are_what_compare_writes_now(vehicle, tmp_path):
    written = ROOT / "docs" / "img" / f"controllers_{vehicle}.md"
    assert block(ROOT / "docs" / "controllers.md", f"controllers_{vehicle}") == written.read_text()
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "compare", "controllers", "--vehicle", vehicle,
                          "--out", str(tmp_path)], capture_output=True, text=True, timeout=280, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / written.name).read_text() == written.read_text(), "run `make figures`"


@pytest.mark.parametrize("name", sorted(make_figures.PROSE))
def test_each_figure_in_the_prose_of_controllers_md_is_what_its_commands_give_now(name):
    assert block(ROOT / "docs" / "controllers.md", name).rstrip(" \t") == make_figures.PROSE[name](), \
        "run `make figures`"


def test_every_figures_block_of_controllers_md_is_one_the_script_writes():
    names = set(re.findall(r"<!-- figures: (\w+) -->", (ROOT / "docs" / "controllers.md").read_text()))
    assert names == set(make_figures.PROSE) | {"controllers_large", "controllers_small"}


def test_every_picture_the_docs_show_is_one_the_script_writes():
    shown = set()
    for doc in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]:
        shown |= set(re.findall(r"\]\((?:docs/)?img/([\w.]+\.png)\)", doc.read_text()))
    written = {f"{study}_{vehicle}.png" for study, vehicle in make_figures.STUDIES}
    written |= {"identification_thrust.png", "identification_power.png", "flight_path.png", "flight_attitude.png",
                "visualization.png"}
    assert shown and shown <= written, shown - written
