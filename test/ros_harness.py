"""Start node processes in a private ROS domain, probe them, and always tear them down."""
from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"

#: Put before a script a test runs in a fresh interpreter: ``kernels()``, how many compiled overloads each numba
#: kernel of the package's loaded modules has (more after a call: that call compiled, or loaded from the cache).
KERNELS = """
import sys

def kernels():
    return {obj.py_func.__qualname__: len(obj.overloads) for name, mod in list(sys.modules.items())
            if name.startswith(("quad_smc", "quad_sim")) for obj in list(vars(mod).values())
            if hasattr(obj, "overloads") and hasattr(obj, "py_func")}
"""
# One block of ten domain ids per test process, one id per graph within it, chosen by pid. pytest-xdist's
# workers (gw0, gw1, ...) take consecutive blocks from their parent's pid, so no two of one run share a domain.
_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "gw")[2:]
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
_BLOCK = (os.getppid() * _WORKERS + int(_WORKER)) % 12 if _WORKER.isdigit() else os.getpid() % 12
_BASE = 100 + _BLOCK * 10
_ids = itertools.count()


def console_scripts() -> dict[str, str]:
    """The installed package's console scripts (setup.py's entry points): name -> ``module:function``."""
    from importlib.metadata import distribution
    return {e.name: e.value for e in distribution("quad_smc").entry_points if e.group == "console_scripts"}


def next_domain() -> int:
    return _BASE + next(_ids) % 10


def ros_env(domain: int) -> dict:
    return {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "PYTHONUNBUFFERED": "1"}


def params_file(tmp: Path, name: str, values: dict) -> Path:
    from quad_smc.stack.description import write_params
    return write_params(tmp, name, values)


def node_cmd(node: str, *param_files: Path, ns: str = "/quad", extra: tuple = ()) -> list[str]:
    cmd = [sys.executable, "-m", f"quad_smc.nodes.{node}", "--ros-args", "-r", f"__ns:={ns}"]
    for p in param_files:
        cmd += ["--params-file", str(p)]
    return cmd + list(extra)


class Graph:
    """Node processes in one domain; ``stop()`` (also on failure) ends every one of them."""

    def __init__(self, domain: int, tmp: Path):
        self.domain, self.tmp, self.env = domain, tmp, ros_env(domain)
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, cmd: list[str]) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "w")
        proc = subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text()

    def policies(self, name: str) -> set[int]:
        """The scheduling policies of a running node's threads (os.SCHED_OTHER, os.SCHED_FIFO, ...)."""
        pid, out = self.procs[name].pid, set()
        for tid in os.listdir(f"/proc/{pid}/task"):
            try:
                out.add(os.sched_getscheduler(int(tid)))
            except ProcessLookupError:
                pass
        return out

    def stop(self, name: str | None = None, sig=signal.SIGINT, timeout: float = 10.0) -> dict[str, int]:
        names = [name] if name else list(self.procs)
        for n in names:
            if self.procs[n].poll() is None:
                self.procs[n].send_signal(sig)
        codes = {}
        for n in names:
            try:
                codes[n] = self.procs[n].wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.procs[n].pid, signal.SIGKILL)
                codes[n] = self.procs[n].wait()
        return codes


def described(sim: dict | None = None, ctl: dict | None = None, trk: dict | None = None, vehicle: str = "large"):
    """The stack description's nodes (quad_smc.stack.description) for ``vehicle``, with these per-node overrides."""
    from quad_smc.stack.description import StackArgs, describe
    overrides = {"simulator": sim or {}, "attitude_controller": ctl or {}, "position_tracker": trk or {}}
    return describe(StackArgs(vehicle=vehicle, overrides=overrides))


def start_node(graph: Graph, node) -> subprocess.Popen:
    """One node of the description, its own parameters in a file of the graph's folder."""
    return graph.start(node.name, node_cmd(node.executable, *node.params_files,
                                           params_file(graph.tmp, node.name, node.params), ns=node.namespace))


def start_simulator(graph: Graph, sim: dict | None = None, vehicle: str = "large") -> None:
    """The simulator; unless told otherwise, time starts once the controller and the tracker listen."""
    start_node(graph, next(n for n in described(sim=sim, vehicle=vehicle) if n.name == "simulator"))


def standard_stack(graph: Graph, sim: dict | None = None, ctl: dict | None = None, trk: dict | None = None,
                   vehicle: str = "large", simulator: bool = True) -> None:
    """The described stack; no tracker unless ``trk`` is given; ``simulator=False`` leaves the simulator to
    :func:`start_simulator` later."""
    if trk is None:             # no tracker: no setpoint to wait for in a lockstep step
        sim = {"lockstep_inputs": ["sonar/range"], **(sim or {})}
    for node in described(sim, ctl, trk, vehicle):
        if (node.name == "simulator" and not simulator) or (node.name == "position_tracker" and trk is None):
            continue
        start_node(graph, node)


@contextmanager
def graph(tmp: Path):
    g = Graph(next_domain(), tmp)
    try:
        yield g
    finally:
        g.stop()


class Probe:
    """An rclpy node in the test process, in the graph's domain, with its own context."""

    def __init__(self, domain: int, name: str = "probe"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._clients = {}          # service name -> client, made once: each new client is discovered anew

    def spin_until(self, condition, timeout: float, step: float = 0.05) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=step)
        return condition()

    def call(self, srv_type, name: str, request, timeout: float = 20.0, resend_after: float = 5.0):
        """Call once the service is ready; ask again every ``resend_after`` s without an answer: a client
        that sees the service may not be matched on the service's side yet, and its answer is then lost
        (seen under load, here and by others with rclcpp clients; asked again, the service answers)."""
        client = self._clients.get(name) or self.node.create_client(srv_type, name)
        self._clients[name] = client
        assert self.spin_until(client.service_is_ready, timeout), f"service {name} not available"
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            future = client.call_async(request)
            if self.spin_until(future.done, min(resend_after, end - time.monotonic())):
                return future.result()
            client.remove_pending_request(future)
        raise AssertionError(f"service {name} did not answer")

    def arm(self, name: str = "/quad/arm", timeout: float = 60.0):
        """Arm once the pre-arm checks pass (a fresh IMU sample, a range sample, level, a setpoint): a
        refusal, with its reason, is asked again until ``timeout``; the accepted answer. Asked again soon
        (in lockstep simulated time runs several times faster than the wall clock); call
        :meth:`wait_for_service` before the simulator starts so that no discovery delays it."""
        from std_srvs.srv import SetBool
        end = time.monotonic() + timeout
        while True:
            answer = self.call(SetBool, name, SetBool.Request(data=True), timeout=max(end - time.monotonic(), 1.0),
                               resend_after=0.5)
            if answer.success or time.monotonic() > end:
                assert answer.success, f"arming refused for {timeout:g} s: {answer.message}"
                return answer
            self.spin_until(lambda: False, 0.02)

    def wait_for_service(self, srv_type, name: str, timeout: float = 60.0) -> None:
        client = self._clients.get(name) or self.node.create_client(srv_type, name)
        self._clients[name] = client
        assert self.spin_until(client.service_is_ready, timeout), f"service {name} not available"

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


@contextmanager
def probe(domain: int, name: str = "probe"):
    p = Probe(domain, name)
    try:
        yield p
    finally:
        p.close()


def arming_of(node) -> list[float]:
    """Subscribe ``node`` to /diagnostics; the list it returns gets the controller's ``armed_at_s`` (simulated
    s) once the controller reports it: when it armed, whatever wall-clock moment the request was made at."""
    from diagnostic_msgs.msg import DiagnosticArray
    armed: list[float] = []

    def on_diag(m):
        for status in m.status:
            value = {v.key: v.value for v in status.values}.get("armed_at_s")
            if status.name.endswith("attitude_controller") and value and not armed:
                armed.append(float(value))
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    return armed


def may_raise_priority(priority: int = 50) -> bool:
    """Whether a process started here may move itself to SCHED_FIFO ``priority``."""
    import resource
    return os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= priority


# ------------------------------------------------------------------ `quad-smc fly`, and against offline

def fly(*args):
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "fly", "--json", "--domain", str(next_domain()),
                          *args], capture_output=True, text=True, timeout=600)
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 1, out.stdout + out.stderr          # one JSON object, nothing else, on stdout
    return out.returncode, json.loads(lines[0])


def same_table(tmp_path, fly_options: tuple, *options: str, prefix: bool = False,
               arm_at: str = "0.5") -> tuple[str, dict, Path, dict]:
    """`fly --timeseries` and `simulate --timeseries` of one flight (armed at ``arm_at`` s): '' when the two
    files are the same bytes (``prefix``: the offline one, which ends with a waypoint mission, begins the other),
    else where they first differ (a line of each); with `fly`'s summary, the offline table and its summary."""
    ros, offline = tmp_path / "ros.csv", tmp_path / "offline.csv"
    flown = ("--arm-at", arm_at, *options)
    code, s = fly(*flown, *fly_options, "--timeseries", str(ros))
    assert s.get("timeseries") == str(ros), s
    out = subprocess.run([sys.executable, "-m", "quad_smc.cli", "simulate", "--json", *flown,
                          "--timeseries", str(offline)], capture_output=True, text=True, timeout=300)
    assert out.returncode in (0, 1) and offline.exists(), out.stderr         # 1: a flight that ended in a stop
    a, b = ros.read_text().splitlines(), offline.read_text().splitlines()
    assert len(b) > 1000 and (len(a) >= len(b) if prefix else len(a) == len(b)), (len(a), len(b))
    s["code"] = code
    differ = next((f"line {n + 1}:\n{x}\n{y}" for n, (x, y) in enumerate(zip(a, b)) if x != y), "")
    return differ, s, offline, json.loads(out.stdout)
