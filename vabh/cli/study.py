"""The commands that evaluate many designs or plants: ``vabh paper`` (the paper's
figures), ``study`` (a sweep of one parameter), ``optimize`` (the best VABH under
constraints) and ``robust`` (the VABH over the plant's uncertainty)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from vabh_core.errors import VabhError

from .common import (
    SCHEDULER_HELP,
    bounds,
    bounds_options,
    cluster,
    cluster_options,
    json_option,
    load,
    num,
    numbers,
    params_option,
    params_path,
    params_text,
    spread,
    spread_options,
)


# ----------------------------------------------------------------------------- paper
def add_paper(sub: Any) -> None:
    pp = sub.add_parser("paper", help="the paper's numerical figures (Sections 3-5)")
    pp.add_argument("--out", required=True, help="folder for the figures, report.md and paper.json")
    params_option(pp)
    json_option(pp)
    pp.set_defaults(func=run_paper)


def run_paper(args: argparse.Namespace) -> int:
    from vabh_core.workflows import paper

    result = paper.run(load(args.params), Path(args.out), progress=not args.json)
    print(json.dumps(result) if args.json else paper.summary(result))
    return 0


# ----------------------------------------------------------------------------- study
def add_study(sub: Any) -> None:
    s = sub.add_parser("study", help="parametric sweep of one controller parameter")
    s.add_argument("--param", default="n_cb",
                   help="n_cb | abh.damping_ratio | abh.length_m | abh.youngs_modulus_pa | ...")
    s.add_argument("--values", help="comma-separated values, negative ones too (default: the "
                   "paper's three)")
    params_option(s)
    s.add_argument("--out", default="out/study",
                   help="folder for the figures and study.json (default out/study)")
    s.add_argument("--delay-s", type=num(0.0),
                   help="loop delay of the study (default: one block of the params)")
    bounds_options(s)
    cluster_options(s)
    json_option(s)
    s.set_defaults(func=run_study)


def run_study(args: argparse.Namespace) -> int:
    from vabh_core.workflows import study

    values = numbers("--values", args.values) if args.values else None
    cfg = load(args.params)
    with cluster(args) as ex:
        result = study.run(cfg, args.param, values, Path(args.out),
                           progress=not args.json, delay_s=args.delay_s, executor=ex,
                           bounds=bounds(args, cfg))
    (Path(args.out) / "study.json").write_text(json.dumps(result, indent=2))  # as --help says
    if args.json:
        print(json.dumps(result))
    else:
        print(study.summary(result))
        print(f"  wrote {result['figure']}, {Path(args.out) / 'study.json'}")
    return 0


# ----------------------------------------------------------------------------- optimize
def add_optimize(sub: Any) -> None:
    o = sub.add_parser("optimize", help="the best VABH for the rig under stability, "
                       "robustness and actuator constraints")
    params_option(o)
    o.add_argument("--free", action="append", metavar="NAME[=LO:HI[:log]]",
                   help="a free controller parameter, repeated (default: abh.length_m, "
                   "abh.damping_ratio, abh.youngs_modulus_pa, f_lp_hz, gain)")
    o.add_argument("--objective", default="band", choices=("band", "mean", "worst"),
                   help="band: RMS acceleration reduction over --band for the bench's "
                   "multisine; mean / worst: attenuation of the resonances in the band")
    o.add_argument("--band", default="5:500", help="F1:F2 in Hz (default 5:500)")
    o.add_argument("--min-gain-margin-db", type=num(0.0), default=6.0,
                   help="smallest gain margin accepted (dB, default 6)")
    o.add_argument("--min-delay-margin-s", type=num(0.0),
                   help="default: twice the loop delay")
    o.add_argument("--max-force-n", type=num(0.0, above=True),
                   help="peak control force for the bench's excitation (default: the "
                   "params' force_limit_n)")
    o.add_argument("--budget", type=num(1, integer=True), default=600,
                   help="designs evaluated, about (default 600)")
    o.add_argument("--seed", type=num(0, integer=True), default=0,
                   help="seed of the differential evolution (default 0)")
    o.add_argument("--workers", type=num(1, integer=True), help="processes (default: every core)")
    o.add_argument("--scheduler", help=SCHEDULER_HELP)
    o.add_argument("--robust-samples", type=num(0, 100000, integer=True), default=0,
                   dest="robust_samples", help="hold the constraints over this many plant "
                   "samples, the same for every candidate (vabh robust's draws; default 0: "
                   "the nominal plant only)")
    o.add_argument("--robust-quantile", type=num(0.0, 1.0, above=True), default=1.0,
                   dest="robust_quantile", help="the constraints hold at this quantile of "
                   "the samples (default 1: at every sample)")
    o.add_argument("--robust-seed", type=num(0, integer=True), default=1, dest="robust_seed",
                   help="seed of the plant samples (default 1)")
    spread_options(o)
    o.add_argument("--out", default="out/optimize",
                   help="folder for optimum.yaml, optimize.json/.md and figures")
    json_option(o)
    o.set_defaults(func=run_optimize)


def run_optimize(args: argparse.Namespace) -> int:
    import yaml

    from vabh_core.workflows import optimize as op

    params_file = params_path(args)
    problem = _problem(args, load(params_file))
    with cluster(args) as ex:
        result = op.optimize(problem, budget=args.budget, seed=args.seed, executor=ex,
                             progress=not args.json)
    doc = yaml.safe_load(params_text(params_file))
    j = op.write(result, Path(args.out), doc or {})
    if args.json:
        print(json.dumps({k: v for k, v in j.items() if k != "evaluations"}, default=str))
    else:
        print(op.summary(j))
        print(f"  wrote {args.out}/optimum.yaml, optimize.json, optimize.md, frf.png, "
              "tradeoff.png")
    if result.optimum is None:
        print("vabh: error: no candidate met every constraint", file=sys.stderr)
        return 1
    return 130 if result.interrupted else 0


def _problem(args: argparse.Namespace, cfg: Any) -> Any:
    """The optimization problem of the command line (refused before any evaluation)."""
    from vabh_core.workflows import optimize as op

    free = [op.parse_free(t) for t in (args.free or op.DEFAULT_FREE)]
    try:
        f1, f2 = (float(v) for v in args.band.split(":"))
    except ValueError as exc:
        raise VabhError(f"--band {args.band}: expected F1:F2 in Hz") from exc
    cons = op.default_constraints(cfg, min_gain_margin_db=args.min_gain_margin_db,
                                  min_delay_margin_s=args.min_delay_margin_s,
                                  max_force_n=args.max_force_n)
    return op.Problem(cfg, free, objective=args.objective, band_hz=(f1, f2),
                      constraints=cons, robust_samples=args.robust_samples,
                      robust_quantile=args.robust_quantile, robust_seed=args.robust_seed,
                      spread=spread(args))


# ----------------------------------------------------------------------------- robust
def add_robust(sub: Any) -> None:
    rob = sub.add_parser("robust", help="the VABH over the plant's uncertainty: probability "
                         "of instability, margins and attenuation quantiles, the worst plant")
    params_option(rob)
    rob.add_argument("--samples", type=num(1, 10**7, integer=True), default=1000,
                     help="plant samples (default 1000)")
    rob.add_argument("--seed", type=num(0, integer=True), default=0,
                     help="seed of the draws (the same numbers on any machine and any "
                     "number of workers)")
    spread_options(rob)
    rob.add_argument("--identified", help="vabh identify's identify.json: each mode's spreads "
                     "from its standard errors (±3 of them; --params its plant.yaml), instead "
                     "of the --*-spread options")
    bounds_options(rob)
    cluster_options(rob)
    rob.add_argument("--out", default="out/robust", help="folder for robust.json, robust.md, "
                     "figures and worst.yaml (default out/robust)")
    json_option(rob)
    rob.set_defaults(func=run_robust)


def run_robust(args: argparse.Namespace) -> int:
    from vabh_core.workflows import robust as rb

    params_file = params_path(args)
    cfg = load(params_file)
    sp = spread(args)
    if args.identified:
        from vabh_core.model.structures import experimental_plant

        sp = rb.spread_from_identify(args.identified, experimental_plant(cfg),
                                     delay_samples=args.delay_samples or (0, 0))
    with cluster(args) as ex:
        where = ex.describe()  # asked while the client is open (a closed one cannot answer)
        res = rb.run(cfg, n=args.samples, seed=args.seed, spread=sp, executor=ex,
                     progress=not args.json, bounds=bounds(args, cfg))
    s = rb.to_json(res)
    out = Path(args.out)
    rb.write(out, s, res, rb.worst_params(params_text(params_file), res, s["worst"], cfg))
    if args.json:
        print(json.dumps(s, default=str))
        return 0
    print(rb.summary(s, where=where, out=out))
    print(f"wrote {out}/robust.json, robust.md, margins.png, attenuation.png, worst.yaml")
    return 0
