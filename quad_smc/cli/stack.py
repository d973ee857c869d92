"""`quad-smc fly | check-driver | arm | disarm | land | estop`: the ROS 2 stack flown, checked and called."""
from __future__ import annotations

from ..stack import options


def add_parsers(sub) -> None:
    """The group's subcommands on ``sub``, the parser's subparsers."""
    fly = sub.add_parser("fly", help="fly the full ROS 2 stack and print a summary",
                         description="Start simulator, attitude_controller and position_tracker (in one container "
                                     "process with the simulated plant, a process each with --processes separate "
                                     "or --plant external) in a fresh ROS domain, arm, fly, summarise, tear down. "
                                     "Exits 1 "
                                     "when the flight failed (emergency stop, a failsafe, divergence, a node "
                                     "died, a waypoint missed).")
    from ..stack.description import DISCOVERY_RANGES, add_arguments
    add_arguments(fly)
    fly.add_argument("--timeseries", type=options.out_file, metavar="FILE",
                     help="write every control step to FILE (.csv, or .parquet with pyarrow) as `simulate "
                          "--timeseries` does: the truth from the simulator, the estimates from the controller; "
                          "in lockstep, the same bytes as `simulate` with the same inputs; a flight that fails "
                          "(an emergency stop) flies on to --arm-at + --duration, so that every step is in it "
                          "(docs/architecture.md)")
    fly.set_defaults(func=cmd_fly)

    chk = sub.add_parser("check-driver", help="check a live driver against the hardware contract (docs/hardware.md)",
                         description="Listen to a running driver (the simulator or your hardware) and report pass or "
                                     "fail, with the measured figure, for each point of docs/hardware.md. The "
                                     "watchdog check spins the motors at idle for a second: only with "
                                     "--spin-motors, and with the propellers off on real hardware.")
    chk.add_argument("--namespace", type=options.namespace, default="/quad",
                     help="the driver's namespace (default: /quad)")
    chk.add_argument("--seconds", type=options.number(1.0, 3600.0, unit="s"), default=5.0,
                     help="how long to listen, 1 to 3600 s (default 5)")
    chk.add_argument("--spin-motors", action="store_true", help="also check the command watchdog (spins motors)")
    chk.add_argument("--domain", type=options.domain, default=None,
                     help=f"ROS domain id, 0 to {options.DOMAIN_MAX} (default: ROS_DOMAIN_ID)")
    chk.add_argument("--vehicle", default="large", metavar="NAME|PATH",
                     help="vehicle file: the watchdog check commands its idle speed and allows its motors "
                          "3 time constants to spin down (default: large)")
    chk.add_argument("--gains", metavar="NAME|PATH",
                     help="the controller's parameter file the stack will fly with: the IMU rate it expects "
                          "(imu_rate) and the range rate its sonar_timeout needs (default: the vehicle's gains)")
    chk.add_argument("--base-frame", default="base_link", help="the body frame id (default: base_link)")
    chk.add_argument("--odom-frame", default="odom", help="the odometry frame id (default: odom)")
    chk.add_argument("--range-frame", default="sonar_link", help="the range sensor's frame id (default: sonar_link)")
    chk.add_argument("--discovery-range", choices=DISCOVERY_RANGES, default=None,
                     help="ROS_AUTOMATIC_DISCOVERY_RANGE for this check (default: the environment's)")
    chk.add_argument("--json", action="store_true")
    chk.set_defaults(func=cmd_check_driver)

    for action, text in (("arm", "arm the attitude_controller (its `arm` service, true; armed already: success)"),
                         ("disarm", "disarm: motors at zero from the next IMU sample (`arm`, false; not in the air)"),
                         ("land", "land: descend at descent_rate, motors off on touchdown (`land`)"),
                         ("estop", "emergency stop: motors at zero, latched until re-armed (`emergency_stop`)")):
        call = sub.add_parser(action, help=text, description=text[0].upper() + text[1:] + ". What `ros2 service "
                              "call` does on a ROS install; the domain comes from ROS_DOMAIN_ID unless --domain.")
        call.add_argument("--namespace", type=options.namespace, default="/quad",
                          help="the controller's namespace (default: /quad)")
        call.add_argument("--domain", type=options.domain, default=None,
                          help=f"ROS domain id, 0 to {options.DOMAIN_MAX} (default: ROS_DOMAIN_ID)")
        call.add_argument("--timeout", type=options.positive_seconds, default=10.0,
                          help="seconds to wait for the service and for its answer, above 0 (default: 10)")
        if action == "disarm":
            call.add_argument("--force", action="store_true",
                              help="also in the air, where a disarm is refused: motors off at once (`force_disarm`)")
        call.set_defaults(func=cmd_call, action=action)


def cmd_fly(args) -> int:
    from ..ros.fly import fly
    return fly(args)


def cmd_check_driver(args) -> int:
    from ..ros.check_driver import check_driver
    return check_driver(args)


def cmd_call(args) -> int:
    from ..ros.service_calls import call
    action = "force_disarm" if getattr(args, "force", False) else args.action
    ok, message = call(action, args.namespace, args.domain, args.timeout)
    print(f"{args.action}: {'accepted' if ok else 'refused'}" + (f": {message}" if message else ""))
    return 0 if ok else 1
