"""`quad-smc identify | stand`: rotor coefficients from a thrust stand, and the simulator's stand log."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from quad_sim.config import ConfigError

from ..stack import options


def add_parsers(sub) -> None:
    """The group's subcommands on ``sub``, the parser's subparsers."""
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


def cmd_identify(args) -> int:
    from quad_sim.vehicle import ROTORS, load_vehicle

    from ..rotors.esc_curves import fit_curve, read_throttle
    from ..rotors.identification import identify, model_yaml, plot_fits, read_stand_csv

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


def cmd_stand(args) -> int:
    from quad_sim.vehicle import load_vehicle

    from ..rotors.identification import stand_log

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
