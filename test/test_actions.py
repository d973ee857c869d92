"""quad_smc_interfaces: the four actions build into the venv with the fields docs/interfaces.md lists; the
command's Ctrl-C."""
from pathlib import Path

import pytest
from conftest import quad_smc_actions
from test_interfaces_doc import action_fields

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["Takeoff", "GoTo", "FollowPath", "Land"])
def test_each_action_imports_with_the_fields_of_its_definition(name):
    action = getattr(quad_smc_actions(), name)
    goal, result, feedback = action_fields(ROOT / "interfaces" / "quad_smc_interfaces" / "action" / f"{name}.action")
    for message, fields in ((action.Goal, goal), (action.Result, result), (action.Feedback, feedback)):
        declared = set(message.get_fields_and_field_types()) | {n for n in dir(message) if n.isupper()}
        assert set(fields) <= declared, (name, message.__name__, set(fields) - declared)
    assert action.Goal().__class__.__module__.startswith("quad_smc_interfaces.action")


def test_ctrl_c_while_a_goal_runs_is_a_flag_set_and_the_old_handler_put_back():
    """The command's SIGINT handler only sets a flag (a KeyboardInterrupt raised inside the executor's
    callbacks can be swallowed); it is put back after; off the main thread none is set."""
    import signal
    import threading

    from quad_smc.ros.action_calls import _on_sigint
    seen = []
    before = signal.getsignal(signal.SIGINT)
    previous = _on_sigint(lambda signum, frame: seen.append(signum))
    try:
        signal.raise_signal(signal.SIGINT)
        assert seen == [signal.SIGINT]
    finally:
        signal.signal(signal.SIGINT, previous)
    assert signal.getsignal(signal.SIGINT) is before
    result = []
    worker = threading.Thread(target=lambda: result.append(_on_sigint(lambda *a: None)))
    worker.start()
    worker.join()
    assert result == [None] and signal.getsignal(signal.SIGINT) is before
