"""`quad-smc sweep` and `quad-smc tune`: designs flown whole, exactly once, the same on any engine."""
import contextlib
import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import optional_import

from quad_sim.config import ConfigError
from quad_sim.sensors import load_sensor_config
from quad_sim.vehicle import load_vehicle
from quad_smc.control.gains import load_gains
from quad_smc.offline import sweep
from quad_smc.offline.simulation import Scenario

pytestmark = pytest.mark.unit
ROOT = Path(__file__).resolve().parents[1]


def cli(*args, ok=(0,)):
    """``quad-smc ARGS`` in this process (the JIT kernels load once): exit code, stdout, stderr."""
    from quad_smc.cli import main
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(list(args))
    out = SimpleNamespace(returncode=code, stdout=stdout.getvalue(), stderr=stderr.getvalue())
    assert out.returncode in ok, out.stderr[-3000:]
    return out


def flights(folder: Path) -> list[dict]:
    with (folder / "flights.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def base(duration=6.0):
    v = load_vehicle("large")
    return Scenario(v, load_gains("large"), "smc_oc", sensors=load_sensor_config(), duration=duration)


def test_a_grid_flies_every_point_with_its_seeds_and_the_gain_shows(tmp_path):
    design = sweep.grid({"C": [0.0, 1.0], "spread": [5.0]}, seeds=8)
    res = sweep.run_sweep(base(), design, tmp_path / "s")
    rows = flights(tmp_path / "s")
    assert res.flights == len(rows) == 16 and res.chunks_run == 2
    assert sorted((int(r["point"]), int(r["seed"])) for r in rows) == [(p, s) for p in (0, 1) for s in range(8)]
    off = {c: np.median([float(r["offset_deg"]) for r in rows if float(r["C"]) == c]) for c in (0.0, 1.0)}
    assert off[0.0] > 0.3 and off[1.0] < 0.1, off              # no offset cancellation: the SMC's offset
    ratios = np.array([[float(r[f"k_{i}"]) for i in range(1, 5)] for r in rows])
    assert (np.abs(ratios - 1.0) <= 0.05 + 1e-12).all() and ratios.std() > 0.01    # drawn within +-5 %


def test_a_point_flies_the_same_whatever_the_chunking(tmp_path):
    design = sweep.grid({"spread": [2.0, 8.0], "noise": [0.0, 1.0]}, seeds=4)
    sweep.run_sweep(base(), design, tmp_path / "one", chunk_points=1)
    sweep.run_sweep(base(), design, tmp_path / "all", chunk_points=4)
    assert flights(tmp_path / "one") == flights(tmp_path / "all")


def test_a_killed_sweep_started_again_flies_each_flight_exactly_once(tmp_path):
    out = tmp_path / "sweep"
    args = ["sweep", "--out", str(out), "--axis", "C=0.5,1,2", "--axis", "spread=2,5", "--seeds", "16",
            "--duration", "6", "--json"]
    proc = subprocess.Popen([sys.executable, "-m", "quad_smc.cli", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 200
        while time.monotonic() < deadline and len(list((out / "chunks").glob("*.csv"))) < 2:
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGKILL)                      # no chance to tidy up: a crash
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(30)
    written = len(list((out / "chunks").glob("*.csv")))
    assert 2 <= written < 6, written
    doc = json.loads(cli(*args).stdout)
    assert doc["chunks_skipped"] == written and doc["chunks_run"] == 6 - written
    rows = flights(out)
    keys = [(r["point"], r["seed"]) for r in rows]
    assert len(keys) == len(set(keys)) == 6 * 16
    # ... and they are the flights an uninterrupted sweep flies.
    cli(*[a if a != str(out) else str(tmp_path / "whole") for a in args])
    assert rows == flights(tmp_path / "whole")


def test_another_design_in_the_same_folder_is_refused(tmp_path):
    cli("sweep", "--out", str(tmp_path), "--axis", "C=1", "--seeds", "2", "--duration", "6")
    out = cli("sweep", "--out", str(tmp_path), "--axis", "C=2", "--seeds", "2", "--duration", "6", ok=(2,))
    assert "holds another sweep" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize("axis,needle", [("gain=1", "NAME one of lambda, M, C, spread, noise"),
                                         ("C=a,b", "must be numbers"), ("spread=80", "within 0 to 50"),
                                         ("C=2..1", "LO < HI")])
def test_a_bad_axis_is_named(axis, needle):
    with pytest.raises(ConfigError, match=needle):
        sweep.parse_axis(axis)


def test_a_random_design_draws_within_its_ranges():
    d = sweep.random_design({"C": (0.1, 3.0), "noise": [0.0, 2.0]}, samples=50, seeds=1, seed=3)
    assert len(d.points) == 50
    assert all(0.1 <= p.values["C"] <= 3.0 and p.values["noise"] in (0.0, 2.0) for p in d.points)
    assert d.points == sweep.random_design({"C": (0.1, 3.0), "noise": [0.0, 2.0]}, 50, 1, seed=3).points
    with pytest.raises(ConfigError, match="range LO..HI is for --design random"):
        sweep.grid({"C": (0.1, 3.0)}, 1)


def test_two_dask_workers_fly_the_rows_this_process_flies(tmp_path):
    optional_import("dask.distributed", "the cluster extra: pip install .[cluster]")
    args = ["--axis", "C=0.5,1", "--axis", "spread=5,10", "--seeds", "8", "--duration", "6", "--json"]
    here = json.loads(cli("sweep", "--out", str(tmp_path / "here"), *args).stdout)
    dask = json.loads(cli("sweep", "--out", str(tmp_path / "dask"), "--workers", "2", *args).stdout)
    assert here["workers"] == 1 and dask["workers"] == 2 and dask["chunks_run"] == 4
    assert flights(tmp_path / "here") == flights(tmp_path / "dask")
    assert (tmp_path / "dask" / "flights.parquet").is_file() and (tmp_path / "dask" / "sweep_offsets.png").is_file()


def test_a_sweep_flies_on_the_workers_of_a_scheduler_given_by_its_address(tmp_path):
    distributed = optional_import("dask.distributed", "the cluster extra: pip install .[cluster]")
    args = ["--axis", "C=1", "--axis", "spread=5,10", "--seeds", "4", "--duration", "6", "--json"]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        doc = json.loads(cli("sweep", "--out", str(tmp_path / "remote"), "--scheduler", c.scheduler_address,
                             *args).stdout)
    here = json.loads(cli("sweep", "--out", str(tmp_path / "here"), *args).stdout)
    assert doc["workers"] == 1 and doc["chunks_run"] == here["chunks_run"] == 2
    assert flights(tmp_path / "remote") == flights(tmp_path / "here")


def test_without_dask_a_cluster_sweep_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)      # import fails as if not installed
    with pytest.raises(ConfigError, match=r"pip install \.\[cluster\]"):
        sweep.DaskEngine(2)


def test_tune_raises_a_poor_offset_cancellation_gain_and_writes_a_gains_file_the_controller_loads(tmp_path):
    optional_import("cma", "the cluster extra: pip install .[cluster]")
    gains = tmp_path / "tuned.yaml"
    poor = "attitude_controller:gains.smc_oc.C=[6.0,6.0,6.0,20.0]"            # a tenth of roll and pitch
    doc = json.loads(cli("tune", "--vehicle", "large", "--param", poor, "--draws", "8", "--generations", "4",
                         "--population", "6", "--duration", "8", "-o", str(gains), "--json").stdout)
    assert doc["offset_deg"] < 0.5 * doc["start"]["offset_deg"], doc
    assert doc["factors"]["C"] > 1.5 and doc["evaluations"] == 1 + 4 * 6
    tuned = load_gains(gains)                                   # what `--gains` and `--params-file` take
    assert tuned["gains.smc_oc.C"][0] == pytest.approx(6.0 * doc["factors"]["C"])
    assert tuned["gains.smc_oc.C"][2:] == [6.0, 20.0]                     # yaw and altitude untouched
    s = json.loads(cli("simulate", "--gains", str(gains), "--duration", "8", "--json").stdout)
    assert s["stable"]
