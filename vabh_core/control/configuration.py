"""One controller configuration, as both controller nodes and ``vabh simulate`` run it.

:func:`configure` is the one path from a set of flat controller values to a
configuration that may run: it synthesizes the VABH, checks the closed loop's
stability and margins against their bounds (:func:`vabh_core.control.design.check`)
and raises the refusal's :class:`~vabh_core.errors.VabhError`, whose message is
the verdict's reason, when the set is refused. What it returns is a frozen
:class:`Configuration`: its id, the values, the discrete VABH, the margins and
the verdict.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

from ..params import CONTROLLER_SPECS, Config
from .controller import DiscreteVabh
from .design import check
from .loop import Bounds, DiscretePlant, Margins, Verdict


@dataclass(frozen=True)
class Configuration:
    """A checked controller configuration (frozen; its ``values`` read-only).

    Attributes
    ----------
    config_id : int
        The configuration's number, as ``controller_state`` announces it.
    values : Mapping[str, Any]
        The flat values it was made from: the controller's (``vabh_controller``'s
        keys), and any the caller keeps beside them (vabh_rt's safety limits).
    controller : DiscreteVabh
        The synthesized discrete VABH (kept when ``enabled`` is False).
    margins : Margins
        Gain, phase and delay margins of the loop at the verdict's delay.
    verdict : Verdict
        The loop's verdict against the bounds it was checked with (accepted).
    """

    config_id: int
    values: Mapping[str, Any] = field(repr=False)
    controller: DiscreteVabh = field(repr=False)
    margins: Margins
    verdict: Verdict

    def __post_init__(self) -> None:
        object.__setattr__(self, "values", MappingProxyType(dict(self.values)))

    @property
    def enabled(self) -> bool:
        """Whether the VABH acts (``enabled`` of the values)."""
        return bool(self.values["enabled"])

    def controller_values(self) -> dict[str, Any]:
        """The controller's values (``vabh_controller``'s keys, in their order), a copy."""
        return {k: v for k, v in self.values.items() if k in CONTROLLER_SPECS}

    def margin_values(self) -> tuple[float | None, float | None, float | None]:
        """``(gain_margin_db, phase_margin_deg, delay_margin_s)``, None where infinite."""
        m = self.margins
        return m.gain_margin_db, m.phase_margin_deg, m.delay_margin_s

    def with_values(self, config_id: int | None = None, **changes: Any) -> Configuration:
        """The same controller and verdict with ``changes`` to values that need no new
        synthesis (``enabled`` False, a safety limit), as ``config_id`` (default its own)."""
        return replace(self, config_id=self.config_id if config_id is None else config_id,
                       values={**self.values, **changes})


def configure(cfg: Config, plant_d: DiscretePlant, values: Mapping[str, Any], *,
              config_id: int = 0, delay_samples: int | None = None,
              bounds: Bounds | None = None) -> Configuration:
    """The configuration of ``values`` on ``cfg``: synthesized, checked for stability and
    against the margin ``bounds`` at ``delay_samples`` (defaults those of
    :func:`vabh_core.control.design.check`: one block, the params' bounds).

    Parameters
    ----------
    cfg : Config
        The run's parameters (plant, loop); ``values`` replace its controller's.
    plant_d : DiscretePlant
        The discretized plant the loop is checked with.
    values : Mapping[str, Any]
        Flat values; the ``vabh_controller`` keys among them are synthesized, the others
        kept in :attr:`Configuration.values`.
    config_id, delay_samples, bounds
        The configuration's id, the loop delay (samples) and the margin bounds.

    Returns
    -------
    Configuration
        The accepted configuration.

    Raises
    ------
    UnstableLoopError, MarginError
        The set is refused: the message is the verdict's reason.
    ParamsError, DesignError
        The values cannot be synthesized.

    Examples
    --------
    >>> from vabh_core import params
    >>> from vabh_core.control.loop import discretize_plant
    >>> from vabh_core.model.structures import experimental_plant
    >>> cfg = params.defaults()
    >>> pd = discretize_plant(experimental_plant(cfg), cfg.sample_rate_hz)
    >>> c = configure(cfg, pd, cfg.raw["vabh_controller"])
    >>> c.config_id, c.controller.order, c.verdict.accepted
    (0, 42, True)
    """
    flat = {k: v for k, v in values.items() if k in CONTROLLER_SPECS}
    q, v = check(cfg.with_controller(**flat), plant_d, delay_samples=delay_samples,
                 bounds=bounds)
    v.raise_if_refused()
    return Configuration(config_id, values, q, v.margins, v)
