"""`quad-smc sweep` and `quad-smc tune`: studies bigger than one flight, here, on local cores or a Dask cluster."""
from __future__ import annotations

import argparse
import json
import sys
import time

from quad_sim.config import ConfigError

from ..stack.description import stack_argument
from ..stack import options

ENGINE_HELP = ("in this process by default; --workers N: a Dask LocalCluster of N processes; --scheduler "
               "tcp://HOST:8786: any Dask cluster (Dask: pip install .[cluster])")


def _engine_arguments(p) -> None:
    p.add_argument("--workers", type=options.number(0, 256, int), default=0, metavar="N",
                   help="fly the chunks on a Dask LocalCluster of N worker processes (default: in this process)")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786", help="fly the chunks on this Dask scheduler's workers")


def add_parsers(sub) -> None:
    """`sweep` and `tune` on ``sub``, the parser's subparsers."""
    from ..offline.scenario_args import add_arguments as add_scenario_arguments
    from ..offline.sweep import AXES, DEFAULTS
    sw = sub.add_parser(
        "sweep", help="fly a design over gains x rotor spread x noise x seeds on the batched core",
        description="Fly every point of a design (grid or random) over the gains' factors, the rotor spread and "
                    "the noise, each point a batch of --seeds random rotor sets; one row per flight in "
                    "DIR/flights.csv (and .parquet with pyarrow), a summary table and a plot. Chunks run " +
                    ENGINE_HELP + "; each finished chunk is kept, so a sweep started again on the same --out "
                    "flies only what is missing.",
        epilog="axes (--axis NAME=V1,V2,... for a grid, NAME=LO..HI for a random design):\n"
               "  lambda, M, C   factors on the roll and pitch entries of gains.smc.lambda, gains.smc.M, "
               "gains.smc_oc.C\n  spread         rotor spread [+-%%]: each k_i, alpha_i uniform within it\n"
               "  noise          factor on every sensor noise std\n"
               f"defaults: {', '.join(f'{a}={v:g}' for a, v in DEFAULTS.items())}\n\n"
               "example:\n  quad-smc sweep --out results/sweep --axis C=0.1,0.3,1,3 --axis spread=2,5,10 "
               "--seeds 64 --workers 2",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    add_scenario_arguments(sw, duration=15.0)
    sw.add_argument("--out", type=options.out_dir, required=True, metavar="DIR", help="the sweep's folder (resumable)")
    sw.add_argument("--axis", action="append", default=[], metavar="NAME=VALUES",
                    help=f"a design axis, NAME one of {', '.join(AXES)}; repeatable")
    sw.add_argument("--design", choices=("grid", "random"), default="grid")
    sw.add_argument("--samples", type=options.number(1, 1000000, int), default=32,
                    help="random design: the number of points (default 32)")
    sw.add_argument("--seeds", type=options.number(1, 100000, int), default=32,
                    help="flights per point: random rotor sets (default 32)")
    sw.add_argument("--chunk", type=options.number(1, 10000, int), default=1, metavar="POINTS",
                    help="design points per chunk (default 1)")
    stack_argument("controller").add_to(sw)
    _engine_arguments(sw)
    sw.set_defaults(func=cmd_sweep)

    tn = sub.add_parser(
        "tune", help="search gains (CMA-ES) that minimise the offset over a rotor-mismatch distribution",
        description="Search the factors on lambda, M and C (roll and pitch) of the start gains (--gains and "
                    "--param) that minimise the mean |offset| plus a chattering penalty over --draws random "
                    "rotor sets (--spread), subject to every flight stable and a saturation limit; write a "
                    "gains file the controller loads. Candidates fly " + ENGINE_HELP + ".")
    add_scenario_arguments(tn, duration=15.0)
    tn.add_argument("-o", "--output", type=options.out_file, required=True, metavar="GAINS.yaml",
                    help="the tuned gains file")
    tn.add_argument("--draws", type=options.number(1, 100000, int), default=32,
                    help="rotor sets each candidate flies (default 32)")
    tn.add_argument("--generations", type=options.number(1, 1000, int), default=12,
                    help="CMA-ES generations (default 12)")
    tn.add_argument("--population", type=options.number(2, 1000, int), default=8,
                    help="candidates per generation (default 8)")
    tn.add_argument("--chattering-weight", type=options.number(0.0, 100.0), default=0.02, metavar="W",
                    help="score = mean |offset| [deg] + W x chattering [rad/s per step] (default 0.02)")
    tn.add_argument("--saturation-limit", type=options.number(0.0, 1.0), default=0.05, metavar="SHARE",
                    help="largest mean share of saturated control steps a candidate may have (default 0.05)")
    _engine_arguments(tn)
    tn.set_defaults(func=cmd_tune)


def _engine(args):
    from ..offline.sweep import DaskEngine, LocalEngine
    if args.workers and args.scheduler:
        raise ConfigError("--workers and --scheduler: one or the other")
    if not 0 <= args.workers <= 256:
        raise ConfigError(f"--workers: expected 0 (this process) to 256, got {args.workers}")
    if args.workers or args.scheduler:
        return DaskEngine(args.workers, args.scheduler)
    return LocalEngine()


def _check(name: str, value: int, low: int, high: int) -> None:
    if not low <= value <= high:
        raise ConfigError(f"--{name}: expected {low} to {high}, got {value}")


def cmd_sweep(args) -> int:
    from quad_sim.config import files_read

    from ..offline import sweep
    from ..offline.scenario_args import scenario_args
    from ..stack.description import config_line, name_config

    _check("seeds", args.seeds, 1, 100000)
    _check("samples", args.samples, 1, 1000000)
    _check("chunk", args.chunk, 1, 10000)
    axes = dict(sweep.parse_axis(a) for a in args.axis)
    if args.spread is not None:
        axes.setdefault("spread", [args.spread])
    with files_read() as files:
        k = scenario_args(args, args.controller)
    design = (sweep.grid(axes, args.seeds) if args.design == "grid"
              else sweep.random_design(axes, args.samples, args.seeds, args.seed))
    describe = {"vehicle": k.scenario.vehicle.name, "rotors": k.rotors if k.explicit_truth else "nominal",
                "axes": args.axis, "params": args.param}
    name_config(files, describe)
    engine = _engine(args)
    say = (lambda *a: None) if args.json else (lambda text: print(text, file=sys.stderr))
    say(f"sweep: {len(design.points)} points x {design.seeds} flights = {design.flights} flights, "
        f"{'in this process' if engine.workers == 1 and not args.scheduler else f'{engine.workers} Dask workers'}")
    try:
        res = sweep.run_sweep(k.draw_base, design, args.out, engine, args.chunk, describe,
                              on_chunk=lambda done, todo: say(f"  chunk {done}/{todo} written"))
    except KeyboardInterrupt:
        print(f"quad-smc: sweep interrupted; the chunks written stay in {args.out}/chunks: run the same command "
              "again to fly the rest", file=sys.stderr)
        return 130
    finally:
        engine.close()
    rows = sweep.read_rows(args.out)
    table = sweep.summary(rows)
    from ..offline.paper import csv_table, markdown_table
    (args.out / "summary.csv").write_text(csv_table(table))
    plots = sweep.plot(args.out, rows, design)
    doc = {"folder": str(args.out), "flights": res.flights, "points": len(design.points), "chunks": res.chunks,
           "chunks_run": res.chunks_run, "chunks_skipped": res.chunks_skipped, "workers": res.workers,
           "wall_s": res.wall_s, "engine_start_s": res.engine_start_s, "flights_per_s": res.flights_per_s,
           "files": [str(f) for f in res.files + [args.out / "summary.csv"] + plots], **describe}
    if args.json:
        print(json.dumps(doc))
        return 0
    print(f"{res.flights} flights in {args.out}/flights.csv ({res.chunks_run} chunks flown, {res.chunks_skipped} "
          f"already there; {res.flights_per_s:.1f} flights/s on {res.workers} worker(s))")
    cols = ["point", *[a for a in sweep.AXES if len({p.values[a] for p in design.points}) > 1],
            "flights", "offset_median_deg", "offset_max_deg", "chattering", "saturation_share", "stable_share"]
    print(markdown_table(table[:40], cols), end="")
    if len(table) > 40:
        print(f"... {len(table) - 40} more points in {args.out}/summary.csv")
    for f in doc["files"]:
        print(f"wrote {f}")
    print(config_line(doc["config_files"]))
    return 0


def cmd_tune(args) -> int:
    from quad_sim.config import files_read

    from ..offline.scenario_args import scenario_args
    from ..offline.tune import gains_yaml, tune
    from ..stack.description import config_line, name_config

    _check("draws", args.draws, 1, 100000)
    _check("generations", args.generations, 1, 1000)
    _check("population", args.population, 2, 1000)
    if not 0.0 <= args.chattering_weight <= 100.0:
        raise ConfigError(f"--chattering-weight: expected 0 to 100, got {args.chattering_weight:g}")
    if not 0.0 <= args.saturation_limit <= 1.0:
        raise ConfigError(f"--saturation-limit: expected 0 to 1, got {args.saturation_limit:g}")
    with files_read() as files:
        k = scenario_args(args, "smc_oc")
    engine = _engine(args)
    say = (lambda *a: None) if args.json else (lambda text: print(text, file=sys.stderr))
    started = time.perf_counter()
    try:
        res = tune(k.draw_base, args.draws, k.spread * 100, args.generations, args.population, args.chattering_weight,
                   args.saturation_limit, engine, args.seed,
                   on_generation=lambda g, b: say(f"  generation {g}: best score {b.score:.5f} (offset "
                                                  f"{b.offset_deg:.4f} deg, chattering {b.chattering:.3f})"))
    finally:
        engine.close()
    wall = time.perf_counter() - started
    f = res.best.factors
    header = (f"Gains tuned by `quad-smc tune` from {k.scenario.vehicle.name}'s start gains"
              f"{' with ' + ' '.join(args.param) if args.param else ''}:\n"
              f"factors on roll/pitch lambda {f['lambda']:.4g}, M {f['M']:.4g}, C {f['C']:.4g}; over {args.draws} "
              f"rotor sets +-{k.spread * 100:g} %, {args.duration:g} s, seed {args.seed}:\n"
              f"mean offset {res.best.offset_deg:.4f} deg (start {res.start.offset_deg:.4f}), chattering "
              f"{res.best.chattering:.4f} (start {res.start.chattering:.4f}).")
    try:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(gains_yaml(res.gains, header))
    except OSError as exc:
        raise ConfigError(f"{args.output}: cannot write: {exc.strerror}") from None
    doc = {"output": str(args.output), "factors": f, "score": res.best.score, "offset_deg": res.best.offset_deg,
           "chattering": res.best.chattering, "saturation_share": res.best.saturation_share,
           "start": res.start.__dict__, "evaluations": res.evaluations, "history": res.history, "wall_s": wall}
    name_config(files, doc)
    if args.json:
        print(json.dumps(doc))
        return 0
    print(header.replace("\n", "\n  "))
    print(f"{res.evaluations} candidates in {wall:.1f} s -> {args.output}")
    print(config_line(doc["config_files"]))
    return 0
