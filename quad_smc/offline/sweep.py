"""Sweeps: a design over gains x rotor spread x noise x seeds, flown on the batched core in chunks.

A design point fixes the gains' factors (``lambda``, ``M``, ``C``: each scales the roll and pitch
entries of that gain, as the gains study does), the rotor ``spread`` (percent) and a ``noise`` factor
(on every sensor noise standard deviation); its ``seeds`` flights fly as one batch, each on its own
random rotor set. A point's draws come from (seed, point index) alone, so a row does not depend on
the chunking, the workers or the order chunks finish in.

Chunks run in this process, on a Dask ``LocalCluster`` (``workers``) or on any Dask scheduler
(``scheduler``); each finished chunk is written to ``DIR/chunks/`` at once (write, then rename), and
a sweep started again on the same folder flies only the chunks not there yet. Dask is imported only
for a cluster: the core needs neither it nor pyarrow.
"""
from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from quad_sim.config import ConfigError
from quad_sim.vehicle import RotorSet

from .paper import GAIN_KEYS, MONTE_CARLO_SPREAD, draw_rotor_sets, scaled_gains
from .simulation import Scenario, run

AXES = ("lambda", "M", "C", "spread", "noise")
DEFAULTS = {"lambda": 1.0, "M": 1.0, "C": 1.0, "spread": MONTE_CARLO_SPREAD * 100, "noise": 1.0}
LIMITS = {"lambda": (0.0, 100.0), "M": (0.0, 100.0), "C": (0.0, 100.0), "spread": (0.0, 50.0), "noise": (0.0, 10.0)}
ROW_COLUMNS = (["point", "seed", *AXES] + [f"k_{i}" for i in range(1, 5)] + [f"alpha_{i}" for i in range(1, 5)]
               + ["roll_mean_deg", "pitch_mean_deg", "yaw_mean_deg", "alt_mean_m", "offset_deg", "roll_rms_deg",
                  "pitch_rms_deg", "chattering", "saturation_share", "stable"])


@dataclass(frozen=True)
class Point:
    index: int
    values: dict                    # {axis: value}, every axis of AXES


@dataclass
class Design:
    points: list[Point]
    seeds: int                      # flights per point, one batch
    kind: str = "grid"

    @property
    def flights(self) -> int:
        return len(self.points) * self.seeds


def parse_axis(text: str) -> tuple[str, list[float] | tuple[float, float]]:
    """``NAME=V1,V2,...`` (values) or ``NAME=LO..HI`` (a range, for a random design)."""
    name, eq, spec = text.partition("=")
    name = name.strip()
    if not eq or name not in AXES:
        raise ConfigError(f"--axis '{text}': expected NAME=V1,V2,... or NAME=LO..HI with NAME one of "
                          f"{', '.join(AXES)}")
    lo, hi = LIMITS[name]
    try:
        if ".." in spec:
            a, b = (float(x) for x in spec.split(".."))
            values: list[float] | tuple[float, float] = (a, b)
            bad = not lo <= a < b <= hi
        else:
            values = [float(x) for x in spec.split(",")]
            bad = not values or not all(lo <= v <= hi for v in values)
    except ValueError:
        raise ConfigError(f"--axis '{text}': the values must be numbers") from None
    if bad:
        raise ConfigError(f"--axis '{text}': expected values within {lo:g} to {hi:g} (a range LO..HI with LO < HI)")
    return name, values


def grid(axes: dict[str, list[float]], seeds: int) -> Design:
    """Every combination of the axes' values (an axis not given: its default)."""
    lists = {a: axes.get(a, [DEFAULTS[a]]) for a in AXES}
    if any(isinstance(v, tuple) for v in lists.values()):
        raise ConfigError("--design grid takes lists of values (NAME=V1,V2); a range LO..HI is for --design random")
    combos = itertools.product(*(lists[a] for a in AXES))
    return Design([Point(i, dict(zip(AXES, c))) for i, c in enumerate(combos)], seeds, "grid")


def random_design(axes: dict, samples: int, seeds: int, seed: int) -> Design:
    """``samples`` points, each axis uniform in its range LO..HI, or one of its listed values."""
    rng = np.random.default_rng([seed, 7])
    points = []
    for i in range(samples):
        values = {}
        for a in AXES:
            spec = axes.get(a, [DEFAULTS[a]])
            values[a] = float(rng.uniform(*spec)) if isinstance(spec, tuple) else float(rng.choice(spec))
        points.append(Point(i, values))
    return Design(points, seeds, "random")


def point_scenario(base: Scenario, p: Point, seeds: int) -> Scenario:
    """The batch of one design point: its gains, its noise, ``seeds`` rotor sets drawn around the truth."""
    v = p.values
    gains = scaled_gains(base.gains, {gain: v[gain] for gain in GAIN_KEYS})
    rng = np.random.default_rng([base.seed, p.index])
    k, alpha = draw_rotor_sets(base.truth or base.vehicle.nominal, v["spread"] / 100.0, seeds, rng)
    return base.with_(gains=gains, sensors=base.sensors.with_noise_scaled(v["noise"]), batch=seeds, truth_k=k,
                      truth_alpha=alpha, seed=int(rng.integers(2**31)))


def fly_points(base: Scenario, points: list[Point], seeds: int) -> list[dict]:
    """Fly each point's batch; one row per flight (ROW_COLUMNS)."""
    rows = []
    nominal: RotorSet = base.vehicle.nominal
    for p in points:
        scn = point_scenario(base, p, seeds)
        out = run(scn)
        for n, r in enumerate(out.results):
            row = {"point": p.index, "seed": n, **p.values}
            row.update({f"k_{i + 1}": float(scn.truth_k[n, i] / nominal.k[i]) for i in range(4)})
            row.update({f"alpha_{i + 1}": float(scn.truth_alpha[n, i] / nominal.alpha[i]) for i in range(4)})
            row.update({k: r[k] for k in ("roll_mean_deg", "pitch_mean_deg", "yaw_mean_deg", "alt_mean_m",
                                          "roll_rms_deg", "pitch_rms_deg", "chattering", "saturation_share")})
            row["offset_deg"] = max(abs(r["roll_mean_deg"]), abs(r["pitch_mean_deg"]))
            row["stable"] = int(r["stable"])
            rows.append(row)
    return rows


def chunked(points: list[Point], size: int) -> list[list[Point]]:
    return [points[i:i + size] for i in range(0, len(points), size)]


# ------------------------------------------------------------------ engines

class LocalEngine:
    """Chunks in this process, one after the other."""

    def __init__(self):
        self.workers = 1

    def map(self, fn: Callable, jobs: list) -> "itertools.chain":
        return ((job, fn(*job)) for job in jobs)

    def close(self) -> None:
        pass


class DaskEngine:
    """Chunks as Dask tasks: a LocalCluster of ``workers`` processes, or the scheduler at ``address``."""

    def __init__(self, workers: int = 0, address: str | None = None):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError("--workers/--scheduler need Dask, an optional extra: pip install .[cluster] "
                              "(or -r requirements-cluster.txt)") from None
        self.cluster = None
        started = time.perf_counter()
        if address:
            try:
                self.client = Client(address, timeout="10s")
            except OSError as exc:
                raise ConfigError(f"--scheduler {address}: cannot connect ({exc})") from None
        else:
            # Processes (the core holds the GIL), one thread each, no dashboard (a port that may be taken).
            self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                        dashboard_address=None, silence_logs=40)
            self.client = Client(self.cluster)
        self.workers = len(self.client.scheduler_info()["workers"]) or workers
        self.client.run(_warm_up)              # imports and the JIT cache loaded before the first chunk
        self.start_s = time.perf_counter() - started

    def map(self, fn: Callable, jobs: list):
        from dask.distributed import as_completed
        futures = {self.client.submit(fn, *job, pure=False): job for job in jobs}
        for future in as_completed(futures):
            yield futures[future], future.result()

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _warm_up() -> None:
    from quad_sim.sensors import load_sensor_config
    from quad_sim.vehicle import load_vehicle

    from ..control.gains import load_gains
    v = load_vehicle("large")
    run(Scenario(v, load_gains("large"), "smc_oc", sensors=load_sensor_config(), duration=0.01))


# ------------------------------------------------------------------ the sweep on disk

@dataclass
class SweepResult:
    folder: Path
    flights: int
    chunks: int
    chunks_run: int
    chunks_skipped: int
    wall_s: float                     # flying the chunks run now (the cluster already up)
    engine_start_s: float = 0.0
    workers: int = 1
    files: list = field(default_factory=list)

    @property
    def flights_per_s(self) -> float:
        flown = self.flights * self.chunks_run / max(self.chunks, 1)
        return flown / self.wall_s if self.wall_s > 0 else float("nan")


def _manifest(base: Scenario, design: Design, chunk_points: int, describe: dict) -> dict:
    return {"describe": describe, "law": base.law, "duration_s": base.duration, "seed": base.seed,
            "seeds": design.seeds, "design": design.kind, "chunk_points": chunk_points,
            "points": [asdict(p) for p in design.points],
            "gains": hashlib.sha256(json.dumps(base.gains, sort_keys=True, default=str).encode()).hexdigest()[:16]}


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=ROW_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def run_sweep(base: Scenario, design: Design, folder: Path, engine=None, chunk_points: int = 1,
              describe: dict | None = None, on_chunk: Callable[[int, int], None] | None = None) -> SweepResult:
    """Fly every chunk of ``design`` not yet in ``folder``; merge all chunks into ``flights.csv``."""
    engine = engine or LocalEngine()
    chunks_dir = folder / "chunks"
    chunks_dir.mkdir(parents=True, exist_ok=True)
    manifest = _manifest(base, design, chunk_points, describe or {})
    mfile = folder / "sweep.json"
    if mfile.exists():
        try:
            old = json.loads(mfile.read_text())
        except json.JSONDecodeError:
            old = None
        if old != manifest:
            raise ConfigError(f"{folder}: holds another sweep (its sweep.json differs from this one's design or "
                              "options): choose another --out, or delete the folder to start again")
    else:
        _write_atomic(mfile, json.dumps(manifest, indent=1))
    chunks = chunked(design.points, chunk_points)
    path_of = {i: chunks_dir / f"chunk_{i:05d}.csv" for i in range(len(chunks))}
    todo = [i for i in range(len(chunks)) if not path_of[i].exists()]
    started = time.perf_counter()
    done = 0
    for (i, *_), rows in engine.map(_fly_chunk, [(i, base, chunks[i], design.seeds) for i in todo]):
        _write_atomic(path_of[i], _csv(rows))
        done += 1
        if on_chunk:
            on_chunk(done, len(todo))
    wall = time.perf_counter() - started
    files = merge(folder, [path_of[i] for i in range(len(chunks))])
    return SweepResult(folder, design.flights, len(chunks), len(todo), len(chunks) - len(todo), wall,
                       getattr(engine, "start_s", 0.0), engine.workers, files)


def _fly_chunk(i: int, base: Scenario, points: list[Point], seeds: int) -> list[dict]:
    return fly_points(base, points, seeds)


def merge(folder: Path, chunk_files: list[Path]) -> list[Path]:
    """Every chunk's rows in one ``flights.csv`` (and ``flights.parquet`` with pyarrow)."""
    rows = []
    for f in chunk_files:
        with f.open(newline="") as fh:
            rows += list(csv.DictReader(fh))
    out = folder / "flights.csv"
    with out.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=ROW_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    files = [out]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return files
    cols = {c: np.array([float(r[c]) for r in rows]) for c in ROW_COLUMNS}
    for c in ("point", "seed", "stable"):
        cols[c] = cols[c].astype(np.int64)
    pq.write_table(pa.table(cols), folder / "flights.parquet")
    return files + [folder / "flights.parquet"]


def read_rows(folder: Path) -> list[dict]:
    with (folder / "flights.csv").open(newline="") as fh:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def summary(rows: list[dict]) -> list[dict]:
    """Per design point: its values, the flights, the median and largest offset, chattering, stability."""
    out = []
    for point, group in itertools.groupby(sorted(rows, key=lambda r: r["point"]), key=lambda r: r["point"]):
        g = list(group)
        off = np.array([r["offset_deg"] for r in g])
        out.append({"point": int(point), **{a: g[0][a] for a in AXES}, "flights": len(g),
                    "offset_median_deg": float(np.median(off)), "offset_max_deg": float(off.max()),
                    "chattering": float(np.mean([r["chattering"] for r in g])),
                    "saturation_share": float(np.mean([r["saturation_share"] for r in g])),
                    "stable_share": float(np.mean([r["stable"] for r in g]))})
    return out


def plot(folder: Path, rows: list[dict], design: Design) -> list[Path]:
    """The offset against each axis the design varies (one box per value, or a scatter for a range)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    varied = [a for a in AXES if len({p.values[a] for p in design.points}) > 1] or ["spread"]
    fig, axes = plt.subplots(1, len(varied), figsize=(4.2 * len(varied) + 1, 4), squeeze=False)
    off = np.maximum([r["offset_deg"] for r in rows], 1e-4)
    for ax, a in zip(axes[0], varied):
        x = np.array([r[a] for r in rows])
        values = sorted(set(x))
        if design.kind == "grid" and len(values) <= 12:
            ax.boxplot([off[x == v] for v in values], showfliers=True)
            ax.set_xticks(range(1, len(values) + 1), [f"{v:g}" for v in values])
        else:
            ax.scatter(x, off, s=4, alpha=0.4)
        ax.set_yscale("log")
        ax.set_xlabel({"spread": "rotor spread [+-%]", "noise": "noise factor"}.get(a, f"{a} factor"))
        ax.grid(True, alpha=0.3, which="both")
    axes[0, 0].set_ylabel("max(|mean roll|, |mean pitch|) error [deg]")
    fig.suptitle(f"{len(rows)} flights, {len(design.points)} design points x {design.seeds} rotor sets", fontsize=10)
    fig.tight_layout()
    path = folder / "sweep_offsets.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return [path]
