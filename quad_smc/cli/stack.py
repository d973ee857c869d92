"""`quad-smc fly | check-driver | arm | disarm | estop | takeoff | goto | follow | land`: the ROS 2 stack flown,
checked, called and driven."""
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
    add_action_parsers(sub)


ACTION_SERVER_WAIT_S = 30.0    # a stack started just before: its nodes take seconds to come up on a loaded host


def _reach(parser) -> None:
    parser.add_argument("--namespace", type=options.namespace, default="/quad",
                        help="the vehicle's namespace (default: /quad)")
    parser.add_argument("--domain", type=options.domain, default=None,
                        help=f"ROS domain id, 0 to {options.DOMAIN_MAX} (default: ROS_DOMAIN_ID)")
    parser.add_argument("--timeout", type=options.positive_seconds, default=ACTION_SERVER_WAIT_S,
                        help="seconds to wait for the position_tracker's action server (with --service: for the "
                             f"controller's service and its answer), above 0 (default: {ACTION_SERVER_WAIT_S:g})")


def add_action_parsers(sub) -> None:
    """The tracker's actions: each waits for its server, prints progress, exits 0 on success, 1 with the reason
    otherwise, 130 on Ctrl-C (which cancels the goal: the vehicle holds)."""
    speed = options.number(0.0, 20.0, unit="m/s")
    tail = (" Waits for the action server, prints a progress line from the feedback, exits 0 on success and 1 with "
            "the reason when refused, aborted or preempted; Ctrl-C cancels the goal (the vehicle holds where it "
            "is) and exits 130. The domain comes from ROS_DOMAIN_ID unless --domain (docs/actions.md).")
    takeoff = sub.add_parser("takeoff", help="climb to HEIGHT above the take-off point and hold (Takeoff action)",
                             description="Climb to HEIGHT above where the vehicle armed and hold there." + tail)
    takeoff.add_argument("height", type=options.number(0.01, 1e4, unit="m"), metavar="HEIGHT",
                         help="[m] above the take-off point, 0.01 to 10000")
    takeoff.add_argument("--climb-speed", type=speed, default=0.0,
                         help="[m/s], 0 to 20 (default 0: the tracker's speed_limit)")
    goto = sub.add_parser("goto", help="fly to X Y Z and hold (GoTo action)",
                          description="Fly to the position X Y Z and hold there." + tail)
    for axis in "XYZ":
        goto.add_argument(axis.lower(), type=options.number(-1e4, 1e4, unit="m"), metavar=axis, help=f"{axis} [m]")
    goto.add_argument("--frame", choices=("odom", "map"), default="odom",
                      help="the frame of X Y Z (default: odom; map: the tracker's map_frame, map_origin from odom)")
    goto.add_argument("--speed", type=speed, default=0.0, help="[m/s], 0 to 20 (default 0: the tracker's speed_limit)")
    goto.add_argument("--face-goal", action="store_true", help="turn to face the goal (default: keep the yaw)")
    follow = sub.add_parser("follow", help="fly through the poses of a path file (FollowPath action)",
                            description="Fly through the poses of PATH.yaml in order, holding at the last "
                                        "(config/paths/abcd.yaml: the path A-D)." + tail)
    follow.add_argument("path", type=options.in_file, metavar="PATH.yaml",
                        help="a path file: frame, speed, poses [{id, x, y, z}] (docs/actions.md)")
    follow.add_argument("--speed", type=speed, default=None, help="[m/s], 0 to 20 (default: the file's)")
    land = sub.add_parser("land", help="land where the vehicle is, motors off on touchdown (Land action)",
                          description="Descend where the vehicle is; the controller stops the motors on "
                                      "touchdown." + tail)
    land.add_argument("--descent-speed", type=speed, default=0.0,
                      help="[m/s], 0 to 20 (default 0: the controller's descent_rate from here)")
    land.add_argument("--service", action="store_true",
                      help="call the controller's land service instead and return once it is accepted (no "
                           "tracker needed)")
    for parser, what in ((takeoff, "takeoff"), (goto, "goto"), (follow, "follow_path"), (land, "land")):
        _reach(parser)
        parser.set_defaults(func=cmd_action, action=what)


def cmd_fly(args) -> int:
    if args.fleet:
        from ..ros.fly_fleet import fly_fleet
        return fly_fleet(args)
    from ..ros.fly import fly
    return fly(args)


def cmd_check_driver(args) -> int:
    from ..ros.check_driver import check_driver
    return check_driver(args)


def cmd_action(args) -> int:
    from ..ros import action_calls as calls
    if args.action == "land" and args.service:
        return cmd_call(args)
    goal = {"takeoff": lambda: calls.takeoff_goal(args.height, args.climb_speed),
            "goto": lambda: calls.goto_goal(args.x, args.y, args.z, args.frame, args.speed, args.face_goal),
            "follow_path": lambda: calls.follow_goal(args.path, args.speed),
            "land": lambda: calls.land_goal(args.descent_speed)}[args.action]()
    return calls.send(args.action, goal, args.namespace, args.domain, args.timeout)


def cmd_call(args) -> int:
    from ..ros.service_calls import call
    action = "force_disarm" if getattr(args, "force", False) else args.action
    ok, message = call(action, args.namespace, args.domain, args.timeout)
    print(f"{args.action}: {'accepted' if ok else 'refused'}" + (f": {message}" if message else ""))
    return 0 if ok else 1
