"""A cylinder towed through a channel of elongated grains: fabric advected around an obstacle (2-D).

The problem, in the frame of the cylinder
-----------------------------------------
In the laboratory a cylinder of radius R is towed at speed U along the
middle of a channel of height H filled with grains at rest under the
pressure P. In the cylinder's frame (the one the mesh
``meshes/obstacle_channel.py`` describes, cylinder at (x_c, H/2)) the grains
enter on the left with the plug velocity v = U e1, the walls slide at U e1
(no slip: they are at rest in the laboratory), the cylinder is at rest (no
slip), and the grains leave on the right, where the traction is the ambient
pressure, T n = -P n::

    "left"      v = (U, 0)                      inflow; the fabric entering: isotropic
    "bottom"    v = (U, 0)                      the walls, at rest in the laboratory
    "top"       v = (U, 0)
    "obstacle"  v = 0                           the cylinder
    "right"     T n = -P n                      outflow at the ambient pressure

    ρ (∂v/∂t + (v·∇)v) = div T,  div v = 0,  T = -p 1 + τ(D, A, p),
    ∂A/∂t + (v·∇)A = W A - A W + λ (D A + A D - 2 (A:D) A) - ψ |D| (A - 1/2).

Why this formulation (and not the first, pressure-driven one)
-------------------------------------------------------------
* Pressure-driven flow past a cylinder between walls at rest needs an
  upstream pressure that grows like exp(2 μ L/H) with the channel length
  (the walls resist by friction along the whole channel); Newton failed at
  the first step. Here the walls move with the grains, so away from the
  cylinder the flow is a rigid plug (D = 0, no wall friction); only the
  cylinder and the walls beside it (where the grains squeeze past faster
  than the walls) resist, so the upstream pressure does not grow with the
  channel length.
* The fabric needs an inflow boundary: DG transport across periodic sides
  is not supported (:mod:`granular_fem.fem.advection`). With an inflow the
  fabric that enters is known physically: the grains ahead of a towed
  cylinder have not been sheared, so it is the isotropic fabric 1/2 of the
  undisturbed packing (the initial fabric as well).
* The plug makes the role of advection plain. Where D = 0 Nadler's source
  vanishes, so the fabric only changes where the grains shear (round the
  cylinder), and what they acquired there is carried downstream unchanged:
  a wake of aligned fabric reaches the outlet, while upstream the fabric
  stays isotropic. Without the transport term the fabric would stay 1/2 in
  the whole downstream plug and the wake would not exist.
* The flow is solved first at steady state with the fabric frozen at 1/2
  (:func:`fresh_law`: at A = 1/2 the anisotropic law is the isotropic μ(I)
  law with friction φ(1 + η) μ(I), solved by :class:`~granular_fem.fem.SteadyFlow`
  with continuation in δ), then marched in time with the fabric advected
  (:class:`~granular_fem.fem.transient.TransientFlow`, ``advect_fabric``)
  until the fabric is steady around the cylinder (a few transit times
  H/U, L/U); the momentum and fabric are coupled at every step.
* A rate-dependent friction (power law μ = μ_s + μ_1 I^α, Nagy et al. 2017's
  α = 0.4) and a small but finite density (quasi-static: ρU²/P = 10⁻²) keep
  the problem well posed and the momentum solve robust; the pressure scale
  is set by the outlet, so P only scales the stresses (the law is nearly
  rate independent), and U only the time.
* Grain parameters: r_g = 0.5 (λ = 0.77, ψ = 0.31) with the thesis's
  alignment η = ν = -0.26 (Table 3.2). The interlocking φ defaults to
  1/(1 + η), so that the fresh (isotropic) material is exactly the μ(I) law
  of spheres and the cylinder's drag is that of an ordinary granular
  material. With the thesis's φ = 4.01/√2 the bulk friction of the fresh
  material is φ(1 + η) μ = 2.1 μ ≈ 1.2, and the steady start does not
  converge (Newton stalls at δ = U/(10 R), measured on the quick mesh): with
  that much friction the frictional (Prandtl-type) stress field round the
  cylinder amplifies the pressure ahead of it and empties it behind even
  more than with μ ≈ 0.5, where the front pressure is already ~40 P and the
  rear one ~0. Pass ``phi`` to try other values.
* The cavity: behind the cylinder the pressure falls to about zero, where
  μ(I) has no strength; the law sees at least ``p_floor`` P there (the
  solver's ``p_min``), so that Newton converges on fine meshes. It acts on
  about 0.1 % of the area (:attr:`ObstacleRun.cavity_fraction`).

What a run gives (:func:`run_obstacle_channel`): the drag on the cylinder
F = -∫ T n ds (n the domain's outward normal, which points into the
cylinder), the fabric's order parameter S = λ₁ - λ₂ and principal direction
averaged over windows upstream, in the wake and at the outlet, their
history, and the fields (XDMF: velocity, pressure, fabric, its eigenvalues
and principal direction, stress, dissipation; a PNG map of the fabric round
the cylinder).
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from .. import _compat as C
from ..fem import NormalStress, SolverOptions, SteadyFlow, Velocity, fields
from ..fem.domain import Domain
from ..fem.steady import SteadyResult
from ..fem.stepping import StepInfo
from ..fem.transient import TimeStepping, TransientError, TransientFlow
from ..friction import FrictionLaw, PowerLawFriction
from ..options import NuWeight
from ..parameters import THESIS_ETA
from ..shape import GrainShape
from ..stress import StressLaw
from ..validate import positive_fields

__all__ = [
    "ObstacleChannel",
    "ObstacleRun",
    "WINDOWS",
    "channel_laws",
    "build_obstacle_channel",
    "ChannelProbes",
    "run_obstacle_channel",
    "fabric_samples",
    "fabric_figure",
]

#: Averaging windows, as x-intervals in units of R measured from the cylinder's centre
#: (full channel height); "inlet" and "outlet" are measured from the channel's ends.
WINDOWS = {"inlet": (0.0, 2.0), "upstream": (-5.0, -2.0), "wake": (2.0, 5.0), "outlet": (-3.0, 0.0)}


@dataclass(frozen=True)
class ObstacleChannel:
    """The towed cylinder's configuration (SI units; the defaults are dimensionless-like).

    Attributes:
        length: channel length L (m).
        height: channel height H (m).
        radius: cylinder radius R (m).
        centre_x: the cylinder's centre x_c (m) (at mid-height).
        U: towing speed (m/s): the inflow and wall velocity in the cylinder's frame.
        P: ambient pressure (Pa), the traction -P n at the outlet.
        r_g: grain shape ratio (λ(r_g), ψ(r_g) of Nadler et al.).
        eta: alignment parameter η (= ν, thesis 3.11).
        phi: interlocking φ (library units); None: 1/(1 + η) (module docstring).
        nu_weight: "unit" or "rate" (MODEL.md 3).
        friction: μ(I); default power law 0.4 + 0.5 I^0.4.
        d_g: grain diameter (m), in I = γ̇ d_g sqrt(ρ_s/p).
        delta: the regularisation rate δ (1/s), a few percent of U/R.
        p_floor: the smallest pressure the law sees, as a fraction of P (the
            solver option ``p_min = p_floor P``): behind the cylinder the
            pressure falls to zero (the grains would open a cavity), where μ(I)
            has no strength; the floor gives the material there a small
            strength c μ φ p_min, so that Newton converges on fine meshes
            (0.001 P does not on h = 0.05). :attr:`ObstacleRun.cavity_fraction`
            reports the area it acts on.
        density: bulk density ρ (kg/m³) in the inertia term.
        h: mesh size (m) away from the cylinder.
        h_obstacle: mesh size on the cylinder (m).
        order: geometry order of the mesh (2: curved cylinder).
    """

    length: float = 2.0
    height: float = 1.0
    radius: float = 0.1
    centre_x: float = 0.6
    U: float = 1.0
    P: float = 1.0
    r_g: float = 0.5
    eta: float = THESIS_ETA
    phi: float | None = None
    nu_weight: NuWeight = "unit"
    friction: FrictionLaw = field(default_factory=lambda: PowerLawFriction(0.4, 0.5, 0.4))
    d_g: float = 0.01
    delta: float = 0.05
    p_floor: float = 0.01
    density: float = 0.01
    h: float = 0.1
    h_obstacle: float = 0.03
    order: int = 2

    def __post_init__(self) -> None:
        GrainShape(self.r_g)  # validates r_g
        positive_fields(
            self,
            (
                "length",
                "height",
                "radius",
                "U",
                "P",
                "d_g",
                "delta",
                "p_floor",
                "density",
                "h",
                "h_obstacle",
            ),
        )
        R, xc = self.radius, self.centre_x
        if not (R < 0.5 * self.height and 5 * R <= xc <= self.length - 5 * R):
            raise ValueError(
                f"ObstacleChannel: the cylinder (centre x = {xc}, radius {R}) needs 5 radii of channel "
                f"on either side (0 <= x <= {self.length}) and R < H/2 = {0.5 * self.height}, for the "
                "averaging windows; lengthen the channel or move the cylinder"
            )
        if not -0.5 <= self.eta <= 0.0:
            raise ValueError(f"ObstacleChannel: eta = {self.eta!r} must lie in [-1/2, 0] (alignment softens)")

    @property
    def centre(self) -> tuple[float, float]:
        """The cylinder's centre (m)."""
        return (self.centre_x, 0.5 * self.height)

    @property
    def transit_time(self) -> float:
        """L/U (s): the time grains take to cross the channel in the plug."""
        return self.length / self.U

    def window(self, name: str) -> tuple[float, float]:
        """The x-interval (m) of averaging window ``name`` (:data:`WINDOWS`)."""
        if name not in WINDOWS:
            raise KeyError(f"ObstacleChannel: no window {name!r}; there are {sorted(WINDOWS)}")
        a, b = WINDOWS[name]
        R = self.radius
        if name == "inlet":
            return (a * R, b * R)
        if name == "outlet":
            return (self.length + a * R, self.length + b * R)
        return (self.centre_x + a * R, self.centre_x + b * R)


def channel_laws(cfg: ObstacleChannel) -> tuple[StressLaw, StressLaw, GrainShape]:
    """(the anisotropic law, the same law at A = 1/2, the grain shape).

    At A = 1/2, N A + A N - (N:A) 1 = N and A - 1/2 = 0, so τ = c p μ φ (1 + η) N:
    the isotropic μ(I) law with φ(1 + η) in place of φ (:func:`fresh_law`).
    """
    shape = GrainShape(cfg.r_g)
    phi = 1.0 / (1.0 + cfg.eta) if cfg.phi is None else cfg.phi
    kw = {"d_g": cfg.d_g, "delta": cfg.delta}
    law = StressLaw.thesis_2d(cfg.friction, phi, cfg.eta, nu_weight=cfg.nu_weight, **kw)
    return law, fresh_law(law), shape


def fresh_law(law: StressLaw) -> StressLaw:
    """The law ``law`` at the isotropic fabric A = 1/2 (2-D): φ → φ(1 + η), η = ν = 0."""
    return StressLaw(
        law.friction,
        phi=law.phi * (1.0 + law.eta),
        eta=0.0,
        nu=0.0,
        delta=law.delta,
        d_g=law.d_g,
        rho_s=law.rho_s,
        c=law.c,
        dim=2,
    )


def _conditions(cfg: ObstacleChannel) -> list:
    U = cfg.U
    return [
        Velocity("left", (U, 0.0)),
        Velocity("bottom", (U, 0.0)),
        Velocity("top", (U, 0.0)),
        Velocity("obstacle", (0.0, 0.0)),
        NormalStress("right", cfg.P),
    ]


def _domain(cfg: ObstacleChannel, comm: MPI.Comm) -> Domain:
    from ..fem.meshes import obstacle_channel

    return obstacle_channel(
        comm,
        length=cfg.length,
        height=cfg.height,
        centre=cfg.centre,
        radius=cfg.radius,
        h=cfg.h,
        h_obstacle=cfg.h_obstacle,
        order=cfg.order,
        periodic=False,
    )


def build_obstacle_channel(
    cfg: ObstacleChannel,
    stepping: TimeStepping,
    options: SolverOptions | None = None,
    domain: Domain | None = None,
    comm: MPI.Comm = MPI.COMM_WORLD,
) -> tuple[TransientFlow, SteadyResult]:
    """The transient problem, started from the steady flow of the fresh (isotropic) material.

    ``options`` default to :class:`SolverOptions` with ``p_min = cfg.p_floor * cfg.P``;
    the steady start uses the same options with continuation in δ from U/(10 R).

    Returns:
        (flow, start): the :class:`TransientFlow` with its initial state set
        (velocity and pressure of the steady solution, A = 1/2), and the
        :class:`~granular_fem.fem.SteadyResult` of the start.
    """
    if not stepping.advect_fabric:
        import warnings

        warnings.warn(
            "build_obstacle_channel: advect_fabric is off; the fabric will not be carried round the "
            "cylinder (a comparison run only)",
            RuntimeWarning,
            stacklevel=2,
        )
    domain = domain or _domain(cfg, comm)
    domain.require(["left", "right", "bottom", "top", "obstacle"])
    law, fresh, shape = channel_laws(cfg)
    conditions = _conditions(cfg)
    options = options or SolverOptions(p_min=cfg.p_floor * cfg.P)
    # the steady start: continuation in δ from U/(10 R) (a nearly viscous flow) down to cfg.delta
    start_options = SolverOptions(
        degree=options.degree,
        linear_solver=options.linear_solver,
        petsc_options=options.petsc_options,
        p_min=options.p_min,
        continuation_start=cfg.U / cfg.radius / 10.0,
        quadrature_degree=options.quadrature_degree,
    )
    steady = SteadyFlow(domain, fresh, conditions, options=start_options)
    steady.set_initial(velocity=lambda x: np.vstack([np.full(x.shape[1], cfg.U), np.zeros(x.shape[1])]))
    start = steady.solve()
    flow = TransientFlow(
        domain,
        law,
        conditions,
        stepping,
        shape=shape,
        density=cfg.density,
        options=options,
        inflow_fabric=np.eye(2) / 2,
    )
    flow.set_initial(velocity=start.velocity, pressure=start.pressure, fabric=np.eye(2) / 2)
    return flow, start


class ChannelProbes:
    """Functionals of the flow, compiled once: the drag on the cylinder and window means of the fabric.

    * drag: the force of the grains on the cylinder (N/m), F = -∫_obstacle T n ds,
      evaluated as the reaction of the discrete momentum balance,
      F_i = -R(w; φ_i): the residual form of the last step with its test
      function replaced by φ_i, the velocity basis functions of the
      cylinder's nodes in direction i (φ_i = e_i on the cylinder, 0 at every
      other node). Integrating by parts, R(w; φ_i) = ∫_obstacle (T n)·e_i ds
      for the exact solution; for the discrete one this is the variationally
      consistent value (it closes the momentum balance with the outer
      boundaries), where the stress integrated on the cylinder is not: the
      pressure peak ahead of it is resolved by a few P1 cells only
      (:meth:`traction_drag`: 9 % lower on the quick mesh, 11 % at h = 0.05,
      where the reaction closes the balance with the tractions on the outer
      boundaries to 1.6 % and 1.1 %; the reaction changes by 2.4 % between
      them). Evaluated by :func:`granular_fem.fem.fields.boundary_force`
      (its inertia term: the backward difference of the last step). With the lagged
      coupling the stress in R holds the fabric already advanced over the
      step, a difference of the order of the fabric's change in one step;
    * for each window of :data:`WINDOWS` (the full height over an x-interval):
      the mean fabric Ā = ∫_w A dx / |w|, the mean order parameter
      S̄ = ∫_w (λ₁ - λ₂) dx / |w| with λ₁ - λ₂ = 2 sqrt(((A11 - A22)/2)² + A12²),
      and the principal direction of Ā, θ = atan2(2 Ā12, Ā11 - Ā22)/2 (rad from e1).
    """

    def __init__(self, flow: TransientFlow, cfg: ObstacleChannel):
        msh = flow.domain.mesh
        self.flow, self.cfg, self.comm = flow, cfg, msh.comm
        n = ufl.FacetNormal(msh)
        ds = flow.domain.ds("obstacle")
        traction = ufl.dot(flow.stress, n)
        self._traction_drag = [C.form(-traction[i] * ds) for i in range(2)]
        assert flow.fabric is not None  # the scene's grains are non-spherical
        A = flow.fabric.A
        x = ufl.SpatialCoordinate(msh)
        S = 2.0 * ufl.sqrt(0.25 * (A[0, 0] - A[1, 1]) ** 2 + A[0, 1] ** 2 + 1e-300)
        dx = ufl.dx(domain=msh, metadata={"quadrature_degree": 4})
        self._windows = {}
        for name in WINDOWS:
            a, b = cfg.window(name)
            chi = ufl.conditional(ufl.And(ufl.ge(x[0], a), ufl.le(x[0], b)), 1.0, 0.0)
            forms = [C.form(chi * dx), C.form(chi * S * dx)]
            forms += [C.form(chi * A[i, j] * dx) for i, j in ((0, 0), (0, 1), (1, 1))]
            self._windows[name] = forms
        p = ufl.split(flow.w)[1]
        below = ufl.conditional(ufl.lt(p, flow.p_min), 1.0, 0.0)
        self._cavity = [C.form(below * dx), C.form(1.0 * dx)]

    def _sum(self, form) -> float:
        return self.comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM)

    def drag(self) -> np.ndarray:
        """The force of the grains on the cylinder (N/m), (F_x, F_y): the reaction -R(w; φ_i)."""
        return -fields.boundary_force(self.flow, "obstacle", method="reaction")

    def traction_drag(self) -> np.ndarray:
        """The same force from the stress on the cylinder, -∫ T n ds (N/m): less accurate, for comparison."""
        return np.array([self._sum(f) for f in self._traction_drag])

    def cavity_fraction(self) -> float:
        """The fraction of the area where p < p_min (the law sees the floor p_min there)."""
        below, total = (self._sum(f) for f in self._cavity)
        return below / total

    def windows(self) -> dict:
        """Window name -> {"S": mean order parameter, "A": mean fabric (2, 2), "theta": its direction}."""
        out = {}
        for name, forms in self._windows.items():
            vol, S, A11, A12, A22 = (self._sum(f) for f in forms)
            A = np.array([[A11, A12], [A12, A22]]) / vol
            theta = 0.5 * np.arctan2(2.0 * A[0, 1], A[0, 0] - A[1, 1])
            out[name] = {"S": S / vol, "A": A, "theta": float(theta)}
        return out


@dataclass
class ObstacleRun:
    """The history of a run (t = 0, then one row per accepted step) and its end state.

    Attributes:
        config: the channel.
        t: times (s).
        drag: force on the cylinder (N/m), (nt, 2) (:meth:`ChannelProbes.drag`).
        traction_drag: the same at the end, from the stress (:meth:`ChannelProbes.traction_drag`).
        S: window name -> mean order parameter per time.
        newton: Newton iterations per step.
        coupling: momentum-fabric passes per step.
        psd_points: fabric nodes projected onto the PSD cone per step (transport).
        min_dissipation: minimum dissipation density per step (W/m³).
        start_newton: Newton iterations of the steady start (per δ of the continuation).
        start_delta: the δ path of the steady start.
        final: window diagnostics at the end (:meth:`ChannelProbes.windows`).
        fabric_rate: max over the nodes of |ΔA|/Δt over the last step (1/s): how steady the fabric is.
        trace_defect: max |tr A - 1| at the end (all nodes, all ranks).
        min_eigenvalue: the smallest eigenvalue of A at the end (all nodes).
        cavity_fraction: area fraction where p < p_min at the end (:attr:`ObstacleChannel.p_floor`).
        status: "completed" or why the run stopped.
    """

    config: ObstacleChannel
    t: list = field(default_factory=list)
    drag: list = field(default_factory=list)
    traction_drag: list = field(default_factory=list)
    S: dict = field(default_factory=dict)
    newton: list = field(default_factory=list)
    coupling: list = field(default_factory=list)
    psd_points: list = field(default_factory=list)
    min_dissipation: list = field(default_factory=list)
    start_newton: list = field(default_factory=list)
    start_delta: list = field(default_factory=list)
    final: dict = field(default_factory=dict)
    fabric_rate: float = float("nan")
    trace_defect: float = float("nan")
    min_eigenvalue: float = float("nan")
    cavity_fraction: float = float("nan")
    status: str = "completed"

    def summary(self) -> dict:
        """The numbers of the run, JSON-ready."""
        F = np.asarray(self.drag)
        cfg = self.config
        out = {
            "status": self.status,
            "t_end": self.t[-1] if self.t else 0.0,
            "steps": len(self.newton),
            "start_newton": self.start_newton,
            "start_delta": self.start_delta,
            "newton_per_step_mean": float(np.mean(self.newton)) if self.newton else 0.0,
            "newton_per_step_max": int(np.max(self.newton)) if self.newton else 0,
            "coupling_passes_mean": float(np.mean(self.coupling)) if self.coupling else 0.0,
            "psd_projections": int(np.sum(self.psd_points)),
            "min_dissipation": float(np.min(self.min_dissipation)) if self.min_dissipation else None,
            "drag_N_per_m": F[-1].tolist() if len(F) else None,
            "drag_coefficient_F_over_2RP": float(F[-1, 0] / (2 * cfg.radius * cfg.P)) if len(F) else None,
            "traction_drag_N_per_m": list(self.traction_drag),
            "fabric_rate_end": self.fabric_rate,
            "trace_defect": self.trace_defect,
            "min_eigenvalue": self.min_eigenvalue,
            "cavity_fraction": self.cavity_fraction,
        }
        for name, w in self.final.items():
            out[f"{name}_S"] = w["S"]
            out[f"{name}_theta_deg"] = float(np.degrees(w["theta"]))
            out[f"{name}_A"] = w["A"].tolist()
        return out


def _output_fields(flow: TransientFlow) -> dict:
    from ..fem.output import FIELD_NAMES, fabric_fields

    v, p = ufl.split(flow.w)
    fields = {FIELD_NAMES["velocity"]: v, FIELD_NAMES["pressure"]: p, FIELD_NAMES["stress"]: flow.stress}
    fields[FIELD_NAMES["dissipation"]] = flow.dissipation_field
    assert flow.fabric is not None  # the scene's grains are non-spherical
    fields[FIELD_NAMES["fabric"]] = flow.fabric.A
    fields.update(fabric_fields(flow.fabric.A))
    return fields


def run_obstacle_channel(
    cfg: ObstacleChannel,
    stepping: TimeStepping,
    options: SolverOptions | None = None,
    writer_path: str | pathlib.Path | None = None,
    write_every: int = 1,
    progress: Callable[[TransientFlow, StepInfo], None] | None = None,
    comm: MPI.Comm = MPI.COMM_WORLD,
) -> tuple[ObstacleRun, TransientFlow]:
    """Build the channel, march it to ``stepping.t_end``, record the history.

    A failed step is not an exception here: the history up to the failure is
    returned with ``status`` naming the cause.

    Returns:
        (run, flow): the :class:`ObstacleRun` and the :class:`TransientFlow` at the end.
    """
    from ..fem.output import XDMFSeries

    flow, start = build_obstacle_channel(cfg, stepping, options, comm=comm)
    probes = ChannelProbes(flow, cfg)
    run = ObstacleRun(cfg, start_newton=list(start.newton_iterations), start_delta=list(start.delta_path))
    run.S = {name: [] for name in WINDOWS}
    writer = None
    if writer_path is not None:
        writer = XDMFSeries(writer_path, flow.domain.mesh, _output_fields(flow))
        writer.write(0.0)
    assert flow.fabric is not None  # the scene's grains are non-spherical
    state = {"A": flow.fabric.values(), "t": 0.0}
    n_own = flow.fabric.num_owned

    def record(f: TransientFlow, info) -> None:
        run.t.append(f.t)
        run.drag.append(probes.drag())
        for name, w in probes.windows().items():
            run.S[name].append(w["S"])
        if info is None:
            return
        run.newton.append(info.newton_iterations)
        run.coupling.append(info.coupling_iterations)
        run.min_dissipation.append(info.min_dissipation)
        run.psd_points.append(f.advection.stats["psd_points"] if f.advection is not None else 0)
        assert f.fabric is not None  # the scene's grains are non-spherical
        A = f.fabric.values()
        change = float(np.max(np.abs(A - state["A"])[:n_own], initial=0.0))
        run.fabric_rate = comm.allreduce(change, op=MPI.MAX) / info.dt
        state["A"] = A
        if writer is not None and f.step_count % write_every == 0:
            writer.write(f.t)

    record(flow, None)
    try:
        flow.run(callback=record, progress=progress)
    except TransientError as exc:
        run.status = f"stopped at t = {flow.t:.4g}: {exc}"
    if run.psd_points:  # the transport's counter is cumulative: per-step counts
        run.psd_points = np.diff(np.concatenate([[0], run.psd_points])).tolist()
    run.final = probes.windows()
    run.traction_drag = probes.traction_drag().tolist()
    run.cavity_fraction = probes.cavity_fraction()
    assert flow.fabric is not None
    A = flow.fabric.values()[:n_own]
    tr = np.abs(np.einsum("nii->n", A) - 1.0).max(initial=0.0)
    run.trace_defect = comm.allreduce(float(tr), op=MPI.MAX)
    lmin = np.linalg.eigvalsh(A)[:, 0].min(initial=np.inf) if len(A) else np.inf
    run.min_eigenvalue = comm.allreduce(float(lmin), op=MPI.MIN)
    if writer is not None and flow.step_count % write_every:
        writer.write(flow.t)
    return run, flow


def fabric_samples(flow: TransientFlow) -> tuple[np.ndarray, np.ndarray] | None:
    """Cell-centre points (n, 2) and fabric (n, 2, 2) of the whole mesh, on rank 0 (None elsewhere).

    The fabric is evaluated at the cell centres (its DG0 interpolation).
    """
    msh = flow.domain.mesh
    S = C.functionspace(msh, C.element("DG", msh, 0, (2, 2)))
    A0 = fem.Function(S)
    assert flow.fabric is not None  # the scene's grains are non-spherical
    A0.interpolate(C.expression(flow.fabric.A, C.interpolation_points(S), msh))
    n = S.dofmap.index_map.size_local
    X = S.tabulate_dof_coordinates()[:n, :2]
    A = A0.x.array.reshape(-1, 2, 2)[:n]
    parts = msh.comm.gather((X, A), root=0)
    if msh.comm.rank != 0:
        return None
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def fabric_figure(
    X: np.ndarray, A: np.ndarray, cfg: ObstacleChannel, path: str | pathlib.Path, title: str = ""
) -> pathlib.Path:
    """A map of the fabric round the cylinder: order parameter λ₁ - λ₂ in colour, principal direction as bars.

    Args:
        X: sample points (n, 2) (:func:`fabric_samples`).
        A: fabric at the points (n, 2, 2).
        cfg: the channel (for the cylinder and the extent).
        path: the PNG to write.
        title: figure title.
    """
    import matplotlib.pyplot as plt  # no display: matplotlib falls back to Agg itself
    import matplotlib.tri as mtri

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    half = 0.5 * (A[:, 0, 0] - A[:, 1, 1])
    S = 2.0 * np.hypot(half, A[:, 0, 1])
    theta = 0.5 * np.arctan2(2.0 * A[:, 0, 1], A[:, 0, 0] - A[:, 1, 1])
    tri = mtri.Triangulation(X[:, 0], X[:, 1])
    xc, yc = cfg.centre
    mid = X[tri.triangles].mean(axis=1)
    tri.set_mask(np.hypot(mid[:, 0] - xc, mid[:, 1] - yc) < cfg.radius)
    aspect = cfg.length / cfg.height
    fig, ax = plt.subplots(figsize=(min(16.0, 3.2 * aspect + 1.5), 3.6))
    im = ax.tripcolor(tri, S, shading="gouraud", cmap="viridis", vmin=0.0, vmax=max(S.max(), 1e-3))
    step = max(1, len(X) // 900)
    sel = np.argsort(X[:, 0] + 1e-3 * X[:, 1])[::step]
    ax.quiver(
        X[sel, 0],
        X[sel, 1],
        S[sel] * np.cos(theta[sel]),
        S[sel] * np.sin(theta[sel]),
        headwidth=0,
        headlength=0,
        headaxislength=0,
        pivot="mid",
        color="w",
        scale=40,
        width=0.0025,
    )
    ax.add_patch(plt.Circle((xc, yc), cfg.radius, color="0.5"))
    ax.set_aspect("equal")
    ax.set_xlim(0.0, cfg.length)
    ax.set_ylim(0.0, cfg.height)
    ax.set_xlabel("x [m] (flow →)")
    ax.set_ylabel("y [m]")
    fig.colorbar(im, ax=ax, label="fabric anisotropy λ₁ - λ₂ [1]", shrink=0.9)
    ax.set_title(title or "fabric round the cylinder: anisotropy (colour), principal direction (bars)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
