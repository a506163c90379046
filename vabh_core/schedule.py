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

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from . import params as vp


@dataclass
class Segment:
    name: str
    set: dict = field(default_factory=dict)
    settle_s: float = 1.0
    periods: int = 1


def load_schedule(path: str | Path | None, cfg: vp.Config) -> list[Segment]:
    """The schedule file, or the default: controller off, then the configured VABH."""
    if path is None:
        settle = 1.0
        return [Segment("plant", {"enabled": False}, settle, 1),
                Segment("vabh", {"enabled": True}, settle, 1)]
    try:
        doc = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise vp.ParamsError(f"{path}: cannot read schedule: {exc}") from exc
    if not isinstance(doc, list) or not doc:
        raise vp.ParamsError(f"{path}: a schedule is a non-empty list of segments")
    segs = []
    for i, item in enumerate(doc):
        unknown = set(item) - {"name", "set", "settle_s", "periods"}
        if unknown:
            keys = ", ".join(sorted(unknown))
            raise vp.ParamsError(f"{path}: segment {i}: unknown key(s) {keys}")
        for k, v in (item.get("set") or {}).items():
            if k not in vp.CONTROLLER_SPECS:
                raise vp.ParamsError(f"{path}: segment {i}: unknown controller parameter {k!r}")
            vp.CONTROLLER_SPECS[k].check(k, v)
        segs.append(Segment(str(item.get("name", f"segment{i}")), dict(item.get("set") or {}),
                            float(item.get("settle_s", 1.0)), int(item.get("periods", 1))))
    return segs


def segment_samples(seg: Segment, cfg: vp.Config) -> int:
    fs = cfg.sample_rate_hz
    n_period = int(round(cfg.excitation.period_s * fs))
    n_settle = -(-int(round(seg.settle_s * fs)) // cfg.block_size) * cfg.block_size
    return n_settle + seg.periods * n_period
