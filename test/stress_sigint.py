"""Start a node, stop it with SIGINT as soon as it logs, N times; count the exit codes.

    .venv/bin/python test/stress_sigint.py recorder 80      # docs/reliability.md: {0: 80}

Not a pytest module (a few minutes per node): the reliability check of a node's stop on SIGINT
(docs/reliability.md). A segfault shows as -11, with Python's fault handler trace.
"""
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    node, count = (sys.argv[1:] + ["recorder", "40"])[:2]
    codes: dict[int, int] = {}
    with tempfile.TemporaryDirectory() as work:
        for i in range(int(count)):
            env = dict(os.environ, ROS_DOMAIN_ID=str(150 + i % 50), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                       PYTHONUNBUFFERED="1", PYTHONFAULTHANDLER="1", PYTHONPATH=str(ROOT))
            log = Path(work) / "node.log"
            with open(log, "w") as out:
                proc = subprocess.Popen([sys.executable, "-m", f"quad_smc.nodes.{node}", "--ros-args", "-r",
                                         "__ns:=/quad", "--params-file", str(ROOT / "config" / "tracker.yaml")],
                                        env=env, stdout=out, stderr=subprocess.STDOUT, cwd=work)
            try:
                deadline = time.monotonic() + 60
                while "[INFO]" not in log.read_text() and proc.poll() is None and time.monotonic() < deadline:
                    time.sleep(0.2)
                proc.send_signal(signal.SIGINT)
                code = proc.wait(timeout=30)
            finally:
                if proc.poll() is None:
                    proc.kill()
            codes[code] = codes.get(code, 0) + 1
            if code != 0:
                print(f"run {i}: exit {code}\n{log.read_text()[-2000:]}", file=sys.stderr)
            shutil.rmtree(Path(work) / "flight_bag", ignore_errors=True)
    print(codes)
    return 0 if set(codes) == {0} else 1


if __name__ == "__main__":
    raise SystemExit(main())
