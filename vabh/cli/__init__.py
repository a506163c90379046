"""The ``vabh`` command: design, study, bench over ROS 2, analyze, replay and export a VABH.

``vabh design --params FILE [--delay-s S] [--json] [--out DIR]``
``vabh paper --out DIR [--json]``
``vabh study --param NAME --values V1,V2,... [--params FILE] [--delay-s S] [--out DIR] [--json]``
``vabh optimize [--params FILE] [--free NAME[=LO:HI[:log]] ...] [--objective ...] --out DIR``
``vabh robust --params FILE [--samples N] [--seed S] [--scheduler ADDRESS] [--out DIR]``
``vabh export --params FILE --format c|json --out DIR [--float32] [--target T [--precision P]]``
``vabh bench [--params FILE] [--schedule FILE] [--out DIR] [--composed] [--loop block|rt]``
``vabh simulate [--params FILE] [--schedule FILE] [--out DIR] [--loop block|rt]``
``vabh analyze BAG [--out DIR] [--json]``
``vabh identify BAG [--band LO:HI] [--max-order N] [--modes N] [--out DIR] [--json]``
``vabh param list|get|set|describe NODE [NAME [VALUE]]``
``vabh lifecycle get|list|set NODE [TRANSITION]``
``vabh replay BAG [--topics ...] [--rate R] [--lockstep TOPIC]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

from vabh_core import params as _params
from vabh_core.errors import VabhError

DEFAULT_PARAMS = Path(__file__).resolve().parents[2] / "params" / "nominal.yaml"


def _load(path: str | None) -> _params.Config:
    """The params file given (refused when it does not exist), else the shipped nominal."""
    if path and not Path(path).is_file():
        raise VabhError(f"--params {path}: no such file")
    p = Path(path) if path else DEFAULT_PARAMS
    return _params.load(p) if p.exists() else _params.defaults()


def _num(lo: float | None = None, hi: float | None = None, *, integer: bool = False,
         above: bool = False):
    """An argparse type: a finite number (an integer with ``integer``) in [lo, hi]
    (``above``: strictly above ``lo``), refused in one line naming the value."""
    def parse(text: str) -> float:
        try:
            v: float = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'an integer' if integer else 'a number'}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not finite")
        if lo is not None and (v <= lo if above else v < lo):
            raise argparse.ArgumentTypeError(f"{text} is not {'>' if above else '>='} {lo:g}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"{text} is above {hi:g}")
        return v
    return parse


PARAMS_HELP = "ROS 2 params YAML of the setup (default: params/nominal.yaml)"
JSON_HELP = "print one JSON object on stdout instead of the text summary"
ARITHMETICS = ("float64", "float32", "q31")  # vabh_core.rt.hardloop.ARITHMETICS (not imported here)
ARITHMETIC_HELP = ("--loop rt: the controller's arithmetic, float64 (the direct form in double) "
                   "or float32 / q31 (the coupled form as vabh export --target runs it on a "
                   "microcontroller, bit for bit); default: the params' vabh_rt: arithmetic")


def cmd_design(args: argparse.Namespace) -> int:
    from vabh_core.control import design as vd
    from vabh_core.errors import UnstableLoopError

    cfg = _load(args.params)
    try:
        d = vd.design(cfg, delay_samples=vd.delay_samples_of(cfg, args.delay_s),
                      bounds=_bounds(args, cfg))
    except UnstableLoopError as exc:  # the margins it has and the largest stable delay too
        if isinstance(exc.design, vd.Design):
            print(json.dumps(vd.to_json(exc.design)) if args.json else vd.summary(exc.design))
        raise
    if args.out:
        from vabh_core.workflows.figures import design_figures

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "controller.json").write_text(json.dumps(vd.controller_file(d), indent=2))
        sweep = vd.delay_sweep(d, vd.DELAY_SWEEP_S)
        design_figures(d, out, delay_sweep=sweep)
        (out / "design.json").write_text(json.dumps({**vd.to_json(d), "delay_sweep": sweep},
                                                    indent=2))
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


def cmd_paper(args: argparse.Namespace) -> int:
    from vabh_core.workflows import paper

    result = paper.run(_load(args.params), Path(args.out), progress=not args.json)
    print(json.dumps(result) if args.json else paper.summary(result))
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    from vabh_core.workflows import study
    from vabh_core.workflows.cluster import executor

    values = _numbers("--values", args.values) if args.values else None
    cfg = _load(args.params)
    ex = executor(args.scheduler, args.workers)
    try:
        result = study.run(cfg, args.param, values, Path(args.out),
                           progress=not args.json, delay_s=args.delay_s, executor=ex,
                           bounds=_bounds(args, cfg))
    finally:
        if hasattr(ex, "close"):
            ex.close()
    (Path(args.out) / "study.json").write_text(json.dumps(result, indent=2))  # as --help says
    if args.json:
        print(json.dumps(result))
    else:
        print(study.summary(result))
        print(f"  wrote {result['figure']}, {Path(args.out) / 'study.json'}")
    return 0


def _numbers(option: str, text: str) -> list[float]:
    """``1,2.5,-3e-2`` as numbers (integers stay integers), or a clear refusal."""
    out: list[float] = []
    for t in (t.strip() for t in text.split(",")):
        try:
            out.append(int(t) if t.lstrip("+-").isdigit() else float(t))
        except ValueError:
            raise VabhError(f"{option} {text}: {t!r} is not a number") from None
    return out


def cmd_optimize(args: argparse.Namespace) -> int:
    import yaml

    from vabh_core.workflows import optimize as op

    params_file = Path(args.params) if args.params else DEFAULT_PARAMS
    cfg = _load(str(params_file))
    free = [op.parse_free(t) for t in (args.free or op.DEFAULT_FREE)]
    try:
        f1, f2 = (float(v) for v in args.band.split(":"))
    except ValueError as exc:
        raise VabhError(f"--band {args.band}: expected F1:F2 in Hz") from exc
    cons = op.default_constraints(cfg, min_gain_margin_db=args.min_gain_margin_db,
                                  min_delay_margin_s=args.min_delay_margin_s,
                                  max_force_n=args.max_force_n)
    from vabh_core.workflows.cluster import executor
    from vabh_core.workflows.robust import Spread

    problem = op.Problem(cfg, free, objective=args.objective, band_hz=(f1, f2),
                         constraints=cons, robust_samples=args.robust_samples,
                         robust_quantile=args.robust_quantile, robust_seed=args.robust_seed,
                         spread=Spread(args.frequency_spread, args.damping_spread,
                                       args.constant_spread, args.delay_samples or (0, 0)))
    ex = executor(args.scheduler, args.workers)
    try:
        result = op.optimize(problem, budget=args.budget, seed=args.seed, executor=ex,
                             progress=not args.json)
    finally:
        if hasattr(ex, "close"):
            ex.close()
    doc = yaml.safe_load(params_file.read_text()) if params_file.exists() else {}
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


def cmd_robust(args: argparse.Namespace) -> int:
    from vabh_core.workflows import robust as rb
    from vabh_core.workflows.cluster import executor

    params_file = Path(args.params) if args.params else DEFAULT_PARAMS
    cfg = _load(str(params_file))
    spread = rb.Spread(args.frequency_spread, args.damping_spread, args.constant_spread,
                       args.delay_samples or (0, 0))
    if args.identified:
        from vabh_core.model.structures import experimental_plant

        spread = rb.spread_from_identify(args.identified, experimental_plant(cfg),
                                         delay_samples=args.delay_samples or (0, 0))
    ex = executor(args.scheduler, args.workers)
    where = ex.describe()  # asked while the client is open (a closed one cannot answer)
    try:
        res = rb.run(cfg, n=args.samples, seed=args.seed, spread=spread, executor=ex,
                     progress=not args.json, bounds=_bounds(args, cfg))
    finally:
        if hasattr(ex, "close"):
            ex.close()
    s = rb.summary(res)
    out = Path(args.out)
    text = params_file.read_text() if params_file.exists() else ""
    rb.write(out, s, res, rb.worst_params(text, res, s["worst"], cfg))
    if args.json:
        print(json.dumps({k: v for k, v in s.items()}, default=str))
        return 0
    lo, hi = s["probability_unstable_ci95"]
    print(f"robust: {s['samples']} plant samples (seed {s['seed']}) on {where}; "
          f"delay {s['delay_range_samples'][0]}-{s['delay_range_samples'][1]} samples")
    print(f"  unstable: {s['unstable']} of {s['samples']}, probability "
          f"{s['probability_unstable']:.3g} (95 % interval {lo:.3g} to {hi:.3g})")
    for line in rb.text_lines(s):
        print(line)
    print(f"  worst sample {s['worst']['sample']} ({s['why_worst']}): {out / 'worst.yaml'}")
    print(f"wrote {out}/robust.json, robust.md, margins.png, attenuation.png, worst.yaml")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from vabh_core.control import export as ex
    from vabh_core.control.controller import synthesize

    cfg = _load(args.params)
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


def _in_netns_or_reexec(argv: list[str]) -> int | None:
    """Re-run this command (``argv``) inside a loopback-only network namespace unless
    already in one."""
    from vabh_ros import rig

    if rig.in_loopback_netns():
        return None
    import os
    import signal
    import subprocess

    env = dict(os.environ, **{rig.NETNS_FLAG: "1"})
    cmd = rig.netns_command([sys.executable, "-m", "vabh.cli", *argv])
    child = subprocess.Popen(cmd, env=env)
    forward = lambda sig, _frame: child.send_signal(sig)  # noqa: E731 - stop it cleanly
    signal.signal(signal.SIGINT, forward)
    signal.signal(signal.SIGTERM, forward)
    return child.wait()


def _bits(text: str | None) -> float | None:
    """``10M``, ``1.5M``, ``800k`` or a number: bits per second."""
    if not text:
        return None
    mult = {"k": 1e3, "M": 1e6, "G": 1e9}.get(text[-1], 1.0)
    try:
        return float(text[:-1] if mult != 1.0 else text) * mult
    except ValueError as exc:
        raise VabhError(f"--link-rate {text}: expected bits/s, e.g. 10M or 800k") from exc


def cmd_bench(args: argparse.Namespace) -> int:
    _load(args.params)  # a bad params file is refused here, before any namespace
    code = _in_netns_or_reexec(args.argv)
    if code is not None:
        return code
    from vabh_core.workflows.analysis import table
    from vabh_ros import rig

    params_file = Path(args.params) if args.params else DEFAULT_PARAMS
    os.environ[rig.FRESH_PROCESS] = "1"  # no participant in this process yet
    s = rig.run(params_file, schedule_file=Path(args.schedule) if args.schedule else None,
                  out=Path(args.out), composed=args.composed, progress=not args.json,
                  monitors=args.monitors, compression=args.compression,
                  domain_id=args.domain_id, topology=args.topology,
                  analyze=not args.no_analyze, monitor_host=args.monitor_host,
                  loop=args.loop, pace=args.pace, arithmetic=args.arithmetic, live=args.live,
                  record_monitor=args.record_monitor,
                  link=rig.LinkFaults(loss_percent=args.link_loss,
                                        rate_bit_s=_bits(args.link_rate),
                                        down_at_s=args.link_down_at, down_s=args.link_down_s,
                                        timeout_s=args.link_timeout_s))
    if args.json:
        print(json.dumps(s, default=str))
    else:
        print(rig.summary_line(s))
        _print_sets(s["events"].get("sets", []))
        if "analysis" in s:  # the delay before the table, what it lacks and where after
            before, after = rig.analysis_lines(s)
            print("\n".join([*before, table(s["analysis"]), *after]))
        if "monitor" in s:
            print(rig.monitor_line(s["monitor"]))
    if "error" in s:
        print(f"vabh: error: {s['error']}", file=sys.stderr)
        return 1
    return 130 if s["status"] == "interrupted" else 0


def _print_sets(sets: list[dict]) -> None:
    """Each runtime set of a run: accepted from which sample, or refused and why."""
    for e in sets:
        verdict = "accepted" if e["accepted"] else "refused: " + "; ".join(e["reasons"])
        print(f"  set {e['set']} ({e['segment']}): {verdict}, from sample "
              f"{e['effective_from_sample']}")


def cmd_simulate(args: argparse.Namespace) -> int:
    from vabh_core.workflows import simulate
    from vabh_core.workflows.analysis import analyze_bag, table
    from vabh_core.workflows.schedule import load_schedule

    cfg = _load(args.params)
    schedule = load_schedule(args.schedule, cfg)  # checked before anything is written
    out = Path(args.out)
    if (out / "bag").exists():
        raise VabhError(f"{out / 'bag'} exists: choose a new --out")
    out.mkdir(parents=True, exist_ok=True)
    s = simulate.run(cfg, schedule, out / "bag", progress=not args.json,
                     model_file=out / "loop_model.json", loop=args.loop,
                     arithmetic=args.arithmetic)
    s["analysis"] = analyze_bag(out / "bag", out=out / "analysis", cfg=cfg)
    if args.json:
        print(json.dumps(s, default=str))
        return 0
    print(f"simulate: {s['simulated_s']:.2f} s simulated; bag {out / 'bag'}")
    _print_sets(s["events"]["sets"])
    print(table(s["analysis"]))
    return 0


def cmd_analyze(args: argparse.Namespace) -> int:
    from vabh_core.workflows.analysis import analyze_bag, table

    r = analyze_bag(Path(args.bag), out=Path(args.out) if args.out else None,
                    cfg=_load(args.params) if args.params else None, settle_s=args.settle_s,
                    method=args.method, nperseg=args.nperseg, window=args.window,
                    baseline=args.baseline, params_source=f"--params {args.params}")
    if not args.json:
        print(f"params: {r['params_from']}")
        settle = r["settle_s"] if isinstance(r["settle_s"], list) else [r["settle_s"]]
        print(f"settling dropped per configuration: {', '.join(f'{v:g}' for v in settle)} s "
              f"({r['settle_from']})")
    for w in r["warnings"]:
        print(f"vabh: warning: {w}", file=sys.stderr)
    print(json.dumps(r, default=str) if args.json else table(r))
    return 0


def cmd_identify(args: argparse.Namespace) -> int:
    from vabh_core.workflows.identify_bag import identify_bag

    cfg = _load(args.params) if args.params else None  # default: the run's own (the bag's)
    text = Path(args.params).read_text() if args.params else None
    out = Path(args.out)
    r = identify_bag(Path(args.bag), cfg, params_text=text, out=out, band_hz=args.band,
                     max_order=args.max_order, n_modes=args.modes, method=args.method,
                     hold=args.hold, force_topic=args.force_topic,
                     acc_topic=args.acceleration_topic, sample_rate_hz=args.sample_rate,
                     settle_s=args.settle_s)
    for w in r["warnings"]:
        print(f"vabh: warning: {w}", file=sys.stderr)
    if args.json:
        slim = {k: v for k, v in r.items() if k not in ("fit_error_per_line", "f_hz",
                                                         "stabilization")}
        print(json.dumps({**slim, "out": str(out)}))
        return 0
    print(f"identify: {r['method']} FRF, {r['lines']} lines in {r['band_hz'][0]:g}-"
          f"{r['band_hz'][1]:g} Hz ({r['periods_or_averages']} periods/averages), hold "
          f"{r['hold']}")
    for n in r["notes"]:
        print(f"  {n}")
    for b in r["bands"]:
        print(f"  band {b['own_hz'][0]:.4g}-{b['own_hz'][1]:.4g} Hz: {b['why']}")
    print("  mode   f (Hz)        xi (%)        A (1/kg)         stable orders")
    for i, m in enumerate(r["modes"]):
        print(f"  {i + 1:>4}  {m['frequency_hz']:9.3f} ±{m['frequency_std_hz']:<7.2g} "
              f"{100 * m['damping_ratio']:6.3f} ±{100 * m['damping_std']:<6.2g} "
              f"{m['modal_constant_per_kg']:9.5g} ±{m['modal_constant_std']:<7.2g} "
              f"{m['stable_orders']:>4}")
    from vabh_core.workflows.identify_bag import MAX_FIT_ERROR

    print(f"  fit error per line |H_fit - H| / |H|: median {r['fit_error_median']:.2g} (at "
          f"most {MAX_FIT_ERROR:g}), max {r['fit_error_max']:.2g}")
    for n in r["resolution"]["notes"]:
        print(f"  {n}")
    print(f"wrote {out / 'plant.yaml'} (vabh design --params {out / 'plant.yaml'}), "
          "identify.json, identify.md, stabilization.png, frf_fit.png")
    return 0


def _pair(cast: type, unit: str, ok: Any, need: str) -> Any:
    """An argparse type: ``LO:HI`` of ``cast`` values (``unit``), ``ok(lo, hi)`` or refused."""
    def parse(text: str) -> tuple:
        try:
            lo, hi = (cast(v) for v in text.split(":"))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not LO:HI ({unit})") from None
        if not ok(lo, hi):
            raise argparse.ArgumentTypeError(f"{text!r}: need {need}")
        return lo, hi
    return parse


_band = _pair(float, "Hz", lambda lo, hi: math.isfinite(lo) and math.isfinite(hi)
              and 0 <= lo < hi, "0 <= LO < HI")
_delay_range = _pair(int, "samples", lambda lo, hi: 1 <= lo <= hi, "1 <= LO <= HI")


def cmd_param(args: argparse.Namespace) -> int:
    from vabh_ros.tools.param import main as param_main

    return param_main(args.action, args.node, args.name, args.value)


def cmd_watch(args: argparse.Namespace) -> int:
    if args.params:
        _load(args.params)  # a bad params file is refused before any node
    from vabh_ros.tools.watch import run

    own = {k: v for k, v in (("settle_s", args.settle_s), ("method", args.method),
                             ("baseline", args.baseline),
                             ("loop_delay_samples", args.loop_delay_samples),
                             ("out_dir", args.out_dir)) if v is not None}
    return run(params_file=Path(args.params) if args.params else None, attach=args.attach,
               plot=Path(args.plot) if args.plot else None, overrides=own,
               duration_s=args.duration_s)


def cmd_lifecycle(args: argparse.Namespace) -> int:
    from vabh_ros.tools.lifecycle import main as lifecycle_main

    return lifecycle_main(args.action, args.node, args.transition)


def cmd_replay(args: argparse.Namespace) -> int:
    from vabh_ros.tools.replay import replay

    r = replay(Path(args.bag), topics=args.topics, rate=args.rate, lockstep=args.lockstep,
               from_sample=args.from_sample, to_sample=args.to_sample,
               out=Path(args.out) if args.out else None, timeout_s=args.wait_s,
               say=lambda text: print(text, file=sys.stderr))
    print(f"replayed {r['blocks']} blocks in {r['wall_s']:.1f} s"
          + (f", {len(r['answers'])} answers on {args.lockstep}" if args.lockstep else ""))
    c = r.get("compared")
    if c:
        print(f"answers vs the bag's {args.lockstep}: largest difference "
              f"{c['max_abs_difference']:.3g} over {c['samples']} samples (its RMS there "
              f"{c['recorded_rms']:.3g})")
    if args.out and r["answers"]:
        print(f"wrote {args.out}: the run as recorded with these answers (vabh analyze "
              f"{args.out})")
    return 0


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("vabh")
    except PackageNotFoundError:
        return "unknown"


SCHEDULER_HELP = ("a Dask scheduler's address (tcp://host:port): evaluate there (default: "
                  "in-process over the cores)")


def _bounds_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--min-gain-margin-db", type=_num(0.0), dest="min_gain_margin_db",
                   help="refuse below this gain margin, as the controllers do (dB; 0: no "
                   "bound; default: the params' vabh_controller min_gain_margin_db, 6)")
    p.add_argument("--min-delay-margin-s", type=_num(0.0), dest="min_delay_margin_s",
                   help="refuse below this delay margin, as the controllers do (s; 0: no "
                   "bound; default: the params' vabh_controller min_delay_margin_s, 1e-4)")


def _bounds(args: argparse.Namespace, cfg: _params.Config) -> Any:
    """The margin bounds of the params file, with the command line's over them."""
    from vabh_core.control.design import bounds_of
    from vabh_core.control.loop import Bounds

    b = bounds_of(cfg)
    return Bounds(b.min_gain_margin_db if args.min_gain_margin_db is None
                  else args.min_gain_margin_db,
                  b.min_delay_margin_s if args.min_delay_margin_s is None
                  else args.min_delay_margin_s)


def _spread_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frequency-spread", type=_num(0.0), default=0.02,
                   dest="frequency_spread", help="plant samples: each mode's frequency scaled "
                   "by 1 + u, u uniform in ±this (default 0.02)")
    p.add_argument("--damping-spread", type=_num(0.0), default=0.30, dest="damping_spread",
                   help="the same for the damping ratios (default 0.30)")
    p.add_argument("--constant-spread", type=_num(0.0), default=0.05, dest="constant_spread",
                   help="the same for the modal constants (default 0.05)")
    p.add_argument("--delay-samples", type=_delay_range, dest="delay_samples",
                   help="LO:HI loop delay of the samples, uniform (default: one block "
                   "± 25 %%)")


class _Help(argparse.HelpFormatter):
    """Every option's default in its help, where the help does not say it already."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (action.option_strings and "default" not in text
                and action.default not in (None, False, argparse.SUPPRESS)):
            text += " (default %(default)s)"
        return text


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Help)
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vabh", description=__doc__.splitlines()[0].replace("``", "'"))
    p.add_argument("--version", action="version", version=f"vabh {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND",
                           parser_class=_Parser)
    d = sub.add_parser("design", help="synthesize a VABH and report its loop")
    d.add_argument("--params", help=PARAMS_HELP)
    d.add_argument("--json", action="store_true", help=JSON_HELP)
    d.add_argument("--out", help="folder for controller.json, design.json and figures")
    d.add_argument("--delay-s", type=_num(0.0),
                   help="loop delay of the design (default: one block of the params)")
    _bounds_options(d)
    d.set_defaults(func=cmd_design)
    pp = sub.add_parser("paper", help="the paper's numerical figures (Sections 3-5)")
    pp.add_argument("--out", required=True, help="folder for the figures and report.md")
    pp.add_argument("--params", help=PARAMS_HELP)
    pp.add_argument("--json", action="store_true", help=JSON_HELP)
    pp.set_defaults(func=cmd_paper)
    s = sub.add_parser("study", help="parametric sweep of one controller parameter")
    s.add_argument("--param", default="n_cb",
                   help="n_cb | abh.damping_ratio | abh.length_m | abh.youngs_modulus_pa | ...")
    s.add_argument("--values", help="comma-separated values, negative ones too (default: the "
                   "paper's three)")
    s.add_argument("--params", help=PARAMS_HELP)
    s.add_argument("--out", default="out/study",
                   help="folder for the figures and study.json (default out/study)")
    s.add_argument("--delay-s", type=_num(0.0),
                   help="loop delay of the study (default: one block of the params)")
    _bounds_options(s)
    s.add_argument("--scheduler", help=SCHEDULER_HELP)
    s.add_argument("--workers", type=_num(1, integer=True),
                   help="in-process worker processes (default: every core)")
    s.add_argument("--json", action="store_true", help=JSON_HELP)
    s.set_defaults(func=cmd_study)
    o = sub.add_parser("optimize", help="the best VABH for the rig under stability, "
                       "robustness and actuator constraints")
    o.add_argument("--params", help=PARAMS_HELP)
    o.add_argument("--free", action="append", metavar="NAME[=LO:HI[:log]]",
                   help="a free controller parameter, repeated (default: abh.length_m, "
                   "abh.damping_ratio, abh.youngs_modulus_pa, f_lp_hz, gain)")
    o.add_argument("--objective", default="band", choices=("band", "mean", "worst"),
                   help="band: RMS acceleration reduction over --band for the bench's "
                   "multisine; mean / worst: attenuation of the resonances in the band")
    o.add_argument("--band", default="5:500", help="F1:F2 in Hz (default 5:500)")
    o.add_argument("--min-gain-margin-db", type=_num(0.0), default=6.0,
                   help="smallest gain margin accepted (dB, default 6)")
    o.add_argument("--min-delay-margin-s", type=_num(0.0),
                   help="default: twice the loop delay")
    o.add_argument("--max-force-n", type=_num(0.0, above=True),
                   help="peak control force for the bench's excitation (default: the "
                   "params' force_limit_n)")
    o.add_argument("--budget", type=_num(1, integer=True), default=600,
                   help="designs evaluated, about (default 600)")
    o.add_argument("--seed", type=_num(0, integer=True), default=0,
                   help="seed of the differential evolution (default 0)")
    o.add_argument("--workers", type=_num(1, integer=True), help="processes (default: every core)")
    o.add_argument("--scheduler", help=SCHEDULER_HELP)
    o.add_argument("--robust-samples", type=_num(0, 100000, integer=True), default=0,
                   dest="robust_samples", help="hold the constraints over this many plant "
                   "samples, the same for every candidate (vabh robust's draws; default 0: "
                   "the nominal plant only)")
    o.add_argument("--robust-quantile", type=_num(0.0, 1.0, above=True), default=1.0,
                   dest="robust_quantile", help="the constraints hold at this quantile of "
                   "the samples (default 1: at every sample)")
    o.add_argument("--robust-seed", type=_num(0, integer=True), default=1, dest="robust_seed",
                   help="seed of the plant samples (default 1)")
    _spread_options(o)
    o.add_argument("--out", default="out/optimize",
                   help="folder for optimum.yaml, optimize.json/.md and figures")
    o.add_argument("--json", action="store_true", help=JSON_HELP)
    o.set_defaults(func=cmd_optimize)
    b = sub.add_parser("bench", help="run the nodes over ROS 2 in lockstep, record, analyze")
    b.add_argument("--params", help=PARAMS_HELP)
    b.add_argument("--schedule", help="YAML list of segments (default: off, then the VABH)")
    b.add_argument("--out", default="out/bench",
                   help="folder of the run: bag/, bench.json, analysis/ (default out/bench)")
    b.add_argument("--composed", action="store_true", help="all nodes in one process")
    b.add_argument("--loop", choices=("block", "rt"), default="block",
                   help="block: the four nodes exchanging 20-sample blocks in lockstep (one "
                   "block of delay); rt: the hard loop in C, per sample at one sample of "
                   "delay, supervised by vabh_rt")
    b.add_argument("--pace", choices=("free", "realtime"), default="free",
                   help="--loop rt: free (as fast as it runs) or realtime (deadlines at the "
                   "sample period; one-segment schedules)")
    b.add_argument("--arithmetic", choices=ARITHMETICS, help=ARITHMETIC_HELP)
    b.add_argument("--monitors", type=_num(0, 100, integer=True), default=0,
                   help="start the loop only once this many extra subscribers (your own "
                   "nodes) listen on every loop topic, so that they get every block")
    b.add_argument("--live", action="store_true",
                   help="run vabh_monitor beside the loop (out/monitor: frf.png each period, "
                   "monitor.json); the summary compares it with the analysis")
    b.add_argument("--record-monitor", action="store_true",
                   help="with --live: record the monitor's topics into the bag (Foxglove)")
    b.add_argument("--domain-id", type=_num(0, 232, integer=True),
                   help="ROS_DOMAIN_ID of the run (default: $ROS_DOMAIN_ID, else random)")
    b.add_argument("--topology", choices=("one-host", "two-hosts"), default="one-host",
                   help="two-hosts: plant + excitation and controller + recorder on two "
                   "network hosts joined by a link (README)")
    b.add_argument("--link-loss", type=_num(0.0, 100.0), default=0.0, metavar="P",
                   help="two-hosts: drop P %% of the packets each way")
    b.add_argument("--link-rate", metavar="R", help="two-hosts: limit the link, e.g. 10M")
    b.add_argument("--link-down-at", type=_num(0.0), metavar="T",
                   help="two-hosts: take the link down at T s of simulated time ...")
    b.add_argument("--link-down-s", type=_num(0.0), default=2.0, metavar="D",
                   help="... for D s (wall clock)")
    b.add_argument("--link-timeout-s", type=_num(0.0, above=True), default=10.0,
                   help="two-hosts: stop the run when nothing moves for this long")
    b.add_argument("--monitor-host", action="store_true",
                   help="two-hosts: a third host on the link (192.0.2.3) for monitoring")
    b.add_argument("--no-analyze", action="store_true", help="record only")
    b.add_argument("--compression", choices=("none", "zstd"), default="none",
                   help="MCAP chunk compression of the bag")
    b.add_argument("--json", action="store_true", help=JSON_HELP)
    b.set_defaults(func=cmd_bench)
    sm = sub.add_parser("simulate", help="the bench's schedule offline (no ROS), same bag")
    sm.add_argument("--params", help=PARAMS_HELP)
    sm.add_argument("--schedule", help="YAML list of segments (default: off, then the VABH)")
    sm.add_argument("--out", default="out/simulate",
                    help="folder of the run: bag/, loop_model.json, analysis/ "
                    "(default out/simulate)")
    sm.add_argument("--loop", choices=("block", "rt"), default="block",
                    help="block: the block loop's run; rt: the hard loop's (C, one sample of "
                    "delay)")
    sm.add_argument("--arithmetic", choices=ARITHMETICS, help=ARITHMETIC_HELP)
    sm.add_argument("--json", action="store_true", help=JSON_HELP)
    sm.set_defaults(func=cmd_simulate)
    an = sub.add_parser("analyze", help="FRFs and attenuation per segment of a bag")
    an.add_argument("bag", help="rosbag2 folder (or .mcap file) of a run")
    an.add_argument("--params", help="params of the run (default: the run's own, recorded in "
                    "the bag; given, their plant is the prediction's and a disagreement with "
                    "the run's excitation is named)")
    an.add_argument("--baseline", choices=("auto", "run", "model"), default="auto",
                    help="run: the first configuration with the VABH off; model: the params' "
                    "plant, open loop; auto (default): the run's, else the model's")
    an.add_argument("--out", help="folder for report.md, analysis.json and figures")
    an.add_argument("--settle-s", type=_num(0.0), dest="settle_s",
                    help="settling dropped at the start of each configuration (s; default: "
                    "what the run recorded, else 1.0)")
    an.add_argument("--method", choices=("auto", "multisine", "h1"), default="auto",
                    help="multisine: per-line ratio over whole periods; h1: Welch H1 with "
                    "coherence; auto (default): multisine for a multisine excitation")
    an.add_argument("--nperseg", type=_num(16, integer=True), default=2**15,
                    help="H1: Welch segment length")
    an.add_argument("--window", default="hann", help="H1: scipy window name")
    an.add_argument("--json", action="store_true", help=JSON_HELP)
    an.set_defaults(func=cmd_analyze)
    rob = sub.add_parser("robust", help="the VABH over the plant's uncertainty: probability "
                         "of instability, margins and attenuation quantiles, the worst plant")
    rob.add_argument("--params", help=PARAMS_HELP)
    rob.add_argument("--samples", type=_num(1, 10**7, integer=True), default=1000,
                     help="plant samples (default 1000)")
    rob.add_argument("--seed", type=_num(0, integer=True), default=0,
                     help="seed of the draws (the same numbers on any machine and any "
                     "number of workers)")
    _spread_options(rob)
    rob.add_argument("--identified", help="vabh identify's identify.json: each mode's spreads "
                     "from its standard errors (±3 of them; --params its plant.yaml), instead "
                     "of the --*-spread options")
    _bounds_options(rob)
    rob.add_argument("--scheduler", help=SCHEDULER_HELP)
    rob.add_argument("--workers", type=_num(1, integer=True),
                     help="in-process worker processes (default: every core)")
    rob.add_argument("--out", default="out/robust", help="folder for robust.json, robust.md, "
                     "figures and worst.yaml (default out/robust)")
    rob.add_argument("--json", action="store_true", help=JSON_HELP)
    rob.set_defaults(func=cmd_robust)
    idf = sub.add_parser("identify", help="the rig's modal plant from a recorded run: FRF, "
                         "LSCF poles, LSFD constants, a params file")
    idf.add_argument("bag", help="rosbag2 folder (or .mcap file) of an identification run")
    idf.add_argument("--params", help="params of the run (its multisine, sample rate); "
                     "plant.yaml is this file with the identified plant (default: the run's "
                     "own, recorded in the bag; a DAQ bag: params/nominal.yaml)")
    idf.add_argument("--out", default="out/identify",
                     help="folder for plant.yaml, identify.json, identify.md and figures "
                     "(default out/identify)")
    idf.add_argument("--band", type=_band, help="LO:HI (Hz) of the lines fitted (default: the "
                     "excitation's f_min_hz:f_max_hz)")
    idf.add_argument("--max-order", type=_num(4, 200, integer=True), default=60,
                     dest="max_order", help="highest LSCF order of each band's "
                     "stabilization diagram (default 60)")
    idf.add_argument("--modes", type=_num(1, 500, integer=True),
                     help="keep this many modes, those of the highest peaks (default: every "
                     "stable one)")
    idf.add_argument("--method", choices=("auto", "multisine", "h1"), default="auto",
                     help="multisine: lines over whole periods; h1: Welch H1 with coherence; "
                     "auto (default): multisine for a multisine excitation")
    idf.add_argument("--hold", choices=("auto", "zoh", "none"), default="auto",
                     help="zoh: the force is held over each sample (the plant twin, a DAC); "
                     "none: sampled from a continuous force; auto: zoh for SignalBlock bags")
    idf.add_argument("--force-topic", dest="force_topic",
                     help="topic of the force on the structure (default: force if recorded, "
                     "else excitation + control_force)")
    idf.add_argument("--acceleration-topic", dest="acceleration_topic",
                     default="acceleration", help="topic of the acceleration (default "
                     "acceleration)")
    idf.add_argument("--sample-rate", type=_num(0.0, above=True), dest="sample_rate",
                     help="Hz, for std_msgs/Float64MultiArray topics (a DAQ's)")
    idf.add_argument("--settle-s", type=_num(0.0), dest="settle_s",
                     help="settling dropped (s; default: what the run recorded, else one "
                     "period)")
    idf.add_argument("--json", action="store_true", help=JSON_HELP)
    idf.set_defaults(func=cmd_identify)
    pa = sub.add_parser("param", help="list/get/set/describe node parameters (standard "
                        "services)")
    pa.add_argument("action", choices=("list", "get", "set", "describe"),
                    help="list a node's parameters, get / set / describe one")
    pa.add_argument("node", help="node name, e.g. vabh_controller")
    pa.add_argument("name", nargs="?", help="parameter name, e.g. abh.length_m")
    pa.add_argument("value", nargs="?", help="new value (set), converted to the declared type")
    pa.set_defaults(func=cmd_param)
    w = sub.add_parser("watch", help="the running loop live in the terminal: configuration, "
                       "margins, attenuation per resonance each period, diagnostics")
    w.add_argument("--params", help="the loop's params file (its plant, multisine and "
                   "vabh_monitor section; default: the embedded defaults)")
    w.add_argument("--attach", metavar="NODE", help="show a running vabh_monitor (e.g. "
                   "vabh_monitor) instead of running a monitor here")
    w.add_argument("--plot", metavar="PNG", help="refresh this PNG of the FRF each period")
    w.add_argument("--settle-s", type=_num(0.0), help="dropped after each change "
                   "(default 1 s, as vabh analyze)")
    w.add_argument("--method", choices=("auto", "multisine", "h1"),
                   help="the FRF: per multisine period, or H1 (default auto: by excitation)")
    w.add_argument("--baseline", help="run (default) | model | a bag's path")
    w.add_argument("--loop-delay-samples", type=_num(0, 10**6, integer=True),
                   help="the prediction's loop delay (default: 1 for vabh_rt, else a block)")
    w.add_argument("--out-dir", help="the monitor's frf.png and monitor.json (at the end)")
    w.add_argument("--duration-s", type=_num(0.0), default=0.0,
                   help="stop after this long (default: Ctrl-C)")
    w.set_defaults(func=cmd_watch)
    lc = sub.add_parser("lifecycle", help="get/list/set a managed node's lifecycle state "
                        "(like ros2 lifecycle)")
    lc.add_argument("action", choices=("get", "list", "set"),
                    help="get the state, list the transitions, set one")
    lc.add_argument("node", help="node name, e.g. vabh_rt")
    lc.add_argument("transition", nargs="?",
                    help="configure | activate | deactivate | cleanup | shutdown")
    lc.set_defaults(func=cmd_lifecycle)
    rp = sub.add_parser("replay", help="republish a bag's blocks over ROS 2 (with /clock)")
    rp.add_argument("bag", help="rosbag2 folder of a run")
    rp.add_argument("--topics", nargs="+", help="default: every signal topic of the bag")
    rp.add_argument("--rate", type=_num(0.0), default=1.0,
                    help="x real time; 0: as fast as possible")
    rp.add_argument("--lockstep", help="wait for this topic's answer to each block")
    rp.add_argument("--from-sample", type=_num(0, integer=True), default=0, dest="from_sample",
                    help="first sample replayed (default 0)")
    rp.add_argument("--to-sample", type=_num(0, integer=True), dest="to_sample",
                    help="replay up to this sample (default: the end)")
    rp.add_argument("--out", help="bag of the lockstep answers")
    rp.add_argument("--wait-s", type=_num(0.0, above=True), default=30.0, dest="wait_s",
                    help="wait this long for the subscribers (and each lockstep answer)")
    rp.set_defaults(func=cmd_replay)
    e = sub.add_parser("export", help="export the discrete VABH as C99 or JSON")
    e.add_argument("--params", help=PARAMS_HELP)
    e.add_argument("--format", choices=("c", "json"), default="c",
                   help="c: vabh_controller.h/.c (C99); json: the sections")
    e.add_argument("--out", required=True, help="folder for the exported files")
    e.add_argument("--float32", action="store_true", help="single-precision coefficients")
    e.add_argument("--target", help="C for a microcontroller: cortex-m7 (double), cortex-m4f "
                   "(float32) or cortex-m3 (q31), its as-built loop checked")
    e.add_argument("--precision", choices=("float64", "float32", "q31"),
                   help="with --target: another arithmetic than the target's own")
    e.set_defaults(func=cmd_export)
    return p


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--values -1,1``: argparse would read ``-1,1`` as an option; join it to its flag."""
    out: list[str] = []
    for a in argv:
        if out and out[-1] == "--values" and a.startswith("-") and a[1:2].isdigit():
            out[-1] = f"--values={a}"
        else:
            out.append(a)
    return out


def main(argv: list[str] | None = None) -> int:
    argv = _join_negative_values(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)  # (argparse's own output ends quietly)
        args.argv = argv
        code = args.func(args)
        sys.stdout.flush()  # here, where a reader gone is caught, not at the exit
        return code
    except VabhError as exc:
        print(f"vabh: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return _reader_gone()
    except KeyboardInterrupt:  # Ctrl-C outside a command's own handling: no traceback
        print("vabh: interrupted", file=sys.stderr)
        return 130


def _reader_gone() -> int:
    """stdout's reader has gone (``vabh ... | head -1``): end quietly with the exit code
    of a command ended by SIGPIPE (128 + 13), as a shell pipeline expects. What is still
    buffered goes to /dev/null, so that the interpreter's exit does not fail on it."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # a stdout without a file descriptor: nothing to flush
        pass
    return 128 + 13


if __name__ == "__main__":
    sys.exit(main())
