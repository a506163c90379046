"""The ``vabh`` command: design, paper figures and parametric studies.

``vabh design --params FILE [--json] [--out DIR]``
``vabh paper --out DIR [--json]``
``vabh study --param NAME --values V1,V2,... [--params FILE] [--out DIR] [--json]``
``vabh export --params FILE --format c|json --out DIR [--float32]``
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vabh_core import params as _params
from vabh_core.errors import VabhError

DEFAULT_PARAMS = Path(__file__).resolve().parent.parent / "params" / "nominal.yaml"


def _load(path: str | None) -> _params.Config:
    p = Path(path) if path else DEFAULT_PARAMS
    return _params.load(p) if p.exists() else _params.defaults()


def cmd_design(args: argparse.Namespace) -> int:
    from vabh_core import design as vd

    d = vd.design(_load(args.params))
    if args.out:
        from vabh_core.figures import design_figures

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "controller.json").write_text(json.dumps(vd.controller_file(d), indent=2))
        design_figures(d, out)
        (out / "design.json").write_text(json.dumps(vd.to_json(d), indent=2))
    if args.json:
        print(json.dumps(vd.to_json(d)))
    else:
        print(vd.summary(d))
        if args.out:
            print(f"  wrote {args.out}/controller.json, design.json and figures")
    return 0


def cmd_paper(args: argparse.Namespace) -> int:
    from vabh_core import paper

    result = paper.run(_load(args.params), Path(args.out), progress=not args.json)
    print(json.dumps(result) if args.json else paper.summary(result))
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    from vabh_core import study

    values = [float(v) for v in args.values.split(",")] if args.values else None
    result = study.run(_load(args.params), args.param, values, Path(args.out),
                       progress=not args.json)
    print(json.dumps(result) if args.json else study.summary(result))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from vabh_core import export as ex
    from vabh_core.controller import synthesize

    cfg = _load(args.params)
    q = synthesize(cfg)
    paths = ex.export(cfg, q, Path(args.out), fmt=args.format, float32=args.float32)
    for p in paths:
        print(f"wrote {p}")
    if args.float32:
        err = ex.float32_error(q)
        print(f"float32 realization: relative RMS error {err:.2e} on a random acceleration")
        if err > ex.FLOAT32_BOUND:
            print(f"vabh: warning: float32 error {err:.2e} exceeds {ex.FLOAT32_BOUND:g}: the "
                  f"poles sit close to z = 1 at {cfg.sample_rate_hz:g} Hz; prefer double",
                  file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vabh", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("design", help="synthesize a VABH and report its loop")
    d.add_argument("--params", help="ROS 2 params YAML (default params/nominal.yaml)")
    d.add_argument("--json", action="store_true", help="one JSON object on stdout")
    d.add_argument("--out", help="folder for controller.json, design.json and figures")
    d.set_defaults(func=cmd_design)
    pp = sub.add_parser("paper", help="the paper's numerical figures (Sections 3-5)")
    pp.add_argument("--out", required=True)
    pp.add_argument("--params")
    pp.add_argument("--json", action="store_true")
    pp.set_defaults(func=cmd_paper)
    s = sub.add_parser("study", help="parametric sweep of one controller parameter")
    s.add_argument("--param", default="n_cb",
                   help="n_cb | abh.damping_ratio | abh.length_m | abh.youngs_modulus_pa | ...")
    s.add_argument("--values", help="comma-separated values (default: the paper's three)")
    s.add_argument("--params")
    s.add_argument("--out", default="out/study")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_study)
    e = sub.add_parser("export", help="export the discrete VABH as C99 or JSON")
    e.add_argument("--params")
    e.add_argument("--format", choices=("c", "json"), default="c")
    e.add_argument("--out", required=True)
    e.add_argument("--float32", action="store_true", help="single-precision coefficients")
    e.set_defaults(func=cmd_export)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except VabhError as exc:
        print(f"vabh: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
