"""Safety rules of the controller, independent of ROS (paper Section 4.3: a VABH
must never make things worse).

Per block, in this order:

1. **Input fault**: a non-finite sample, or one with ``|a|`` above
   ``acceleration_limit``, makes the block's force zero and resets the filter
   state; the fault is latched (counted and kept in the status) and the
   controller resumes on the next clean block, from zero state.
2. **Divergence**: when the RMS of the acceleration over the last ``window``
   samples exceeds ``divergence_rms`` the controller disables itself (zero
   force) until it is enabled again by a parameter change.
3. **Saturation**: the force is clipped to ``±force_limit``; clipped samples
   are counted.
4. A non-finite force (cannot happen with finite input and a stable filter)
   is replaced by zero as a last line: NaN never reaches the actuator.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

Array = np.ndarray


@dataclass
class Guard:
    force_limit: float = 50.0
    acceleration_limit: float = 1e4
    divergence_rms: float = 500.0
    window: int = 2000
    input_faults: int = 0
    saturated: int = 0
    last_fault: str = ""
    # per-block (samples, sum of squares) inside the window: O(1) a block
    _blocks: deque = field(default_factory=deque)
    _n: int = 0
    _ss: float = 0.0

    def input_fault(self, a: Array, first_sample: int) -> str | None:
        """Reason the block is unusable, or None."""
        peak = float(np.max(np.abs(a))) if len(a) else 0.0
        if peak <= self.acceleration_limit:  # false for NaN too: one pass in the usual case
            return None
        if not np.all(np.isfinite(a)):
            return f"non-finite acceleration in the block at sample {first_sample}"
        return (f"acceleration {peak:.3g} m/s^2 beyond the limit "
                f"{self.acceleration_limit:g} at sample {first_sample}")

    def latch(self, reason: str) -> None:
        self.input_faults += 1
        self.last_fault = reason

    def diverged(self, a: Array) -> float | None:
        """RMS over the last ``window`` samples (whole blocks) if beyond the bound, else None."""
        ss = float(np.dot(a, a))
        self._blocks.append((len(a), ss))
        self._n += len(a)
        self._ss += ss
        while self._blocks and self._n - self._blocks[0][0] >= self.window:
            n0, s0 = self._blocks.popleft()
            self._n -= n0
            self._ss -= s0
        if self._n < self.window:
            return None
        rms = float(np.sqrt(max(self._ss, 0.0) / self._n))
        return rms if rms > self.divergence_rms else None

    def reset_window(self) -> None:
        self._blocks.clear()
        self._n, self._ss = 0, 0.0

    def limit(self, y: Array) -> Array:
        """Clip to the force limit, count clipped samples, zero anything non-finite."""
        if len(y) == 0 or float(np.max(np.abs(y))) <= self.force_limit:
            return y  # the usual case, one pass (false for NaN)
        y = np.where(np.isfinite(y), y, 0.0)
        over = np.abs(y) > self.force_limit
        if over.any():
            self.saturated += int(over.sum())
            y = np.clip(y, -self.force_limit, self.force_limit)
        return y
