"""The discrete closed loop plant + VABH with a loop delay of d samples.

The plant is discretized exactly with a zero-order hold, mode by mode; the
loop is ``f_n = f_exc,n - u_{n-d}`` with ``u = Q_d a`` (paper eq. 10 with the
delay ``z^-d``). Everything here is evaluated on state spaces and modal sums:

* stability from the eigenvalues of the closed-loop state matrix (plant,
  controller and the d-sample delay line);
* the loop's frequency response ``L = z^-d P Q`` from the modal forms, so the
  margins never go through transfer-function polynomials (which break for
  high-order systems: python-control's ``margin`` does);
* gain, phase and delay margins located on ``Im L`` and ``|L| - 1`` between grid
  points, every bracket refined at once (``scipy.optimize.elementwise.find_root``);
* the verdict (:func:`verdict`): stable, then each margin against its bound
  (:class:`Bounds`: ``min_gain_margin_db``, ``min_delay_margin_s``, 0 for none),
  with the reasons of a refusal in one set of words;
* a block simulator that is the lockstep loop of the nodes, sample for sample.

Sign convention: the controller's output ``u = Q a`` is the force the virtual
wedge asks of the structure; the *control force* applied to the structure
(topic ``control_force``, ``vabh_step``) is ``-u``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla

from ..errors import MarginError, UnstableLoopError
from ..model.structures import PlantModal
from ..params import MARGIN_SPECS
from ..text import duration, samples
from .controller import DiscreteVabh

Array = np.ndarray


@dataclass(frozen=True)
class DiscretePlant:
    """ZOH-discretized modal plant: 2x2 blocks ``A_k``, ``B_k``; ``a = C x + D f``."""

    A: Array  # (n_modes, 2, 2)
    B: Array  # (n_modes, 2)
    C: Array  # (n_modes, 2)
    D: float
    sample_rate_hz: float

    def state_space(self) -> tuple[Array, Array, Array, Array]:
        n = self.A.shape[0]
        A = sla.block_diag(*self.A)
        return A, self.B.reshape(2 * n, 1), self.C.reshape(1, 2 * n), np.array([[self.D]])

    def freqresp(self, f_hz: Array) -> Array:
        """Discrete accelerance on the unit circle (closed-form 2x2 inverses)."""
        return self.D + np.sum(self.mode_responses(f_hz), axis=1)

    def on_margin_grid(self, n_grid: int = 20000, f_min_hz: float = 0.1) -> Array:
        """:meth:`freqresp` on :func:`margin_grid`, computed once per plant and grid: a
        node checks every set against one plant, and the plant's modes on 20 000 lines
        are most of a check's cost."""
        cache = self.__dict__.setdefault("_on_margin_grid", {})
        key = (int(n_grid), float(f_min_hz))
        if key not in cache:
            cache[key] = self.freqresp(margin_grid(self.sample_rate_hz, n_grid, f_min_hz))
        return cache[key]

    def __getstate__(self) -> dict[str, Any]:  # the cache stays behind (Dask, pools)
        return {k: v for k, v in self.__dict__.items() if k != "_on_margin_grid"}

    def mode_responses(self, f_hz: Array) -> Array:
        """Each mode's term of the accelerance, ``D`` left out (lines x modes)."""
        z = np.exp(2j * np.pi * np.asarray(f_hz, float)[:, None] / self.sample_rate_hz)
        a, b = self.A[:, 0, 0], self.A[:, 0, 1]
        c, d = self.A[:, 1, 0], self.A[:, 1, 1]
        det = (z - a) * (z - d) - b * c
        x0 = ((z - d) * self.B[:, 0] + b * self.B[:, 1]) / det
        x1 = (c * self.B[:, 0] + (z - a) * self.B[:, 1]) / det
        return self.C[:, 0] * x0 + self.C[:, 1] * x1


def discretize_plant(plant: PlantModal, sample_rate_hz: float) -> DiscretePlant:
    """Exact ZOH discretization of each mode: ``expm`` of its augmented 3x3 block
    ``[[A, B], [0, 0]] dt``, all modes in one batched call (what ``cont2discrete``
    computes mode by mode, bit for bit, 100x faster)."""
    dt = 1.0 / sample_rate_hz
    w, z, b = (np.asarray(v, float) for v in (plant.omega, plant.xi, plant.b))
    n = len(w)
    M = np.zeros((n, 3, 3))
    M[:, 0, 1] = 1.0
    M[:, 1, 0] = -(w**2)
    M[:, 1, 1] = -2 * z * w
    M[:, 1, 2] = b
    E = sla.expm(M * dt) if n else np.zeros((0, 3, 3))
    C = np.stack([b * -(w**2), b * (-2 * z * w)], axis=1) if n else np.zeros((0, 2))
    return DiscretePlant(E[:, :2, :2].copy(), E[:, :2, 2].copy(), C,
                         float(np.sum(b**2)), sample_rate_hz)


# ----------------------------------------------------------------------------- stability
def closed_loop_matrix(plant: DiscretePlant, ctrl: DiscreteVabh, delay: int) -> Array:
    """State matrix of [x_plant, x_ctrl, u_{n-1} .. u_{n-d}] with ``delay >= 1``."""
    if delay < 1:
        raise ValueError("the loop delay must be at least one sample")
    Ap, Bp, Cp, Dp = plant.state_space()
    Ac, Bc, Cc, Dc = ctrl.state_space()
    npl, nc = Ap.shape[0], Ac.shape[0]
    n = npl + nc + delay
    A = np.zeros((n, n))
    last = n - 1
    # a_n = Cp xp - Dp z_d ; u_n = Cc xc + Dc a_n
    A[:npl, :npl] = Ap
    A[:npl, last] = -Bp[:, 0]
    A[npl:npl + nc, :npl] = Bc @ Cp
    A[npl:npl + nc, npl:npl + nc] = Ac
    A[npl:npl + nc, last] = -(Bc * Dp)[:, 0]
    z0 = npl + nc
    A[z0, :npl] = (Dc @ Cp)[0]
    A[z0, npl:npl + nc] = Cc[0]
    A[z0, last] += -(Dc * Dp)[0, 0]
    for j in range(1, delay):
        A[z0 + j, z0 + j - 1] = 1.0
    return A


def max_pole_magnitude(plant: DiscretePlant, ctrl: DiscreteVabh, delay: int) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(plant, ctrl, delay)))))


def max_stable_delay(plant: DiscretePlant, ctrl: DiscreteVabh, *, start: int = 1,
                     limit: int = 2000) -> int | None:
    """Largest loop delay (samples) of the exact discrete loop before it goes unstable.

    Exponential search up from ``start``, then bisection between the last stable
    and the first unstable delay, each step an eigenvalue test of
    :func:`closed_loop_matrix` (not a phase-margin estimate, which is first
    order and misses crossings that move with the delay). The result ``d`` is
    stable and ``d + 1`` is not; delays below ``d`` are assumed stable (the
    boundary the bisection finds is the one that matters for a rig whose delay
    grows). Returns ``None`` when the loop is unstable with one sample of
    delay, and ``limit`` when it is still stable there (the search stops).

    Examples
    --------
    >>> from vabh_core import params, design
    >>> d = design.design(params.defaults())
    >>> max_stable_delay(d.plant_d, d.controller, start=20)  # doctest: +SKIP
    110
    """
    def stable(k: int) -> bool:
        return max_pole_magnitude(plant, ctrl, k) < 1.0

    if not stable(1):
        return None
    lo, k = 1, max(2, start)
    while True:
        if k >= limit:
            if stable(limit):
                return limit
            hi = limit
            break
        if not stable(k):
            hi = k
            break
        lo, k = k, 2 * k
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


# ----------------------------------------------------------------------------- margins
@dataclass(frozen=True)
class Margins:
    """Loop margins; ``None`` where a margin is infinite (no crossing).

    ``gain_crossings`` and ``phase_crossings`` list (margin, frequency) of every
    crossing whose margin is within ``GM_NEAR_DB`` / ``PM_NEAR_DEG`` of the
    smallest, smallest first: a loop often has several near-critical crossings.
    """

    gain_margin_db: float | None
    gain_margin_hz: float | None
    phase_margin_deg: float | None
    phase_margin_hz: float | None
    delay_margin_s: float | None
    delay_margin_hz: float | None = None
    gain_crossings: tuple[tuple[float, float], ...] = ()
    phase_crossings: tuple[tuple[float, float], ...] = ()


GM_NEAR_DB, PM_NEAR_DEG = 3.0, 20.0


def loop_response(plant: DiscretePlant, ctrl: DiscreteVabh, delay: int, f_hz: Array) -> Array:
    """Open loop ``L = z^-d P Q`` on the unit circle."""
    f_hz = np.asarray(f_hz, float)
    zd = np.exp(-2j * np.pi * f_hz * delay / plant.sample_rate_hz)
    return zd * plant.freqresp(f_hz) * ctrl.freqresp(f_hz)


def _roots(fun: Callable[[Array], Array], grid: Array) -> Array:
    """Every sign change of ``fun`` between neighbours of ``grid``, refined to the root.

    All brackets at once with scipy's elementwise Chandrupatla solver: one vectorized
    call of ``fun`` per iteration, where brentq made one scalar call per step and
    bracket (tens of brackets on a VABH's loop; bench/margins.py), to the same
    tolerances."""
    from scipy.optimize import elementwise  # here: a node that never asks for margins skips 0.2 s

    vals = fun(grid)
    idx = np.flatnonzero(np.sign(vals[:-1]) * np.sign(vals[1:]) < 0)
    if not len(idx):
        return np.zeros(0)
    res = elementwise.find_root(fun, (grid[idx], grid[idx + 1]),
                                tolerances=dict(xatol=1e-12, xrtol=4e-13, fatol=0.0))
    if not np.all(res.success):
        bad = idx[~res.success]
        raise RuntimeError(f"margins: no root refined between {grid[bad[0]]:g} and "
                           f"{grid[bad[0] + 1]:g} Hz (status {res.status[~res.success][0]})")
    return np.asarray(res.x, float)


def margin_grid(sample_rate_hz: float, n_grid: int = 20000, f_min_hz: float = 0.1) -> Array:
    """The frequencies :func:`margins` brackets its crossings on (up to Nyquist)."""
    return np.geomspace(f_min_hz, sample_rate_hz / 2 * (1 - 1e-9), n_grid)


def margins(plant: DiscretePlant, ctrl: DiscreteVabh, delay: int, *, f_min_hz: float = 0.1,
            n_grid: int = 20000, P_on_grid: Array | None = None,
            Q_on_grid: Array | None = None) -> Margins:
    """Gain, phase and delay margins of the discrete loop up to Nyquist.

    Gain margin: smallest ``-20 log10 |L|`` where ``L`` crosses the negative
    real axis with ``|L| < 1``. Phase margin: smallest ``180° + arg L`` where
    ``|L| = 1``. Delay margin: smallest extra delay that brings a gain
    crossover onto -1, ``((arg L + 180°) mod 360°) / ω``.

    ``P_on_grid``: the plant on :func:`margin_grid` (``f_min_hz``, ``n_grid``),
    when many controllers are checked against one plant (default: the plant's own,
    :meth:`DiscretePlant.on_margin_grid`, computed once per plant); ``Q_on_grid``: the
    controller there, when one controller is checked against many plants.
    """
    fs = plant.sample_rate_hz
    grid = margin_grid(fs, n_grid, f_min_hz)
    # L on the grid once, where both crossings are bracketed (as loop_response computes it)
    P = plant.on_margin_grid(n_grid, f_min_hz) if P_on_grid is None else P_on_grid
    Q = ctrl.freqresp(grid) if Q_on_grid is None else Q_on_grid
    L_grid = np.exp(-2j * np.pi * grid * delay / fs) * P * Q

    def L(f: Array) -> Array:
        return L_grid if f is grid else loop_response(plant, ctrl, delay, f)
    gm = gm_f = pm = pm_f = dm = dm_f = None
    gains: tuple[tuple[float, float], ...] = ()
    phases: tuple[tuple[float, float], ...] = ()
    fp = _roots(lambda f: L(f).imag, grid)
    if len(fp):
        Lp = L(fp)
        neg = (Lp.real < 0) & (np.abs(Lp) < 1)
        if neg.any():
            g, fg_neg = -20 * np.log10(np.abs(Lp[neg])), fp[neg]
            order = np.argsort(g)
            gm, gm_f = float(g[order[0]]), float(fg_neg[order[0]])
            gains = tuple((float(g[i]), float(fg_neg[i])) for i in order
                          if g[i] <= gm + GM_NEAR_DB)
    fg = _roots(lambda f: np.abs(L(f)) - 1.0, grid)
    if len(fg):
        ph = np.degrees(np.angle(L(fg)))
        p = (ph + 180.0 + 180.0) % 360.0 - 180.0  # in (-180, 180]
        order = np.argsort(np.abs(p))
        pm, pm_f = float(p[order[0]]), float(fg[order[0]])
        phases = tuple((float(p[i]), float(fg[i])) for i in order
                       if abs(p[i]) <= abs(pm) + PM_NEAR_DEG)
        lag = np.radians((ph + 180.0) % 360.0) / (2 * np.pi * fg)
        j = int(np.argmin(lag))
        dm, dm_f = float(lag[j]), float(fg[j])
    return Margins(gm, gm_f, pm, pm_f, dm, dm_f, gains, phases)


def check_stable(plant: DiscretePlant, ctrl: DiscreteVabh, delay: int) -> float:
    """Return the largest closed-loop pole magnitude; raise UnstableLoopError if >= 1."""
    r = max_pole_magnitude(plant, ctrl, delay)
    if r >= 1.0:
        raise UnstableLoopError(
            f"closed loop unstable: a pole has |z| = {r:.6f} >= 1 with a loop delay of "
            f"{samples(delay, plant.sample_rate_hz)}",
            max_pole_magnitude=r)
    return r


# ----------------------------------------------------------------------------- verdict
@dataclass(frozen=True)
class Bounds:
    """The least margins a configuration must keep to be accepted; 0 turns a bound off.

    The words of a bound and of a margin that misses it are the same everywhere: the
    controllers' refusals, ``vabh simulate``, ``vabh design`` / ``study`` / ``robust`` and
    ``vabh optimize``'s constraints (:meth:`text`, :meth:`violations`).
    """

    min_gain_margin_db: float = MARGIN_SPECS["min_gain_margin_db"].default
    min_delay_margin_s: float = MARGIN_SPECS["min_delay_margin_s"].default

    @classmethod
    def of(cls, values: Mapping[str, Any]) -> Bounds:
        """From a node's parameters (``min_gain_margin_db``, ``min_delay_margin_s``; the
        specs' defaults for what is missing), each checked as a params file is."""
        return cls(*(MARGIN_SPECS[k].check(k, values.get(k, MARGIN_SPECS[k].default))
                     for k in ("min_gain_margin_db", "min_delay_margin_s")))

    def text(self) -> str:
        """``gain margin >= 6 dB, delay margin >= 100 µs`` (a bound of 0: ``no bound``)."""
        gm = f"gain margin >= {self.min_gain_margin_db:g} dB" if self.min_gain_margin_db > 0 \
            else "gain margin: no bound"
        dm = f"delay margin >= {duration(self.min_delay_margin_s)}" \
            if self.min_delay_margin_s > 0 else "delay margin: no bound"
        return f"{gm}, {dm}"

    def violations(self, gain_margin_db: float | None, delay_margin_s: float | None, *,
                   gain_margin_hz: float | None = None, delay_margin_hz: float | None = None
                   ) -> list[tuple[str, str]]:
        """``(name, words)`` of each margin below its bound (``None``: infinite, never
        below), e.g. ``gain margin 0.836 dB at 955.4 Hz, below the bound 6 dB
        (min_gain_margin_db)``."""
        at = lambda hz: "" if hz is None else f" at {hz:.4g} Hz"  # noqa: E731
        out = []
        g, b = gain_margin_db, self.min_gain_margin_db
        if b > 0 and g is not None and g < b:
            out.append(("gain_margin", f"gain margin {g:.3g} dB{at(gain_margin_hz)}, below "
                        f"the bound {b:g} dB (min_gain_margin_db)"))
        t, b = delay_margin_s, self.min_delay_margin_s
        if b > 0 and t is not None and t < b:
            out.append(("delay_margin", f"delay margin {duration(t)}{at(delay_margin_hz)}, "
                        f"below the bound {duration(b)} (min_delay_margin_s)"))
        return out


@dataclass(frozen=True)
class Verdict:
    """Whether a configuration is accepted at a loop delay, and why not: unstable (the
    largest closed-loop pole), else each margin below its bound."""

    delay_samples: int
    sample_rate_hz: float
    max_pole_magnitude: float
    margins: Margins
    bounds: Bounds
    reasons: tuple[str, ...] = ()
    violated: tuple[str, ...] = ()  # "unstable", "gain_margin", "delay_margin"

    @property
    def stable(self) -> bool:
        return self.max_pole_magnitude < 1.0

    @property
    def accepted(self) -> bool:
        return not self.reasons

    def reason(self) -> str:
        """One line: accepted, or every reason it is refused."""
        return "accepted" if self.accepted else "; ".join(self.reasons)

    def with_bounds(self, bounds: Bounds) -> Verdict:
        """The same loop judged against other bounds (nothing recomputed)."""
        return judge(self.max_pole_magnitude, self.margins, bounds, self.delay_samples,
                     self.sample_rate_hz)

    def error(self) -> UnstableLoopError | MarginError | None:
        """The exception a refusal raises (None when accepted)."""
        if not self.stable:
            return UnstableLoopError(self.reasons[0], max_pole_magnitude=self.max_pole_magnitude)
        if self.reasons:
            return MarginError(self.reasons[0], violated=self.violated)
        return None

    def raise_if_refused(self) -> None:
        exc = self.error()
        if exc is not None:
            raise exc

    def to_json(self) -> dict:
        return {"accepted": self.accepted, "stable": self.stable, "reasons": list(self.reasons),
                "violated": list(self.violated), "bounds": {
                    "min_gain_margin_db": self.bounds.min_gain_margin_db,
                    "min_delay_margin_s": self.bounds.min_delay_margin_s},
                "loop_delay_samples": self.delay_samples}


def judge(max_pole: float, m: Margins, bounds: Bounds, delay: int,
          sample_rate_hz: float) -> Verdict:
    """The verdict of a loop whose largest pole and margins are known."""
    where = samples(delay, sample_rate_hz)
    if max_pole >= 1.0:
        return Verdict(delay, sample_rate_hz, max_pole, m, bounds,
                       (f"closed loop unstable: a pole has |z| = {max_pole:.6f} >= 1 with a "
                        f"loop delay of {where}",), ("unstable",))
    v = bounds.violations(m.gain_margin_db, m.delay_margin_s, gain_margin_hz=m.gain_margin_hz,
                          delay_margin_hz=m.delay_margin_hz)
    if not v:
        return Verdict(delay, sample_rate_hz, max_pole, m, bounds)
    return Verdict(delay, sample_rate_hz, max_pole, m, bounds,
                   (f"margins below their bounds at a loop delay of {where}: "
                    + "; ".join(t for _, t in v),), tuple(k for k, _ in v))


def verdict(plant: DiscretePlant, ctrl: DiscreteVabh, delay: int, bounds: Bounds,
            **margins_kw: Any) -> Verdict:
    """Stability (closed-loop eigenvalues), margins and their bounds at ``delay``: the one
    judgement every configuration passes (the margins are computed for an unstable loop
    too: a report shows them). ``margins_kw`` go to :func:`margins`."""
    return judge(max_pole_magnitude(plant, ctrl, delay), margins(plant, ctrl, delay,
                                                                 **margins_kw),
                 bounds, delay, plant.sample_rate_hz)


def closed_loop_response(plant: DiscretePlant, ctrl: DiscreteVabh | None, delay: int,
                         f_hz: Array) -> Array:
    """Excitation force → acceleration, ``P / (1 + z^-d P Q)`` (``P`` if no controller)."""
    P = plant.freqresp(f_hz)
    if ctrl is None:
        return P
    return P / (1 + loop_response(plant, ctrl, delay, f_hz))


# ----------------------------------------------------------------------------- simulation
class BlockFilter:
    """A discrete SISO state space stepped one block at a time, state carried over.

    Blocks are lifted: for a block of n samples, ``y = O x + T u`` and
    ``x' = A^n x + G u``, precomputed per block length, so a block costs two
    small matrix products and nothing is allocated but the output.
    """

    def __init__(self, A: Array, B: Array, C: Array, D: Array) -> None:
        self.A, self.B, self.C, self.D = A, B, C, float(np.asarray(D).ravel()[0])
        self.x = np.zeros(A.shape[0])
        self._lifted: dict[int, tuple[Array, Array, Array, Array]] = {}

    def reset(self) -> None:
        self.x[:] = 0.0

    def lifted(self, n: int) -> tuple[Array, Array, Array, Array]:
        """(O, T, A^n, G) for blocks of ``n`` samples, cached."""
        if n not in self._lifted:
            ns = self.A.shape[0]
            O = np.zeros((n, ns))  # noqa: E741 - observability rows C A^k
            G = np.zeros((ns, n))  # columns A^(n-1-k) B
            h = np.zeros(n)  # impulse response: D, C B, C A B, ...
            h[0] = self.D
            Ak = np.eye(ns)
            AkB = self.B[:, 0].copy()
            for k in range(n):
                O[k] = self.C[0] @ Ak
                G[:, n - 1 - k] = AkB
                if k + 1 < n:
                    h[k + 1] = self.C[0] @ AkB
                Ak = self.A @ Ak
                AkB = self.A @ AkB
            self._lifted[n] = (O, sla.toeplitz(h, np.zeros(n)), Ak, G)
        return self._lifted[n]

    def step(self, u: Array) -> Array:
        O, T, An, G = self.lifted(len(u))  # noqa: E741
        y = O @ self.x + T @ u
        self.x = An @ self.x + G @ u
        return y


def plant_filter(plant: DiscretePlant) -> BlockFilter:
    return BlockFilter(*plant.state_space())


def controller_filter(ctrl: DiscreteVabh) -> BlockFilter:
    return BlockFilter(*ctrl.state_space())


Schedule = list[tuple[int, "DiscreteVabh | None"]]


def simulate(plant: DiscretePlant, controller: DiscreteVabh | None | Schedule,
             excitation: Array, *, block_size: int,
             sensor_noise: Array | None = None) -> tuple[Array, Array]:
    """Lockstep loop, block by block: the control force of block k is computed from
    the acceleration of block k and applied in block k + 1 (delay = one block).

    ``controller`` is one controller (or None: off) for the whole run, or a
    schedule ``[(start_sample, controller or None), ...]`` of configurations
    starting at block boundaries. Rule for a new configuration: its filter
    starts from zero state at its first sample (as the controller node does).
    ``excitation`` and the returned control force are forces on the structure
    (N); the plant is driven by their sum, and the control force is ``-Q a``.
    ``sensor_noise`` (m/s², one per sample) is added to the acceleration as measured:
    the controller and the returned acceleration see it, as on the plant node.

    Returns
    -------
    acceleration, control_force : arrays of ``len(excitation)`` samples
    """
    schedule = controller if isinstance(controller, list) else [(0, controller)]
    starts = [s for s, _ in schedule]
    if starts != sorted(starts) or any(s % block_size for s in starts):
        raise ValueError("schedule starts must be ascending block boundaries")
    n = len(excitation)
    P = plant_filter(plant)
    acc = np.zeros(n)
    force = np.zeros(n)
    pending = np.zeros(block_size)
    seg, Q = -1, None
    for start in range(0, n, block_size):
        while seg + 1 < len(schedule) and schedule[seg + 1][0] <= start:
            seg += 1
            ctrl = schedule[seg][1]
            Q = controller_filter(ctrl) if ctrl is not None else None
        sl = slice(start, min(n, start + block_size))
        m = sl.stop - sl.start
        acc[sl] = P.step(excitation[sl] + pending[:m])
        if sensor_noise is not None:
            acc[sl] += sensor_noise[sl]
        pending = np.zeros(block_size)
        if Q is not None:
            force[sl] = -Q.step(acc[sl])
            pending[:m] = force[sl]
    return acc, force


# ----------------------------------------------------------------------------- model file
LOOP_MODEL_FORMAT = "vabh loop model 1"


def loop_model_doc(plant: PlantModal, plant_d: DiscretePlant, schedule: Schedule, *,
                   block_size: int) -> dict:
    """The loop of a run as plain numbers: modal plant, its discretization and every
    configuration (start sample, sections or None), floats written exactly (JSON
    round-trips a double), so that a bag can be recomputed on any machine.
    """
    def sections(q: DiscreteVabh | None) -> dict | None:
        return None if q is None else {"b1": q.b1.tolist(), "b2": q.b2.tolist(),
                                       "a1": q.a1.tolist(), "a2": q.a2.tolist(), "d": q.d}
    return {"format": LOOP_MODEL_FORMAT, "sample_rate_hz": plant_d.sample_rate_hz,
            "block_size": block_size,
            "plant": {"omega_rad_s": plant.omega.tolist(), "xi": plant.xi.tolist(),
                      "b": plant.b.tolist()},
            "plant_discrete": {"A": plant_d.A.tolist(), "B": plant_d.B.tolist(),
                               "C": plant_d.C.tolist(), "D": plant_d.D},
            "configurations": [{"from_sample": int(s), "controller": sections(q)}
                               for s, q in schedule]}


def loop_model_from_doc(doc: dict) -> tuple[PlantModal, DiscretePlant, Schedule, int]:
    """Inverse of :func:`loop_model_doc`: (plant, discrete plant, schedule, block size)."""
    if doc.get("format") != LOOP_MODEL_FORMAT:
        raise ValueError(f"not a {LOOP_MODEL_FORMAT!r} document: {doc.get('format')!r}")
    fs = float(doc["sample_rate_hz"])
    p, pd = doc["plant"], doc["plant_discrete"]
    plant = PlantModal(np.array(p["omega_rad_s"]), np.array(p["xi"]), np.array(p["b"]))
    plant_d = DiscretePlant(np.array(pd["A"]), np.array(pd["B"]), np.array(pd["C"]),
                            float(pd["D"]), fs)
    sched: Schedule = []
    for c in doc["configurations"]:
        s = c["controller"]
        q = None if s is None else DiscreteVabh(np.array(s["b1"]), np.array(s["b2"]),
                                                 np.array(s["a1"]), np.array(s["a2"]),
                                                 float(s["d"]), fs)
        sched.append((int(c["from_sample"]), q))
    return plant, plant_d, sched, int(doc["block_size"])
