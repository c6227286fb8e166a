"""Independent 1-D reference for the 2-D shear channel (``MODEL.md`` 6.2, thesis chapter 3).

The scene: grains between two walls, y = 0 moving at ``V_bottom`` (+1) and y = H
moving at ``V_top`` (-1), no slip; the walls press with the normal stress
``e2·T e2 = -P_wall``; no gravity; bulk density ρ. Nothing depends on x, so the
exact equations are one-dimensional. With ``v = v1(y, t) e1`` (mass balance
div v = 0 holds identically) and ``L = grad v = (∂v1/∂y) e1⊗e2``:

* y-momentum, ``ρ ∂v2/∂t = ∂T22/∂y = 0``: T22 is uniform and equal to its wall
  value, so at every point the pressure p solves the algebraic equation::

      -p + τ22(p; L, A) = -P_wall                                   (1)

  (the thesis's eq. 3.30 integrated from the wall, with its boundary condition
  3.40 read with the sign of ``MODEL.md``). With τ = p μ(I(p)) S(L, A) and S
  independent of p (:mod:`granular_fem.stress`), (1) is
  ``p (1 - μ(I(p)) S22) = P_wall``: linear in p for constant μ, a vectorised
  scalar Newton iteration otherwise (:func:`wall_pressure`, which is
  :func:`granular_fem.confinement.confining_pressure`).
* x-momentum::

      ρ ∂v1/∂t = ∂T12/∂y,    T12 = τ12(L, A, p)                      (2)

* fabric, pointwise (no advection: v·grad A = v1 ∂A/∂x = 0)::

      ∂A/∂t = W A - A W + λ (D A + A D - 2 (A:D) A) - ψ |D| (A - 1/2)   (3)

  (thesis 2.9/3.32), or the right-hand side of any other fabric model
  (:class:`granular_fem.fabric.FabricModel`, ``rhs``; it must keep tr A = 1,
  since A22 = 1 - A11 is not integrated).

In simple shear the law gives ``S22 = c φ ν w (A22 - 1/2)`` (the η-term has no
22 component there) and ``S12 = c φ [n (1 + η (A11 + A22)) + ν w A12]`` with
``n = (γ̇/2)/|D|_δ``; the code does not use these closed forms, it calls
:func:`granular_fem.stress.deviatoric_stress` on the (N, 2, 2) batch.

Discretisation (method of lines). N equal cells of width h = H/N; the
velocity lives at the nodes ``y_i = i h`` (the two wall nodes carry the
prescribed wall velocities), and L, A, p and the stress at the cell centres
``y_{j+1/2}``. This staggered finite-volume layout is the natural one for (2):

* ``L_j = (v_{j+1} - v_j)/h`` is a compact second-order gradient; (1) and (3)
  are solved exactly at the centres, where L, A and p are co-located;
* the node balance ``ρ h dv_i/dt = T12_{i+1/2} - T12_{i-1/2}`` is conservative
  (the total momentum changes only by the wall tractions) and its diffusion
  stencil is compact (no odd-even decoupling, unlike central differences of
  collocated nodal values, which is what the thesis's scheme does;
  :mod:`granular_fem.verification.thesis_fd`);
* the wall shear stress is the stress of the wall cell: the half control
  volume at a wall gives ``T12(wall) = T12_{1/2} - (h/2) ρ ∂v/∂t(wall) + O(h²)``
  and the wall velocity is constant, so this is second-order accurate.

The semi-discrete system (N - 1 velocities and 2 N fabric components; A22 =
1 - A11, so tr A = 1 holds exactly) is stored interleaved,
``[A11_0, A12_0, v_1, A11_1, A12_1, v_2, ...]``, so that its Jacobian is a band
of half-width 3 (each node couples to its two cells and its neighbouring nodes,
each cell to its two nodes). It is integrated by ``scipy.integrate.solve_ivp``
at tight tolerances with a stiff method and a structured finite-difference
Jacobian: LSODA (default: it switches between Adams and BDF by itself and uses
the banded Jacobian), or Radau / BDF with a sparse Jacobian built from 7 grouped
evaluations on the exact pattern (Curtis-Powell-Reid colouring) and sparse LU.
The stiffness is real: at rest the regularised law is a viscous fluid of
viscosity ~ c p μ φ (1 + η)/(2δ), and a μ(I) law adds the rate diffusion
κ = ∂T12/∂γ̇ whose grid eigenvalues grow like 4κ/(ρh²).

Starts, reversal and walls: :class:`granular_fem.channel_setup.ChannelSetup`. What
these equations do in the degenerate and the ill-posed cases (measured with this
module): ``docs/validation.md``, "What the 1-D channel equations do".

No dolfinx: this module is the mesh-free reference the FE solver is checked against.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy import sparse
from scipy.integrate import solve_ivp

from .channel_setup import REVERSAL_MODES, STARTS, ChannelSetup, thesis_channel_law
from .confinement import confining_pressure as wall_pressure
from .confinement import unit_friction_law
from .fabric import FabricModel
from .friction import ConstantFriction
from .options import check_choice, choices
from .parameters import THESIS_ETA, THESIS_MU_S, THESIS_PHI, channel_parameters
from .stress import (
    StressLaw,
    deviatoric_stress,
    dissipation_density,
    inertial_number_of,
)
from .validate import fabric as fabric_tensor
from .validate import instance_of, integer, positive

__all__ = [
    "STARTS",
    "REVERSAL_MODES",
    "INTEGRATORS",
    "THESIS_PHI",
    "THESIS_ETA",
    "THESIS_MU_S",
    "channel_parameters",
    "Integrator",
    "ChannelConfig",
    "ChannelResult",
    "ChannelBreakdownError",
    "thesis_channel_law",
    "wall_pressure",
    "channel_stress",
    "run_channel",
    "band_width",
]

Integrator = Literal["LSODA", "Radau", "BDF"]
INTEGRATORS = choices(Integrator)


# ---------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ChannelConfig(ChannelSetup):
    """Settings of one 1-D channel run (``MODEL.md`` 6.2). Units: any consistent set.

    The walls, confinement, density, start and reversal are the keyword-only fields
    of :class:`~granular_fem.channel_setup.ChannelSetup` (``height``, ``v_bottom``,
    ``v_top``, ``p_wall``, ``rho``, ``start``, ``t_reversal``, ``reversal_mode``
    (default ``"walls"``), ``perturbation``).

    Attributes:
        law: the stress law (:class:`~granular_fem.stress.StressLaw`).
        fabric: the fabric model (:class:`~granular_fem.fabric.FabricModel`), e.g.
            ``shape.fabric_model()`` for Nadler's equation with the shape's λ, ψ.
        t_end: final time, > 0 (strain = |V_top - V_bottom| t/H).
        n_cells: number of cells N, ≥ 2 (velocity at N + 1 nodes, fabric at N centres).
        A0: initial fabric, a (2, 2) array with tr = 1 (default: isotropic 1/2).
        n_output: number of equally spaced output times in [0, t_end] (≥ 2); the
            reversal time is added.
        method: stiff integrator: ``"LSODA"`` (default; switches between Adams and
            BDF by itself, banded finite-difference Jacobian), ``"Radau"`` or ``"BDF"``
            (sparse finite-difference Jacobian on the exact pattern).
        rtol: relative tolerance of the integrator (> 0).
        atol: absolute tolerance (> 0).
        max_step: largest step of the integrator (> 0, default inf).
    """

    law: StressLaw
    fabric: FabricModel
    t_end: float
    n_cells: int = 200
    A0: np.ndarray | None = field(default=None, compare=False)
    n_output: int = 301
    method: Integrator = "LSODA"
    rtol: float = 1e-8
    atol: float = 1e-10
    max_step: float = math.inf

    def __post_init__(self) -> None:
        owner = "ChannelConfig"
        instance_of(owner, "law", self.law, StressLaw)
        instance_of(owner, "fabric", self.fabric, FabricModel, "e.g. GrainShape(r_g).fabric_model()")
        for name in ("t_end", "rtol", "atol"):
            object.__setattr__(self, name, positive(owner, name, getattr(self, name)))
        object.__setattr__(self, "max_step", positive(owner, "max_step", self.max_step, allow_inf=True))
        for name in ("n_cells", "n_output"):
            object.__setattr__(self, name, integer(owner, name, getattr(self, name), 2))
        self._check_setup(owner, self.t_end)
        check_choice(owner, "method", self.method, Integrator)
        if self.A0 is not None:
            A0 = fabric_tensor(owner, np.array(self.A0, dtype=float), 2, tol=1e-12)
            if A0.shape != (2, 2):
                raise ValueError(f"{owner}: A0 must be a (2, 2) array, got shape {A0.shape}")
            A0.setflags(write=False)
            object.__setattr__(self, "A0", A0)

    @property
    def h(self) -> float:
        """Cell width H/N."""
        return self.height / self.n_cells


class ChannelBreakdownError(RuntimeError):
    """The channel equations have no solution somewhere (no confined pressure), or the integrator failed."""


# ---------------------------------------------------------------------------
# Pointwise constitutive solve
# ---------------------------------------------------------------------------


def channel_stress(
    law: StressLaw, L: np.ndarray, A: np.ndarray | None, p_wall: float, p0: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Pressure and shear stress of a batch of points confined at -T22 = P_wall.

    Args:
        law: the stress law.
        L: (n, 2, 2) velocity gradients.
        A: (n, 2, 2) fabrics (or None for a fabric-free law).
        p_wall: P_wall > 0.
        p0: Newton initial guess for p (non-constant μ only).

    Returns:
        (p, T12), each of shape (n,); T12 = p μ(I(p)) S12 = τ12(L, A, p).
    """
    S = deviatoric_stress(unit_friction_law(law), L, A, 1.0)
    p = wall_pressure(law, L, A, p_wall, S=S, p0=p0)
    mu = law.friction.mu(inertial_number_of(law, L, p))
    return p, p * mu * S[..., 0, 1]


# ---------------------------------------------------------------------------
# The semi-discrete system
# ---------------------------------------------------------------------------


class _Semidiscrete:
    """Method-of-lines right-hand side on the interleaved state (banded Jacobian, bandwidth 3).

    ``y = [A11_0, A12_0, v_1, A11_1, A12_1, v_2, ..., v_{N-1}, A11_{N-1}, A12_{N-1}]``:
    cell j holds entries 3j and 3j + 1, interior node i the entry 3i - 1.
    """

    BAND = 3  # lower = upper bandwidth of the Jacobian in this ordering

    def __init__(self, cfg: ChannelConfig) -> None:
        self.cfg = cfg
        self.N = cfg.n_cells
        self.h = cfg.h
        self.law = cfg.law
        self.unit_law = unit_friction_law(cfg.law)
        self.fabric = cfg.fabric
        self.constant_mu = isinstance(cfg.law.friction, ConstantFriction)
        self.p_guess = np.full(self.N, cfg.p_wall)
        self.walls = (cfg.v_bottom, cfg.v_top)
        self.size = 3 * self.N - 1
        self._pattern: tuple[np.ndarray, np.ndarray] | None = None
        self.nfev = 0

    def pack(self, v_inner: np.ndarray, a11: np.ndarray, a12: np.ndarray) -> np.ndarray:
        y = np.empty(self.size)
        y[0::3], y[1::3], y[2::3] = a11, a12, v_inner
        return y

    def fields(
        self, y: np.ndarray, walls: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Node velocities (walls included), gradients and fabrics at the centres of states y (..., size).

        ``walls``: the wall velocities, (..., 2) (default: the current ones).
        """
        walls = np.asarray(self.walls if walls is None else walls)
        lead = y.shape[:-1]
        v = np.empty(lead + (self.N + 1,))
        v[..., 0], v[..., -1] = walls[..., 0], walls[..., 1]
        v[..., 1:-1] = y[..., 2::3]
        L = np.zeros(lead + (self.N, 2, 2))
        L[..., 0, 1] = np.diff(v, axis=-1) / self.h
        A = np.empty(lead + (self.N, 2, 2))
        A[..., 0, 0] = y[..., 0::3]
        A[..., 1, 1] = 1.0 - y[..., 0::3]
        A[..., 0, 1] = A[..., 1, 0] = y[..., 1::3]
        return v, L, A

    def stress(self, L: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        S = deviatoric_stress(self.unit_law, L, A, 1.0)
        p = wall_pressure(self.law, L, A, self.cfg.p_wall, S=S, p0=None if self.constant_mu else self.p_guess)
        if not self.constant_mu:
            self.p_guess = p
        mu = self.law.friction.mu(inertial_number_of(self.law, L, p))
        return p, p * mu * S[:, 0, 1]

    def __call__(self, t: float, y: np.ndarray) -> np.ndarray:
        self.nfev += 1
        _, L, A = self.fields(y)
        try:
            _, T12 = self.stress(L, A)
        except ValueError as err:
            raise ChannelBreakdownError(f"run_channel: at t = {t:.6g}: {err}") from err
        dA = self.fabric.rhs(A, L)
        out = np.empty(self.size)
        out[0::3] = dA[:, 0, 0]
        out[1::3] = dA[:, 0, 1]
        out[2::3] = np.diff(T12) / (self.cfg.rho * self.h)
        return out

    def jacobian(self, t: float, y: np.ndarray) -> sparse.csc_matrix:
        """Finite-difference Jacobian on the band, by 2·BAND + 1 grouped evaluations.

        Columns k ≡ c (mod 7) never share a row of the band, so one evaluation
        per colour gives them all (Curtis, Powell & Reid 1974). Forward
        differences with the step 1e-8 max(|y_k|, 1e-3).
        """
        if self._pattern is None:
            P = self.sparsity().tocoo()
            self._pattern = (P.row, P.col)
        rows, cols = self._pattern
        f0 = self(t, y)
        step = 1e-8 * np.maximum(np.abs(y), 1e-3)
        width = 2 * self.BAND + 1
        vals = np.empty(rows.size)
        for c in range(width):
            yk = y.copy()
            yk[c::width] += step[c::width]
            df = self(t, yk) - f0
            sel = cols % width == c
            vals[sel] = df[rows[sel]] / step[cols[sel]]
        return sparse.csc_matrix((vals, (rows, cols)), shape=(self.size, self.size))

    def sparsity(self) -> sparse.csr_matrix:
        """Jacobian pattern: node i ↔ nodes i±1 and cells i-1, i; cell j ↔ nodes j, j+1 and itself."""
        N = self.N
        rows, cols = [], []

        def cell(j: int) -> list[int]:
            return [3 * j, 3 * j + 1]

        def node(i: int) -> list[int]:  # interior node entry, none for a wall
            return [3 * i - 1] if 1 <= i <= N - 1 else []

        for i in range(1, N):
            for c in node(i - 1) + node(i) + node(i + 1) + cell(i - 1) + cell(i):
                rows.append(3 * i - 1)
                cols.append(c)
        for j in range(N):
            for r in cell(j):
                for c in node(j) + node(j + 1) + cell(j):
                    rows.append(r)
                    cols.append(c)
        return sparse.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(self.size, self.size))


# ---------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ChannelResult:
    """Output of :func:`run_channel` at the output times.

    Attributes:
        config: the run's configuration.
        t: (nt,) output times.
        strain: (nt,) accumulated strain ∫ |V_top - V_bottom|/H dt.
        y_nodes: (N + 1,) node positions (velocity).
        y_cells: (N,) cell-centre positions (L, A, p, stress).
        v: (nt, N + 1) velocity v1 at the nodes (walls included).
        A: (nt, N, 2, 2) fabric at the cell centres.
        p: (nt, N) pressure at the cell centres.
        T12: (nt, N) shear stress at the cell centres.
        T12_bottom: (nt,) wall shear stress at y = 0 (T12 of the wall cell, second order).
        T12_top: (nt,) wall shear stress at y = H.
        T12_wall: (nt,) their mean.
        dissipation_min: (nt,) smallest dissipation density T:D over the cells.
        nfev: right-hand-side evaluations, those of the finite-difference Jacobians included.
        njev: Jacobian evaluations.
        nlu: LU factorisations.
        wall_time: seconds spent in the integrator.
    """

    config: ChannelConfig
    t: np.ndarray
    strain: np.ndarray
    y_nodes: np.ndarray
    y_cells: np.ndarray
    v: np.ndarray
    A: np.ndarray
    p: np.ndarray
    T12: np.ndarray
    T12_bottom: np.ndarray
    T12_top: np.ndarray
    T12_wall: np.ndarray
    dissipation_min: np.ndarray
    nfev: int
    njev: int
    nlu: int
    wall_time: float

    @property
    def gamma_dot(self) -> np.ndarray:
        """(nt, N) shear rate ∂v1/∂y at the cell centres."""
        return np.diff(self.v, axis=1) / self.config.h

    @property
    def wall_stress_ratio(self) -> np.ndarray:
        """(nt,) |T12_wall|/P_wall, the thesis's normalised wall shear stress (figure 3.5)."""
        return np.abs(self.T12_wall) / self.config.p_wall

    @property
    def fabric_spread(self) -> np.ndarray:
        """(nt,) max over cells and components of |A - mean_cells A|: 0 for homogeneous flow."""
        return np.abs(self.A - self.A.mean(axis=1, keepdims=True)).max(axis=(1, 2, 3))

    def minimum_wall_stress(self, t_max: float | None = None) -> tuple[float, float]:
        """Smallest |T12_wall|/P_wall up to t_max (default: the reversal, else t_end), and its strain.

        The value is refined by a parabola through the three output points around the
        discrete minimum.
        """
        if t_max is None:
            t_max = self.config.t_reversal if self.config.t_reversal is not None else self.config.t_end
        keep = self.t <= t_max + 1e-12
        r, s = self.wall_stress_ratio[keep], self.strain[keep]
        k = int(np.argmin(r))
        if 0 < k < r.size - 1:
            x, f = s[k - 1 : k + 2], r[k - 1 : k + 2]
            den = (x[0] - x[1]) * (x[0] - x[2]) * (x[1] - x[2])
            a = (x[2] * (f[1] - f[0]) + x[1] * (f[0] - f[2]) + x[0] * (f[2] - f[1])) / den
            b = (x[2] ** 2 * (f[0] - f[1]) + x[1] ** 2 * (f[2] - f[0]) + x[0] ** 2 * (f[1] - f[2])) / den
            if a > 0:
                xm = -b / (2 * a)
                c = f[1] - a * x[1] ** 2 - b * x[1]
                return float(a * xm * xm + b * xm + c), float(xm)
        return float(r[k]), float(s[k])


def band_width(result: ChannelResult, index: int = -1, threshold: float = 0.1) -> float:
    """Total thickness of the sheared region: the cells with |γ̇| ≥ threshold · max |γ̇|.

    H for a homogeneous (linear) profile; about 2h when the shear is localised in
    the two wall cells.

    Args:
        result: a channel result.
        index: output index.
        threshold: fraction of the largest shear rate, in (0, 1).

    Returns:
        The thickness (same unit as H).
    """
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"band_width: threshold = {threshold!r} must lie in (0, 1)")
    g = np.abs(result.gamma_dot[index])
    return float(result.config.h * np.count_nonzero(g >= threshold * g.max()))


# ---------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------


def _initial_state(cfg: ChannelConfig, model: _Semidiscrete, y_nodes: np.ndarray) -> np.ndarray:
    N = cfg.n_cells
    A0 = np.eye(2) / 2 if cfg.A0 is None else cfg.A0
    return model.pack(cfg.initial_velocity(y_nodes)[1:-1], np.full(N, A0[0, 0]), np.full(N, A0[0, 1]))


def run_channel(cfg: ChannelConfig) -> ChannelResult:
    """Integrate the 1-D channel equations (module docstring) from t = 0 to t_end.

    Args:
        cfg: the run's configuration.

    Returns:
        The fields and the wall stress at the output times.

    Raises:
        ChannelBreakdownError: the integrator failed (its message is included), or
            the confined pressure does not exist somewhere (e.g. the thesis's "rate"
            weight at shear rates above the critical one, docs/validation.md).
    """
    N = cfg.n_cells
    y_nodes = np.linspace(0.0, cfg.height, N + 1)
    y_cells = 0.5 * (y_nodes[1:] + y_nodes[:-1])
    model = _Semidiscrete(cfg)
    jac_kw: dict[str, Any]
    if cfg.method == "LSODA":
        jac_kw = {"lband": model.BAND, "uband": model.BAND}
    else:
        jac_kw = {"jac": model.jacobian}
    t_out = np.linspace(0.0, cfg.t_end, cfg.n_output)
    segments = [(0.0, cfg.t_end)]
    if cfg.t_reversal is not None:
        t_out = np.union1d(t_out, [cfg.t_reversal])
        segments = [(0.0, cfg.t_reversal), (cfg.t_reversal, cfg.t_end)]

    y0 = _initial_state(cfg, model, y_nodes)
    states, times, wall_sets = [], [], []
    stats = {"njev": 0, "nlu": 0}
    clock = time.perf_counter()
    for k, (ta, tb) in enumerate(segments):
        sign = 1.0 if k == 0 else -1.0
        model.walls = (sign * cfg.v_bottom, sign * cfg.v_top)
        if k == 1 and cfg.reversal_mode == "field":
            y0 = y0.copy()
            y0[2::3] *= -1.0
        if k == 0:
            te = t_out[t_out <= tb]
        else:
            te = t_out[t_out > ta]
        sol = solve_ivp(
            model,
            (ta, tb),
            y0,
            method=cfg.method,
            t_eval=te,
            rtol=cfg.rtol,
            atol=cfg.atol,
            max_step=cfg.max_step,
            **jac_kw,
        )
        if sol.status != 0:
            raise ChannelBreakdownError(
                f"run_channel: the integrator failed on [{ta:g}, {tb:g}]: {sol.message}"
            )
        for key in stats:
            stats[key] += int(getattr(sol, key))
        states.append(sol.y.T)
        times.append(sol.t)
        wall_sets.append(np.repeat([model.walls], sol.t.size, axis=0))
        y0 = sol.y[:, -1]
    wall_time = time.perf_counter() - clock

    t = np.concatenate(times)
    nt = t.size
    v, L, A = model.fields(np.concatenate(states), np.concatenate(wall_sets))
    L, Af = L.reshape(nt * N, 2, 2), A.reshape(nt * N, 2, 2)
    p_flat, T12_flat = channel_stress(cfg.law, L, Af, cfg.p_wall)
    p = p_flat.reshape(nt, N)
    T12 = T12_flat.reshape(nt, N)
    dmin = dissipation_density(cfg.law, L, Af, p_flat).reshape(nt, N).min(axis=1)
    strain = cfg.strain(t)
    return ChannelResult(
        config=cfg,
        t=t,
        strain=strain,
        y_nodes=y_nodes,
        y_cells=y_cells,
        v=v,
        A=A,
        p=p,
        T12=T12,
        T12_bottom=T12[:, 0].copy(),
        T12_top=T12[:, -1].copy(),
        T12_wall=0.5 * (T12[:, 0] + T12[:, -1]),
        dissipation_min=dmin,
        nfev=model.nfev,
        njev=stats["njev"],
        nlu=stats["nlu"],
        wall_time=wall_time,
    )
