"""The command line every benchmark shares: its own options, ``--json`` for one JSON object, else a table."""
from __future__ import annotations

import argparse
import json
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
