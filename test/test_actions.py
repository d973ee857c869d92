"""quad_smc_interfaces: the four actions build into the venv with the fields docs/interfaces.md lists."""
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
