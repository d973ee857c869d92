"""What the benchmarks share: the command line (their own options, ``--json`` for one JSON object, else a table),
and the composed hover that the step's probes fly."""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

# Every benchmark imports this first: the checkout's own code then comes before an installed copy, so the
# in-process figures describe this tree, as the flights (`python -m` from the checkout) do.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(doc: str, measure, show, add_arguments=lambda parser: None) -> None:
    """Parse the options, ``measure(args) -> dict``, print it as JSON (``--json``) or with ``show(dict)``."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_arguments(parser)
    args = parser.parse_args()
    figures = measure(args)
    if args.json:
        print(json.dumps(figures))
    else:
        show(figures)


def composed_flight(seconds: float, site: Path, env: dict, out: Path, who: str) -> dict:
    """A composed hover (``fly --processes one``, the diagnostics monitor) of ``seconds`` after arming, each of
    its processes loading ``site``'s ``sitecustomize`` (first on PYTHONPATH) with ``env`` set: its JSON summary.
    A flight that fails or leaves ``out`` unwritten (the probe's file) ends ``who`` with the flight's error."""
    env = {**os.environ, **env, "PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}
    fly = subprocess.run([sys.executable, "-m", "quad_smc.cli", "fly", "--json", "--processes", "one",
                          "--monitor", "diagnostics", "--duration", str(seconds)], env=env, capture_output=True,
                         text=True, timeout=900)
    if fly.returncode != 0 or not out.exists():
        raise SystemExit(f"{who}: the flight failed (exit {fly.returncode}):\n{fly.stderr[-2000:]}")
    return json.loads(fly.stdout.strip().splitlines()[-1])
