"""`quad-smc arm | disarm [--force] | land | estop`: the controller's services from a shell.

On a ROS install `ros2 service call /quad/arm std_srvs/srv/SetBool "{data: true}"` does this; the PyPI
wheels have no `ros2` CLI, so the package ships the calls it documents. The domain and discovery range
come from the environment (`ROS_DOMAIN_ID`, `ROS_AUTOMATIC_DISCOVERY_RANGE`) as for any ROS program, or
from `--domain`.
"""
from __future__ import annotations

import os
import time

from quad_sim.config import ConfigError

RESEND_S = 2.0

# action -> (service below the namespace, request field data or None for a Trigger)
ACTIONS = {
    "arm": ("arm", True),
    "disarm": ("arm", False),          # refused in the air: force_disarm forces it
    "force_disarm": ("force_disarm", None),
    "land": ("land", None),
    "estop": ("emergency_stop", None),
}


def call(action: str, namespace: str = "/quad", domain: int | None = None, timeout: float = 10.0) -> tuple[bool, str]:
    """Call the controller's service for ``action``; (success, message) of its answer.

    No service within ``timeout`` s, or no answer, is a :class:`ConfigError` naming the service and domain."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import SetBool, Trigger

    if action not in ACTIONS:
        raise ConfigError(f"unknown action {action!r}: expected one of {', '.join(ACTIONS)}")
    if domain is not None and not 0 <= domain <= 232:
        raise ConfigError(f"--domain: expected a ROS domain id from 0 to 232, got {domain}")
    service, data = ACTIONS[action]
    name = f"{namespace.rstrip('/')}/{service}"
    where = f"ROS domain {domain if domain is not None else os.environ.get('ROS_DOMAIN_ID', '0')}"
    srv_type, request = (Trigger, Trigger.Request()) if data is None else (SetBool, SetBool.Request(data=data))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = rclpy.create_node(f"quad_smc_{action}_{os.getpid()}", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        client = node.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise ConfigError(f"no service {name} in {where} within {timeout:g} s: is the attitude_controller "
                              "running there (same ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE)?")
        try:
            reply = answer(client, request, lambda seconds: executor.spin_once(timeout_sec=seconds),
                           time.monotonic() + timeout, resend_s=RESEND_S)
        except RuntimeError:
            raise ConfigError(f"{name} in {where} did not answer within {timeout:g} s") from None
        return bool(reply.success), reply.message
    finally:
        context.try_shutdown()


def answer(client, request, spin, deadline: float, dead=lambda: "", resend_s: float = 5.0):
    """The answer of ``client``'s service to ``request``, spinning with ``spin(seconds)`` meanwhile. Asked
    again every ``resend_s`` without an answer: a client that sees the service may not yet be matched on
    the service's side, and the answer is then lost (seen under load). RuntimeError when ``dead()`` names a
    reason to give up, or at ``deadline`` (time.monotonic)."""
    future, asked = client.call_async(request), time.monotonic()
    while not future.done():
        spin(0.1)
        why = dead()
        if why:
            raise RuntimeError(why)
        if time.monotonic() > deadline:
            raise RuntimeError(f"{client.srv_name} did not answer in time")
        if time.monotonic() - asked > resend_s:
            client.remove_pending_request(future)
            future, asked = client.call_async(request), time.monotonic()
    return future.result()


def arm_until(client, request, spin, deadline: float, dead=lambda: "", interrupted=lambda: False,
              retry_s: float = 0.2):
    """Ask ``client`` (a SetBool arm service) until it accepts ``request`` or ``deadline`` passes; the accepted
    answer. A refusal (a pre-arm check failing) is asked again every ``retry_s``; at the deadline the error
    names the last refusal, which says why, rather than the unanswered last call."""
    refused = ""
    while True:
        try:
            reply = answer(client, request, spin, deadline, dead)
        except RuntimeError:
            if refused and not dead():
                raise RuntimeError(f"{refused} (asked until the deadline)") from None
            raise
        if reply.success:
            return reply
        refused = reply.message or f"{client.srv_name} refused"
        if time.monotonic() > deadline or interrupted():
            raise RuntimeError(refused)
        spin_for(spin, retry_s)


def spin_for(spin, seconds: float) -> None:
    """Take what comes for ``seconds`` of wall time, in calls of ``spin(0.05)``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        spin(0.05)
