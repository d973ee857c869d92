"""RViz and Foxglove layouts of a fleet: the shipped one-vehicle layouts, every vehicle's topics in them.

`quad-smc fly --fleet F --visualize` writes them beside the node logs. They are made from
``config/rviz/quad_smc.rviz`` and ``config/foxglove/quad_smc_layout.json``, so a change to those carries over:
each display or panel of the ``/quad/`` topics once per vehicle, under its name (``/large/visualization``),
the view fixed on ``odom`` where the fleet flies.
"""
from __future__ import annotations

import copy
import json
from pathlib import Path

import yaml

from quad_sim.config import package_share

SINGLE = "/quad/"


def _below(value: str, name: str) -> str:
    return f"/{name}/" + value[len(SINGLE):]


def rviz_layout(names: list[str]) -> str:
    """The RViz config with every per-vehicle display once per vehicle (named ``NAME: display``)."""
    config = yaml.safe_load((package_share() / "config" / "rviz" / "quad_smc.rviz").read_text())
    manager = config["Visualization Manager"]
    displays = []
    for display in manager["Displays"]:
        topic = display.get("Topic", {}).get("Value", "")
        if not topic.startswith(SINGLE):
            displays.append(display)
            continue
        for name in names:
            own = copy.deepcopy(display)
            own["Name"], own["Topic"]["Value"] = f"{name}: {display['Name']}", _below(topic, name)
            displays.append(own)
    manager["Displays"] = displays
    manager["Views"]["Current"]["Target Frame"] = "odom"
    header = (f"# RViz 2 display config for a quad_smc fleet of {len(names)} ({', '.join(names)}), made from\n"
              "# config/rviz/quad_smc.rviz by `quad-smc fly --fleet --visualize` (docs/visualization.md).\n")
    return header + yaml.safe_dump(config, sort_keys=False)


def foxglove_layout(names: list[str]) -> str:
    """The Foxglove layout: the 3D panel with every vehicle's markers, the plots a line per vehicle, the mode
    indicator once per vehicle."""
    layout = json.loads((package_share() / "config" / "foxglove" / "quad_smc_layout.json").read_text())
    panels = layout["configById"]
    scene = next(panel for key, panel in panels.items() if key.startswith("3D!"))
    scene["topics"] = {_below(t, n) if t.startswith(SINGLE) else t: dict(v)
                       for t, v in scene["topics"].items() for n in (names if t.startswith(SINGLE) else names[:1])}
    scene["followTf"], scene["followMode"] = "odom", "follow-none"
    for panel in panels.values():
        if "paths" in panel:
            panel["paths"] = [{**p, "value": _below(p["value"], n), "label": f"{n} {p.get('label', '')}".strip()}
                              for p in panel["paths"] for n in names]
    indicators = [key for key, panel in panels.items() if "path" in panel]
    for key in indicators:
        panel = panels.pop(key)
        own = {f"{key}_{n}": {**copy.deepcopy(panel), "path": _below(panel["path"], n)} for n in names}
        panels.update(own)
        layout["layout"] = _replace_leaf(layout["layout"], key, _row(list(own)))
    return json.dumps(layout, indent=1) + "\n"


def _row(keys: list[str]):
    """Panels side by side, in a tree of rows as Foxglove lays them out."""
    if len(keys) == 1:
        return keys[0]
    half = len(keys) // 2
    return {"direction": "row", "first": _row(keys[:half]), "second": _row(keys[half:]),
            "splitPercentage": 100.0 * half / len(keys)}


def _replace_leaf(node, key: str, new):
    if isinstance(node, str):
        return new if node == key else node
    return {**node, "first": _replace_leaf(node["first"], key, new), "second": _replace_leaf(node["second"], key, new)}


def write_layouts(folder: Path, fleet_name: str, names: list[str]) -> list[Path]:
    """Both layouts into ``folder``: ``<fleet>.rviz`` and ``<fleet>_layout.json``."""
    rviz, foxglove = folder / f"{fleet_name}.rviz", folder / f"{fleet_name}_layout.json"
    rviz.write_text(rviz_layout(names))
    foxglove.write_text(foxglove_layout(names))
    return [rviz, foxglove]
