"""`quad-smc arm | disarm | estop`: the controller's services called as the README's by-hand flight does."""
import subprocess
import sys
import threading

import pytest
from ros_harness import ROOT, next_domain, probe, ros_env

from quad_sim.config import ConfigError

pytestmark = pytest.mark.node


@pytest.fixture
def controller_services(monkeypatch):
    """A stand-in for the controller's two services, spun in a thread; what they were asked, in order."""
    from std_srvs.srv import SetBool, Trigger
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain, asked = next_domain(), []

    def arm(req, res):
        asked.append(("arm", req.data))
        res.success, res.message = req.data, "armed" if req.data else "refused: a test says no"
        return res

    def estop(req, res):
        asked.append(("emergency_stop", None))
        res.success, res.message = True, "emergency stop"
        return res

    def land(req, res):
        asked.append(("land", None))
        res.success, res.message = True, "landing"
        return res

    with probe(domain, "fake_controller") as p:
        p.node.create_service(SetBool, "/quad/arm", arm)
        p.node.create_service(Trigger, "/quad/emergency_stop", estop)
        p.node.create_service(Trigger, "/quad/land", land)
        stop = threading.Event()
        spinner = threading.Thread(target=lambda: [p.executor.spin_once(timeout_sec=0.05)
                                                   for _ in iter(stop.is_set, True)])
        spinner.start()
        try:
            yield domain, asked
        finally:
            stop.set()
            spinner.join()


def test_each_action_calls_its_service_and_reports_the_answer(controller_services):
    from quad_smc.ros.service_calls import call
    domain, asked = controller_services
    assert call("arm", domain=domain) == (True, "armed")
    assert call("disarm", domain=domain) == (False, "refused: a test says no")
    assert call("land", domain=domain) == (True, "landing")
    assert call("estop", domain=domain) == (True, "emergency stop")
    assert asked == [("arm", True), ("arm", False), ("land", None), ("emergency_stop", None)]


def test_the_command_line_exits_by_the_answer(controller_services):
    domain, asked = controller_services
    run = [sys.executable, "-m", "quad_smc.cli"]
    ok = subprocess.run(run + ["arm"], env=ros_env(domain), cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and ok.stdout.strip() == "arm: accepted: armed", ok
    no = subprocess.run(run + ["disarm", "--domain", str(domain)], env=ros_env(0), cwd=ROOT, capture_output=True,
                        text=True, timeout=60)     # --domain over ROS_DOMAIN_ID
    assert no.returncode == 1 and "refused" in no.stdout, no
    assert asked == [("arm", True), ("arm", False)]


def test_no_controller_is_one_line_naming_the_service_and_domain(monkeypatch):
    from quad_smc.ros.service_calls import call
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain = next_domain()
    with pytest.raises(ConfigError, match=rf"no service /other/arm in ROS domain {domain} within 0.5 s"):
        call("arm", namespace="/other", domain=domain, timeout=0.5)
    with pytest.raises(ConfigError, match="expected a ROS domain id from 0 to 232, got 300"):
        call("arm", domain=300)


class SilentAfterRefusals:
    """An arm service that refuses ``refusals`` times, then never answers (a host too slow to answer in time)."""
    srv_name = "/quad/arm"

    def __init__(self, refusals):
        from rclpy.task import Future
        self.future_type, self.refusals, self.asked = Future, refusals, 0

    def call_async(self, request):
        future, self.asked = self.future_type(), self.asked + 1
        if self.asked <= self.refusals:
            future.set_result(type("Reply", (), {"success": False, "message": "arming refused: no valid range "
                                                 "sample yet (pre-arm check)"})())
        return future

    def remove_pending_request(self, future):
        pass


def test_arming_asked_until_the_deadline_names_the_last_refusal_not_the_unanswered_call():
    import time

    from quad_smc.ros.service_calls import arm_until
    client = SilentAfterRefusals(3)
    with pytest.raises(RuntimeError) as err:
        arm_until(client, None, time.sleep, time.monotonic() + 1.0, retry_s=0.01)
    assert client.asked >= 4 and "arming refused: no valid range sample" in str(err.value), err.value
    with pytest.raises(RuntimeError) as err:          # never answered at all: that is what it says
        arm_until(SilentAfterRefusals(0), None, time.sleep, time.monotonic() + 0.3)
    assert str(err.value) == "/quad/arm did not answer in time"
