"""Exceptions raised by vabh_core, one class per kind of failure."""

from __future__ import annotations


class VabhError(Exception):
    """Base class of every error raised by vabh_core.

    ``about``: the argument the error is about, in the core's words (``delay_s``), where
    its message begins with it; a command line names its own option for it instead.
    """

    def __init__(self, *args: object, about: str | None = None) -> None:
        super().__init__(*args)
        self.about = about


class ParamsError(VabhError, ValueError):
    """A parameter file or value is malformed, unknown or out of range."""


class UnstableLoopError(VabhError):
    """The discrete closed loop plant + VABH + delay has a pole outside the unit circle."""

    def __init__(self, reason: str, *, max_pole_magnitude: float) -> None:
        super().__init__(reason)
        self.reason = reason
        self.max_pole_magnitude = max_pole_magnitude
        self.design: object | None = None  # vabh_core.control.design.Design, where one was made


class DesignError(VabhError):
    """A controller cannot be synthesized from the given parameters."""


class RecordError(VabhError):
    """A record of a run (a bag, an MCAP file) cannot be read or written as asked."""


class IdentificationError(VabhError):
    """A recorded run cannot support a modal model (topics, periods, gaps, coherence, fit)."""


class MarginError(VabhError):
    """The discrete closed loop is stable, but a margin falls below its configured bound."""

    def __init__(self, reason: str, *, violated: tuple[str, ...]) -> None:
        super().__init__(reason)
        self.reason = reason
        self.violated = violated
