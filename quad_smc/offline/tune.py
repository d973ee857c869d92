"""Gain tuning: CMA-ES over the gains' factors, scored on a rotor-mismatch distribution, on the sweep's engine.

A candidate scales the roll and pitch entries of ``lambda``, ``M`` and ``C`` (the factors a sweep
varies, searched in log space) of the start gains. Its score is the mean offset |mean error| over
``draws`` random rotor sets (the same sets for every candidate: common random numbers, so two
candidates differ by their gains alone) plus ``chattering_weight`` x the mean chattering; a candidate
with an unstable flight, or whose mean saturation share exceeds ``saturation_limit``, scores
:data:`INFEASIBLE` plus how far it is off. Each generation's candidates fly as one chunk each on the
engine the sweep uses (this process, or Dask). CMA-ES comes from the optional ``cma`` package.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import yaml

from quad_sim.config import ConfigError

from .paper import scaled_gains
from .simulation import Scenario
from .sweep import DEFAULTS, LocalEngine, Point, _fly_chunk

SEARCHED = ("lambda", "M", "C")
INFEASIBLE = 1000.0
LOG_BOUND = math.log(50.0)          # factors within 1/50 .. 50 of the start gains


@dataclass
class Candidate:
    factors: dict
    score: float
    offset_deg: float
    chattering: float
    saturation_share: float
    stable_share: float


@dataclass
class TuneResult:
    best: Candidate
    start: Candidate
    gains: dict                     # the start gains with the best factors applied
    evaluations: int
    history: list = field(default_factory=list)     # best score per generation


def score(rows: list[dict], chattering_weight: float, saturation_limit: float) -> Candidate:
    off = float(np.mean([r["offset_deg"] for r in rows]))
    chat = float(np.mean([r["chattering"] for r in rows]))
    sat = float(np.mean([r["saturation_share"] for r in rows]))
    stable = float(np.mean([r["stable"] for r in rows]))
    value = off + chattering_weight * chat
    if stable < 1.0 or sat > saturation_limit or not math.isfinite(value):
        value = INFEASIBLE + (1.0 - stable) * 100.0 + max(sat - saturation_limit, 0.0) * 100.0
    factors = {a: rows[0][a] for a in SEARCHED}
    return Candidate(factors, value, off, chat, sat, stable)


def tune(base: Scenario, draws: int = 32, spread_pct: float = 5.0, generations: int = 12, population: int = 8,
         chattering_weight: float = 0.02, saturation_limit: float = 0.05, engine=None, seed: int = 0,
         on_generation=None) -> TuneResult:
    """Search the factors that minimise the score; ``base`` holds the start gains."""
    try:
        import cma
    except ImportError:
        raise ConfigError("tune needs the cma package, an optional extra: pip install .[cluster] "
                          "(or -r requirements-cluster.txt)") from None
    engine = engine or LocalEngine()

    def point(x) -> Point:
        values = dict(DEFAULTS, spread=spread_pct)
        values.update({a: float(math.exp(v)) for a, v in zip(SEARCHED, x)})
        return Point(0, values)          # index 0 for all: the same rotor draws for every candidate

    def evaluate(xs) -> list[Candidate]:
        jobs = [(i, base, [point(x)], draws) for i, x in enumerate(xs)]
        found = {i: rows for (i, *_), rows in engine.map(_fly_chunk, jobs)}
        return [score(found[i], chattering_weight, saturation_limit) for i in range(len(xs))]

    start = evaluate([np.zeros(len(SEARCHED))])[0]
    es = cma.CMAEvolutionStrategy(np.zeros(len(SEARCHED)), 0.7, {
        "popsize": population, "bounds": [-LOG_BOUND, LOG_BOUND], "seed": seed + 1, "verbose": -9,
        "maxiter": generations})
    best, history, evaluations = start, [], 1
    while not es.stop():
        xs = es.ask()
        cands = evaluate(xs)
        evaluations += len(cands)
        es.tell(xs, [c.score for c in cands])
        gen_best = min(cands, key=lambda c: c.score)
        if gen_best.score < best.score:
            best = gen_best
        history.append(best.score)
        if on_generation:
            on_generation(len(history), best)
    return TuneResult(best, start, scaled_gains(base.gains, best.factors), evaluations, history)


def gains_yaml(gains: dict, header: str) -> str:
    """A gains file the controller loads (``--params-file``, ``--gains``): every gain, nested as shipped."""
    tree: dict = {}
    for key, value in sorted(gains.items()):
        node = tree
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    body = yaml.safe_dump({"/**/attitude_controller": {"ros__parameters": tree}}, sort_keys=False,
                          default_flow_style=None)
    return "".join(f"# {line}\n" for line in header.splitlines()) + body
