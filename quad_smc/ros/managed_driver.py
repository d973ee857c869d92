"""A driver that is a managed (lifecycle) node, seen from the stack: found, brought up, stood down.

A driver may be a lifecycle node (docs/hardware.md): ``configure`` opens its link, ``activate`` streams the
sensors and accepts commands, ``deactivate`` sets the motors to zero, ``shutdown`` closes it. ``fly --plant
external`` finds it in the vehicle's namespace by its ``change_state`` service, configures and activates it
before arming, and deactivates it once the vehicle is down; ``check-driver`` checks each transition. A
driver that is a plain node has no such service: nothing is driven, as before.
"""
from __future__ import annotations

import time

CHANGE_STATE = "lifecycle_msgs/srv/ChangeState"
STATES = {0: "unknown", 1: "unconfigured", 2: "inactive", 3: "active", 4: "finalized"}


def find_managed(node, namespace: str) -> str:
    """The full name of the lifecycle node in ``namespace`` (its ``change_state`` service), or ""."""
    prefix = namespace.rstrip("/") + "/"
    for name, types in node.get_service_names_and_types():
        if CHANGE_STATE in types and name.startswith(prefix) and name.endswith("/change_state"):
            return name[:-len("/change_state")]
    return ""


class ManagedDriver:
    """The lifecycle services of the driver node ``name``; ``spin(seconds)`` serves the caller's executor."""

    def __init__(self, node, name: str, spin, timeout: float = 10.0):
        from lifecycle_msgs.srv import ChangeState, GetState
        self.name, self.spin, self.timeout = name, spin, timeout
        self.get_client = node.create_client(GetState, f"{name}/get_state")
        self.change_client = node.create_client(ChangeState, f"{name}/change_state")
        self.done: list[str] = []          # the transitions made, in order

    def _answer(self, client, request):
        from .service_calls import answer
        end = time.monotonic() + self.timeout
        while not client.service_is_ready():
            self.spin(0.05)
            if time.monotonic() > end:
                raise RuntimeError(f"{client.srv_name} did not appear within {self.timeout:g} s")
        return answer(client, request, self.spin, end)

    def state(self) -> str:
        from lifecycle_msgs.srv import GetState
        return STATES.get(self._answer(self.get_client, GetState.Request()).current_state.id, "unknown")

    def change(self, transition: str) -> bool:
        """Make ``transition`` (configure, activate, deactivate, cleanup, shutdown); True when it succeeded."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        ids = {"configure": Transition.TRANSITION_CONFIGURE, "activate": Transition.TRANSITION_ACTIVATE,
               "deactivate": Transition.TRANSITION_DEACTIVATE, "cleanup": Transition.TRANSITION_CLEANUP}
        if transition == "shutdown":
            ids["shutdown"] = {"unconfigured": Transition.TRANSITION_UNCONFIGURED_SHUTDOWN,
                               "inactive": Transition.TRANSITION_INACTIVE_SHUTDOWN,
                               "active": Transition.TRANSITION_ACTIVE_SHUTDOWN}.get(self.state(), 0)
        ok = bool(self._answer(self.change_client, ChangeState.Request(
            transition=Transition(id=ids[transition]))).success)
        if ok:
            self.done.append(transition)
        return ok

    def bring_up(self) -> str:
        """Configure (when unconfigured) and activate (when inactive): "" when active, else why not."""
        state = self.state()
        for transition, before in (("configure", "unconfigured"), ("activate", "inactive")):
            if state == before:
                if not self.change(transition):
                    return f"driver {self.name}: {transition} failed (from {state})"
                state = self.state()
        return "" if state == "active" else f"driver {self.name} is {state}: expected active"
