"""What the lean executor leans on without touching rclpy's private API: whether this rclpy is one it was
written against, and the wait for an answer due within a fraction of a millisecond."""
import functools
import os
import time

LEAN_TESTED_RCLPY = ("7.1.",)        # the versions LeanExecutor's private calls were written against


def poll_until(serve, until, end: float) -> bool:
    """``serve()`` (take what is ready, without sleeping) until ``until()`` or monotonic ``end``, yielding the
    CPU between rounds; True if ``until()``. For an answer due within a fraction of a millisecond."""
    while not until():
        serve()
        if until():
            return True
        if time.monotonic() >= end:
            return False
        os.sched_yield()
    return True


@functools.lru_cache(maxsize=1)
def rclpy_version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    for dist in ("ros-jazzy-rclpy", "rclpy"):
        try:
            return version(dist)
        except PackageNotFoundError:
            continue
    return "unknown"


def lean_refusal() -> str:
    """Why the lean executor cannot run here ("" when it can)."""
    found = rclpy_version()
    if not found.startswith(LEAN_TESTED_RCLPY):
        return (f"executor 'lean' reaches into rclpy's private API and was tested with rclpy "
                f"{', '.join(v + 'x' for v in LEAN_TESTED_RCLPY)} only; this is rclpy {found}: use 'events' or "
                f"'single'")
    return ""
