"""Path files: the poses a FollowPath goal flies (`quad-smc follow PATH.yaml`), checked line by line.

::

    frame: odom          # odom, or the tracker's map_frame (map)
    speed: 0.5           # [m/s]; 0 or left out: the tracker's speed_limit
    poses:
      - {id: A, x: 1.5, y: 0.0, z: 1.0}      # id: optional (then 1, 2, ...)

A mistake is a :class:`~quad_sim.config.ConfigError` naming the file, the line and what was expected.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import yaml

from quad_sim.config import ConfigError, check_yaml, read_text

KEYS = ("frame", "speed", "poses")


@dataclass
class PathFile:
    frame: str
    speed: float                 # [m/s], 0: the tracker's
    ids: list[str]
    points: list[list[float]]    # (K, 3) [m] in ``frame``


def read_path_file(path: str | Path) -> PathFile:
    path = Path(path)
    check_yaml(path)
    root = yaml.compose(read_text(path, "a path file (YAML)"))

    def fail(node, what: str):
        line = f":{node.start_mark.line + 1}" if node is not None else ""
        raise ConfigError(f"{path}{line}: {what}")

    if not isinstance(root, yaml.MappingNode):
        fail(root, "expected a mapping with 'poses' (and optionally 'frame', 'speed')")
    entries = {k.value: (k, v) for k, v in root.value}
    for key, (node, _) in entries.items():
        if key not in KEYS:
            fail(node, f"unknown key '{key}' (known: {', '.join(KEYS)})")
    frame = _scalar(entries, "frame", "odom", str, fail)
    speed = _scalar(entries, "speed", 0.0, float, fail)
    if not (speed == 0.0 or 0.01 <= speed <= 20.0):
        fail(entries["speed"][1], f"speed {speed:g} m/s: expected 0 (the tracker's speed_limit) or 0.01 to 20")
    if "poses" not in entries:
        fail(root, "missing 'poses': expected a list of {id, x, y, z}")
    ids, points = read_poses(entries["poses"][1], fail, "'poses'")
    return PathFile(frame, speed, ids, points)


def read_poses(poses, fail, what: str) -> tuple[list[str], list[list[float]]]:
    """A YAML list node of ``{id, x, y, z}`` mappings: the ids (default 1, 2, ...) and the points [m];
    ``fail(node, text)`` raises with the node's line, ``what`` names the list in its messages."""
    if not isinstance(poses, yaml.SequenceNode) or not poses.value:
        fail(poses, f"{what}: expected a non-empty list of {{id, x, y, z}}")
    ids, points = [], []
    for i, pose in enumerate(poses.value):
        if not isinstance(pose, yaml.MappingNode):
            fail(pose, f"pose {i + 1}: expected a mapping {{id, x, y, z}}")
        fields = {k.value: (k, v) for k, v in pose.value}
        for key, (node, _) in fields.items():
            if key not in ("id", "x", "y", "z"):
                fail(node, f"pose {i + 1}: unknown key '{key}' (known: id, x, y, z)")
        for axis in "xyz":
            if axis not in fields:
                fail(pose, f"pose {i + 1}: missing '{axis}' [m]")
        point = [_scalar(fields, axis, None, float, fail) for axis in "xyz"]
        if not all(map(math.isfinite, point)):
            fail(pose, f"pose {i + 1}: expected finite x, y, z [m], got {point}")
        ids.append(_scalar(fields, "id", str(i + 1), str, fail))
        points.append(point)
    if len(set(ids)) != len(ids):
        fail(poses, f"{what}: ids must differ, got {ids}")
    return ids, points


def _scalar(entries: dict, key: str, default, kind, fail):
    if key not in entries:
        return default
    node = entries[key][1]
    value = yaml.safe_load(yaml.serialize(node)) if isinstance(node, yaml.ScalarNode) else None
    if kind is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if kind is str and isinstance(value, (str, int)) and not isinstance(value, bool) and str(value):
        return str(value)
    fail(node, f"'{key}': expected {'a number' if kind is float else 'a non-empty name'}, got {node.value!r}")
