"""``vabh design`` (synthesize a VABH, report its loop) and ``vabh export`` (the discrete
VABH as C99 or JSON, or C for a microcontroller)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from vabh_core.errors import VabhError

from .common import bounds, bounds_options, json_option, load, num, params_option


# ----------------------------------------------------------------------------- design
def add_design(sub: Any) -> None:
    d = sub.add_parser("design", help="synthesize a VABH and report its loop")
    params_option(d)
    json_option(d)
    d.add_argument("--out", help="folder for controller.json, design.json and figures")
    d.add_argument("--delay-s", type=num(0.0),
                   help="loop delay of the design (default: one block of the params)")
    bounds_options(d)
    d.set_defaults(func=run_design)


def run_design(args: argparse.Namespace) -> int:
    from vabh_core.control import design as vd
    from vabh_core.errors import UnstableLoopError

    cfg = load(args.params)
    try:
        d = vd.design(cfg, delay_samples=vd.delay_samples_of(cfg, args.delay_s),
                      bounds=bounds(args, cfg))
    except UnstableLoopError as exc:  # the margins it has and the largest stable delay too
        if isinstance(exc.design, vd.Design):
            print(json.dumps(vd.to_json(exc.design)) if args.json else vd.summary(exc.design))
        raise
    if args.out:
        _write_design(vd, d, Path(args.out))
    if args.json:
        print(json.dumps(vd.to_json(d)))
    else:
        print(vd.summary(d))
        if args.out:
            print(f"  wrote {args.out}/controller.json, design.json and figures")
    if d.verdict is not None and not d.verdict.accepted:
        print(f"vabh: refused by the controllers' bounds: {d.verdict.reason()}", file=sys.stderr)
        return 1
    return 0


def _write_design(vd: Any, d: Any, out: Path) -> None:
    """``--out``: controller.json, design.json (with the delay sweep) and the figures."""
    from vabh_core.workflows.figures import design_figures

    out.mkdir(parents=True, exist_ok=True)
    (out / "controller.json").write_text(json.dumps(vd.controller_file(d), indent=2))
    sweep = vd.delay_sweep(d, vd.DELAY_SWEEP_S)
    design_figures(d, out, delay_sweep=sweep)
    (out / "design.json").write_text(json.dumps({**vd.to_json(d), "delay_sweep": sweep},
                                                indent=2))


# ----------------------------------------------------------------------------- export
def add_export(sub: Any) -> None:
    e = sub.add_parser("export", help="export the discrete VABH as C99 or JSON")
    params_option(e)
    e.add_argument("--format", choices=("c", "json"), default="c",
                   help="c: vabh_controller.h/.c (C99); json: the sections")
    e.add_argument("--out", required=True, help="folder for the exported files")
    e.add_argument("--float32", action="store_true", help="single-precision coefficients")
    e.add_argument("--target", help="C for a microcontroller: cortex-m7 (double), cortex-m4f "
                   "(float32) or cortex-m3 (q31), its as-built loop checked")
    e.add_argument("--precision", choices=("float64", "float32", "q31"),
                   help="with --target: another arithmetic than the target's own")
    e.set_defaults(func=run_export)


def run_export(args: argparse.Namespace) -> int:
    from vabh_core.control import export as ex
    from vabh_core.control.controller import synthesize

    cfg = load(args.params)
    q = synthesize(cfg)
    if args.target or args.precision:
        return _export_target(args, cfg, q)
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


def _export_target(args: argparse.Namespace, cfg: Any, q: Any) -> int:
    """``vabh export --target``: C for a microcontroller, its as-built loop checked."""
    from vabh_core.control import export as ex

    if not args.target:
        raise VabhError("--precision goes with --target (cortex-m7, cortex-m4f, cortex-m3)")
    if args.float32 or args.format != "c":
        raise VabhError("--target exports C in the target's arithmetic: drop --float32 and "
                        "--format json (use --precision float32)")
    te = ex.export_target(cfg, q, Path(args.out), target=args.target, precision=args.precision)
    for p in te.paths:
        print(f"wrote {p}")
    for line in ex.target_summary(te):
        print(line)
    for w in te.warnings:
        print(f"vabh: warning: {w}", file=sys.stderr)
    return 0
