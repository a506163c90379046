"""What every command shares: the params file, the argument types that refuse a bad value
in one line, the options several commands take (margin bounds, plant spreads, where the
evaluations run) and the help formatter that shows each option's default."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from vabh_core import params as _params
from vabh_core.errors import VabhError

DEFAULT_PARAMS = Path(__file__).resolve().parents[2] / "params" / "nominal.yaml"

PARAMS_HELP = "ROS 2 params YAML of the setup (default: params/nominal.yaml)"
JSON_HELP = "print one JSON object on stdout instead of the text summary"
ARITHMETICS = ("float64", "float32", "q31")  # vabh_core.rt.hardloop.ARITHMETICS (not imported here)
ARITHMETIC_HELP = ("--loop rt: the controller's arithmetic, float64 (the direct form in double) "
                   "or float32 / q31 (the coupled form as vabh export --target runs it on a "
                   "microcontroller, bit for bit); default: the params' vabh_rt: arithmetic")
SCHEDULER_HELP = ("a Dask scheduler's address (tcp://host:port): evaluate there (default: "
                  "in-process over the cores)")
WORKERS_HELP = "in-process worker processes (default: every core)"


# ----------------------------------------------------------------------------- params
def params_path(args: argparse.Namespace) -> Path:
    """The params file a command reads: ``--params``, else the shipped nominal."""
    return Path(args.params) if args.params else DEFAULT_PARAMS


def load(path: str | Path | None) -> _params.Config:
    """The params file given (refused when it does not exist), else the shipped nominal."""
    if path and not Path(path).is_file():
        raise VabhError(f"--params {path}: no such file")
    p = Path(path) if path else DEFAULT_PARAMS
    return _params.load(p) if p.exists() else _params.defaults()


def params_text(path: Path) -> str:
    """The text of a params file, empty when there is none (the embedded defaults)."""
    return path.read_text() if path.exists() else ""


# ----------------------------------------------------------------------------- types
def num(lo: float | None = None, hi: float | None = None, *, integer: bool = False,
        above: bool = False) -> Callable[[str], float]:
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


def pair(cast: type, unit: str, ok: Callable[[Any, Any], bool],
         need: str) -> Callable[[str], tuple]:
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


band = pair(float, "Hz", lambda lo, hi: math.isfinite(lo) and math.isfinite(hi)
            and 0 <= lo < hi, "0 <= LO < HI")
delay_range = pair(int, "samples", lambda lo, hi: 1 <= lo <= hi, "1 <= LO <= HI")


def numbers(option: str, text: str) -> list[float]:
    """``1,2.5,-3e-2`` as numbers (integers stay integers), or a clear refusal."""
    out: list[float] = []
    for t in (t.strip() for t in text.split(",")):
        try:
            out.append(int(t) if t.lstrip("+-").isdigit() else float(t))
        except ValueError:
            raise VabhError(f"{option} {text}: {t!r} is not a number") from None
    return out


# ----------------------------------------------------------------------------- options
def params_option(p: argparse.ArgumentParser) -> None:
    """``--params FILE``: the setup's params file (:func:`params_path`, :func:`load`)."""
    p.add_argument("--params", help=PARAMS_HELP)


def json_option(p: argparse.ArgumentParser) -> None:
    """``--json``: one JSON object on stdout instead of the text summary."""
    p.add_argument("--json", action="store_true", help=JSON_HELP)


def bounds_options(p: argparse.ArgumentParser) -> None:
    """``--min-gain-margin-db`` and ``--min-delay-margin-s``: the controllers' bounds."""
    p.add_argument("--min-gain-margin-db", type=num(0.0), dest="min_gain_margin_db",
                   help="refuse below this gain margin, as the controllers do (dB; 0: no "
                   "bound; default: the params' vabh_controller min_gain_margin_db, 6)")
    p.add_argument("--min-delay-margin-s", type=num(0.0), dest="min_delay_margin_s",
                   help="refuse below this delay margin, as the controllers do (s; 0: no "
                   "bound; default: the params' vabh_controller min_delay_margin_s, 1e-4)")


def bounds(args: argparse.Namespace, cfg: _params.Config) -> Any:
    """The margin bounds of the params file, with the command line's over them."""
    from vabh_core.control.design import bounds_of
    from vabh_core.control.loop import Bounds

    b = bounds_of(cfg)
    return Bounds(b.min_gain_margin_db if args.min_gain_margin_db is None
                  else args.min_gain_margin_db,
                  b.min_delay_margin_s if args.min_delay_margin_s is None
                  else args.min_delay_margin_s)


def spread_options(p: argparse.ArgumentParser) -> None:
    """The plant samples' spreads (``vabh robust``, ``optimize --robust-samples``)."""
    p.add_argument("--frequency-spread", type=num(0.0), default=0.02,
                   dest="frequency_spread", help="plant samples: each mode's frequency scaled "
                   "by 1 + u, u uniform in ±this (default 0.02)")
    p.add_argument("--damping-spread", type=num(0.0), default=0.30, dest="damping_spread",
                   help="the same for the damping ratios (default 0.30)")
    p.add_argument("--constant-spread", type=num(0.0), default=0.05, dest="constant_spread",
                   help="the same for the modal constants (default 0.05)")
    p.add_argument("--delay-samples", type=delay_range, dest="delay_samples",
                   help="LO:HI loop delay of the samples, uniform (default: one block "
                   "± 25 %%)")


def spread(args: argparse.Namespace) -> Any:
    """The spreads of ``spread_options`` as :class:`vabh_core.workflows.robust.Spread`."""
    from vabh_core.workflows.robust import Spread

    return Spread(args.frequency_spread, args.damping_spread, args.constant_spread,
                  args.delay_samples or (0, 0))


def cluster_options(p: argparse.ArgumentParser) -> None:
    """``--scheduler`` and ``--workers``: where the evaluations run."""
    p.add_argument("--scheduler", help=SCHEDULER_HELP)
    p.add_argument("--workers", type=num(1, integer=True), help=WORKERS_HELP)


@contextmanager
def cluster(args: argparse.Namespace) -> Iterator[Any]:
    """The executor of ``--scheduler`` / ``--workers``, closed when the block ends."""
    from vabh_core.workflows.cluster import executor

    ex = executor(args.scheduler, args.workers)
    try:
        yield ex
    finally:
        ex.close()


# ----------------------------------------------------------------------------- parser
class Help(argparse.HelpFormatter):
    """Every option's default in its help, where the help does not say it already."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (action.option_strings and "default" not in text
                and action.default not in (None, False, argparse.SUPPRESS)):
            text += " (default %(default)s)"
        return text


class Parser(argparse.ArgumentParser):
    """A command's parser: :class:`Help` its formatter."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", Help)
        super().__init__(*args, **kwargs)
