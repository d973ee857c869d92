"""ESC-driven motors take a normalised throttle, not a speed: each rotor's speed-vs-throttle curve fitted
from a thrust stand, its inverse for a driver, and a driver's output order (docs/hardware.md).

The curve is ``w = c0 + c1 u + c2 u^2`` for throttle ``u`` in 0..1 (least squares), one row per rotor in
the model YAML as ``model.throttle_curve`` (flattened: c0, c1, c2 of rotor 1, then rotor 2, ...).
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from quad_sim.config import ConfigError, read_text

GRID = np.linspace(0.0, 1.0, 4001)         # the inverse's grid: 2.5e-4 of throttle


def fit_curve(throttle, speed) -> np.ndarray:
    """(c0, c1, c2) of one rotor; the curve must rise over 0..1 (else a speed has no single throttle)."""
    u, w = np.asarray(throttle, float), np.asarray(speed, float)
    if len(u) < 3 or np.ptp(u) <= 0:
        raise ConfigError(f"a throttle curve needs 3 or more samples at different throttles, got {len(u)}")
    c2, c1, c0 = np.polyfit(u, w, 2)
    curve = np.array([c0, c1, c2])
    if not np.all(np.diff(speed_for_throttle(GRID, curve)) > 0):
        raise ConfigError(f"the fitted speed-vs-throttle curve {curve.round(3).tolist()} does not rise over "
                          "throttle 0..1: check the throttle column")
    return curve


def speed_for_throttle(throttle, curve) -> np.ndarray:
    c0, c1, c2 = curve
    u = np.asarray(throttle, float)
    return c0 + c1 * u + c2 * u * u


def throttle_for_speed(speeds, curves) -> np.ndarray:
    """The throttle (0..1, clamped) that gives each rotor its speed: ``speeds`` (4,) or (N, 4), ``curves``
    (4, 3). A speed below the curve's at 0 gives 0, above its at 1 gives 1."""
    speeds, curves = np.asarray(speeds, float), np.asarray(curves, float).reshape(-1, 3)
    out = np.empty_like(speeds)
    for i, curve in enumerate(curves):
        out[..., i] = np.interp(speeds[..., i], speed_for_throttle(GRID, curve), GRID)
    return out


def to_outputs(speeds, order) -> np.ndarray:
    """The flight stack's output j gets ``rotor_{order[j]}``'s value (order lists rotor numbers 1..4)."""
    order = list(order)
    if sorted(order) != list(range(1, len(order) + 1)):
        raise ConfigError(f"output order {order}: expected each rotor number 1..{len(order)} once")
    return np.asarray(speeds, float)[..., [r - 1 for r in order]]


def read_throttle(path: str | Path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """(throttle, speed [rad/s]) per rotor from a thrust-stand CSV with a ``throttle`` column; {} without
    one. The rest of the file is read_stand_csv's to check; a throttle outside 0..1 names its line."""
    from .identification import SPEED_COLUMNS
    rows = list(csv.reader(read_text(path, "a thrust-stand CSV log").splitlines()))
    header = [c.strip().lower() for c in rows[0]] if rows else []
    if "throttle" not in header:
        return {}
    speed_col = next(c for c in SPEED_COLUMNS if c in header)
    i_u, i_w, i_r, scale = header.index("throttle"), header.index(speed_col), header.index("rotor"), \
        SPEED_COLUMNS[speed_col]
    out: dict[int, list] = {}
    for line, row in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in row):
            continue
        try:
            u = float(row[i_u])
        except ValueError:
            raise ConfigError(f"{path}:{line}: throttle '{row[i_u].strip()}' is not a number") from None
        if not 0.0 <= u <= 1.0:
            raise ConfigError(f"{path}:{line}: throttle {u:g} is outside 0..1 (normalised throttle)")
        out.setdefault(int(row[i_r]), []).append((u, float(row[i_w]) * scale))
    return {r: (np.array([u for u, _ in s]), np.array([w for _, w in s])) for r, s in sorted(out.items())}


def load_curves(values: dict) -> np.ndarray | None:
    """``model.throttle_curve`` of a model file's values as (4, 3); None when absent."""
    flat = values.get("model.throttle_curve") or []
    if not flat:
        return None
    if len(flat) % 3:
        raise ConfigError(f"model.throttle_curve: expected 3 coefficients per rotor, got {len(flat)} values")
    return np.array(flat, float).reshape(-1, 3)
