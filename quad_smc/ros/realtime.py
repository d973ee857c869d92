"""Operating-system settings a real-time loop asks for: how fast an idle CPU wakes up, and who runs first.

An idle CPU enters an idle state it takes time to leave: tens of microseconds
on a laptop, and on a virtual machine (the haltpoll idle driver) a halted
virtual CPU the host must reschedule (BENCHMARKS.md: what it costs a
sensor-to-command round trip here). Linux's PM QoS interface lets a process bound
that exit latency while it keeps ``/dev/cpu_dma_latency`` open with the bound
written to it, as ``cyclictest`` does; 0 makes idle CPUs poll. The request is
system-wide and ends when the file is closed (the process exiting included).

    with CpuLatencyRequest(0) as request:      # request.error says why it was not held
        run_the_loop()

A thread under SCHED_FIFO runs as soon as it is ready, ahead of every ordinary (SCHED_OTHER)
thread: on two cores shared with the tracker, a monitor and four processes' middleware threads,
that is the difference between waking at once and waiting out another process's time slice.
:func:`set_fifo_priority` puts every thread of the process there (the middleware's receive threads
with it; threads started later inherit it), as ros2_control's controller manager does for its loop.
"""
from __future__ import annotations

import gc
import os
import struct
import sys

PM_QOS_DEVICE = "/dev/cpu_dma_latency"


class CpuLatencyRequest:
    """Hold a PM QoS CPU wake-up latency bound of ``microseconds`` (negative: ask for nothing)."""

    def __init__(self, microseconds: int, device: str = PM_QOS_DEVICE):
        self.microseconds, self.device = int(microseconds), device
        self._fd: int | None = None
        self.error = ""

    @property
    def held(self) -> bool:
        return self._fd is not None

    def open(self) -> bool:
        """Place the request; False (and ``error`` set) when this system or user may not."""
        if self.microseconds < 0 or self._fd is not None:
            return self._fd is not None
        try:
            fd = os.open(self.device, os.O_WRONLY)
        except OSError as exc:
            self.error = f"cannot open {self.device}: {exc.strerror}"
            return False
        try:
            os.write(fd, struct.pack("i", self.microseconds))
        except OSError as exc:
            os.close(fd)
            self.error = f"cannot write {self.device}: {exc.strerror}"
            return False
        self._fd = fd
        return True

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "CpuLatencyRequest":
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def set_fifo_priority(priority: int, tasks_dir: str = "/proc/self/task") -> str:
    """Every thread of this process to SCHED_FIFO ``priority`` (1-99; 0: leave alone); '' or why not.

    Needs CAP_SYS_NICE or an ``rtprio`` limit (``ulimit -r``) of at least ``priority``. A thread that
    cannot be moved leaves the process as it was found: all or none.
    """
    if priority <= 0:
        return ""
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO is not available on this system"
    moved: list[tuple[int, int, int]] = []         # (thread, old policy, old priority)
    try:
        for name in os.listdir(tasks_dir):
            tid = int(name)
            try:
                old = (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            except ProcessLookupError:        # the thread ended meanwhile
                continue
            moved.append((tid, *old))
    except OSError as exc:
        for tid, policy, old_priority in moved:
            try:
                os.sched_setscheduler(tid, policy, os.sched_param(old_priority))
            except OSError:
                pass
        return f"cannot run at SCHED_FIFO priority {priority}: {exc.strerror}"
    return ""


def settle_for_real_time() -> None:
    """Make a started node's loop steadier: no full garbage collections, precise timed waits.

    Everything built at start-up (modules, numba kernels, the node) is moved out of the collector's
    reach (``gc.freeze``): a full collection of it takes milliseconds, longer than a control period.
    On Linux the thread's timer slack (50 us by default) is set to 1 ns, so a timed wait ends when
    asked, not up to 50 us later.
    """
    gc.collect()
    gc.freeze()
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            ctypes.CDLL(None).prctl(29, 1, 0, 0, 0)      # PR_SET_TIMERSLACK
        except (OSError, AttributeError):
            pass


class RealTimeHold:
    """A node's real-time requests: the PM QoS wake-up bound from construction, SCHED_FIFO once started.

    Neither is required: a request the system refuses is logged once, and the node runs on.
    """

    def __init__(self, node, wake_latency_us: int, thread_priority: int):
        self.node, self.thread_priority = node, thread_priority
        self.cpu_latency = CpuLatencyRequest(wake_latency_us)
        log = node.get_logger()
        if self.cpu_latency.open():
            log.info(f"idle CPUs held to wake within {wake_latency_us} us (/dev/cpu_dma_latency; "
                     f"parameter cpu_wake_latency_us, -1 to leave alone)")
        elif wake_latency_us >= 0:
            log.info(f"{self.cpu_latency.error}: idle CPUs may wake late (parameter cpu_wake_latency_us, "
                     f"docs/hardware.md)")

    def raise_priority(self) -> None:
        error = set_fifo_priority(self.thread_priority)
        if error:
            self.node.get_logger().warning(f"{error}: running at ordinary priority, samples may be answered "
                                           f"late under load (parameter thread_priority, docs/hardware.md)")
        elif self.thread_priority > 0:
            self.node.get_logger().info(f"running at SCHED_FIFO priority {self.thread_priority} "
                                        f"(parameter thread_priority, 0 for ordinary scheduling)")

    def close(self) -> None:
        self.cpu_latency.close()
