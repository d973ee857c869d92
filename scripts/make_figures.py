"""Regenerate every figure and table the README and docs/ show (`make figures`).

    .venv/bin/python scripts/make_figures.py              # everything, the recorded ROS flight included
    .venv/bin/python scripts/make_figures.py --offline    # only what needs no ROS graph (the studies, the stand)

Into docs/img/: the studies' figures and tables (`quad-smc compare ... --out docs/img`), the thrust-stand
fits (`quad-smc identify --plot`), a recorded waypoint flight's plots (`quad-smc analyze --plot`) and its
markers (`scripts/render_markers.py`). Then the tables quoted in README.md and docs/controllers.md, and the
figures docs/controllers.md quotes in its prose, are rewritten from the commands' results, between their
`<!-- figures: NAME -->` and `<!-- /figures -->` marks.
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


def pct(share: float) -> str:
    return f"{100 * share:.1f} %".replace(".0 %", " %")


def by(rows: list[dict], key: str) -> dict[str, dict]:
    return {r[key]: r for r in rows}


# The figures docs/controllers.md quotes in its prose: each block a sentence or two written from the --json of
# the commands PROSE names, so that they are rewritten with the tables and tested against the commands.


def prose_vehicle_large(report: dict) -> str:
    speeds = report["rotor_sets"]["nonidentical"]["hover_speed_rad_s"]
    roll = report["authority_at_hover"]["roll"]
    off = report["offsets"]["nonidentical"]
    return (f"For `large` (`quad-smc vehicle large`): hover {min(speeds):.1f}-{max(speeds):.1f} rad/s on the\n"
            f"nonidentical set, thrust-to-weight {report['rotor_sets']['nonidentical']['thrust_to_weight']:.2f}, "
            f"roll authority\n"
            f"{roll['torque_nm']:.2f} N m ({roll['acceleration_rad_s2']:.0f} rad/s^2), `smc` "
            f"{off['smc']['roll_mean_deg']:+.2f} / {off['smc']['pitch_mean_deg']:+.2f} deg against\n`smc_oc` "
            f"{off['smc_oc']['roll_mean_deg']:+.3f} / {off['smc_oc']['pitch_mean_deg']:+.3f} deg.\n")


def prose_vehicles_micro_heavy(micro: list[dict], heavy: list[dict]) -> str:
    m, h = by(micro, "controller"), by(heavy, "controller")

    def pair(r, digits):
        return f"{r['roll_mean_deg']:.{digits}f} / {r['pitch_mean_deg']:.{digits}f} deg"
    stable = all(r["stable"] for r in micro + heavy)
    return (f"`quad-smc compare controllers --vehicle micro` (and `heavy`): `smc_oc` settles\nto "
            f"{pair(m['smc_oc'], 3)} (heavy: {pair(h['smc_oc'], 3)}), `smc` keeps its offset\n(micro: "
            f"{m['smc']['roll_mean_deg']:.2f} / {m['smc']['pitch_mean_deg']:.1f} deg, heavy: "
            f"{h['smc']['roll_mean_deg']:.2f} / {h['smc']['pitch_mean_deg']:.1f} deg), "
            f"{'every controller stable' if stable else 'NOT every controller stable'}.\n")


def prose_montecarlo_micro(rows: list[dict]) -> str:
    r = by(rows, "controller")
    return (f"`quad-smc compare montecarlo --vehicle micro --draws 200`: `smc_oc` keeps the tilt\nwithin the "
            f"stability bound in {pct(r['smc_oc']['stable_share'])} of the draws "
            f"({pct(r['smc_oc']['share_within_0_1_deg'])} settle within 0.1 deg of level), `pid` in "
            f"{pct(r['pid']['stable_share'])}.\n")


def prose_montecarlo_large(rows: list[dict]) -> str:
    r = by(rows, "controller")
    oc, smc = r["smc_oc"], r["smc"]
    return (f"`montecarlo --draws 200` (large; each `k_i`, `alpha_i` uniform within +-5 %):\n`smc_oc` keeps "
            f"max(|mean roll|, |mean pitch|) below 0.1 deg in {pct(oc['share_within_0_1_deg'])} of the\n"
            f"draws (worst {oc['abs_offset_max_deg']:.3f} deg); `smc` in "
            f"{'none' if smc['share_within_0_1_deg'] == 0 else pct(smc['share_within_0_1_deg'])} (median "
            f"{smc['abs_offset_median_deg']:.1f} deg, worst {smc['abs_offset_max_deg']:.1f} deg).\n")


def prose_rotors_gains_large(rotors: list[dict], gains: list[dict]) -> str:
    r = by(rotors, "rotors")
    beyond = max((g for g in gains if g["gain"] == "C"), key=lambda g: g["factor"])
    return (f"`rotors` (Fig. 10): `smc` {r['identical']['roll_mean_deg']:.3f} deg with identical rotors, "
            f"{r['nonidentical']['roll_mean_deg']:.2f} deg with\nthe nonidentical set. `gains` (Fig. 9): a small "
            f"`lambda` is slow and rings,\n`M` changes the approach, `C = 0` leaves the offset and a `C` beyond the "
            f"Routh\nlimit oscillates; the integral clamp bounds that oscillation to a limit cycle\n(about "
            f"{beyond['roll_rms_deg']:.1f} deg RMS) instead of a divergence.\n")


def prose_filter_large(rows: list[dict]) -> str:
    r = by(rows, "case")
    raw, filtered = r["smc, without low-pass filter"], r["smc, with low-pass filter"]
    return (f"  The second-order filter at 0.05 x the IMU rate (25 Hz) halves the\n  fluctuation of what the "
            f"controller reads and cuts the\n  "
            f"command chattering about {raw['chattering'] / filtered['chattering']:.0f}x ({raw['chattering']:.1f} to "
            f"{filtered['chattering']:.2f} rad/s per step).\n")


def results(*args: str) -> list[dict]:
    """The ``results`` rows of a ``quad-smc ... --json`` command."""
    return json.loads(quad_smc(*args, capture=True))["results"]


# Each prose block of docs/controllers.md and how to write it from its commands' results now.
PROSE = {
    "vehicle_large": lambda: prose_vehicle_large(json.loads(quad_smc("vehicle", "large", "--json", capture=True))),
    "vehicles_micro_heavy": lambda: prose_vehicles_micro_heavy(
        results("compare", "controllers", "--vehicle", "micro", "--json"),
        results("compare", "controllers", "--vehicle", "heavy", "--json")),
    "montecarlo_micro": lambda: prose_montecarlo_micro(
        results("compare", "montecarlo", "--vehicle", "micro", "--draws", "200", "--json")),
    "montecarlo_large": lambda: prose_montecarlo_large(
        results("compare", "montecarlo", "--vehicle", "large", "--draws", "200", "--json")),
    "rotors_gains_large": lambda: prose_rotors_gains_large(
        results("compare", "rotors", "--vehicle", "large", "--json"),
        results("compare", "gains", "--vehicle", "large", "--json")),
    "filter_large": lambda: prose_filter_large(results("compare", "filter", "--vehicle", "large", "--json")),
}


def replace_block(path: Path, name: str, text: str) -> None:
    """Put ``text`` between ``<!-- figures: name -->`` and ``<!-- /figures -->`` in ``path`` (the closing mark
    keeps its indentation: a block may stand inside a list item)."""
    doc = path.read_text()
    pattern = re.compile(rf"(<!-- figures: {re.escape(name)} -->\n).*?([ \t]*<!-- /figures -->)", re.S)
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
    for name, write in PROSE.items():
        replace_block(ROOT / "docs" / "controllers.md", name, write())
    print(f"figures and tables regenerated in {IMG.relative_to(ROOT)}/, README.md and docs/controllers.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
