"""The paper's structures: uniform beam, tapered wedge, their assemblies and the
experimental plant (Sections 3.1 and 4.2).

A structure is assembled from *parts* (frame chains with their own boundary
conditions and their own modal damping, :mod:`vabh_core.model.damping`), DOFs shared
between parts, DOFs held to ground, lumped masses, springs and extra DOFs.
The result is a :class:`Model`: sparse M and K over its free DOFs and the
damping as the sum of the parts' low-rank factors.

The VABH of Section 3.2 is itself a mechanical assembly: the wedge shares only
the vertical DOF v_B with the beam while its u_B and φ_B stay at zero, which is
exactly "only v̈_B measured and only the vertical force applied". That lets the
same FRF and eigen machinery serve no ABH, full ABH and VABH.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..params import AbhParams, BeamParams, Config, LayerParams
from .damping import DampingMatch, ModalDamping, match_identified, modal_damping
from .fem import DOFS_PER_NODE, PHI, FrameModel, Layer, Section, U, V, abh_thickness, frame
from .fem import uniform_thickness as _uniform
from .modes import normal_modes

Array = np.ndarray


def layer_of(lp: LayerParams) -> Layer | None:
    """The damping layer, or None when it has no thickness."""
    return Layer(lp.thickness_m, lp.youngs_modulus_pa, lp.density_kg_m3) if lp.thickness_m else None


@dataclass(frozen=True)
class Part:
    """A frame chain with its own supports and its own modal damping."""

    name: str
    frame: FrameModel
    fixed: Array
    damping: ModalDamping

    @property
    def free(self) -> Array:
        return np.setdiff1d(np.arange(self.frame.n_dofs), self.fixed)

    def rigid_modes(self) -> Array:
        """The part's rigid motions on its free DOFs (none once it is supported)."""
        return supported_rigid_modes(self.frame, self.fixed)


def supported_rigid_modes(fm: FrameModel, fixed: Array) -> Array:
    """The rigid motions of ``fm`` that its supports ``fixed`` leave free, on its free DOFs."""
    R = fm.rigid_modes()
    free = np.setdiff1d(np.arange(fm.n_dofs), fixed)
    still = np.all(R[fixed] == 0.0, axis=0)
    return R[np.ix_(free, np.flatnonzero(still))]


def make_part(
    name: str, fm: FrameModel, *, fixed: Array, xi: float, xi_layer: float, f_max_hz: float
) -> Part:
    """Wrap a frame with its supports and build its damping on its free DOFs."""
    fixed = np.asarray(fixed, dtype=int)
    free = np.setdiff1d(np.arange(fm.n_dofs), fixed)
    sub = np.ix_(free, free)
    D = modal_damping(fm.M[sub], fm.K[sub], xi=xi, f_max_hz=f_max_hz,
                      K_layer=fm.K_layer[sub], xi_layer=xi_layer,
                      rigid=supported_rigid_modes(fm, fixed))
    U_full = np.zeros((fm.n_dofs, D.U.shape[1]))
    U_full[free] = D.U
    return Part(name, fm, fixed, ModalDamping(U_full, D.d, D.omega, D.xi))


def node_dofs(node: int | Array, kind: int) -> Array:
    return np.asarray(node) * DOFS_PER_NODE + kind


def axial_dofs(n_nodes: int) -> Array:
    return node_dofs(np.arange(n_nodes), U)


def beam_part(
    beam: BeamParams, layer: LayerParams | None, *, f_max_hz: float, length_m: float | None = None,
    n_elements: int | None = None, axial: bool = True,
) -> Part:
    """Uniform beam clamped at x = 0, free at its tip."""
    L = beam.length_m if length_m is None else length_m
    n_el = beam.n_elements if n_elements is None else n_elements
    x = np.linspace(0.0, L, n_el + 1)
    ly = layer_of(layer) if layer is not None else None
    sec = Section(beam.youngs_modulus_pa, beam.density_kg_m3, beam.width_m,
                  _uniform(beam.thickness_m), ly)
    fm = frame(x, sec)
    fixed = np.arange(DOFS_PER_NODE)
    if not axial:
        fixed = np.union1d(fixed, axial_dofs(len(x)))
    return make_part("beam", fm, fixed=fixed, xi=beam.damping_ratio,
                     xi_layer=layer.damping_ratio if layer else 0.0, f_max_hz=f_max_hz)


def wedge_frame(beam: BeamParams, abh: AbhParams, layer: LayerParams | None) -> FrameModel:
    """The tapered wedge on [L, L + L_ABH - x0] (paper eq. 1), free-free."""
    L = beam.length_m
    x = np.linspace(L, L + abh.length_m - abh.x0_m, abh.n_elements + 1)
    sec = Section(abh.youngs_modulus_pa, abh.density_kg_m3, beam.width_m,
                  abh_thickness(beam.thickness_m, L, abh.length_m, abh.exponent),
                  layer_of(layer) if layer is not None else None)
    n_gauss = max(6, int(np.ceil((3 * abh.exponent + 3) / 2)) + 1)
    return frame(x, sec, n_gauss=n_gauss)


def wedge_part(
    beam: BeamParams, abh: AbhParams, layer: LayerParams | None, *, f_max_hz: float,
    axial: bool = True,
) -> Part:
    """The free wedge with its own modal damping (free-free modes)."""
    fm = wedge_frame(beam, abh, layer)
    fixed = axial_dofs(len(fm.x_nodes)) if not axial else np.zeros(0, int)
    return make_part("wedge", fm, fixed=fixed, xi=abh.damping_ratio,
                     xi_layer=layer.damping_ratio if layer else 0.0, f_max_hz=f_max_hz)


def wedge_mass(beam: BeamParams, abh: AbhParams) -> float:
    """Analytic mass of the wedge: ∫ ρ b h(x) dx over its length (no layer)."""
    r = abh.x0_m / abh.length_m
    return (abh.density_kg_m3 * beam.width_m * beam.thickness_m * abh.length_m
            * (1 - r ** (abh.exponent + 1)) / (abh.exponent + 1))


@dataclass(frozen=True)
class Model:
    """An assembled, damped second-order system over its free DOFs.

    ``M q̈ + C q̇ + K q = f`` with ``C = U diag(d) U^T``. ``dofs`` names DOFs of
    interest; ``v_dofs``/``x_v``/``region`` list the vertical DOF of every
    node with its abscissa and the part it belongs to (for Γ and |R|).
    """

    M: sp.csr_matrix
    K: sp.csr_matrix
    U: Array
    d: Array
    dofs: dict[str, int]
    v_dofs: Array = field(default_factory=lambda: np.zeros(0, int))
    x_v: Array = field(default_factory=lambda: np.zeros(0))
    region: Array = field(default_factory=lambda: np.zeros(0, int))

    @property
    def n(self) -> int:
        return self.M.shape[0]

    def C(self) -> Array:
        """Dense damping matrix."""
        return (self.U * self.d) @ self.U.T


def assemble(
    parts: list[Part], *, links: Sequence[tuple[tuple[int, int], tuple[int, int]]] = (),
    grounded: Sequence[tuple[int, int]] = (),
) -> tuple[Model, list[Array]]:
    """Assemble parts into a Model.

    Parameters
    ----------
    parts : list of Part
    links : list of ((part, local_dof), (part, local_dof))
        DOFs that are one and the same (the later one takes the earlier's index).
    grounded : list of (part, local_dof)
        DOFs held at zero in the assembly besides each part's own ``fixed``.

    Returns
    -------
    model : Model (no named DOFs yet)
    maps : list of arrays, the global index of each part's local DOF (-1 if held).
    """
    maps: list[Array] = []
    alias = {tuple(b): tuple(a) for a, b in links}
    ground = {tuple(g) for g in grounded}
    n = 0
    for pi, part in enumerate(parts):
        m = np.full(part.frame.n_dofs, -1, dtype=int)
        fixed = set(part.fixed.tolist())
        for ld in range(part.frame.n_dofs):
            if ld in fixed or (pi, ld) in ground:
                continue
            if (pi, ld) in alias:
                pj, lj = alias[(pi, ld)]
                m[ld] = maps[pj][lj]
            else:
                m[ld] = n
                n += 1
        maps.append(m)
    M = sp.csr_matrix((n, n))
    K = sp.csr_matrix((n, n))
    Us, ds = [], []
    for part, m in zip(parts, maps, strict=True):
        keep = np.flatnonzero(m >= 0)
        P = sp.csr_matrix((np.ones(len(keep)), (m[keep], keep)), shape=(n, part.frame.n_dofs))
        M = M + P @ part.frame.M @ P.T
        K = K + P @ part.frame.K @ P.T
        Us.append(P @ part.damping.U)
        ds.append(part.damping.d)
    model = Model(M.tocsr(), K.tocsr(), np.hstack(Us), np.concatenate(ds), {})
    return model, maps


def _v_layout(parts: list[Part], maps: list[Array]) -> tuple[Array, Array, Array]:
    dofs: list[int] = []
    xs: list[float] = []
    reg: list[float] = []
    for pi, (part, m) in enumerate(zip(parts, maps, strict=True)):
        nodes = np.arange(len(part.frame.x_nodes))
        g = m[node_dofs(nodes, V)]
        seen = set(dofs)
        for gi, x in zip(g, part.frame.x_nodes, strict=True):
            if gi >= 0 and gi not in seen:
                dofs.append(gi)
                xs.append(x)
                reg.append(pi)
    return np.array(dofs), np.array(xs), np.array(reg)


def _finish(parts: list[Part], maps: list[Array], model: Model,
            dofs: dict[str, int]) -> Model:
    v, x, r = _v_layout(parts, maps)
    return Model(model.M, model.K, model.U, model.d, dofs, v, x, r)


def no_abh(cfg: Config, *, length_m: float | None = None, layer: bool = True) -> Model:
    """Uniform cantilever with the damping layer on it (paper's "no ABH")."""
    L = cfg.beam.length_m if length_m is None else length_m
    n_el = max(2, round(cfg.beam.n_elements * L / cfg.beam.length_m))
    part = beam_part(cfg.beam, cfg.layer if layer else None, f_max_hz=cfg.damping_f_max_hz,
                     length_m=L, n_elements=n_el)
    model, maps = assemble([part])
    tip = int(maps[0][node_dofs(round(n_el * cfg.beam.length_m / L), V)])
    return _finish([part], maps, model, {"tip": tip, "end": int(maps[0][node_dofs(n_el, V)])})


def beam_with_abh(
    cfg: Config, abh: AbhParams, *, layer: bool = True, vabh: bool = False
) -> Model:
    """Host beam + wedge (layer on the wedge). ``vabh=True``: SISO truncated coupling.

    With ``vabh`` the wedge shares only v_B with the beam; its u_B and φ_B are
    held at zero (Section 3.2).
    """
    beam = beam_part(cfg.beam, None, f_max_hz=cfg.damping_f_max_hz)
    wedge = wedge_part(cfg.beam, abh, cfg.layer if layer else None, f_max_hz=cfg.damping_f_max_hz)
    tip = cfg.beam.n_elements
    kinds = (V,) if vabh else (U, V, PHI)
    links = [((0, int(node_dofs(tip, k))), (1, int(node_dofs(0, k)))) for k in kinds]
    grounded = [(1, int(node_dofs(0, k))) for k in (U, PHI)] if vabh else []
    parts = [beam, wedge]
    model, maps = assemble(parts, links=links, grounded=grounded)
    return _finish(parts, maps, model, {"tip": int(maps[0][node_dofs(tip, V)])})


# ----------------------------------------------------------------------------- plant
@dataclass(frozen=True)
class PlantModal:
    """Collocated SISO plant (shaker force → shaker acceleration) in modal form.

    q̈_k + 2 ξ_k ω_k q̇_k + ω_k² q_k = b_k f,  a = Σ_k b_k q̈_k,
    with ``b_k`` the mode shape at the shaker DOF (mass-normalized modes).
    """

    omega: Array
    xi: Array
    b: Array
    damping: DampingMatch | None = field(default=None, compare=False, repr=False)

    @property
    def frequency_hz(self) -> Array:
        return self.omega / (2 * np.pi)

    def freqresp(self, f_hz: Array) -> Array:
        """Accelerance a/f (m/s²/N) at ``f_hz``."""
        s = 2j * np.pi * np.asarray(f_hz, dtype=float)[:, None]
        w, z = self.omega[None, :], self.xi[None, :]
        return np.sum(self.b**2 * s**2 / (s**2 + 2 * z * w * s + w**2), axis=1)


def experimental_model(cfg: Config) -> Model:
    """Undamped FE model of the experimental setup (Section 4.2, Fig. 13).

    Bending DOFs only: a straight beam with a symmetric section does not couple
    its axial motion to a transverse force, so the axial DOFs are held at zero.
    The impedance head is a lumped mass on v at ``attach_offset_m`` from the
    tip; the shaker coil is an extra DOF tied to ground by k_vg and to the same
    node by the stinger k_vs. The damping is left to :func:`experimental_plant`.
    """
    bp, pp = cfg.beam, cfg.plant
    n_el = bp.n_elements
    x = np.linspace(0.0, bp.length_m, n_el + 1)
    sec = Section(bp.youngs_modulus_pa, bp.density_kg_m3, bp.width_m, _uniform(bp.thickness_m))
    fm = frame(x, sec)
    node = int(np.argmin(np.abs(x - (bp.length_m - pp.attach_offset_m))))
    fixed = np.union1d(np.arange(DOFS_PER_NODE), axial_dofs(len(x)))
    free = np.setdiff1d(np.arange(fm.n_dofs), fixed)
    n = len(free) + 1
    sh = n - 1
    att = int(np.searchsorted(free, node_dofs(node, V)))
    M = sp.lil_matrix((n, n))
    K = sp.lil_matrix((n, n))
    M[: n - 1, : n - 1] = fm.M[np.ix_(free, free)]
    K[: n - 1, : n - 1] = fm.K[np.ix_(free, free)]
    M[att, att] += pp.head_mass_kg
    M[sh, sh] = pp.shaker_mass_kg
    ks = pp.k_stinger_n_m
    K[sh, sh] += pp.k_ground_n_m + ks
    K[att, att] += ks
    K[att, sh] -= ks
    K[sh, att] -= ks
    v_free = np.searchsorted(free, node_dofs(np.arange(1, len(x)), V))
    return Model(M.tocsr(), K.tocsr(), np.zeros((n, 0)), np.zeros(0),
                 {"shaker": sh, "attach": att, "tip": int(v_free[-1])},
                 v_free, x[1:], np.zeros(len(v_free), int))


def experimental_plant(cfg: Config) -> PlantModal:
    """The plant of ``cfg``: its modal model as given (``plant.model: modal``, an identified
    rig: ``b_k = sqrt(A_k)``), or the FE model's (below).

    Modal SISO plant with the identified damping (Section 4.2, Table 2).

    Each FE mode takes the ratio of the identified mode nearest in frequency,
    within ``plant.damping_match_tolerance`` (:func:`~vabh_core.model.damping.match_identified`);
    the others get ``plant.modal_damping_rest``. The experimental modes 3, 6, 8
    and 10 (stinger coupling, torsion) have no counterpart in this bending
    model and no identified ratio. Modes above ``plant.f_max_hz`` are dropped.
    """
    p = cfg.plant
    if p.model == "modal":
        return PlantModal(2 * np.pi * np.array(p.modal_frequencies_hz),
                          np.array(p.modal_damping_ratios),
                          np.sqrt(np.array(p.modal_constants_per_kg)))
    key = repr((cfg.beam, p))  # all it depends on (frozen dataclasses)
    plant = _PLANTS.get(key)
    if plant is None:
        m = experimental_model(cfg)
        omega, Phi = normal_modes(m.M, m.K, f_max_hz=cfg.plant.f_max_hz)
        match = plant_damping(cfg, omega / (2 * np.pi))
        plant = PlantModal(omega, match.xi, Phi[m.dofs["shaker"]], match)
        for a in (plant.omega, plant.xi, plant.b):
            a.setflags(write=False)  # shared by every caller of the same rig
        if len(_PLANTS) >= _PLANTS_KEPT:
            _PLANTS.pop(next(iter(_PLANTS)))
        _PLANTS[key] = plant
    return plant


# The FE plant of the last rigs asked for: a study, the paper or an optimization asks for
# the same rig's plant once per case, and its eigensolution is most of a case's time.
_PLANTS: dict[str, PlantModal] = {}
_PLANTS_KEPT = 16


def plant_damping(cfg: Config, f_model_hz: Array) -> DampingMatch:
    """The identified damping of ``cfg`` matched to model modes at ``f_model_hz``."""
    p = cfg.plant
    return match_identified(f_model_hz, p.identified_frequencies_hz, p.identified_damping,
                            rel_tol=p.damping_match_tolerance, xi_rest=p.modal_damping_rest)
