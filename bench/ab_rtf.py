"""Two checkouts' lockstep speed side by side: ``lockstep_rtf_composed`` as bench/run.py measures it (a 30 s
hover, the stack in one process, a monitor on /diagnostics only), flown in turn by each checkout's own .venv,
so that the host's drift over minutes falls on both alike.

    python bench/ab_rtf.py OTHER_CHECKOUT [--runs 5] [--json]

Prints each run's real-time factor, both medians, their ratio (this checkout / the other) and the median of
the pairwise ratios. Each checkout needs its .venv (`make install` there).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
FLIGHT = ["fly", "--mission", "hover", "--duration", "30", "--domain", "76", "--monitor", "diagnostics",
          "--processes", "one", "--json"]


def rtf(checkout: Path) -> float:
    out = subprocess.run([str(checkout / ".venv" / "bin" / "python"), "-m", "quad_smc.cli", *FLIGHT], cwd=checkout,
                         capture_output=True, text=True, timeout=600)
    return float(json.loads(out.stdout.strip().splitlines()[-1])["rtf"])


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("other", type=Path, help="the checkout to compare with (its .venv installed)")
    parser.add_argument("--runs", type=int, default=5, help="pairs of flights (default 5)")
    parser.add_argument("--json", action="store_true", help="one JSON object")
    args = parser.parse_args(argv)
    if not (args.other / ".venv" / "bin" / "python").exists():
        parser.error(f"{args.other}: no .venv/bin/python there (make install in it first)")
    pairs = []
    for n in range(args.runs):
        pairs.append((rtf(args.other), rtf(HERE)))
        if not args.json:
            print(f"run {n + 1}: other {pairs[-1][0]:.3f} x, this {pairs[-1][1]:.3f} x", flush=True)
    other, this = zip(*pairs)
    result = {"other_rtf": list(other), "this_rtf": list(this), "other_median": statistics.median(other),
              "this_median": statistics.median(this),
              "ratio_of_medians": statistics.median(this) / statistics.median(other),
              "median_pairwise_ratio": statistics.median(b / a for a, b in pairs)}
    print(json.dumps(result) if args.json else
          f"medians: other {result['other_median']:.3f} x, this {result['this_median']:.3f} x; ratio "
          f"{result['ratio_of_medians']:.3f}, median pairwise ratio {result['median_pairwise_ratio']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
