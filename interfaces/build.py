"""Build the ROS 2 interfaces the PyPI wheels lack (tf2_msgs) and this package's own (quad_smc_interfaces, the
actions) into a venv, where no ROS install provides them.

    python interfaces/build.py VENV        # builds only what does not import yet (a real Jazzy has tf2_msgs)
    python interfaces/build.py VENV --repair-only

It needs the build wheels of ``interfaces/requirements.txt`` in the venv, cmake and a C/C++ compiler. The
wheels' exported CMake targets name the include directories of the machine they were built on
(``/opt/python/cp311-cp311/include/python3.11`` and that prefix's numpy): :func:`repair` rewrites them to the
venv's own, once (a second run changes nothing). The package is built with colcon and installed into the venv
itself (its ``lib/`` is on the library path the ROS wheels set up, its site-packages on ``sys.path``).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
# package -> (the module that imports once it is built, what the stack lacks without it)
PACKAGES = {"tf2_msgs": ("msg", "the simulator publishes no /tf"),
            "quad_smc_interfaces": ("action", "the tracker serves no actions (takeoff, goto, follow, land)")}
MISSING = ".interfaces-missing"      # in the venv: why the interfaces could not be built (no compiler)
NO_TOOLS = 3                         # exit status then: `make` warns and goes on
# A build machine's Python prefix, as the wheels' CMake files carry it.
FOREIGN_PYTHON = re.compile(r"/opt/python/cp3\d+-cp3\d+/include/python3\.\d+")
FOREIGN_NUMPY = re.compile(r"/opt/python/cp3\d+-cp3\d+/lib/python3\.\d+/site-packages/numpy/(?:_core|core)/include")


def venv_python(venv: Path) -> Path:
    return venv / "bin" / "python"


def includes(python: Path) -> tuple[str, str]:
    """The Python and numpy include directories of ``python``."""
    out = subprocess.run([str(python), "-c", "import sysconfig, numpy; print(sysconfig.get_paths()['include']); "
                          "print(numpy.get_include())"], capture_output=True, text=True, check=True)
    py, np_ = out.stdout.split()
    return py, np_


def repair(share: Path, python_include: str, numpy_include: str) -> list[Path]:
    """Rewrite the build machine's include directories in ``share/*/cmake/*.cmake``; the files changed."""
    changed = []
    for path in sorted(share.glob("*/cmake/*.cmake")):
        text = path.read_text()
        fixed = FOREIGN_NUMPY.sub(numpy_include, FOREIGN_PYTHON.sub(python_include, text))
        if fixed != text:
            path.write_text(fixed)
            changed.append(path)
    return changed


def present(python: Path, package: str) -> bool:
    module = f"{package}.{PACKAGES[package][0]}"
    return subprocess.run([str(python), "-c", f"import {module}"], capture_output=True).returncode == 0


def build(venv: Path) -> int:
    python = venv_python(venv)
    missing = [p for p in PACKAGES if not present(python, p)]
    if not missing:
        print(f"interfaces: {', '.join(PACKAGES)} found; nothing to build")
        return 0
    for tool in ("cmake", "cc", "c++"):
        if shutil.which(tool) is None:
            lacks = "; ".join(PACKAGES[p][1] for p in missing)
            why = (f"building {', '.join(missing)} needs '{tool}' (install cmake and a C/C++ compiler, e.g. apt "
                   f"install cmake g++, or use a ROS 2 Jazzy install that provides them): until then {lacks}")
            print(f"interfaces: {why}", file=sys.stderr)
            (venv / MISSING).write_text(why + "\n")
            return NO_TOOLS
    py_inc, np_inc = includes(python)
    repair(venv / "share", py_inc, np_inc)
    with tempfile.TemporaryDirectory(prefix="quad-smc-interfaces-") as tmp:
        src = Path(tmp) / "src"
        src.mkdir()
        for package in missing:
            shutil.copytree(HERE / package, src / package)
        env = {**os.environ, "PATH": f"{venv / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}",
               "AMENT_PREFIX_PATH": str(venv), "CMAKE_PREFIX_PATH": str(venv)}
        env.pop("PYTHONPATH", None)
        cmd = [str(python), "-m", "colcon", "build", "--base-paths", "src", "--merge-install", "--install-base",
               str(venv), "--cmake-args", f"-DPython3_EXECUTABLE={python}", "-DBUILD_TESTING=OFF"]
        out = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True)
        if out.returncode != 0:
            text = out.stdout + out.stderr
            first = text.find("CMake Error")           # where it went wrong, not the configuring before it
            print(f"interfaces: building {', '.join(missing)} failed:\n"
                  f"{text[first:first + 3000] if first >= 0 else text[-3000:]}", file=sys.stderr)
            return 1
    if not all(present(python, p) for p in missing):
        print(f"interfaces: {', '.join(missing)} built but not importable from {python}", file=sys.stderr)
        return 1
    (venv / MISSING).unlink(missing_ok=True)
    print(f"interfaces: built {', '.join(missing)} into {venv}")
    return 0


def main(argv: list[str]) -> int:
    if not argv or argv[0].startswith("-"):
        print(__doc__.strip().splitlines()[2], file=sys.stderr)
        return 2
    venv = Path(argv[0]).resolve()
    if "--repair-only" in argv:
        changed = repair(venv / "share", *includes(venv_python(venv)))
        print(f"interfaces: {len(changed)} CMake files repaired")
        return 0
    return build(venv)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
