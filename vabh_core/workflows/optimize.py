"""``vabh optimize``: the best virtual ABH for a given rig.

The rig is fixed by the params file: plant, sample rate and loop delay (one
block) are never free. Free are controller parameters within bounds
(:data:`DEFAULT_BOUNDS`). The objective, maximized, is one of

- ``band`` (default): reduction in dB of the RMS acceleration over a band
  for the bench's multisine excitation, ``20 log10 (‖P F‖ / ‖T F‖)`` over its
  lines in the band, with ``T = P / (1 + z^-d P Q)`` the exact discrete loop;
- ``mean`` / ``worst``: the mean / smallest attenuation of the plant's
  resonances in the band, as ``vabh design`` computes them.

Constraints are never traded away: stable at the loop delay (eigenvalues of
the closed-loop matrix); gain margin ≥ ``min_gain_margin_db``; delay margin ≥
``min_delay_margin_s``; steady-state peak control force for the bench's
multisine ≤ ``max_force_n``.

Method: scipy's ``differential_evolution``. The objective is not smooth
(resonance peaks move, margins jump from one crossing to another) and has
unstable holes, so a population-based, derivative-free global search fits; N_CB
is an integer (``integrality``); the search is seeded and reproducible.
Constraints are handled by feasibility-first ranking inside each evaluation
(Deb 2000): a feasible candidate scores ``-objective``, an infeasible one
``BIG + total normalized violation``, so every feasible point beats every
infeasible one and infeasible ones are drawn toward feasibility. scipy's own
``constraints=`` would evaluate every constraint a second time, serially in
the parent process; here one evaluation gives both, in a process pool over the
machine's cores (the plant, its discretization and its response on every grid
are computed once, before the workers fork). The best is then polished by a
bounded Nelder-Mead and re-checked at the full resolution of ``vabh design``;
Ctrl-C returns the best so far.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.optimize as so
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from ..control.controller import DiscreteVabh, synthesize
from ..control.design import Design, attenuation, design
from ..control.loop import Bounds, discretize_plant, margins, max_pole_magnitude
from ..errors import ParamsError, VabhError
from ..model.structures import experimental_plant
from ..params import CONTROLLER_SPECS, SAFETY_SPECS, Config, controller_values
from ..signals.excitation import multisine_lines, multisine_period

Array = np.ndarray

# name: (lo, hi, log) — the box a user gets without giving bounds
DEFAULT_BOUNDS: dict[str, tuple[float, float, bool]] = {
    "abh.length_m": (0.1, 3.0, False),
    "abh.youngs_modulus_pa": (2.1e9, 2.1e13, True),
    "abh.density_kg_m3": (780.0, 78000.0, True),
    "abh.damping_ratio": (0.005, 0.5, True),
    "abh.exponent": (1.5, 4.0, False),
    "abh.truncation_fraction": (0.001, 0.05, True),
    "f_lp_hz": (200.0, 3000.0, True),
    "gain": (0.2, 3.0, True),
    "n_cb": (5, 20, False),
}
DEFAULT_FREE = ("abh.length_m", "abh.damping_ratio", "abh.youngs_modulus_pa", "f_lp_hz", "gain")
N_CB_TARGET_LIMIT = 20  # sections a real-time target runs comfortably (the paper's choice)
OBJECTIVES = ("band", "mean", "worst")
BIG = 1e6
SEARCH_GRID = 4000  # margins grid during the search; the optimum is re-checked at 20000


@dataclass(frozen=True)
class Free:
    """One free parameter: its box, searched on a log scale if ``log``."""

    name: str
    lo: float
    hi: float
    log: bool = False

    @property
    def integer(self) -> bool:
        return self.name == "n_cb"

    def value(self, x: float) -> float | int:
        v = math.exp(x) if self.log else x
        return int(round(v)) if self.integer else float(v)

    def coordinate(self, v: float) -> float:
        return math.log(v) if self.log else float(v)

    @property
    def bounds(self) -> tuple[float, float]:
        return self.coordinate(self.lo), self.coordinate(self.hi)


def parse_free(text: str, *, n_cb_limit: int = N_CB_TARGET_LIMIT) -> Free:
    """A free parameter as ``NAME[=LO:HI[:log]]`` (``vabh optimize --free``).

    Examples
    --------
    >>> parse_free("gain=0.5:2:log")
    Free(name='gain', lo=0.5, hi=2.0, log=True)
    >>> parse_free("n_cb").hi
    20
    """
    name, _, box = text.partition("=")
    name = name.strip()
    if name not in CONTROLLER_SPECS or name in ("enabled", "prewarp", "abh.n_elements"):
        raise ParamsError(f"free {name}: not a free controller parameter (one of "
                          f"{', '.join(DEFAULT_BOUNDS)})", about="free")
    if not box:
        if name not in DEFAULT_BOUNDS:
            raise ParamsError(f"free {name}: no default bounds; give {name}=LO:HI", about="free")
        lo, hi, log = DEFAULT_BOUNDS[name]
    else:
        parts = box.split(":")
        if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] != "log"):
            raise ParamsError(f"free {text}: expected NAME=LO:HI or NAME=LO:HI:log",
                              about="free")
        try:
            lo, hi = float(parts[0]), float(parts[1])
        except ValueError as exc:
            raise ParamsError(f"free {text}: bounds must be numbers",
                              about="free") from exc
        log = len(parts) == 3
    spec = CONTROLLER_SPECS[name]
    spec.check(name, lo)
    spec.check(name, hi)
    if name == "n_cb":
        lo, hi = int(lo), int(min(hi, n_cb_limit))
    if not lo < hi or (log and lo <= 0):
        raise ParamsError(f"free {text}: need 0 < LO < HI for log, LO < HI otherwise",
                          about="free")
    return Free(name, lo, hi, log)


@dataclass(frozen=True)
class Constraints:
    min_gain_margin_db: float
    min_delay_margin_s: float
    max_force_n: float

    @property
    def bounds(self) -> Bounds:
        """The margin constraints as the controllers' bounds: the same words (and the same
        verdict) in a refusal and here."""
        return Bounds(self.min_gain_margin_db, self.min_delay_margin_s)


@dataclass
class Evaluation:
    """One candidate: its parameters, objective and constraint values."""

    values: dict[str, float | int]
    objective: float | None = None
    stable: bool = False
    max_pole: float | None = None
    gain_margin_db: float | None = None
    delay_margin_s: float | None = None
    peak_force_n: float | None = None
    violations: dict[str, float] = field(default_factory=dict)
    reason: str = ""
    robust: dict[str, Any] | None = None  # over the problem's plant samples, if any

    @property
    def feasible(self) -> bool:
        return self.stable and not self.violations and self.objective is not None

    def to_json(self) -> dict:
        return {"values": self.values, "objective_db": self.objective, "stable": self.stable,
                "max_pole_magnitude": self.max_pole, "gain_margin_db": self.gain_margin_db,
                "delay_margin_s": self.delay_margin_s, "peak_force_n": self.peak_force_n,
                "violations": self.violations, "feasible": self.feasible,
                "reason": self.reason, "robust": self.robust}


class Problem:
    """The rig, the objective and the constraints; evaluates candidates.

    Everything that depends on the plant only (its modes, discretization and
    response on the margin grid, the band lines and the resonance bands) is
    computed here once.
    """

    def __init__(self, cfg: Config, free: list[Free], *, objective: str = "band",
                 band_hz: tuple[float, float] = (5.0, 500.0),
                 constraints: Constraints | None = None, robust_samples: int = 0,
                 robust_quantile: float = 1.0, robust_seed: int = 1,
                 spread: Any = None) -> None:
        if objective not in OBJECTIVES:
            raise ParamsError(f"objective {objective!r}: one of {', '.join(OBJECTIVES)}")
        if not 0 <= band_hz[0] < band_hz[1]:
            raise ParamsError(f"band {band_hz[0]}:{band_hz[1]} Hz: need 0 <= F1 < F2")
        names = [f.name for f in free]
        if len(set(names)) != len(names) or not names:
            raise ParamsError("free parameters: give each once, at least one")
        self.cfg, self.free, self.objective, self.band_hz = cfg, free, objective, band_hz
        self.delay = cfg.block_size
        fs = cfg.sample_rate_hz
        self.plant = experimental_plant(cfg)
        self.plant_d = discretize_plant(self.plant, fs)
        self.constraints = constraints or default_constraints(cfg)
        # margins: the plant on the search grid (an array: it travels with the problem to
        # Dask's workers, where the plant's own cache does not)
        self.P_grid = self.plant_d.on_margin_grid(SEARCH_GRID)
        # the bench's multisine: force spectrum on its lines, in the band for the objective
        ex = cfg.excitation
        period = multisine_period(ex, fs) * cfg.plant.force_gain_n_per_v
        k = multisine_lines(ex)
        self.F_lines = np.fft.rfft(period)[k]
        self.f_lines = k / ex.period_s
        self.n_period = len(period)
        inb = (self.f_lines >= band_hz[0]) & (self.f_lines <= band_hz[1])
        if not inb.any():
            raise ParamsError(f"band {band_hz[0]}:{band_hz[1]} Hz: no multisine line in it")
        self.inb = inb
        self.P_lines = self.plant_d.freqresp(self.f_lines)
        self.zd_lines = np.exp(-2j * np.pi * self.f_lines * self.delay / fs)
        self.rms_open = float(np.linalg.norm(self.P_lines[inb] * self.F_lines[inb]))
        fm = self.plant.frequency_hz
        self.f_res = fm[(fm >= band_hz[0]) & (fm <= band_hz[1])]
        # a force waveform sampled at >= 40 lines of its highest line: peak within 0.3 %
        self.n_wave = min(self.n_period, max(4 * len(k), int(2 * 40 * k[-1])))
        self._robust_setup(robust_samples, robust_quantile, robust_seed, spread)

    def _robust_setup(self, n: int, quantile: float, seed: int, spread: Any) -> None:
        """Common plant samples for every candidate (:mod:`vabh_core.workflows.robust`'s draws),
        each discretized and on the search grid and the lines once."""
        from .robust import Spread, draw

        self.robust_quantile, self.robust_seed = quantile, seed
        self.spread = spread or Spread()
        self.samples: list[tuple[Any, Array, Array, Array, int]] = []
        if not n:
            return
        if not 0 < quantile <= 1:
            raise ParamsError(f"robust quantile {quantile!r}: in (0, 1]")
        fs = self.cfg.sample_rate_hz
        self.spread.check(self.plant, fs)
        smp = draw(self.plant, self.spread, n, seed=seed, block=self.delay)
        for i in range(n):
            pd = discretize_plant(smp.plant(self.plant, i), fs)
            d = int(smp.delay[i])
            self.samples.append((pd, pd.on_margin_grid(SEARCH_GRID), pd.freqresp(self.f_lines),
                                 np.exp(-2j * np.pi * self.f_lines * d / fs), d))

    def robust_check(self, q: DiscreteVabh) -> dict[str, Any]:
        """Over the plant samples: how many are unstable, and each constraint's value at the
        quantile (the ``floor((1 - quantile) N)`` worst samples may fail it)."""
        gms, dms, forces, unstable = [], [], [], 0
        for pd, P_grid, P_lines, zd, d in self.samples:
            if max_pole_magnitude(pd, q, d) >= 1.0:
                unstable += 1
                gms.append(-math.inf)
                dms.append(0.0)
                forces.append(math.inf)
                continue
            m = margins(pd, q, d, n_grid=SEARCH_GRID, P_on_grid=P_grid)
            gms.append(math.inf if m.gain_margin_db is None else m.gain_margin_db)
            dms.append(math.inf if m.delay_margin_s is None else m.delay_margin_s)
            Q_lines = q.freqresp(self.f_lines)
            forces.append(self.peak_force(Q_lines, P_lines / (1 + zd * P_lines * Q_lines)))
        n = len(self.samples)
        k = int(math.floor((1 - self.robust_quantile) * n + 1e-9))
        return {"samples": n, "unstable": unstable, "allowed_failures": k,
                "gain_margin_db": sorted(gms)[k], "delay_margin_s": sorted(dms)[k],
                "peak_force_n": sorted(forces, reverse=True)[k]}

    # ------------------------------------------------------------------ candidates
    def values(self, x: Array) -> dict[str, float | int]:
        return {f.name: f.value(float(v)) for f, v in zip(self.free, x, strict=True)}

    def config(self, values: dict[str, float | int]) -> Config:
        return self.cfg.with_controller(**values)

    def evaluate(self, values: dict[str, float | int]) -> Evaluation:
        """The objective and every constraint of one candidate (never raises)."""
        ev = Evaluation(dict(values))
        try:
            q = synthesize(self.config(values))
        except VabhError as exc:
            ev.reason = str(exc)
            return ev
        ev.max_pole = max_pole_magnitude(self.plant_d, q, self.delay)
        ev.stable = ev.max_pole < 1.0
        if not ev.stable:
            ev.reason = f"closed loop unstable (|z| = {ev.max_pole:.6f})"
            return ev
        m = margins(self.plant_d, q, self.delay, n_grid=SEARCH_GRID, P_on_grid=self.P_grid)
        ev.gain_margin_db, ev.delay_margin_s = m.gain_margin_db, m.delay_margin_s
        Q_lines = q.freqresp(self.f_lines)
        T_lines = self.P_lines / (1 + self.zd_lines * self.P_lines * Q_lines)
        ev.peak_force_n = self.peak_force(Q_lines, T_lines)
        ev.objective = self.objective_db(q, T_lines)
        c = self.constraints
        gm = math.inf if m.gain_margin_db is None else m.gain_margin_db
        dm = math.inf if m.delay_margin_s is None else m.delay_margin_s
        if gm < c.min_gain_margin_db:
            ev.violations["gain_margin"] = (c.min_gain_margin_db - gm) / max(1.0, abs(
                c.min_gain_margin_db))
        if dm < c.min_delay_margin_s:
            ev.violations["delay_margin"] = (c.min_delay_margin_s - dm) / c.min_delay_margin_s
        if ev.peak_force_n > c.max_force_n:
            ev.violations["peak_force"] = (ev.peak_force_n - c.max_force_n) / c.max_force_n
        ev.reason = "; ".join(t for _, t in c.bounds.violations(
            m.gain_margin_db, m.delay_margin_s, gain_margin_hz=m.gain_margin_hz,
            delay_margin_hz=m.delay_margin_hz))
        if self.samples:
            self._robust_violations(ev, q)
        return ev

    def _robust_violations(self, ev: Evaluation, q: DiscreteVabh) -> None:
        r = ev.robust = self.robust_check(q)
        c, n = self.constraints, r["samples"]
        if r["unstable"] > r["allowed_failures"]:
            ev.violations["robust_stability"] = (r["unstable"] - r["allowed_failures"]) / n
        gm = max(r["gain_margin_db"], -100.0)  # -inf: an unstable sample within the quantile
        if gm < c.min_gain_margin_db:
            ev.violations["robust_gain_margin"] = (c.min_gain_margin_db - gm) / max(
                1.0, abs(c.min_gain_margin_db))
        if r["delay_margin_s"] < c.min_delay_margin_s:
            ev.violations["robust_delay_margin"] = (c.min_delay_margin_s - r["delay_margin_s"]
                                                    ) / c.min_delay_margin_s
        if r["peak_force_n"] > c.max_force_n:
            ev.violations["robust_peak_force"] = min(10.0, (r["peak_force_n"] - c.max_force_n)
                                                     / c.max_force_n)

    def peak_force(self, Q_lines: Array, T_lines: Array) -> float:
        """Steady-state peak of the control force ``-Q a`` for the bench's multisine."""
        spec = np.zeros(self.n_wave // 2 + 1, complex)
        k = np.rint(self.f_lines * self.cfg.excitation.period_s).astype(int)
        spec[k] = -Q_lines * T_lines * self.F_lines
        u = np.fft.irfft(spec, self.n_wave) * (self.n_wave / self.n_period)
        return float(np.max(np.abs(u)))

    def objective_db(self, q: DiscreteVabh, T_lines: Array) -> float:
        if self.objective == "band":
            rms = float(np.linalg.norm(T_lines[self.inb] * self.F_lines[self.inb]))
            return 20 * math.log10(self.rms_open / rms)
        att = [a.attenuation_db for a in attenuation(self.plant_d, self.plant, q, self.delay,
                                                     f_max_hz=self.band_hz[1], n_grid=600)
               if a.frequency_hz >= self.band_hz[0]]
        return float(np.mean(att)) if self.objective == "mean" else float(np.min(att))

    @staticmethod
    def score(ev: Evaluation) -> float:
        """What the search minimizes: feasible first (module doc)."""
        if ev.feasible:
            return -float(ev.objective)  # type: ignore[arg-type]
        if not ev.stable or ev.objective is None:
            return 2 * BIG + (ev.max_pole or 2.0)
        return BIG + sum(ev.violations.values())


def default_constraints(cfg: Config, *, min_gain_margin_db: float = 6.0,
                        min_delay_margin_s: float | None = None,
                        max_force_n: float | None = None) -> Constraints:
    """GM ≥ 6 dB, delay margin ≥ twice the loop delay, force ≤ the params' force limit."""
    force = cfg.raw.get("vabh_controller", {}).get("force_limit_n",
                                                   SAFETY_SPECS["force_limit_n"].default)
    return Constraints(min_gain_margin_db,
                       2 * cfg.loop_delay_s if min_delay_margin_s is None else min_delay_margin_s,
                       float(force if max_force_n is None else max_force_n))


# ----------------------------------------------------------------------------- search
def _evaluate_x(problem: Problem, x: Array) -> Evaluation:
    with threadpool_limits(1):  # the same numbers wherever it runs
        return problem.evaluate(problem.values(x))


class _Recorder:
    """DE's map-like ``workers``: evaluates the population on the executor (the problem
    handed to the workers once), keeps every evaluation (the history and the trade-off
    figure come from it)."""

    def __init__(self, problem: Problem, executor: Any, bar: tqdm) -> None:
        self.problem, self.executor, self.bar = problem, executor, bar
        self.evaluations: list[Evaluation] = []

    def __call__(self, _func: Callable | None, xs: Iterable[Array]) -> list[float]:
        xs = list(xs)
        evs = self.executor.map(_evaluate_x, xs, shared=self.problem, progress=False)
        self.evaluations += evs
        self.bar.update(len(evs))
        return [Problem.score(e) for e in evs]

    def best(self) -> Evaluation | None:
        feas = [e for e in self.evaluations if e.feasible]
        return max(feas, key=lambda e: e.objective) if feas else None  # type: ignore[arg-type, return-value]


@dataclass
class Result:
    problem: Problem
    optimum: Evaluation | None
    nominal: Evaluation
    evaluations: list[Evaluation]
    history: list[dict]
    elapsed_s: float
    interrupted: bool
    checked: Design | None = None  # the optimum through vabh design (full resolution)
    rejected: list[dict] = field(default_factory=list)

    def active_constraints(self, *, rel: float = 0.05) -> list[str]:
        """Constraints the optimum sits on (within ``rel`` of their bound)."""
        o, c = self.optimum, self.problem.constraints
        if o is None:
            return []
        out = []
        if o.gain_margin_db is not None and o.gain_margin_db <= c.min_gain_margin_db + max(
                0.3, rel * abs(c.min_gain_margin_db)):
            out.append("gain_margin")
        if o.delay_margin_s is not None and o.delay_margin_s <= (1 + rel) * c.min_delay_margin_s:
            out.append("delay_margin")
        if o.peak_force_n is not None and o.peak_force_n >= (1 - rel) * c.max_force_n:
            out.append("peak_force")
        for f in self.problem.free:
            v = o.values[f.name]
            lo, hi = f.bounds
            x = f.coordinate(v)
            if x <= lo + rel * (hi - lo) or x >= hi - rel * (hi - lo):
                out.append(f"bound {f.name}")
        return out


def optimize(problem: Problem, *, budget: int = 600, seed: int = 0, workers: int | None = None,
             progress: bool = True, polish: bool = True, executor: Any = None) -> Result:
    """Search ``problem`` with about ``budget`` evaluations (module doc).

    ``executor``: where the candidates are evaluated (:mod:`vabh_core.workflows.cluster`; default
    an in-process pool of ``workers``).
    """
    from .cluster import Local

    t0 = time.monotonic()
    dims = len(problem.free)
    popsize = max(5, min(15, budget // (dims * 10) or 5))
    n_pop = popsize * dims
    maxiter = max(1, int(budget * (0.9 if polish else 1.0)) // n_pop - 1)
    nominal = problem.evaluate(nominal_values(problem.cfg, problem.free))
    ex = executor or Local(workers)
    bar = tqdm(total=budget, desc="vabh optimize", unit="design",
               disable=not progress, leave=False)
    rec = _Recorder(problem, ex, bar)
    history: list[dict] = []

    def on_generation(intermediate_result: so.OptimizeResult) -> None:
        best = rec.best()
        history.append({"evaluations": len(rec.evaluations),
                        "best_objective_db": None if best is None else best.objective,
                        "elapsed_s": time.monotonic() - t0})

    x0 = np.array([f.coordinate(min(max(nominal.values[f.name], f.lo), f.hi))
                   for f in problem.free])
    interrupted = False
    try:
        so.differential_evolution(
            lambda x: 0.0, [f.bounds for f in problem.free], seed=seed, popsize=popsize,
            maxiter=maxiter, polish=False, updating="deferred", workers=rec,
            integrality=[f.integer for f in problem.free], init="latinhypercube", x0=x0,
            callback=on_generation, tol=1e-6)
        if polish and rec.best() is not None:
            _polish(problem, rec, budget - len(rec.evaluations))
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        if executor is None:
            ex.close()
    result = Result(problem, rec.best(), nominal, rec.evaluations, history,
                    time.monotonic() - t0, interrupted)
    _check_at_full_resolution(result)
    return result


def nominal_values(cfg: Config, free: list[Free]) -> dict[str, float | int]:
    """The params file's values of the free parameters."""
    flat = controller_values(cfg.controller)
    return {f.name: flat[f.name] for f in free}


def _polish(problem: Problem, rec: _Recorder, budget: int) -> None:
    """Bounded Nelder-Mead from the best feasible point, integers held."""
    best = rec.best()
    if best is None or budget < 5:
        return
    cont = [i for i, f in enumerate(problem.free) if not f.integer]
    if not cont:
        return
    x_best = np.array([f.coordinate(best.values[f.name]) for f in problem.free])

    def f(xc: Array) -> float:
        x = x_best.copy()
        x[cont] = xc
        return rec(None, [x])[0]

    so.minimize(f, x_best[cont], method="Nelder-Mead",
                bounds=[problem.free[i].bounds for i in cont],
                options={"maxfev": budget, "xatol": 1e-4, "fatol": 1e-3})


def _check_at_full_resolution(result: Result) -> None:
    """The optimum as ``vabh design`` sees it (20000-point margins); a candidate the
    finer check finds infeasible is replaced by the next best that passes."""
    p = result.problem
    ranked = sorted((e for e in result.evaluations if e.feasible),
                    key=lambda e: -e.objective)  # type: ignore[operator]
    c = p.constraints
    for ev in ranked[:20]:
        d = design(p.config(ev.values), plant=p.plant, plant_d=p.plant_d)
        m = d.margins
        gm = math.inf if m.gain_margin_db is None else m.gain_margin_db
        dm = math.inf if m.delay_margin_s is None else m.delay_margin_s
        if gm >= c.min_gain_margin_db and dm >= c.min_delay_margin_s:
            ev.gain_margin_db, ev.delay_margin_s = m.gain_margin_db, m.delay_margin_s
            result.optimum, result.checked = ev, d
            return
        result.rejected.append({"values": ev.values, "gain_margin_db": m.gain_margin_db,
                                "delay_margin_s": m.delay_margin_s, "reason": "; ".join(
                                    t for _, t in c.bounds.violations(
                                        m.gain_margin_db, m.delay_margin_s,
                                        gain_margin_hz=m.gain_margin_hz,
                                        delay_margin_hz=m.delay_margin_hz))})
    result.optimum = None


def pareto_front(evaluations: list[Evaluation], constraints: Constraints) -> list[Evaluation]:
    """Non-dominated (objective, delay margin) among candidates feasible but for the
    delay margin: what each extra second of delay margin costs in objective."""
    pts = [e for e in evaluations if e.stable and e.objective is not None
           and e.delay_margin_s is not None
           and set(e.violations) <= {"delay_margin"}]
    pts.sort(key=lambda e: (-e.delay_margin_s, -e.objective))  # type: ignore[operator]
    front, best = [], -math.inf
    for e in pts:
        if e.objective > best:  # type: ignore[operator]
            front.append(e)
            best = e.objective  # type: ignore[assignment]
    return front


# ----------------------------------------------------------------------------- outputs
def optimum_params(params_doc: dict, values: dict[str, float | int]) -> dict:
    """The user's params document with the optimum in its ``vabh_controller`` section."""
    doc = {k: v for k, v in params_doc.items()}
    sec = doc.setdefault("vabh_controller", {}).setdefault("ros__parameters", {})
    for name, v in values.items():
        *parents, leaf = name.split(".")
        d = sec
        for p in parents:
            d = d.setdefault(p, {})
        d[leaf] = float(v) if isinstance(v, float) else int(v)
    return doc


def to_json(result: Result) -> dict:
    p, c = result.problem, result.problem.constraints
    front = pareto_front(result.evaluations, c)
    nominal_design = design(p.cfg, plant=p.plant, plant_d=p.plant_d)
    opt = result.optimum
    return {
        "problem": {"free": [f.__dict__ for f in p.free], "objective": p.objective,
                    "band_hz": list(p.band_hz), "loop_delay_s": p.cfg.loop_delay_s,
                    "constraints": c.__dict__,
                    "robust": None if not p.samples else {
                        "samples": len(p.samples), "quantile": p.robust_quantile,
                        "seed": p.robust_seed, "spread": p.spread.__dict__}},
        "nominal": {**result.nominal.to_json(),
                    "attenuation": [a.__dict__ for a in nominal_design.attenuation]},
        "optimum": None if opt is None else {
            **opt.to_json(),
            "attenuation": [a.__dict__ for a in result.checked.attenuation]
            if result.checked else [],
            "max_stable_delay_s": result.checked.max_stable_delay_s if result.checked else None},
        "gain_over_nominal_db": None if opt is None or result.nominal.objective is None
        else opt.objective - result.nominal.objective,  # type: ignore[operator]
        "active_constraints": result.active_constraints(),
        "history": result.history, "elapsed_s": result.elapsed_s,
        "interrupted": result.interrupted, "n_evaluations": len(result.evaluations),
        "rejected_at_full_resolution": result.rejected,
        "pareto_delay_margin": [{"delay_margin_s": e.delay_margin_s,
                                 "objective_db": e.objective, "values": e.values}
                                for e in front],
        "evaluations": [e.to_json() for e in result.evaluations],
    }


def summary(j: dict) -> str:
    """The table: nominal vs optimum, per resonance and for the objective."""
    o, n = j["optimum"], j["nominal"]
    lines = [f"vabh optimize: {j['n_evaluations']} designs in {j['elapsed_s']:.0f} s"
             + (" (interrupted: best so far)" if j["interrupted"] else "")]
    c = j["problem"]["constraints"]
    bounds = Bounds(c["min_gain_margin_db"], c["min_delay_margin_s"])
    lines.append(f"  constraints: stable at {j['problem']['loop_delay_s'] * 1e6:.0f} µs, "
                 f"{bounds.text()}, peak force <= {c['max_force_n']:g} N")
    rb = j["problem"].get("robust")
    if rb:
        lines.append(f"  held over {rb['samples']} plant samples (seed {rb['seed']}) at quantile "
                     f"{rb['quantile']:g}: the params' VABH has "
                     f"{(n.get('robust') or {}).get('unstable', '-')} unstable"
                     + ("" if o is None else f", the optimum {o['robust']['unstable']}"))
    if o is None:
        lines.append("  no candidate met every constraint")
        return "\n".join(lines)
    lines.append(f"  objective ({j['problem']['objective']}, {j['problem']['band_hz'][0]:g}-"
                 f"{j['problem']['band_hz'][1]:g} Hz): nominal {n['objective_db']:.2f} dB, "
                 f"optimum {o['objective_db']:.2f} dB ({j['gain_over_nominal_db']:+.2f} dB)")
    lines.append("  optimum: " + ", ".join(f"{k} = {v:.4g}" for k, v in o["values"].items()))
    lines.append(f"  at the optimum: gain margin {o['gain_margin_db']:.2f} dB, delay margin "
                 f"{o['delay_margin_s'] * 1e6:.0f} µs, peak force {o['peak_force_n']:.3g} N; "
                 f"active: {', '.join(j['active_constraints']) or 'none'}")
    lines += ["  mode  f (Hz)   nominal (dB)  optimum (dB)"]
    lines += [f"  {a['mode']:>4}  {a['frequency_hz']:7.2f}  {a['attenuation_db']:12.2f}  "
              f"{b['attenuation_db']:12.2f}" for a, b in
              zip(n["attenuation"], o["attenuation"], strict=False)]
    return "\n".join(lines)


def write(result: Result, out: Any, params_doc: dict) -> dict:
    """optimum.yaml, optimize.json, optimize.md and the figures in ``out``."""
    from pathlib import Path

    import yaml

    from ..control.loop import closed_loop_response
    from .figures import plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    j = to_json(result)
    (out / "optimize.json").write_text(json.dumps(j, indent=1, default=str))
    (out / "optimize.md").write_text("```\n" + summary(j) + "\n```\n")
    if result.optimum is not None:
        (out / "optimum.yaml").write_text(
            "# vabh optimize: the params file with the optimum VABH (vabh design, vabh bench\n"
            "# and the nodes take it as is)\n"
            + yaml.safe_dump(optimum_params(params_doc, result.optimum.values), sort_keys=False))
    p = result.problem
    f = np.geomspace(max(1.0, p.band_hz[0] / 2), p.band_hz[1] * 1.2, 3000)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(f, np.abs(p.plant_d.freqresp(f)), "k", lw=1, label="plant")
    q_nom = synthesize(p.cfg)
    ax.semilogy(f, np.abs(closed_loop_response(p.plant_d, q_nom, p.delay, f)), lw=0.9,
                label="nominal VABH")
    if result.checked is not None:
        ax.semilogy(f, np.abs(closed_loop_response(p.plant_d, result.checked.controller,
                                                   p.delay, f)), lw=0.9, label="optimum")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|a / f| (m/s² / N)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "frf.png", dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    pts = [e for e in result.evaluations if e.stable and e.objective is not None
           and e.delay_margin_s is not None and set(e.violations) <= {"delay_margin"}]
    ax.plot(np.array([e.delay_margin_s for e in pts], float) * 1e6,
            np.array([e.objective for e in pts], float), ".",
            color="0.7", ms=3, label="candidates (other constraints met)")
    front = pareto_front(result.evaluations, p.constraints)
    ax.plot(np.array([e.delay_margin_s for e in front], float) * 1e6,
            np.array([e.objective for e in front], float), "o-",
            color="C3", ms=3, label="Pareto front")
    ax.axvline(p.constraints.min_delay_margin_s * 1e6, ls="--", color="k", lw=0.8,
               label="delay margin constraint")
    if result.nominal.delay_margin_s is not None:
        ax.plot([result.nominal.delay_margin_s * 1e6], [float(result.nominal.objective or 0)], "s",
                color="C0", label="nominal")
    ax.set_xscale("log")
    ax.set_xlabel("delay margin (µs)")
    ax.set_ylabel(f"objective: {p.objective} (dB)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "tradeoff.png", dpi=120)
    plt.close(fig)
    return j
