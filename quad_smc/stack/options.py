"""The command line's option types, each checked when the line is parsed, before anything runs or is written.

A bad value is an ``argparse.ArgumentTypeError``: argparse names the option, ``quad-smc`` prints that one
line and exits 2 (:mod:`quad_smc.cli`). The ranges are the nodes' own where a node takes the same value
(the seed, the domain, the namespace), so a flight found offline is one the stack accepts.
"""
from __future__ import annotations

import argparse
import math
import os
import re
from pathlib import Path

SEED_MAX = 2**31 - 1        # the simulator node's ``seed`` parameter (quad_sim.runtime.PLANT_SCHEMA)
DOMAIN_MAX = 232            # the largest ROS domain id rcl accepts on Linux

# A ROS 2 namespace (design article "Topic and Service name mapping"): absolute, tokens of letters, digits and
# underscores that do not start with a digit, no empty token; "/" alone is the root.
_NAMESPACE = re.compile(r"/|(/[A-Za-z_][A-Za-z0-9_]*)+/?")


def _number(text: str, kind=float):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, "
                                         f"got {text!r}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def number(low: float | None = None, high: float | None = None, kind=float, low_open: bool = False, unit: str = ""):
    """A number within [low, high] (``low_open``: above low), as argparse's ``type=``."""
    def check(text: str):
        value = _number(text, kind)
        above = low is None or (value > low if low_open else value >= low)
        if not (above and (high is None or value <= high)):
            lo, hi = (f"{x:g}" if kind is float and x is not None else str(x) for x in (low, high))
            if high is None:
                want = f"{'more than' if low_open else 'at least'} {lo}"
            elif low is None:
                want = f"at most {hi}"
            else:
                want = f"{'more than ' if low_open else ''}{lo} to {hi}"
            raise argparse.ArgumentTypeError(f"expected {want}{' ' + unit if unit else ''}, got {text}")
        return value
    return check


seed = number(0, SEED_MAX, int)
domain = number(0, DOMAIN_MAX, int)
positive_seconds = number(0.0, 86400.0, low_open=True, unit="s")


def namespace(text: str) -> str:
    """A ROS namespace, as the nodes and the service calls take it (``/quad``; a trailing slash is dropped)."""
    if not _NAMESPACE.fullmatch(text) or "//" in text:
        raise argparse.ArgumentTypeError(
            f"expected a ROS namespace such as /quad (absolute; letters, digits and underscores between slashes, "
            f"no token starting with a digit), got {text!r}")
    return text.rstrip("/") or "/"


def _nearest_existing(path: Path) -> Path:
    for parent in [path, *path.parents]:
        if parent.exists():
            return parent
    return Path(".")


def _writable_below(path: Path) -> None:
    """Every existing ancestor of ``path`` that matters is a folder this process may create in."""
    existing = _nearest_existing(path.parent if path.parent != path else path)
    if not existing.is_dir():
        raise argparse.ArgumentTypeError(f"{path}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{path}: no permission to write in {existing}")


def out_dir(text: str) -> Path:
    """A folder to write into: it exists as a folder, or can be made."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} exists and is not a folder (expected a folder to write into)")
    if not path.exists():
        _writable_below(path)
    elif not os.access(path, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{path}: no permission to write in it")
    return path


def out_file(text: str) -> Path:
    """A file to write: not a folder, and its folder exists or can be made."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a folder (expected a file to write)")
    _writable_below(path)
    return path


def new_dir(text: str) -> Path:
    """A folder to create: nothing there yet."""
    path = Path(text)
    if path.exists():
        raise argparse.ArgumentTypeError(f"{path} already exists (expected a new folder)")
    _writable_below(path)
    return path


def in_file(text: str) -> Path:
    """A file to read: there, and a file (what is in it is checked where it is read)."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{path}: {'a folder' if path.is_dir() else 'no such file'} "
                                         "(expected a file to read)")
    return path
