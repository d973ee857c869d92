"""`quad-smc compare | simulate | vehicle`: flights in this process, the paper's studies, a vehicle's report."""
from __future__ import annotations

import argparse
import json
import time

from quad_sim.config import ConfigError

from ..stack.description import stack_argument
from ..stack import options


def add_parsers(sub) -> None:
    """The group's subcommands on ``sub``, the parser's subparsers."""
    from ..offline.paper import SCENARIOS
    cmp_ = sub.add_parser("compare", help="reproduce the paper's simulation studies offline",
                          description="Run one of the paper's simulation studies offline and report the "
                                      "steady-state errors (window: 5 s to the end).",
                          epilog="scenarios:\n  rotors       conventional SMC, identical vs nonidentical rotors "
                                 "(Fig. 10)\n  controllers  pid, smc, adaptive_smc, smc_oc on nonidentical rotors "
                                 "(Fig. 11)\n  filter       with and without the low-pass filter (Fig. 12)\n"
                                 "  gains        influence of lambda, M and C (Fig. 9)\n  montecarlo   random "
                                 "rotor sets (+-5 %, --spread) through the batched core\n  waypoints    the path "
                                 "through A-D, smc and smc_oc (Fig. 21), as `fly --mission waypoints` flies it\n\n"
                                 "The plant flies --rotors (default nonidentical) or --truth; `rotors` compares it "
                                 "with identical rotors.",
                          formatter_class=argparse.RawDescriptionHelpFormatter)
    cmp_.add_argument("scenario", choices=SCENARIOS, metavar="SCENARIO", help=", ".join(SCENARIOS))
    from ..offline.scenario_args import add_arguments as add_scenario_arguments
    add_scenario_arguments(cmp_, None, "30; waypoints 40, as `fly --mission waypoints`")
    cmp_.add_argument("--draws", type=options.number(1, 100000, int), default=200,
                      help="montecarlo: number of rotor sets, 1 to 100000 (default: 200)")
    cmp_.add_argument("--jobs", type=options.number(0, 64, int), default=0, metavar="N",
                      help="montecarlo: worker processes, one controller each (default 0: one per core)")
    cmp_.add_argument("--factors", default="", metavar="GAIN=F,...;...",
                      help="gains: the factors each gain is scaled by, e.g. 'lambda=0.5,1,2;C=0,1,4' "
                           "(default: lambda=0.25,1,2;M=0.5,1,4;C=0,1,12)")
    cmp_.add_argument("--timeseries", type=options.out_file, metavar="FILE",
                      help="write every sample of every case (not montecarlo) to FILE: .csv, or .parquet "
                           "with pyarrow (docs/api.md lists the columns)")
    cmp_.add_argument("--out", type=options.out_dir, metavar="DIR",
                      help="write SCENARIO_VEHICLE.png, .md and .csv (figure and results table)")
    cmp_.set_defaults(func=cmd_compare)

    sim = sub.add_parser("simulate", help="fly once offline (no ROS) and print a summary",
                         description="One closed-loop flight through the same runtimes the nodes wrap, in this "
                                     "process: the plant with --rotors (or --truth, or one random set with "
                                     "--spread), the controller with --gains and --param overrides.")
    add_scenario_arguments(sim)
    stack_argument("controller").add_to(sim)
    sim.add_argument("--mission", default=None, choices=("hover", "waypoints"),
                     help="hover: the attitude and altitude setpoints alone, as the paper's studies fly "
                          "(default; with --arm-at the tracker's hover, as `fly`); waypoints: the position "
                          "tracker's path through A-D, ending with it; with --fleet: every vehicle's mission "
                          "instead of the fleet file's")
    sim.add_argument("--fleet", metavar="NAME|PATH",
                     help="fly a fleet file (config/fleets: pair, four, or a path): each vehicle with its own "
                          "vehicle, rotors, gains, controller, start and mission, and its own noise; a row per "
                          "vehicle, the closest approach of any two, --json a 'vehicles' list (docs/fleet.md). "
                          "The file gives what --vehicle, --gains, --rotors, --truth, --spread, --model, "
                          "--controller and --seed would")
    sim.add_argument("--timeseries", type=options.out_file, metavar="FILE",
                     help="write every sample to FILE: .csv, or .parquet with pyarrow (docs/api.md)")
    sim.add_argument("--fault", action="append", default=[], metavar="LINE",
                      help="a fault as the simulator node takes it, e.g. 'dropout start=8 duration=0.2 sensor=imu' "
                           "(docs/safety.md); repeatable. A sensor fault flies the controller node's safety logic "
                           "too (failsafe, landing), as over ROS")
    sim.add_argument("--arm-at", type=options.number(0.0, 3600.0, unit="s"), default=None, metavar="S",
                     help="fly the stack `fly --arm-at` flies: start on the ground, disarmed, arm after the "
                          "IMU sample at S s through the pre-arm checks, the position tracker in the loop (a hover "
                          "holds its hover point); --duration and the steady window then count from S; the "
                          "controller node's safety logic and the tracker's geofence too (default: the law flies "
                          "from 0)")
    sim.add_argument("--land-at", type=options.number(0.0, low_open=True, unit="s"), default=None, metavar="S",
                     help="ask the controller to land at S s of simulated time, as `quad-smc land` (the land "
                          "service) does: a descent at descent_rate, motors off on touchdown; flies the "
                          "controller node's safety logic (default: no landing)")
    sim.set_defaults(func=cmd_simulate)

    veh = sub.add_parser("vehicle", help="check a vehicle file and print what a builder wants to know",
                         description="Load and check a vehicle file (a shipped name or a path), then print per "
                                     "rotor set the hover speed per rotor, thrust-to-weight and hover power, the "
                                     "control authority per axis at hover, and the attitude offset a "
                                     "conventional SMC settles to (a 20 s offline hover, beside smc_oc's).")
    veh.add_argument("file", metavar="NAME|PATH", help="the vehicle file")
    veh.add_argument("--gains", metavar="NAME|PATH",
                     help="gains for the offline hovers (default: named like the vehicle, else the default gains)")
    veh.add_argument("--no-flight", action="store_true", help="skip the offline hovers (no offsets)")
    veh.add_argument("--json", action="store_true", help="print the report as one JSON object")
    veh.set_defaults(func=cmd_vehicle)


def cmd_compare(args) -> int:
    from quad_sim.config import files_read

    from ..offline import paper as compare
    from ..offline.scenario_args import scenario_args
    from ..plots import figures
    from ..stack.description import config_line, name_config

    if args.duration is None:
        args.duration = 40.0 if args.scenario == "waypoints" else 30.0
    with files_read() as files:
        k = scenario_args(args)
        base = k.scenario
        try:
            factors = compare.parse_factors(args.factors)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        if args.factors and args.scenario != "gains":
            raise ConfigError(f"--factors: only the gains study varies gains, not {args.scenario}")
        if args.timeseries and args.scenario == "montecarlo":
            raise ConfigError("--timeseries: montecarlo flies thousands of vehicles; take `simulate --spread` "
                              "for one draw's time series")
        started = time.perf_counter()
        if args.scenario == "montecarlo":
            rows = compare.monte_carlo(base, args.draws, jobs=args.jobs or None, spread=k.spread,
                                       center=k.draw_base.truth)
            table_rows, figure = rows, (lambda out: figures.plot_monte_carlo(base.vehicle, rows, out))
            columns = ["controller", "draws", "abs_offset_median_deg", "abs_offset_p99_deg", "abs_offset_max_deg",
                       "share_within_0_1_deg", "alt_mean_m", "chattering", "stable_share"]
        else:
            record = args.out is not None or args.timeseries is not None
            cases, outcomes = compare.run_scenario(args.scenario, base, record=record, rotors=k.rotors,
                                                   factors=factors,
                                                   tracker=k.tracker if args.scenario == "waypoints" else None)
            table_rows = compare.results_rows(cases, outcomes)
            figure = lambda out: figures.plot_scenario(args.scenario, base.vehicle, cases, outcomes, out)  # noqa: E731
            columns = compare.WAYPOINT_COLUMNS if args.scenario == "waypoints" else compare.SUMMARY_COLUMNS
        wall = time.perf_counter() - started
        public = [{k_: v for k_, v in r.items() if not k_.startswith("_")} for r in table_rows]
        written = []
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            written += [figure(args.out)]
            for suffix, text in (("md", compare.markdown_table(public, columns)), ("csv", compare.csv_table(public))):
                written.append(args.out / f"{args.scenario}_{base.vehicle.name}.{suffix}")
                written[-1].write_text(text)
        if args.timeseries:
            from ..offline.timeseries import write
            write(args.timeseries, [(c.label, o.trace) for c, o in zip(cases, outcomes)])
            written.append(args.timeseries)
    doc = {"scenario": args.scenario, "vehicle": base.vehicle.name, "rotors": k.rotors, "seed": args.seed,
           "duration_s": args.duration, "params": args.param, "wall_time_s": wall, "results": public,
           "written": [str(w) for w in written]}
    name_config(files, doc)
    if args.json:
        print(json.dumps(doc))
    else:
        print(f"{args.scenario} on the {base.vehicle.name} quadrotor, {k.rotors} rotors, {args.duration:g} s, "
              f"seed {args.seed} ({wall:.1f} s wall)" + (f", {' '.join(args.param)}" if args.param else ""))
        print(compare.markdown_table(public, columns), end="")
        for w in written:
            print(f"wrote {w}")
        print(config_line(files))
    return 0


def cmd_simulate(args) -> int:
    from quad_sim.config import files_read
    if args.fleet:
        return cmd_simulate_fleet(args)
    args.mission = args.mission or "hover"
    from quad_sim.faults import FaultSchedule

    from ..offline.scenario_args import scenario_args, with_spread_truth
    from ..offline.simulation import run, supervised
    from ..stack.description import config_line, name_config

    FaultSchedule(args.fault)                  # a bad line: one clear error, before flying
    with files_read() as files:
        k = scenario_args(args, args.controller)
        if args.spread is not None:
            k = with_spread_truth(k)
        arm_at = args.arm_at or 0.0
        end = arm_at + args.duration
        if args.land_at is not None and not arm_at < args.land_at < end:
            raise ConfigError(f"--land-at: expected a time after {arm_at:g} s and before the end ({end:g} s), "
                              f"got {args.land_at:g}")
        scn = k.scenario.with_(faults=tuple(args.fault), land_at=args.land_at, arm_at=args.arm_at, duration=end,
                               steady_from=arm_at + k.scenario.steady_from)
        if args.mission == "waypoints" or args.arm_at is not None:     # armed at a tick: the stack `fly` flies
            scn = scn.with_(tracker={**k.tracker, "mission": args.mission}, end_with_mission=args.mission != "hover")
        if args.arm_at is not None:     # the tracker node's geofence, its verdicts to the controller
            from ..mission.geofence import FENCE_DEFAULTS
            scn = scn.with_(fence={key: k.tracker.get(key, value) for key, value in FENCE_DEFAULTS.items()})
        started = time.perf_counter()
        out = run(scn, record=args.timeseries is not None)
        wall = time.perf_counter() - started
        if args.timeseries:
            from ..offline.timeseries import write
            write(args.timeseries, [(args.controller, out.trace)])
    r = out.results[0]
    summary = {"vehicle": scn.vehicle.name, "controller": args.controller, "rotors": k.rotors,
               "mission": args.mission, "duration_s": args.duration, "faults": args.fault, "params": args.param,
               "real_time_factor": args.duration / wall, **r}
    if out.tracker is not None:
        summary["waypoints"] = [a.__dict__ for a in out.tracker.mission.arrivals[0]]
        summary["flown_s"] = out.flown_s
    if args.timeseries:
        summary["timeseries"] = str(args.timeseries)
    if supervised(scn):
        diag = out.runtime.diagnostics(args.duration * 1e9)
        summary["controller_state"] = {k_: diag[k_] for k_ in ("mode", "reason", "failsafe_at_s", "landed_at_s")}
    name_config(files, summary)
    if args.json:
        print(json.dumps(summary))
        return 0 if r["stable"] else 1
    what = "hover at 1.0 m" if args.mission == "hover" else "the path through A-D"
    print(f"Offline flight: {scn.vehicle.name} quadrotor, {k.rotors} rotors, controller {args.controller}, "
          f"{what} for {args.duration:g} s (seed {args.seed})" +
          (f", faults: {'; '.join(args.fault)}" if args.fault else "") +
          (f", {' '.join(args.param)}" if args.param else ""))
    print(f"  steady-state mean error  roll {r['roll_mean_deg']:+.3f} deg   pitch {r['pitch_mean_deg']:+.3f} deg"
          f"   yaw {r['yaw_mean_deg']:+.3f} deg   altitude {r['alt_mean_m']:+.4f} m")
    print(f"  RMS error                roll {r['roll_rms_deg']:.3f} deg   pitch {r['pitch_rms_deg']:.3f} deg")
    print(f"  altitude settled after {r['settling_s']:.2f} s; chattering {r['chattering']:.3f} rad/s per step;"
          f" {'stable' if r['stable'] else 'UNSTABLE'}; {summary['real_time_factor']:.1f}x real time")
    for w in summary.get("waypoints", []):
        print(f"  waypoint {w['name']} reached {w['arrival_s']:.2f} s, mean distance during the hold "
              f"{w['error_m']:.3f} m")
    if "controller_state" in summary:
        c = summary["controller_state"]
        print(f"  controller: {c['mode']}" + (f" ({c['reason']})" if c["reason"] else "") +
              (f"; failsafe at {c['failsafe_at_s']} s" if c["failsafe_at_s"] else "") +
              (f", landed at {c['landed_at_s']} s" if c["landed_at_s"] else ""))
    if args.timeseries:
        print(f"  wrote {args.timeseries}")
    print(config_line(files))
    return 0 if r["stable"] else 1


# What a fleet file gives each vehicle: these options are refused beside --fleet (default, option).
FLEET_GIVES = (("gains", None, "--gains"), ("model", None, "--model"), ("rotors", None, "--rotors"),
               ("truth", None, "--truth"), ("spread", None, "--spread"), ("fault", [], "--fault (the fleet file's "
               "faults, per vehicle)"), ("param", [], "--param"), ("seed", 0, "--seed (the fleet file's fleet.seed)"))


def cmd_simulate_fleet(args) -> int:
    from quad_sim.config import files_read

    from ..offline.fleet import fly_fleet, summary as fleet_summary
    from ..stack.description import config_line, name_config, stack_argument
    from ..stack.fleet import load_fleet

    given = [flag for dest, default, flag in FLEET_GIVES if getattr(args, dest, default) != default]
    given += [f"--{name}" for name in ("vehicle", "controller") if getattr(args, name) != stack_argument(name).default]
    if given:
        raise ConfigError(f"--fleet: the fleet file gives each vehicle its own; drop {', '.join(given)}")
    arm_at = args.arm_at or 0.0
    if args.land_at is not None and not arm_at < args.land_at < arm_at + args.duration:
        raise ConfigError(f"--land-at: expected a time after {arm_at:g} s and before the end "
                          f"({arm_at + args.duration:g} s), got {args.land_at:g}")
    with files_read() as files:
        fleet = load_fleet(args.fleet)
        started = time.perf_counter()
        flight = fly_fleet(fleet, args.duration, args.mission, args.arm_at, args.land_at)
        wall = time.perf_counter() - started
        doc = fleet_summary(flight)
        doc["real_time_factor"] = args.duration / wall
        if args.timeseries:
            from ..offline.timeseries import write
            write(args.timeseries, [(v.name, o.trace) for v, o in zip(fleet.vehicles, flight.outcomes)])
            doc["timeseries"] = str(args.timeseries)
    name_config(files, doc)
    if args.json:
        print(json.dumps(doc))
        return 0 if doc["ok"] else 1
    print(f"Offline fleet flight: {fleet.source}, {len(fleet.vehicles)} vehicles, {args.duration:g} s "
          f"(seed {fleet.seed}, each vehicle its own noise)")
    print(f"  {'name':<10} {'vehicle':<8} {'controller':<12} {'mission':<10} {'roll mean':>10} {'pitch mean':>11}"
          f" {'waypoints':>9}  final position [m]")
    for v in doc["vehicles"]:
        reached = f"{len(v['waypoints'])}" if v["mission"] == "waypoints" else "-"
        print(f"  {v['name']:<10} {v['vehicle']:<8} {v['controller']:<12} {v['mission']:<10} "
              f"{v['roll_mean_deg']:+9.3f}° {v['pitch_mean_deg']:+10.3f}° {reached:>9}  "
              f"({', '.join(f'{c:.2f}' for c in v['final_position_m'])})"
              + ("" if v["stable"] else "  UNSTABLE"))
    pair = doc["closest_pair"]
    print("  fleet: " + (f"closest approach {doc['closest_approach_m']:.2f} m ({pair[0]} and {pair[1]}, at "
                         f"{doc['closest_at_s']:.2f} s), min_separation {doc['min_separation_m']:g} m"
                         if pair else "one vehicle, no separation") +
          f"; {doc['real_time_factor']:.1f}x real time; " + ("ok" if doc["ok"] else f"FAILED: {doc['failure']}"))
    if args.timeseries:
        print(f"  wrote {args.timeseries}")
    print(config_line(files))
    return 0 if doc["ok"] else 1


def cmd_vehicle(args) -> int:
    from quad_sim.config import files_read
    from quad_sim.vehicle import load_vehicle

    from ..control.gains import gains_file, load_gains
    from ..offline.vehicle_report import print_report, report
    from ..stack.description import config_line, name_config
    with files_read() as files:
        vehicle = load_vehicle(args.file)
        r = report(vehicle, load_gains(args.gains or gains_file(vehicle.name)), fly=not args.no_flight)
    name_config(files, r)
    if args.json:
        print(json.dumps(r))
    else:
        print_report(r)
        print(config_line(files))
    return 0
