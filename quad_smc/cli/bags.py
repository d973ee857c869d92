"""`quad-smc replay | analyze | bag recover`: recorded flights played, analysed and recovered."""
from __future__ import annotations

import json
from pathlib import Path

from quad_sim.config import ConfigError

from ..stack import options


def add_parsers(sub) -> None:
    """The group's subcommands on ``sub``, the parser's subparsers."""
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
    ana.add_argument("--namespace", type=options.namespace, default=None,
                     help="the vehicle's namespace in the bag (default: /quad; a fleet's bag, `fly --fleet "
                          "--record`: every vehicle's, a row each)")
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


def cmd_replay(args) -> int:
    from ..nodes.player import main as player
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
    from ..bags.flights import analyze, plot_flights, read_flight, vehicle_namespaces
    if len(args.bags) > 2:
        raise ConfigError(f"analyze takes one bag or two to compare, got {len(args.bags)}")
    if args.namespace is None and len(args.bags) == 1:
        vehicles = vehicle_namespaces(args.bags[0], args.salvage)
        if len(vehicles) > 1 and "/quad" not in vehicles:
            return analyze_fleet(args, vehicles)
    args.namespace = args.namespace or "/quad"
    labels = [str(b) for b in args.bags] if len(set(map(str, args.bags))) == len(args.bags) else \
        [f"{i + 1}: {b}" for i, b in enumerate(args.bags)]
    flights = {label: read_flight(b, args.namespace, salvage=args.salvage) for label, b in zip(labels, args.bags)}
    if args.until is not None and args.until <= args.steady_from:
        raise ConfigError(f"--until: expected more than --steady-from ({args.steady_from:g} s), got {args.until:g}")
    results = {name: analyze(d, args.steady_from, args.until) for name, d in flights.items()}
    plots = [str(p) for p in plot_flights(flights, args.plot)] if args.plot else []
    if args.html:
        if len(flights) != 1:
            raise ConfigError(f"--html: a report is of one bag, got {len(flights)}")
        from ..plots.html_report import html_report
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


def analyze_fleet(args, namespaces: list[str]) -> int:
    """A fleet's bag: each vehicle analysed as one vehicle's bag is, a column (``--json``: a ``vehicles`` list)."""
    from ..bags.flights import analyze, read_flight
    if args.plot or args.html:
        raise ConfigError(f"{args.bags[0]}: a fleet's bag ({', '.join(namespaces)}): --plot and --html are of one "
                          "vehicle, give its --namespace")
    if args.until is not None and args.until <= args.steady_from:
        raise ConfigError(f"--until: expected more than --steady-from ({args.steady_from:g} s), got {args.until:g}")
    results = {ns.lstrip("/"): analyze(read_flight(args.bags[0], ns, salvage=args.salvage), args.steady_from,
                                       args.until) for ns in namespaces}
    if args.json:
        print(json.dumps({"bag": str(args.bags[0]), "vehicles": [{"name": name, **r} for name, r in results.items()],
                          "plots": []}))
        return 0
    names = list(results)
    print(f"{args.bags[0]}: a fleet of {len(names)} vehicles")
    print("| figure | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for k in ("roll_mean_deg", "pitch_mean_deg", "yaw_mean_deg", "alt_mean_m", "roll_rms_deg", "pitch_rms_deg",
              "path_error_rms_m", "chattering", "duration_s"):
        print(f"| {k} | " + " | ".join("-" if results[n][k] is None else f"{results[n][k]:.4g}" for n in names) + " |")
    for n in names:
        for w in results[n]["waypoints"]:
            print(f"  {n}: waypoint {w['name']} at {w['arrival_s']:.2f} s after arming, error {w['error_m']:.3f} m")
    return 0


def cmd_bag_recover(args) -> int:
    from ..bags.recovery import recover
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
