"""The other supported Pythons: for each one on this machine, a fresh venv from the pinned requirements, the
package and the interfaces installed as `make` installs them, the fast suite's smoke tests (marker ``smoke``,
test/conftest.py; ``--full``: the whole fast suite, `make test-fast`'s markers) and one short lockstep flight.
Without the cluster extra (requirements-cluster.txt: Dask, cma, pyarrow), so these runs also show that the
package and its suite need none of it (the tests of the extra skip there).

    python .ci/pythons.py            # every supported version but the one running this: the smoke tests
    python .ci/pythons.py 3.13       # just these
    python .ci/pythons.py --full     # the whole fast suite instead of its smoke tests

A supported version this machine lacks is reported (NOT CHECKED), never skipped in silence. Exit status 1 when
a check failed, 0 otherwise.
"""
from __future__ import annotations

import glob
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SUPPORTED = ("3.11", "3.12", "3.13")
# The ROS wheels' start-up hook re-runs Python once with LD_LIBRARY_PATH set to its venv's libraries, and marks
# the environment done: another venv's Python must not inherit either, or it loads this venv's libraries.
CLEAN_ENV = {k: v for k, v in os.environ.items() if k not in ("_ROS_WHEELS_BOOTSTRAP_COMPLETE", "LD_LIBRARY_PATH")}


def find(version: str) -> str | None:
    """An interpreter of ``version`` that runs: on PATH, else under pyenv's versions."""
    candidates = [shutil.which(f"python{version}")]
    root = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv"))
    candidates += sorted(glob.glob(str(root / "versions" / f"{version}.*" / "bin" / f"python{version}")))
    for exe in filter(None, candidates):
        out = subprocess.run([exe, "-c", "import sys; print('%d.%d' % sys.version_info[:2])"], capture_output=True,
                             text=True, env=CLEAN_ENV)
        if out.returncode == 0 and out.stdout.strip() == version:
            return exe
    return None


def run(cmd: list[str], log, **kw) -> int:
    log.write(f"$ {' '.join(map(str, cmd))}\n")
    log.flush()
    return subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=CLEAN_ENV, **kw).returncode


def check(version: str, exe: str, full: bool = False) -> dict:
    """Venv, install, fast suite, flight: what passed, how long each took."""
    started, out = time.monotonic(), {"python": version, "interpreter": exe}
    with tempfile.TemporaryDirectory(prefix=f"quad-smc-py{version}-") as tmp:
        venv, logfile = Path(tmp) / "venv", Path(tmp) / "log.txt"
        py = venv / "bin" / "python"
        with open(logfile, "w") as log:
            pip = [str(py), "-m", "pip", "--disable-pip-version-check", "install", "--quiet"]
            steps = [("venv", [exe, "-m", "venv", str(venv)]),
                     ("requirements", pip + ["-r", str(ROOT / "requirements.txt")]),
                     ("package", pip + ["--no-deps", "--no-build-isolation", "--force-reinstall", str(ROOT)])]
            for name, cmd in steps:
                if run(cmd, log, cwd=tmp) != 0:
                    return {**out, "ok": False, "failed": name, "log": logfile.read_text()[-3000:]}
            if run([str(py), "-c", "import tf2_msgs.msg, quad_smc_interfaces.action"], log) != 0:  # as make: what lacks
                for name, cmd in (("interface wheels", pip + ["-r", str(ROOT / "interfaces" / "requirements.txt")]),
                                  ("interfaces", [str(py), str(ROOT / "interfaces" / "build.py"), str(venv)])):
                    if run(cmd, log, cwd=tmp) != 0:
                        return {**out, "ok": False, "failed": name, "log": logfile.read_text()[-3000:]}
            shutil.rmtree(ROOT / "build", ignore_errors=True)
            for info in ROOT.glob("*.egg-info"):
                shutil.rmtree(info, ignore_errors=True)
            t = time.monotonic()
            workers = str(min(os.cpu_count() or 2, 4))            # as `make test-fast` runs it
            suite = subprocess.run([str(py), "-m", "pytest", "-q", "-m", "unit or node" if full else "smoke",
                                    "-n", workers, "-p", "no:cacheprovider", "--durations=25"],
                                   cwd=ROOT, capture_output=True, text=True, env=CLEAN_ENV)
            out["fast_suite"] = suite.stdout.strip().splitlines()[-1] if suite.stdout.strip() else suite.stderr[-500:]
            out["fast_suite_s"] = round(time.monotonic() - t, 1)
            if suite.returncode != 0:
                return {**out, "ok": False, "failed": "fast suite", "log": (suite.stdout + suite.stderr)[-3000:]}
            t = time.monotonic()
            fly = subprocess.run([str(venv / "bin" / "quad-smc"), "fly", "--mission", "hover", "--duration", "12",
                                  "--json"], cwd=tmp, capture_output=True, text=True, timeout=600, env=CLEAN_ENV)
            out["flight_s"] = round(time.monotonic() - t, 1)
            try:
                summary = json.loads(fly.stdout.strip().splitlines()[-1])
            except (IndexError, json.JSONDecodeError):
                return {**out, "ok": False, "failed": "flight", "log": (fly.stdout + fly.stderr)[-3000:]}
            out["flight"] = {k: summary.get(k) for k in ("ok", "failure", "armed_at_s", "roll_mean_deg", "rtf")}
            if fly.returncode != 0 or not summary.get("ok"):
                return {**out, "ok": False, "failed": "flight"}
    return {**out, "ok": True, "total_s": round(time.monotonic() - started, 1)}


def main(argv: list[str]) -> int:
    mine = "%d.%d" % sys.version_info[:2]
    full = "--full" in argv
    argv = [a for a in argv if a != "--full"]
    wanted = argv or [v for v in SUPPORTED if v != mine]
    unknown = [v for v in wanted if v not in SUPPORTED]
    if unknown:
        print(f"pythons: {', '.join(unknown)} not supported (expected some of {', '.join(SUPPORTED)})", file=sys.stderr)
        return 2
    failed = False
    for version in wanted:
        exe = find(version)
        if exe is None:
            print(f"python {version}: NOT CHECKED: no interpreter found on this machine (PATH, pyenv)", flush=True)
            continue
        result = check(version, exe, full)
        failed |= not result["ok"]
        print(f"python {version}: {'OK' if result['ok'] else 'FAILED at ' + result['failed']} "
              f"({exe}): {json.dumps({k: v for k, v in result.items() if k not in ('log', 'python', 'interpreter')})}",
              flush=True)
        if not result["ok"] and result.get("log"):
            print(result["log"])
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
