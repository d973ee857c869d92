"""``quad-smc``: the command-line front end of the offline tools.

Subcommands: ``compare`` (the paper's simulation studies), ``simulate`` (one
offline closed-loop flight with a printed summary), ``fly`` (the ROS 2 stack) and the bag,
identification and driver tools. User errors (a bad file,
a value out of range) print one line naming the problem and exit with 2.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from quad_sim.config import ConfigError

from . import options

EXAMPLES = """examples:
  quad-smc compare rotors                      # paper Fig. 10 on the large quadrotor
  quad-smc compare controllers --vehicle small --out results/
  quad-smc compare montecarlo --draws 200 --json
  quad-smc fly --mission waypoints             # the full ROS 2 stack through A, B, C, D
  quad-smc identify stand.csv -o rotors.yaml --plot plots/
  quad-smc simulate --controller smc           # one offline flight, summary printed
  quad-smc sweep --out results/sweep --axis C=0.1,1,3 --axis spread=2,5,10 --workers 2
  quad-smc arm                                 # arm the running controller (/quad/arm)
"""


class Parser(argparse.ArgumentParser):
    """argparse's parser, whose errors are one line on stderr: what is wrong, and where the help is."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="quad-smc", description="Sliding-mode quadrotor control with offset cancellation: offline tools.",
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    from .compare import SCENARIOS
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
    from .study import add_arguments as add_scenario_arguments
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

    fly = sub.add_parser("fly", help="fly the full ROS 2 stack (three node processes) and print a summary",
                         description="Start simulator, attitude_controller and position_tracker as separate "
                                     "processes in a fresh ROS domain, arm, fly, summarise, tear down. Exits 1 "
                                     "when the flight failed (emergency stop, a failsafe, divergence, a node "
                                     "died, a waypoint missed).")
    from .stack import DISCOVERY_RANGES, add_arguments
    add_arguments(fly)
    fly.add_argument("--timeseries", type=options.out_file, metavar="FILE",
                     help="write every control step to FILE (.csv, or .parquet with pyarrow) as `simulate "
                          "--timeseries` does: the truth from the simulator, the estimates from the controller; "
                          "in lockstep, the same bytes as `simulate` with the same inputs; a flight that fails "
                          "(an emergency stop) flies on to --arm-at + --duration, so that every step is in it "
                          "(docs/architecture.md)")
    fly.set_defaults(func=cmd_fly)

    ident = sub.add_parser("identify", help="fit k_i and alpha_i from a thrust-stand CSV log",
                           description="Fit each rotor's lift coefficient (F = k w^2) and drag-torque coefficient "
                                       "(P = alpha w^3) by least squares through the origin, and write them as a "
                                       "parameter file the controller loads (model_file) and the simulator can "
                                       "take as its truth (truth_file).",
                           epilog="CSV: a header and the columns rotor,speed_rad_s,thrust_n,power_w; speed_rpm "
                                  "may replace speed_rad_s, thrust_kgf or thrust_g may replace thrust_n.\n"
                                  "Any problem (missing column, bad value, fewer than 5 samples for a rotor, a "
                                  "rotor outside the vehicle, an empty file) exits 2 and writes nothing.",
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    ident.add_argument("input", type=Path, metavar="INPUT.csv", help="thrust-stand log")
    ident.add_argument("-o", "--output", type=options.out_file, required=True, metavar="OUT.yaml",
                       help="identified coefficients")
    ident.add_argument("--plot", type=options.out_dir, metavar="DIR",
                       help="write thrust and power plots (paper Figs. 4, 5)")
    ident.add_argument("--json", action="store_true", help="print the fits as one JSON object, nothing else")
    ident.add_argument("--vehicle", metavar="NAME|PATH",
                       help="also compare each fit with this vehicle file's nominal k and alpha (per cent)")
    ident.add_argument("--efficiency", type=options.number(0.05, 1.0), default=1.0,
                       help="motor+ESC efficiency when power_w is electrical power, 0.05 to 1 (default 1: shaft "
                            "power)")
    ident.set_defaults(func=cmd_identify)

    stand = sub.add_parser("stand", help="log the simulator's thrust stand to a CSV, as a real stand would",
                           description="Sweep each rotor of the vehicle's rotor set on the simulated thrust stand "
                                       "(the test_stand node's stand, offline) and write the samples as a CSV "
                                       "that `quad-smc identify` reads.")
    stand.add_argument("-o", "--output", type=options.out_file, required=True, metavar="OUT.csv")
    stand.add_argument("--vehicle", default="large", metavar="NAME|PATH")
    stand.add_argument("--rotors", default="nonidentical", help="rotor set to put on the stand")
    stand.add_argument("--seed", type=options.seed, default=0,
                       help=f"the stand's noise, 0 to {options.SEED_MAX} (default 0)")
    stand.set_defaults(func=cmd_stand)

    rep = sub.add_parser("replay", help="publish a recorded bag with its original timing (the player node)")
    rep.add_argument("bag", type=Path, metavar="BAG")
    rep.add_argument("--rate", type=options.number(0.0, 1000.0, low_open=True), default=1.0,
                     help="playback speed, above 0 up to 1000 (default 1)")
    rep.add_argument("--loop", action="store_true", help="start again at the end")
    rep.add_argument("--topics", nargs="+", default=[], metavar="TOPIC", help="only these topics")
    rep.add_argument("--remap", nargs="+", default=[], metavar="FROM:=TO", help="rename topics")
    rep.add_argument("--start-offset", type=options.number(0.0, unit="s"), default=0.0,
                     help="skip this much of the start [s]")
    rep.add_argument("--clock", action="store_true", help="publish /clock from bag timestamps if none recorded")
    rep.add_argument("--wait-for-subscribers", type=options.number(0.0, 3600.0, unit="s"), default=0.0, metavar="S",
                     help="wait up to S seconds for a subscriber on each topic (default: start at once)")
    rep.add_argument("--delay", type=options.number(0.0, 3600.0, unit="s"), default=0.0, metavar="S",
                     help="then wait S seconds more, so subscribers finish matching on their side (default 0)")
    rep.set_defaults(func=cmd_replay)

    ana = sub.add_parser("analyze", help="steady-state errors, waypoints, chattering and latency of recorded flights",
                         description="Analyse one bag, or compare two side by side (analyze A B). Errors are "
                                     "setpoint - odometry from 5 s after arming (the first non-zero command). Command "
                                     "latency (receive time - stamp) only for bags received on the system clock: "
                                     "on simulated time receive times move in /clock steps.")
    ana.add_argument("bags", type=Path, nargs="+", metavar="BAG", help="one or two bags")
    ana.add_argument("--plot", type=options.out_dir, metavar="DIR", help="write the paper-style plots")
    ana.add_argument("--json", action="store_true", help="print one JSON object, nothing else")
    ana.add_argument("--namespace", type=options.namespace, default="/quad",
                     help="the vehicle's namespace in the bag (default: /quad)")
    ana.add_argument("--steady-from", type=options.number(0.0, unit="s"), default=5.0,
                     help="the window starts this long after arming [s]")
    ana.add_argument("--until", type=options.number(0.0, low_open=True, unit="s"), default=None,
                     help="the window ends this long after arming [s] (default: the end of the bag); "
                          "`fly --duration` for the span its summary covers")
    ana.add_argument("--html", type=options.out_file, metavar="FILE",
                     help="also write a flight report: one self-contained page (summary, every axis against "
                          "its setpoint, the path, rotor speeds, offset-cancellation integrals, mode timeline) "
                          "that opens without network; one bag")
    ana.add_argument("--salvage", action="store_true",
                     help="read a bag whose recorder died as it is (every message of its complete chunks), "
                          "without rewriting it (`quad-smc bag recover` rewrites it)")
    ana.set_defaults(func=cmd_analyze)

    bag = sub.add_parser("bag", help="bag tools: recover a bag whose recorder died",
                         description="Bag tools. `recover` rebuilds a readable rosbag2 bag from what a recorder "
                                     "that died left (an MCAP file without summary or footer, a last chunk cut "
                                     "short, no metadata.yaml): every message of every complete chunk kept, index "
                                     "and metadata.yaml rewritten. The original stays untouched unless --in-place.")
    bag_sub = bag.add_subparsers(dest="bag_command", required=True, metavar="COMMAND")
    rec = bag_sub.add_parser("recover", help="rebuild a readable bag from a damaged one")
    rec.add_argument("bag", type=Path, metavar="DIR", help="the damaged bag folder (or its .mcap file)")
    rec.add_argument("-o", "--output", type=Path, metavar="OUT", help="the recovered bag (default: DIR.recovered)")
    rec.add_argument("--in-place", action="store_true",
                     help="rewrite DIR itself; the damaged file stays beside it as *.mcap.damaged")
    rec.add_argument("--json", action="store_true", help="print what was recovered as one JSON object")
    rec.set_defaults(func=cmd_bag_recover)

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

    for action, text in (("arm", "arm the attitude_controller (its `arm` service, true)"),
                         ("disarm", "disarm it: motors at zero from the next IMU sample (`arm`, false)"),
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
        call.set_defaults(func=cmd_call, action=action)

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

    sim = sub.add_parser("simulate", help="fly once offline (no ROS) and print a summary",
                         description="One closed-loop flight through the same runtimes the nodes wrap, in this "
                                     "process: the plant with --rotors (or --truth, or one random set with "
                                     "--spread), the controller with --gains and --param overrides.")
    add_scenario_arguments(sim)
    sim.add_argument("--controller", default="smc_oc", choices=("pid", "smc", "adaptive_smc", "smc_oc"))
    sim.add_argument("--mission", default="hover", choices=("hover", "waypoints"),
                     help="hover: the attitude and altitude setpoints alone, as the paper's studies fly "
                          "(default; with --arm-at the tracker's hover, as `fly`); waypoints: the position "
                          "tracker's path through A-D, ending with it")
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

    from .cli_sweep import add_parsers
    add_parsers(sub, add_scenario_arguments)
    return parser


def cmd_compare(args) -> int:
    from quad_sim.config import files_read

    from . import compare, figures
    from .study import config_line, knobs, name_config

    if args.duration is None:
        args.duration = 40.0 if args.scenario == "waypoints" else 30.0
    with files_read() as files:
        k = knobs(args)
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
            from .timeseries import write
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


def cmd_stand(args) -> int:
    from quad_sim.vehicle import load_vehicle

    from .identification import stand_log

    vehicle = load_vehicle(args.vehicle)
    text = stand_log(vehicle, vehicle.rotor_set(args.rotors), args.seed)
    try:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(text)
    except OSError as exc:
        raise ConfigError(f"{args.output}: cannot write: {exc.strerror}") from None
    print(f"{text.count(chr(10)) - 1} thrust-stand samples of the {vehicle.name} quadrotor's "
          f"{args.rotors} rotors -> {args.output}")
    return 0


def cmd_identify(args) -> int:
    from quad_sim.vehicle import ROTORS, load_vehicle

    from .identification import identify, model_yaml, plot_fits, read_stand_csv
    from .throttle import fit_curve, read_throttle

    nominal = load_vehicle(args.vehicle).nominal if args.vehicle else None
    fits = identify(read_stand_csv(args.input, ROTORS), args.efficiency)
    throttle = read_throttle(args.input)
    curves = [fit_curve(*throttle[f.rotor]) for f in fits] if throttle else None
    text = model_yaml(fits, str(args.input), "shaft" if args.efficiency == 1.0 else
                      f"electrical power x efficiency {args.efficiency:g}", curves)
    rows = [f.as_dict() for f in fits]
    if nominal is not None:              # how far each rotor is from what a controller of this vehicle assumes
        for r in rows:
            r["k_vs_nominal_pct"] = 100.0 * (r["k"] / float(nominal.k[r["rotor"] - 1]) - 1.0)
            r["alpha_vs_nominal_pct"] = 100.0 * (r["alpha"] / float(nominal.alpha[r["rotor"] - 1]) - 1.0)
    try:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(text)
    except OSError as exc:
        raise ConfigError(f"{args.output}: cannot write: {exc.strerror}") from None
    plots = plot_fits(fits, args.plot, args.input.name) if args.plot else []
    if args.json:
        print(json.dumps({"rotors": rows, "output": str(args.output), "vehicle": args.vehicle,
                          "throttle_curves": None if curves is None else [c.tolist() for c in curves],
                          "plots": [str(p) for p in plots]}))
        return 0
    print(f"identified {len(fits)} rotors from {args.input} -> {args.output}")
    for d in rows:
        versus = "" if nominal is None else (f"   vs {args.vehicle}'s nominal: k {d['k_vs_nominal_pct']:+.2f} %, "
                                             f"alpha {d['alpha_vs_nominal_pct']:+.2f} %")
        print(f"  rotor {d['rotor']}: k = {d['k']:.5e} +- {d['k_stderr']:.1e} (R^2 {d['k_r2']:.5f})   "
              f"alpha = {d['alpha']:.5e} +- {d['alpha_stderr']:.1e} (R^2 {d['alpha_r2']:.5f})   {d['samples']} samples"
              + versus)
    for i, c in enumerate(curves or []):
        print(f"  rotor {i + 1}: speed = {c[0]:.4g} + {c[1]:.4g} u + {c[2]:.4g} u^2 rad/s (u: throttle 0..1)")
    for p in plots:
        print(f"  plot: {p}")
    return 0


def cmd_replay(args) -> int:
    from .nodes.player import main as player
    if not args.bag.exists():
        raise ConfigError(f"{args.bag}: no such bag")
    argv = ["player", "--ros-args", "-p", f"bag:={args.bag}", "-p", f"rate:={float(args.rate)}",
            "-p", f"loop:={str(args.loop).lower()}", "-p", f"start_offset:={float(args.start_offset)}",
            "-p", f"clock:={str(args.clock).lower()}",
            "-p", f"wait_for_subscribers:={float(args.wait_for_subscribers)}", "-p", f"delay:={float(args.delay)}"]
    if args.topics:
        argv += ["-p", "topics:=[" + ",".join(f"'{t}'" for t in args.topics) + "]"]
    if args.remap:
        argv += ["-p", "remap:=[" + ",".join(f"'{r}'" for r in args.remap) + "]"]
    return player(argv)


def cmd_analyze(args) -> int:
    from . import bags
    if len(args.bags) > 2:
        raise ConfigError(f"analyze takes one bag or two to compare, got {len(args.bags)}")
    labels = [str(b) for b in args.bags] if len(set(map(str, args.bags))) == len(args.bags) else \
        [f"{i + 1}: {b}" for i, b in enumerate(args.bags)]
    flights = {label: bags.read_flight(b, args.namespace, salvage=args.salvage) for label, b in zip(labels, args.bags)}
    if args.until is not None and args.until <= args.steady_from:
        raise ConfigError(f"--until: expected more than --steady-from ({args.steady_from:g} s), got {args.until:g}")
    results = {name: bags.analyze(d, args.steady_from, args.until) for name, d in flights.items()}
    plots = [str(p) for p in bags.plot_flights(flights, args.plot)] if args.plot else []
    if args.html:
        if len(flights) != 1:
            raise ConfigError(f"--html: a report is of one bag, got {len(flights)}")
        from .report import html_report
        label = labels[0]
        try:
            args.html.parent.mkdir(parents=True, exist_ok=True)
            args.html.write_text(html_report(flights[label], results[label], f"Flight report: {label}"))
        except OSError as exc:
            raise ConfigError(f"--html {args.html}: cannot write: {exc.strerror}") from None
        plots.append(str(args.html))
    if args.json:
        if len(results) == 1:
            doc = {**next(iter(results.values())), "bag": str(args.bags[0])}
        else:
            doc = {"bags": [{"bag": str(b), **results[label]} for label, b in zip(labels, args.bags)]}
        print(json.dumps({**doc, "plots": plots}))
        return 0
    keys = ["roll_mean_deg", "pitch_mean_deg", "yaw_mean_deg", "alt_mean_m", "roll_rms_deg", "pitch_rms_deg",
            "path_error_rms_m", "chattering", "latency_median_ms", "latency_p99_ms", "duration_s"]
    print("| figure | " + " | ".join(labels) + " |")
    print("|---|" + "---|" * len(labels))
    for k in keys:
        print(f"| {k} | " + " | ".join("-" if results[n][k] is None else f"{results[n][k]:.4g}" for n in labels) + " |")
    for n in labels:
        for w in results[n]["waypoints"]:
            print(f"  {n}: waypoint {w['name']} at {w['arrival_s']:.2f} s after arming, error {w['error_m']:.3f} m")
    for n in labels:
        if results[n]["latency_median_ms"] is None:
            print(f"  {n}: received on simulated time: no command latency (the recorder's clock moves in /clock steps)")
    for p in plots:
        print(f"plot: {p}")
    return 0


def cmd_bag_recover(args) -> int:
    from .bag_recovery import recover
    if args.in_place and args.output:
        raise ConfigError("--in-place and --output: one or the other")
    r = recover(args.bag, args.output, args.in_place)
    if args.json:
        print(json.dumps(r))
        return 0
    span = "" if r["start_s"] is None else f", {r['start_s']:.3f} to {r['end_s']:.3f} s"
    print(f"{r['bag']}: {r['messages']} messages recovered from {r['source']} ({r['chunks']} complete chunks{span})")
    for topic, n in sorted(r["topics"].items()):
        print(f"  {topic:<32} {n}")
    if r["was_whole"]:
        print("  the file was whole: nothing dropped")
    else:
        print(f"  dropped: {r['dropped_bytes']} bytes at the end ({r['problem']})")
    return 0


def cmd_check_driver(args) -> int:
    from .nodes.check_driver import check_driver
    return check_driver(args)


def cmd_fly(args) -> int:
    from .nodes.fly import fly
    return fly(args)


def cmd_vehicle(args) -> int:
    from quad_sim.vehicle import load_vehicle

    from .gains import gains_file, load_gains
    from .study import config_line, name_config
    from .vehicle_report import print_report, report
    from quad_sim.config import files_read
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


def cmd_call(args) -> int:
    from .nodes.calls import call
    ok, message = call(args.action, args.namespace, args.domain, args.timeout)
    print(f"{args.action}: {'accepted' if ok else 'refused'}" + (f": {message}" if message else ""))
    return 0 if ok else 1


def cmd_simulate(args) -> int:
    from quad_sim.config import files_read
    from quad_sim.faults import FaultSchedule

    from .simulation import run, supervised
    from .study import config_line, knobs, name_config, with_spread_truth

    FaultSchedule(args.fault)                  # a bad line: one clear error, before flying
    with files_read() as files:
        k = knobs(args, args.controller)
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
            from .geofence import FENCE_DEFAULTS
            scn = scn.with_(fence={key: k.tracker.get(key, value) for key, value in FENCE_DEFAULTS.items()})
        started = time.perf_counter()
        out = run(scn, record=args.timeseries is not None)
        wall = time.perf_counter() - started
        if args.timeseries:
            from .timeseries import write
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


def user_error(exc: BaseException) -> str | None:
    """The one line a user's mistake that got past the checks is told as; None for a bug (its traceback shows).

    The one place that maps what the libraries raise on bad input: a file that is not text, a path that
    cannot be read or written, a value a library refuses, a ROS name rclpy refuses.
    """
    if isinstance(exc, ConfigError):
        return str(exc)
    if isinstance(exc, UnicodeDecodeError):
        return f"a file is not UTF-8 text ({exc.reason} at byte {exc.start})"
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror or exc}"
    if any(c.__name__ == "NameValidationException" for c in type(exc).__mro__):    # rclpy.exceptions
        return f"not a valid ROS name: {exc}"
    if isinstance(exc, ValueError):
        return f"bad value: {exc}"
    return None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("quad-smc: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        message = user_error(exc)
        if message is None:
            raise
        print(f"quad-smc {args.command}: error: {' '.join(message.split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
