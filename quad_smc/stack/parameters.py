"""The parameters of the stack's nodes, as schemas, with no ROS in them.

The nodes declare them (with descriptors: type, range, description); `quad-smc fly`,
the launch file and the stack description check overrides against them; the
docs list them (docs/interfaces.md).
"""
from __future__ import annotations

from dataclasses import replace

from quad_sim.config import ConfigError, Param
from quad_sim.runtime import PLANT_SCHEMA, check_plant_params

from ..control.gains import GAIN_SCHEMA
from ..control.safety import SAFETY_SCHEMA
from ..mission.geofence import FENCE_SCHEMA, check_limits
from ..mission.tracker import TRACKER_SCHEMA, check_waypoints
from .names import EXECUTORS

CPU_WAKE_LATENCY = Param(
    "cpu_wake_latency_us", "int", 0, "bound on how long an idle CPU takes to wake, held while the node runs "
    "(PM QoS, /dev/cpu_dma_latency, as cyclictest does; system-wide; needs write access to it): 0 = idle CPUs "
    "poll, the lowest latency and the most power; -1 = leave the system's setting [us]", low=-1, high=1_000_000)
THREAD_PRIORITY = Param(
    "thread_priority", "int", 0, "run every thread of the node (its middleware threads too) at this SCHED_FIFO "
    "priority once started, ahead of every ordinary process (on a small computer they may then lag: a recorder, "
    "a viewer); needs CAP_SYS_NICE or an rtprio limit (docs/hardware.md); 0 = ordinary scheduling", low=0, high=99)

EXECUTOR = Param(
    "executor", "str", "events", "the executor the node spins on when run alone (in a `stack` container, the "
    "container's): events (rclpy.experimental.EventsExecutor) or single (SingleThreadedExecutor), rclpy's public "
    "API (docs/composition.md)",
    choices=EXECUTORS)

CDR_CODEC = Param(
    "cdr_codec", "bool", True, "publish and take the stack's topics (IMU, command, sonar, odometry, setpoint, "
    "/tf, /clock) as CDR bytes through the package's codec (quad_smc/ros/cdr_codecs.py) instead of message objects; "
    "the same messages on the wire either way (BENCHMARKS.md: what it buys)")

# ------------------------------------------------------------------ simulator
# The controller's inputs a lockstep step waits for (topics as the controller names them, its input_ack).
LOCKSTEP_INPUTS = ("sonar/range", "odom", "setpoint", "/clock")
#: Both the simulator and the controller record their side of each step into such a file, which
#: `quad-smc fly --timeseries` joins into one table (simulation.trace_of).
TIMESERIES = Param("timeseries", "str", "", "record every step and write it to this file (NumPy .npz) when the "
                   "node stops, for `quad-smc fly --timeseries`; empty: off")
SIMULATOR_SCHEMA = PLANT_SCHEMA + (
    Param("lockstep", "bool", True, "wait for the command answering each IMU sample before stepping on; "
          "simulated time holds at the first sample until a controller answers it"),
    Param("lockstep_timeout", "float", 0.5, "wall time to wait for that command before stepping on (the first "
          "sample: before sending it again) [s]", low=0.001, high=60.0),
    Param("lockstep_inputs", "str[]", [], "in lockstep, the controller's inputs each step waits for before its IMU "
          "sample: each sonar/range or odom sample, and the setpoint answering each odometry sample, sent first and "
          "acknowledged by the controller on input_ack (the first step's are sent again until they are); /clock: "
          "each /clock of a step without an IMU sample, acknowledged once the controller's clock-driven checks "
          "ran on it, before the step is integrated; empty: none, the IMU sample alone is answered",
          choices=LOCKSTEP_INPUTS),
    Param("real_time_factor", "float", 1.0, "pace when not in lockstep (1 = real time)", low=0.01, high=100.0),
    Param("command_poll", "float", 0.002, "after each IMU sample, busy-take the command answering it for up to "
          "this long before sleeping on it (costs CPU while waiting, saves a wake-up); in real time only while the "
          "sample before was answered [s]", low=0.0, high=0.01),
    Param("real_time_spin", "float", 0.0003, "when not in lockstep, busy-wait this long before each IMU sample "
          "instead of sleeping to it: a sleeping (virtual) CPU wakes late [s]", low=0.0, high=0.002),
    Param("publish_clock", "bool", True, "publish /clock (the simulator is the only source)"),
    Param("publish_tf", "bool", True, "publish odom -> base_link on /tf with each odometry sample, and "
          "base_link -> sonar_link on /tf_static (needs tf2_msgs: make builds it where ROS lacks it)"),
    Param("clock_rate", "float", 100.0, "rate of /clock [Hz]: node clocks (timers) advance in these steps; "
          "message stamps stay exact (the controller dates its samples by them)", low=1.0, high=10000.0),
    Param("wait_for_subscribers", "str[]", [], "topics (of this node's publishers, e.g. imu/data, odom) that "
          "must have a subscriber (TOPIC:N: N of them) before simulated time starts; empty: start at once"),
    EXECUTOR,
    CDR_CODEC,
    CPU_WAKE_LATENCY,
    replace(THREAD_PRIORITY, description=THREAD_PRIORITY.description + "; real time only (in lockstep the "
            "simulator busy-waits on each answer and would starve ordinary processes)"),
    TIMESERIES,
    Param("base_frame", "str", "base_link", "body frame id (REP-105)"),
    Param("odom_frame", "str", "odom", "world-fixed frame id (REP-105)"),
    Param("sonar_frame", "str", "sonar_link", "sonar frame id"),
)


# The fleet's simulator: the simulator's parameters but those the fleet file gives each vehicle (its vehicle,
# rotors, seed, start and faults) and its frames (each vehicle's are <name>/base_link and <name>/sonar_link).
FLEET_GIVES = ("vehicle", "rotor_set", "truth_file", "seed", "initial_position", "initial_yaw_deg", "faults",
               "base_frame", "sonar_frame")
FLEET_SIMULATOR_SCHEMA = (
    Param("fleet", "str", "pair", "fleet file: shipped name (pair, four) or path (docs/fleet.md); every vehicle "
          "of it is simulated, its topics under /<name>"),
    replace(TIMESERIES, description="record every step of every vehicle and write them into this folder, "
            "<name>_simulator.npz each, when the node stops, for `quad-smc fly --timeseries`; empty: off"),
) + tuple(replace(p, description=p.description.replace("odom -> base_link", "odom -> <name>/base_link"))
          for p in SIMULATOR_SCHEMA if p.name not in FLEET_GIVES + ("timeseries",))


def check_simulator(v: dict) -> None:
    check_plant_params(v, ("clock_rate",))
    ratio = v["sensors.imu_rate"] / v["clock_rate"]
    if ratio < 1.0 or abs(ratio - round(ratio)) > 1e-9:
        raise ConfigError(f"parameter 'clock_rate': {v['clock_rate']:g} Hz must divide sensors.imu_rate "
                          f"({v['sensors.imu_rate']:g} Hz): /clock goes out with IMU samples")

# ------------------------------------------------------------------ attitude_controller
CONTROLLER_VEHICLE = Param("vehicle", "str", "large", "vehicle file: shipped name (large, small, micro, heavy) or "
                           "path; its name picks the default gains, config/controllers/<name>.yaml, else default.yaml")
CONTROLLER_NODE_SCHEMA = (
    Param("model_file", "str", "", "identified rotor coefficients (model.k, model.alpha) for the mixer; "
          "empty = the vehicle's nominal coefficients"),
    Param("imu_rate", "float", 500.0, "IMU rate the filter and integrators are designed for [Hz]",
          low=10.0, high=2000.0),
    Param("diagnostics_period", "float", 1.0, "period of /diagnostics (node clock) [s]", low=0.05, high=60.0),
    Param("imu_poll", "float", 0.0003, "busy-take the subscriptions from this long before the next IMU sample is "
          "expected (one IMU period after the last) instead of sleeping to it, a sleeping (virtual) CPU waking "
          "late; only while samples come at their period (not in lockstep); 0 = always sleep [s, wall]",
          low=0.0, high=0.002),
    Param("wait_for_graph", "str[]", [], "under simulated time, answer no IMU sample until each of these "
          "topics has its other end in the graph: a publisher for one this node takes (setpoint), a subscriber "
          "for one it publishes (mode); in lockstep simulated time holds meanwhile, so a flight starts from a "
          "settled graph (the stack description: setpoint, mode; `fly --record` adds command/motor_speed:2); "
          "TOPIC:N: N other ends"),
    Param("arm_at", "float", -1.0, "arm after the first IMU sample stamped at or after this time, through the "
          "arm service's pre-arm checks (refused: tried again after each sample, the reason logged once); "
          "-1 = only on the arm service [s, node clock]", low=-1.0, high=1e6),
    Param("land_at", "float", -1.0, "land after the first IMU sample stamped at or after this time, as the land "
          "service does; -1 = only on the land service [s, node clock]", low=-1.0, high=1e6),
    TIMESERIES,
    EXECUTOR,
    CDR_CODEC,
    CPU_WAKE_LATENCY,
    THREAD_PRIORITY,
)
CONTROLLER_NODE_SCHEMA = CONTROLLER_NODE_SCHEMA + SAFETY_SCHEMA
CONTROLLER_SCHEMA = (CONTROLLER_VEHICLE,) + GAIN_SCHEMA + CONTROLLER_NODE_SCHEMA
CONTROLLER_STRUCTURAL = ("vehicle", "model_file", "imu_rate", "filter.enabled", "filter.order",
                         "filter.cutoff_ratio", "altitude_observer_bandwidth", "altitude_source", "diagnostics_period",
                         "imu_poll", "wait_for_graph", "arm_at", "land_at", "timeseries", "executor", "cdr_codec",
                         "cpu_wake_latency_us", "thread_priority")   # changing any of them needs a restart

# ------------------------------------------------------------------ position_tracker
TRACKER_NODE_SCHEMA = TRACKER_SCHEMA + FENCE_SCHEMA + (
    Param("gravity", "float", 9.81, "gravity used to turn accelerations into tilt [m/s^2]", low=0.1, high=30.0),
    Param("odom_frame", "str", "odom", "frame of the setpoint"),
    Param("map_frame", "str", "map", "goals (actions) may also be in this frame, map_origin from odom_frame"),
    Param("map_origin", "float[]", [0.0, 0.0, 0.0], "where map_frame's origin is in odom_frame [m]: a fixed "
          "offset (no tf listener), zero in the simulator, where the two coincide", low=-1e4, high=1e4, length=3),
    Param("diagnostics_period", "float", 1.0, "period of the mission report (node clock) [s]", low=0.05,
          high=60.0),
    Param("start_on_arming", "bool", True, "start the mission when the controller's mode turns armed (until "
          "then hold the vehicle where it is); false: at the first odometry sample, for a controller that "
          "publishes no mode"),
    EXECUTOR,
    CDR_CODEC,
    replace(THREAD_PRIORITY, description=THREAD_PRIORITY.description + "; below the controller's, if both "
            "are raised: the setpoints must keep up (the simulator does not wait for them), the command first"),
)


def check_tracker(values: dict) -> None:
    try:
        check_limits(values)
        check_waypoints(values)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


# ------------------------------------------------------------------ visualizer
VISUALIZER_SCHEMA = (
    Param("vehicle", "str", "large", "vehicle file (its geometry and nominal lift): a shipped name or a path"),
    Param("rate", "float", 20.0, "marker rate, wall time [Hz]", low=0.5, high=100.0),
    Param("path_points", "int", 2000, "points of the path kept (oldest dropped)", low=2, high=100000),
    Param("path_spacing", "float", 0.01, "a path point every this far [m]", low=0.0, high=10.0),
    *(p for p in TRACKER_SCHEMA if p.name in ("mission", "hover_position") or p.name.startswith("waypoints.")),
    EXECUTOR,
)
