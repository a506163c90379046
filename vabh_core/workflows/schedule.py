"""Run schedules: segments of settling plus whole excitation periods, each with
the controller parameters it sets.

A schedule file is a YAML list::

    - {name: plant, set: {enabled: false}, settle_s: 1.0, periods: 1}
    - {name: nominal, set: {enabled: true}, settle_s: 1.0, periods: 1}

``vabh bench`` sets each segment's parameters through the parameter services
when the previous segment has run its length; ``vabh simulate`` switches at
exactly those lengths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .. import params as vp


@dataclass
class Segment:
    name: str
    set: dict = field(default_factory=dict)
    settle_s: float = 1.0
    periods: int = 1


class _NamesAsWritten(yaml.SafeLoader):
    """A segment's ``name`` is the text as written: YAML 1.1 would read ``on`` as True."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        m = super().construct_mapping(node, deep=deep)
        for k, v in node.value:
            if isinstance(k, yaml.ScalarNode) and k.value == "name" \
                    and isinstance(v, yaml.ScalarNode):
                m["name"] = v.value
        return m


SEGMENT_KEYS = ("name", "set", "settle_s", "periods")


def load_schedule(path: str | Path | None, cfg: vp.Config) -> list[Segment]:
    """The schedule file, or the default: controller off, then the configured VABH.

    Raises
    ------
    ParamsError
        Naming the file, the segment and the key of anything wrong.
    """
    if path is None:
        settle = 1.0
        return [Segment("plant", {"enabled": False}, settle, 1),
                Segment("vabh", {"enabled": True}, settle, 1)]
    try:
        doc = yaml.load(Path(path).read_text(), Loader=_NamesAsWritten)  # noqa: S506 - safe
    except (OSError, yaml.YAMLError) as exc:
        raise vp.ParamsError(f"{path}: cannot read schedule: {exc}") from exc
    if not isinstance(doc, list) or not doc:
        raise vp.ParamsError(f"{path}: a schedule is a non-empty list of segments")
    return [_segment(path, i, item) for i, item in enumerate(doc)]


def _segment(path: str | Path, i: int, item: object) -> Segment:
    where = f"{path}: segment {i}"
    if not isinstance(item, dict):
        raise vp.ParamsError(f"{where}: a segment is a mapping of {', '.join(SEGMENT_KEYS)}")
    name = item.get("name", f"segment{i}")
    where += f" ({name})"
    unknown = set(item) - set(SEGMENT_KEYS)
    if unknown:
        raise vp.ParamsError(f"{where}: unknown key(s) {', '.join(sorted(map(str, unknown)))} "
                             f"(known: {', '.join(SEGMENT_KEYS)})")
    sets = item.get("set") or {}
    if not isinstance(sets, dict):
        raise vp.ParamsError(f"{where}: set: a mapping of controller parameters to values")
    for k, v in sets.items():
        if k in vp.MARGIN_SPECS:
            raise vp.ParamsError(f"{where}: set: {k} is the run's bound, not a "
                                 "configuration: give it in the params file's "
                                 "vabh_controller section")
        if k not in vp.CONTROLLER_SPECS:
            raise vp.ParamsError(f"{where}: unknown controller parameter {k!r}")
        try:
            vp.CONTROLLER_SPECS[k].check(k, v)
        except vp.ParamsError as exc:
            raise vp.ParamsError(f"{where}: set: {exc}") from exc
    settle = item.get("settle_s", 1.0)
    if isinstance(settle, bool) or not isinstance(settle, int | float) \
            or not math.isfinite(settle) or settle < 0:
        raise vp.ParamsError(f"{where}: settle_s: {settle!r} is not a duration >= 0 s")
    periods = item.get("periods", 1)
    if isinstance(periods, bool) or not isinstance(periods, int) or periods < 1:
        raise vp.ParamsError(f"{where}: periods: {periods!r} is not a whole number >= 1")
    return Segment(str(name), dict(sets), float(settle), periods)


def segment_samples(seg: Segment, cfg: vp.Config) -> int:
    fs = cfg.sample_rate_hz
    n_period = int(round(cfg.excitation.period_s * fs))
    n_settle = -(-int(round(seg.settle_s * fs)) // cfg.block_size) * cfg.block_size
    return n_settle + seg.periods * n_period


def set_lines(sets: list[dict]) -> list[str]:
    """Each runtime set of a run (its events' ``sets``, offline or over ROS): accepted
    from which sample, or refused and why; one line each."""
    return [f"  set {e['set']} ({e['segment']}): "
            + ("accepted" if e["accepted"] else "refused: " + "; ".join(e["reasons"]))
            + f", from sample {e['effective_from_sample']}" for e in sets]
