"""``quad-smc``: the parser over the command groups, and the one place a user's error becomes one line.

The groups, a module each: :mod:`.offline` (``compare``, ``simulate``, ``vehicle``), :mod:`.stack` (``fly``,
``check-driver``, ``arm``, ``disarm``, ``land``, ``estop``), :mod:`.rotors` (``identify``, ``stand``),
:mod:`.bags` (``replay``, ``analyze``, ``bag recover``) and :mod:`.sweep` (``sweep``, ``tune``). User errors (a
bad file, a value out of range) print one line naming the problem and exit with 2.
"""
from __future__ import annotations

import argparse
import sys

from quad_sim.config import ConfigError

EXAMPLES = """examples:
  quad-smc compare rotors                      # paper Fig. 10 on the large quadrotor
  quad-smc compare controllers --vehicle small --out results/
  quad-smc compare montecarlo --draws 200 --json
  quad-smc fly --mission waypoints             # the full ROS 2 stack through A, B, C, D
  quad-smc identify stand.csv -o rotors.yaml --plot plots/
  quad-smc simulate --controller smc           # one offline flight, summary printed
  quad-smc sweep --out results/sweep --axis C=0.1,1,3 --axis spread=2,5,10 --workers 2
  quad-smc arm                                 # arm the running controller (/quad/arm)
"""


class Parser(argparse.ArgumentParser):
    """argparse's parser, whose errors are one line on stderr: what is wrong, and where the help is."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="quad-smc", description="Sliding-mode quadrotor control with offset cancellation: offline flights "
                                     "and studies, the ROS 2 stack, rotor identification and bag tools.",
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    from . import bags, offline, rotors, stack, sweep
    for group in (offline, stack, rotors, bags, sweep):
        group.add_parsers(sub)
    return parser


def user_error(exc: BaseException) -> str | None:
    """The one line a user's mistake that got past the checks is told as; None for a bug (its traceback shows).

    The one place that maps what the libraries raise on bad input: a file that is not text, a path that
    cannot be read or written, a value a library refuses, a ROS name rclpy refuses.
    """
    if isinstance(exc, ConfigError):
        return str(exc)
    if isinstance(exc, UnicodeDecodeError):
        return f"a file is not UTF-8 text ({exc.reason} at byte {exc.start})"
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror or exc}"
    if any(c.__name__ == "NameValidationException" for c in type(exc).__mro__):    # rclpy.exceptions
        return f"not a valid ROS name: {exc}"
    if isinstance(exc, ValueError):
        return f"bad value: {exc}"
    return None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("quad-smc: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        message = user_error(exc)
        if message is None:
            raise
        print(f"quad-smc {args.command}: error: {' '.join(message.split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
