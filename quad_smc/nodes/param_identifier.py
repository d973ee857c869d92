"""`param_identifier`: rotor coefficients from a thrust stand (the simulator's or a real one).

Collects the stand's samples (``test_stand/rotor_speed``, ``test_stand/wrench``,
``test_stand/power``, paired by stamp and rotor frame ``rotor_i``), fits
``k_i`` on ``F = k w^2`` and ``alpha_i`` on ``P = alpha w^3`` per rotor, and
then writes ``output_file`` (a parameter file: the controller's
``model_file``, the simulator's ``truth_file``), saves the plots in
``plot_dir``, and publishes the result on ``test_stand/result`` and
/diagnostics. It fits when every rotor has ``min_samples`` and no sample has
come for ``idle_time`` (node clock), or on the ``identify`` service.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from sensor_msgs.msg import BatteryState, JointState
from std_srvs.srv import Trigger

from quad_sim.config import ConfigError, Param
from quad_sim.vehicle import ROTORS

from ..ros.messages import stamp_ns
from ..ros.node import SchemaParameters, run_node
from ..rotors.identification import MIN_SAMPLES, identify, model_yaml, plot_fits
from ..stack.parameters import EXECUTOR

SCHEMA = (
    Param("output_file", "str", "identified_rotors.yaml", "where to write the identified coefficients"),
    Param("plot_dir", "str", "", "folder for the thrust and power plots (empty: no plots)"),
    Param("min_samples", "int", 20, "samples each rotor needs before an automatic fit", low=MIN_SAMPLES,
          high=100000),
    Param("idle_time", "float", 1.0, "fit automatically after this long without a sample [s]", low=0.05,
          high=600.0),
    Param("efficiency", "float", 1.0, "motor+ESC efficiency: shaft power = electrical power x efficiency",
          low=0.05, high=1.0),
    EXECUTOR,
)

TOPICS = """topics (relative to the node's namespace, default /quad):
  subscribes test_stand/rotor_speed sensor_msgs/JointState      name rotor_i, velocity [rad/s]
             test_stand/wrench      geometry_msgs/WrenchStamped frame rotor_i, force.z thrust [N]
             test_stand/power       sensor_msgs/BatteryState    frame rotor_i, voltage [V] x current [A]
  publishes  test_stand/result      diagnostic_msgs/DiagnosticArray  one status per rotor with the fit
             /diagnostics           diagnostic_msgs/DiagnosticArray
  services   identify               std_srvs/Trigger            fit now with what was collected"""


class ParamIdentifier(Node):
    def __init__(self, **options):      # rclpy Node options: cli_args, context, ... (a container's)
        super().__init__("param_identifier", **options)
        self.params = SchemaParameters(self, SCHEMA, read_only=("executor",))
        self.partial: dict[tuple[int, int], dict] = {}
        self.samples: dict[int, list[tuple[float, float, float]]] = {r: [] for r in range(1, ROTORS + 1)}
        self.rejected = 0
        self.last_sample = None
        self.fitted_count = -1
        self.result_pub = self.create_publisher(DiagnosticArray, "test_stand/result", 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(JointState, "test_stand/rotor_speed", self._on_speed, 100)
        self.create_subscription(WrenchStamped, "test_stand/wrench", self._on_wrench, 100)
        self.create_subscription(BatteryState, "test_stand/power", self._on_power, 100)
        self.create_service(Trigger, "identify", self._on_identify)
        self.create_timer(0.1, self._check_idle)
        self.get_logger().info(f"collecting thrust-stand samples; result to {self.params['output_file']}")

    @staticmethod
    def _rotor(frame: str) -> int | None:
        if frame.startswith("rotor_") and frame[6:].isdigit() and 1 <= int(frame[6:]) <= ROTORS:
            return int(frame[6:])
        return None

    def _add(self, frame: str, stamp, key: str, value: float) -> None:
        rotor = self._rotor(frame)
        if rotor is None or not np.isfinite(value):
            self.rejected += 1
            return
        entry = self.partial.setdefault((rotor, stamp_ns(stamp)), {})
        entry[key] = value
        if len(entry) == 3:
            del self.partial[(rotor, stamp_ns(stamp))]
            if entry["speed"] > 0:
                self.samples[rotor].append((entry["speed"], entry["thrust"], entry["power"]))
            else:
                self.rejected += 1
            self.last_sample = self.get_clock().now()

    def _on_speed(self, msg: JointState) -> None:
        if len(msg.name) != 1 or len(msg.velocity) != 1:
            self.rejected += 1
            return
        self._add(msg.name[0], msg.header.stamp, "speed", float(msg.velocity[0]))

    def _on_wrench(self, msg: WrenchStamped) -> None:
        self._add(msg.header.frame_id, msg.header.stamp, "thrust", float(msg.wrench.force.z))

    def _on_power(self, msg: BatteryState) -> None:
        self._add(msg.header.frame_id, msg.header.stamp, "power", float(msg.voltage) * float(msg.current))

    def _check_idle(self) -> None:
        total = sum(len(s) for s in self.samples.values())
        if self.last_sample is None or total == self.fitted_count:
            return
        idle = (self.get_clock().now() - self.last_sample).nanoseconds / 1e9
        if idle >= self.params["idle_time"] and all(len(s) >= self.params["min_samples"]
                                                   for s in self.samples.values()):
            self.fit()

    def _on_identify(self, request, response):
        try:
            response.message = self.fit()
            response.success = True
        except ConfigError as exc:
            response.success, response.message = False, str(exc)
        return response

    def fit(self) -> str:
        short = {r: len(s) for r, s in self.samples.items() if len(s) < MIN_SAMPLES}
        if short:
            raise ConfigError(f"not enough samples to fit: {short} (at least {MIN_SAMPLES} per rotor)")
        data = {r: tuple(np.array(c) for c in zip(*s)) for r, s in self.samples.items()}
        fits = identify(data, self.params["efficiency"])
        if self.params["plot_dir"]:
            plot_fits(fits, Path(self.params["plot_dir"]), "thrust stand")
        out = Path(self.params["output_file"])      # written last: its appearance means the fit is complete
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(out.suffix + ".tmp")
        tmp.write_text(model_yaml(fits, "the thrust stand on ROS topics test_stand/*"))
        tmp.replace(out)
        self.fitted_count = sum(len(s) for s in self.samples.values())
        statuses = []
        for f in fits:
            d = f.as_dict()
            statuses.append(DiagnosticStatus(
                name=f"{self.get_fully_qualified_name()}: rotor_{f.rotor}", level=DiagnosticStatus.OK,
                message=f"k {d['k']:.5e}, alpha {d['alpha']:.5e}",
                values=[KeyValue(key=k, value=f"{v:.8g}") for k, v in d.items() if k != "rotor"]))
        msg = DiagnosticArray(status=statuses)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.result_pub.publish(msg)
        self.diag_pub.publish(msg)
        text = f"identified {len(fits)} rotors from {self.fitted_count} samples -> {out}"
        self.get_logger().info(text)
        return text


def main(args=None) -> int:
    return run_node("param_identifier", ParamIdentifier, (__doc__, SCHEMA, TOPICS), argv=args)


if __name__ == "__main__":
    raise SystemExit(main())
