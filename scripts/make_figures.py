"""Regenerate every figure and table the README and docs/ show (`make figures`).

    .venv/bin/python scripts/make_figures.py              # everything, the recorded ROS flight included
    .venv/bin/python scripts/make_figures.py --offline    # only what needs no ROS graph (the studies, the stand)

Into docs/img/: the studies' figures and tables (`quad-smc compare ... --out docs/img`), the thrust-stand
fits (`quad-smc identify --plot`), a recorded waypoint flight's plots (`quad-smc analyze --plot`) and its
markers (`scripts/render_markers.py`). Then the tables quoted in README.md and docs/controllers.md are
rewritten from the studies' results, between their `<!-- figures: NAME -->` and `<!-- /figures -->` marks.
Each step is a command of the package, printed before it runs.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IMG = ROOT / "docs" / "img"
STUDIES = [("rotors", "large"), ("controllers", "large"), ("controllers", "small"), ("filter", "large"),
           ("gains", "large"), ("montecarlo", "large"), ("waypoints", "large")]
README_LABELS = {"pid": "`pid`", "smc": "`smc` (conventional)", "adaptive_smc": "`adaptive_smc`",
                 "smc_oc": "`smc_oc` (offset cancellation)"}
BOLD = {"smc", "smc_oc"}


def command(*args: str, capture: bool = False) -> str:
    print("+ " + " ".join(args), flush=True)
    out = subprocess.run(args, cwd=ROOT, check=True, text=True, stdout=subprocess.PIPE if capture else None)
    return out.stdout or ""


def quad_smc(*args: str, capture: bool = False) -> str:
    return command(sys.executable, "-m", "quad_smc.cli", *args, capture=capture)


def readme_table(rows: list[dict]) -> str:
    """The README's controller table from `compare controllers --json` rows (its rounding: 3 decimals, 4 for
    the altitude)."""
    lines = ["| controller (large quadrotor, nonidentical rotors, noise) | mean roll error [deg] | mean pitch error "
             "[deg] | mean altitude error [m] | stable |", "|---|---|---|---|---|"]
    for r in rows:
        roll, pitch = f"{r['roll_mean_deg']:+.3f}", f"{r['pitch_mean_deg']:+.3f}"
        if r["controller"] in BOLD:
            roll, pitch = f"**{roll}**", f"**{pitch}**"
        lines.append(f"| {README_LABELS[r['controller']]} | {roll} | {pitch} | {r['alt_mean_m']:+.4f} | "
                     f"{'yes' if r['stable'] else 'no'} |")
    return "\n".join(lines) + "\n"


def replace_block(path: Path, name: str, text: str) -> None:
    """Put ``text`` between ``<!-- figures: name -->`` and ``<!-- /figures -->`` in ``path``."""
    doc = path.read_text()
    pattern = re.compile(rf"(<!-- figures: {re.escape(name)} -->\n).*?(<!-- /figures -->)", re.S)
    if not pattern.search(doc):
        raise SystemExit(f"{path}: no '<!-- figures: {name} -->' ... '<!-- /figures -->' block")
    path.write_text(pattern.sub(lambda m: m.group(1) + text + m.group(2), doc))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--offline", action="store_true", help="skip the recorded ROS flight and its pictures")
    args = parser.parse_args()
    IMG.mkdir(parents=True, exist_ok=True)
    for study, vehicle in STUDIES:
        extra = ["--draws", "200"] if study == "montecarlo" else []
        quad_smc("compare", study, "--vehicle", vehicle, "--out", str(IMG), *extra)
    with tempfile.TemporaryDirectory() as tmp:
        stand, model = Path(tmp) / "stand.csv", Path(tmp) / "rotors.yaml"
        quad_smc("stand", "-o", str(stand))
        quad_smc("identify", str(stand), "-o", str(model), "--plot", str(IMG))
        if not args.offline:
            bag = Path(tmp) / "flight_bag"
            quad_smc("fly", "--mission", "waypoints", "--visualize", "--record", str(bag))
            quad_smc("analyze", str(bag), "--plot", str(IMG))
            command(sys.executable, "scripts/render_markers.py", str(bag), "-o", str(IMG / "visualization.png"),
                    "--at", "15.5")
    rows = json.loads(quad_smc("compare", "controllers", "--vehicle", "large", "--json", capture=True))["results"]
    replace_block(ROOT / "README.md", "controllers_large", readme_table(rows))
    for vehicle in ("large", "small"):
        replace_block(ROOT / "docs" / "controllers.md", f"controllers_{vehicle}",
                      (IMG / f"controllers_{vehicle}.md").read_text())
    print(f"figures and tables regenerated in {IMG.relative_to(ROOT)}/, README.md and docs/controllers.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
