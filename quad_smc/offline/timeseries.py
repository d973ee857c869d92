"""A run's every sample as a table: `--timeseries FILE` of `simulate`, `compare` and `fly`.

One row per control step (IMU period) and vehicle (and case, for a study): time, true and estimated attitude,
setpoints, errors (reference - true, as the summaries average them), altitude, position, rotor
speeds commanded and actual, the offset-cancellation integrals and the mixer's saturation. Angles
in degrees, speeds in rad/s. CSV by default; a ``.parquet`` file needs pyarrow
(``pip install .[cluster]``).

`fly` joins what its simulator and controller recorded (their ``timeseries`` parameters) with the code that
joins an offline run's (:func:`quad_smc.offline.simulation.trace_of`): a lockstep flight and `simulate` with the same
inputs write the same bytes.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from quad_sim.config import ConfigError

from .simulation import Trace, trace_of

AXES = ("roll", "pitch", "yaw")


def columns(trace: Trace) -> dict[str, np.ndarray]:
    """The trace as named columns, each (steps * N,): vehicle-major within a step."""
    steps, n = trace.altitude.shape
    deg = np.degrees
    out: dict[str, np.ndarray] = {"t_s": np.repeat(trace.t, n), "vehicle": np.tile(np.arange(n), steps)}

    def add(name, values):
        out[name] = np.asarray(values).reshape(steps * n)
    error = trace.error()
    for j, axis in enumerate(AXES):
        add(f"{axis}_deg", deg(trace.euler[..., j]))
        add(f"{axis}_estimated_deg", deg(trace.measured_euler[..., j]))
        add(f"{axis}_setpoint_deg", deg(trace.reference[..., j]))
        add(f"{axis}_error_deg", deg(error[..., j]))
    add("altitude_m", trace.altitude)
    add("altitude_estimated_m", trace.measured_altitude)
    add("altitude_setpoint_m", trace.reference[..., 3])
    add("altitude_error_m", error[..., 3])
    for j, axis in enumerate("xyz"):
        add(f"{axis}_m", trace.position[..., j])
    for i in range(4):
        add(f"rotor_{i + 1}_command_rad_s", trace.command[..., i])
    for i in range(4):
        add(f"rotor_{i + 1}_speed_rad_s", trace.rotor_speed[..., i])
    for i, name in enumerate(("roll", "pitch", "yaw", "altitude")):
        add(f"oc_integral_{name}", np.full((steps, n), np.nan) if trace.integral is None
            else trace.integral[..., i])
    add("saturated", trace.saturated.astype(np.int8))
    return out


def write(path: Path, traces: list[tuple[str, Trace]]) -> int:
    """Write ``(case, trace)`` pairs to ``path`` (CSV, or Parquet by its suffix); the number of rows."""
    tables = []
    for case, trace in traces:
        cols = columns(trace)
        tables.append({"case": np.full(cols["t_s"].size, case, dtype=object), **cols})
    merged = {k: np.concatenate([t[k] for t in tables]) for k in tables[0]}
    rows = merged["t_s"].size
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix == ".parquet":
            _parquet(path, merged)
        else:
            _csv(path, merged)
    except OSError as exc:
        raise ConfigError(f"--timeseries {path}: cannot write: {exc.strerror}") from None
    return rows


def flight_files(args) -> tuple[Path, Path]:
    """`fly --timeseries`: the files (beside it, removed once joined) the simulator and the controller record
    into, set as their ``timeseries`` parameters in ``args.overrides``; refused where a flight is not a
    function of its inputs."""
    if args.plant != "sim" or args.real_time or not args.overrides.get("simulator", {}).get("lockstep", True):
        raise ConfigError("--timeseries: needs the simulator in lockstep (not --real-time, --plant external or "
                          "simulator:lockstep=false): only there does a flight give one table")
    path = Path(args.timeseries).resolve()
    if path.suffix == ".parquet":
        _pyarrow(path)               # refused before the flight, not after it
    path.parent.mkdir(parents=True, exist_ok=True)
    files = tuple(path.with_name(f".{path.name}.{node}.npz") for node in ("simulator", "attitude_controller"))
    args.overrides.setdefault("simulator", {})["timeseries"] = str(files[0])
    args.overrides.setdefault("attitude_controller", {})["timeseries"] = str(files[1])
    return files


def write_flight(path: Path, case: str, files: tuple[Path, Path], end_s: float, summary: dict) -> None:
    """Join the two nodes' files into ``path``, the steps before ``end_s`` (the landing's tick; < 0: all),
    and say so in `fly`'s ``summary``: ``timeseries``, or a failure naming the file that is missing."""
    arrays = []
    try:
        for f in files:
            with np.load(f) as data:
                arrays.append(dict(data))
    except (OSError, ValueError) as exc:
        summary.update(ok=False, failure=summary.get("failure") or f"--timeseries {path}: {f.name} was not "
                       f"written ({exc}); the node's log says why")
        return
    finally:
        for f in files:
            f.unlink(missing_ok=True)
    write(path, [(case, trace_of(*arrays, None if end_s < 0 else round(end_s * 1e9)))])
    summary["timeseries"] = str(path)


def _csv(path: Path, cols: dict[str, np.ndarray]) -> None:
    names = list(cols)
    numeric = np.column_stack([cols[k].astype(float) for k in names[1:]])
    fmt = ["%.17g"] * numeric.shape[1]        # every digit: a mean taken from the file is the summary's
    fmt[names.index("vehicle") - 1] = fmt[-1] = "%d"
    with path.open("w") as f:
        f.write(",".join(names) + "\n")
        for case in dict.fromkeys(cols["case"]):
            rows = cols["case"] == case
            label = str(case).replace('"', '""').replace("%", "%%")
            np.savetxt(f, numeric[rows], fmt=[f'"{label}",' + fmt[0]] + fmt[1:], delimiter=",")


def _pyarrow(path: Path):
    """pyarrow and its parquet module, or a ConfigError saying how to get them."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ConfigError(f"--timeseries {path}: Parquet needs pyarrow, an optional extra "
                          "(pip install .[cluster], or -r requirements-cluster.txt); or write a .csv") from None
    return pa, pq


def _parquet(path: Path, cols: dict[str, np.ndarray]) -> None:
    pa, pq = _pyarrow(path)
    table = pa.table({k: (v.astype(str) if k == "case" else v) for k, v in cols.items()})
    pq.write_table(table, path)


def read(path: Path) -> dict[str, np.ndarray]:
    """A written table back as columns (CSV or Parquet): for tests and quick looks."""
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq
        table = pq.read_table(path)
        return {k: table.column(k).to_numpy() for k in table.column_names}
    import csv
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = list(reader)
    out = {"case": np.array([r[0] for r in rows], dtype=object)}
    data = np.array([r[1:] for r in rows], dtype=float).reshape(len(rows), len(header) - 1)
    out.update({name: data[:, i] for i, name in enumerate(header[1:])})
    return out
