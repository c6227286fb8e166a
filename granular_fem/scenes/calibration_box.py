"""The steady 3-D calibration scene (MODEL.md 6.1, thesis section 2.3): fit, then check on a 3-D mesh.

For every shape ratio r_g of a 3-D DEM data set (steady simple shear):

1. **fit** φ(r_g), η(r_g) of the thesis's 3-D law (2.29, ν = 0) to the data
   (:mod:`granular_fem.scenes.calibration_fit`), by default inside the exact
   dissipation bound η ≥ -3/4, with μ(I) fitted to the spheres;
2. **solve** the steady sheared 3-D box with the scene's default law
   (``CalibrationBox.law``, :func:`~granular_fem.scenes.calibration_fit.box_law_choice`:
   the law of least AIC among the admissible laws well-posed at the calibration
   states, the potential N1 law of :mod:`granular_fem.n1_stress` for the Yade
   data at μ_p = 0, the thesis law at μ_p = 0.5)
   (:func:`build_calibration_box` on
   :func:`~granular_fem.scenes.sheared_layer.build_sheared_layer`: v = γ̇ y e1,
   bottom at rest, top moving with the confining stress e2·T e2 = -P_wall,
   periodic x-faces, free-slip z-faces), the shear rate chosen so that the FE
   inertial number is the DEM state's I, from a perturbed shear profile that is
   not the answer and the 0-D steady fabric, by the box's fabric fixed point
   (:mod:`granular_fem.scenes.fabric_fixed_point`);
   falling back to the pseudo-time march where that does not settle;
3. **probe** the converged state: perturb the fabric by ε = 1e-6 and iterate the
   fixed point (the ratio of successive changes is its gain: > 1, the iteration
   is unstable there), and march the coupled transient (the growth rate λ per
   unit strain: λ > 0, the homogeneous state is physically unstable, reported);
4. **compare** the FE volume-averaged stress T/P_wall with the calibration's 0-D
   stress of the same law (:func:`~granular_fem.calibration.model_stress`) and the FE fabric with
   the 0-D steady fabric: the flow is homogeneous, so they must agree to solver
   tolerance.

With ν = 0 the 3-D law gives N1 = T11 - T22 = 0 for every fabric (MODEL.md
section 7), so the thesis law's T11/|T22| is -1 whatever φ, η are; the data's N1/P is
its "T11 deficit", reported per state (the N1 laws give N1 ≠ 0). The data file defaults to the project's
Yade data (``data/dem_yade_clumps3d.csv``) where it exists, else the SYNTHETIC set
made by ``benchmarks/make_synthetic_dem.py``; every output names the file and
says which. The charts are :func:`granular_fem.plots.plot_calibration`.

The fit needs no dolfinx (it is imported only by the FE steps).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ..calibration import DemState, model_stress
from ..friction import FrictionLaw
from ..material import Material
from ..n1_stress import AnyStressLaw
from ..options import check_choice
from ..shape import GrainShape
from ..stress import ETA_MIN, eta_min_at_fabric
from ..validate import positive_fields, positive_int
from .calibration_fit import (
    REAL_DEM,
    SYNTHETIC_DEM,
    ShapeFit,
    box_law_summary,
    calibrate,
    data_source,
    default_data_file,
    fit_friction,
    fit_summary,
    inertial_number,
    load_states,
)
from .calibration_progress import case_line, fit_line
from .fabric_fixed_point import (
    BOX_FABRIC_TOL,
    BOX_PETSC_OPTIONS,
    PROBE_EPSILON,
    PROBE_RTOL,
    BoxFixedPoint,
    FixedPointProbe,
    TransientProbe,
    TransientProbing,
    box_fixed_point,
    probe_fabric_fixed_point,
    probe_transient,
)

if TYPE_CHECKING:
    from mpi4py import MPI

    from ..fem import Domain, SteadyFlow
    from ..fem.problem import LinearSolver

__all__ = [
    "REAL_DEM",
    "SYNTHETIC_DEM",
    "BOX_FABRIC_TOL",
    "BOX_PETSC_OPTIONS",
    "PROBE_EPSILON",
    "PROBE_RTOL",
    "CalibrationBox",
    "ShapeFit",
    "BoxCase",
    "CalibrationBoxResult",
    "default_data_file",
    "data_source",
    "load_states",
    "fit_friction",
    "calibrate",
    "box_rate",
    "build_calibration_box",
    "solve_box",
    "FixedPointProbe",
    "probe_fabric_fixed_point",
    "TransientProbe",
    "probe_transient",
    "BoxFixedPoint",
    "box_fixed_point",
    "run_calibration_box",
]

_COMPONENTS = {"T11": (0, 0), "T12": (0, 1), "T22": (1, 1), "T33": (2, 2)}
_SPHERE_NOTE = "spheres: only phi (1 + 2 eta/3) is identifiable; reported as phi, eta = 0"

FeStates = Literal["all", "one"]
"""Which DEM states of each shape the scene solves in the FE box: all, or the median-I one."""

Constraint = Literal["admissible", "none"]
"""The thesis-law fit: inside the exact dissipation region, or unconstrained."""

BoxLaw = Literal["aic", "thesis", "nu", "work_free", "potential"]
"""The law the FE box runs: the AIC choice of docs/calibration.md section 7, or a named one."""


@dataclass(frozen=True)
class CalibrationBox:
    """Settings of the calibration scene.

    Attributes:
        data: the DEM CSV file; None takes :func:`default_data_file`.
        mu_p: keep the rows of this interparticle friction (rows without mu_p are
            kept); None keeps every row.
        friction: μ(I) of the law; None fits μ_s + μ_1 I^α to the spheres' T12.
        alpha: α of that fit (Nagy et al. 2017: 0.4).
        weights: (α, β, κ) of the cost (2.34).
        use_measured_fabric: fit with the data's fabric where given (the FE box
            then differs from the fit by the fabric); default the steady Nadler
            fabric, the thesis's procedure and what the FE box computes.
        n: cells across the box height (and per unit length along x, z).
        periodic: periodic x-faces (else the exact velocity on them).
        P_wall: confining stress (Pa).
        d_g: grain size (m) of the FE law; the shear rate is set from I.
        fe_states: ``"all"`` (an FE solve per DEM state) or ``"one"`` (per r_g,
            the state of the median I).
        linear_solver: "direct" or "iterative" (the latter needs periodic=False).
        constraint: ``"admissible"`` (default): the thesis law is fitted
            inside the exact dissipation region (η ≥ -3/4); ``"none"``: the
            unconstrained fit. Both fits are reported either way.
        law: the law the FE box runs for the elongated shapes: ``"aic"`` (default),
            the admissible law of least total AIC well-posed at every calibration
            state (:func:`~granular_fem.scenes.calibration_fit.box_law_choice`);
            ``"thesis"``: the thesis-law fit (as ``constraint`` says); ``"nu"``,
            ``"work_free"``, ``"potential"``: that law's admissible fit.
        probe_fixed_point: run the fixed-point stability probe after each box.
        probe_iterations: the probe's iteration limit.
        probe_transient: where to run the transient stability probe
            (:func:`probe_transient`): ``"fallback"`` (default) where the local
            fixed point did not settle and the pseudo-time march gave the fabric,
            ``"all"`` after every converged box with fabric, or ``"none"``.
        krylov: the transient probe's Krylov dimension (transient steps).
    """

    data: str | Path | None = None
    mu_p: float | None = 0.0
    friction: FrictionLaw | None = None
    alpha: float = 0.4
    weights: tuple[float, float, float] = (3.0, 1.0, 1.0)
    use_measured_fabric: bool = False
    n: int = 4
    periodic: bool = True
    P_wall: float = 1.0
    d_g: float = 0.01
    fe_states: FeStates = "all"
    linear_solver: LinearSolver = "direct"
    constraint: Constraint = "admissible"
    law: BoxLaw = "aic"
    probe_fixed_point: bool = True
    probe_iterations: int = 8
    probe_transient: TransientProbing = "fallback"
    krylov: int = 20

    def __post_init__(self) -> None:
        check_choice("CalibrationBox", "constraint", self.constraint, Constraint)
        check_choice("CalibrationBox", "law", self.law, BoxLaw)
        check_choice("CalibrationBox", "fe_states", self.fe_states, FeStates)
        check_choice("CalibrationBox", "probe_transient", self.probe_transient, TransientProbing)
        # the words of fem.problem.LinearSolver (importing it here would load dolfinx)
        check_choice("CalibrationBox", "linear_solver", self.linear_solver, Literal["direct", "iterative"])
        if self.linear_solver == "iterative" and self.periodic:
            raise ValueError(
                "CalibrationBox: periodic x-faces work with the direct solver only; set periodic=False"
            )
        positive_fields(self, ("P_wall", "d_g", "alpha"))
        positive_int("CalibrationBox", "n", self.n)
        positive_int("CalibrationBox", "krylov", self.krylov)

    @property
    def data_file(self) -> Path:
        """The data file used."""
        return Path(self.data) if self.data is not None else default_data_file()


@dataclass
class BoxCase:
    """One FE solve of the sheared box and its comparison with the 0-D model.

    Attributes:
        r_g, I: the DEM state.
        gamma_dot: the box's wall shear rate (1/s).
        pressure: the 0-D pressure p at T22 = -P_wall (Pa).
        T_fe: the FE volume-averaged stress / P_wall, (3, 3).
        T_0d: the calibration's 0-D stress T/|T22|, (3, 3).
        stress_difference: max |T_fe - T_0d| (units of P_wall).
        fabric_difference: max |A_fe - A_0d| over the DG nodes (None for spheres).
        newton_iterations: Newton iterations of each momentum solve.
        fabric_iterations: fixed-point iterations.
        dofs: unknowns of the mixed (v, p) space.
        wall_time: seconds for build and solve.
        failure: None, or why the solve failed (recorded and reported, see
            :func:`run_calibration_box`).
        fixed_point_converged: the box's steady fabric from the 0-D fabric converged
            (:func:`box_fixed_point`); None without fabric. If not, the stresses
            are those of the first momentum solve, at the 0-D fabric.
        fabric_changes: max |ΔA| of each fixed-point iteration.
        fabric_method: "local" or "pseudo_time" (:class:`BoxFixedPoint`); None without fabric.
        final_fabric_change: max |ΔA| of the method's last update or step.
        pseudo_time_steps: steps of the pseudo-time march (0 if not run).
        fabric_failure: why the pseudo-time march failed, or None.
        fixed_point_gain: the probe's gain of the steady fabric fixed point at the
            converged state (NaN if not probed or no fabric).
        fixed_point_multiplier: the probe's signed multiplier (:class:`FixedPointProbe`).
        fixed_point_stable: the probe's verdict (:class:`FixedPointProbe`);
            None if not probed.
        probe_iterations: fixed-point iterations of the probe.
        probe_deviations: ε, then the fabric change of each probe iteration.
        transient: the transient probe (:class:`TransientProbe`), or None.
    """

    r_g: float
    I: float
    gamma_dot: float
    pressure: float
    T_fe: np.ndarray
    T_0d: np.ndarray
    stress_difference: float
    fabric_difference: float | None
    newton_iterations: list[int]
    fabric_iterations: int
    dofs: int
    wall_time: float
    failure: str | None = None
    fixed_point_converged: bool | None = None
    fabric_changes: list[float] = field(default_factory=list)
    fixed_point_gain: float = float("nan")
    fixed_point_multiplier: float = float("nan")
    fixed_point_stable: bool | None = None
    probe_iterations: int = 0
    probe_deviations: list[float] = field(default_factory=list)
    fabric_method: str | None = None
    final_fabric_change: float = float("nan")
    pseudo_time_steps: int = 0
    fabric_failure: str | None = None
    transient: TransientProbe | None = None

    @classmethod
    def failed(cls, state: DemState, message: str) -> BoxCase:
        """The record of a box whose solve failed with ``message``."""
        nan, full = float("nan"), np.full((3, 3), float("nan"))
        return cls(state.r_g, inertial_number(state), nan, nan, full, full, nan, None, [], 0, 0, nan, message)

    def summary(self) -> dict[str, Any]:
        """JSON-ready: the FE stress, its difference from the 0-D model, the solves and the probe."""
        return {
            "I": self.I,
            "gamma_dot": self.gamma_dot,
            "pressure": self.pressure,
            "fe_stress": {k: self.T_fe[i, j] for k, (i, j) in _COMPONENTS.items()},
            "fe_minus_0d": self.stress_difference,
            "fabric_difference": self.fabric_difference,
            "newton_iterations": self.newton_iterations,
            "fabric_iterations": self.fabric_iterations,
            "dofs": self.dofs,
            "wall_time_s": self.wall_time,
            "failure": self.failure,
            "converged": self.failure is None and self.fixed_point_converged is not False,
            "fixed_point_converged": self.fixed_point_converged,
            "fabric_changes": self.fabric_changes,
            "fixed_point_gain": self.fixed_point_gain,
            "fixed_point_multiplier": self.fixed_point_multiplier,
            "fixed_point_stable": self.fixed_point_stable,
            "probe_iterations": self.probe_iterations,
            "probe_deviations": self.probe_deviations,
            "fabric_method": self.fabric_method,
            "final_fabric_change": self.final_fabric_change,
            "pseudo_time_steps": self.pseudo_time_steps,
            "fabric_failure": self.fabric_failure,
            "transient_probe": None if self.transient is None else vars(self.transient),
        }


@dataclass
class CalibrationBoxResult:
    """Everything the scene produced (:meth:`summary` makes it JSON-ready)."""

    config: CalibrationBox
    source: dict[str, str]
    friction: FrictionLaw
    friction_fitted: bool
    shapes: dict[float, ShapeFit]
    cases: list[BoxCase] = field(default_factory=list)
    fit_time: float = 0.0
    fe_time: float = 0.0

    @property
    def max_stress_difference(self) -> float:
        """The largest max |T_fe - T_0d| of the FE cases (units of P_wall)."""
        return max((c.stress_difference for c in self.cases if c.failure is None), default=float("nan"))

    def summary(self) -> dict:
        """JSON-ready: per r_g φ, η, data and model stresses, T11 deficit, FE minus 0-D; the source."""
        fr = self.friction
        out: dict[str, Any] = {
            "data_source": self.source,
            "friction": {"law": type(fr).__name__, **{k: float(v) for k, v in vars(fr).items()}},
            "friction_fitted_to_spheres": self.friction_fitted,
            "config": {
                k: (str(v) if isinstance(v, Path) else v)
                for k, v in vars(self.config).items()
                if not isinstance(v, FrictionLaw)
            },
            "max_fe_minus_0d": self.max_stress_difference,
            "fit_time_s": self.fit_time,
            "fe_time_s": self.fe_time,
            "shapes": {},
        }
        worst = {"T11": 0.0, "T12": 0.0, "T33": 0.0}
        for r_g, s in self.shapes.items():
            rows = [_state_summary(st, T, worst) for st, T in zip(s.states, s.model, strict=True)]
            out["shapes"][f"{r_g:g}"] = {
                "r_g": r_g,
                "phi": s.law.phi,
                "phi_thesis": s.law.c * s.law.phi,
                "eta": s.law.eta,
                "identifiable": s.identifiable,
                "note": "" if s.identifiable else _SPHERE_NOTE,
                "phi_se": s.stderr[0],
                "eta_se": s.stderr[1],
                "se_weighted": s.fit.se_weighted,
                "cost": s.fit.cost,
                "objective": s.fit.objective,
                "reduced_chi2": s.fit.reduced_chi2,
                "fit_success": s.fit.success,
                "constrained": s.fit.constrained,
                "at_bound": s.fit.at_bound,
                "dissipative": s.dissipative,
                "eta_min_at_fabric": float(eta_min_at_fabric(s.fit.fabric[0])),
                "unconstrained": fit_summary(s.unconstrained, s.identifiable),
                "box_law": box_law_summary(s),
                "states": rows,
                "fe": [c.summary() for c in self.cases if c.r_g == r_g],
            }
        out["worst_relative_error"] = worst
        return out


def _state_summary(st: DemState, T: np.ndarray, worst: dict[str, float]) -> dict[str, Any]:
    """One DEM state against the model's 0-D stress; updates ``worst`` relative errors."""
    if st.T33 is None:
        raise ValueError(
            f"CalibrationBoxResult.summary: the state at r_g = {st.r_g}, I = {st.I} has no T33; "
            "give T33 (or N2_over_P) for every 3-D state"
        )
    data = {"T11": st.T11, "T12": st.T12, "T33": st.T33}
    model = {"T11": T[0, 0], "T12": T[0, 1], "T33": T[2, 2]}
    rel = {k: abs(model[k] - data[k]) / abs(data[k]) for k in data}
    for k in worst:
        worst[k] = max(worst[k], rel[k])
    return {
        "I": st.I,
        "data": data,
        "model": model,
        "relative_error": rel,
        "T11_deficit": data["T11"] - model["T11"],
    }


def _median_state(states: list[DemState]) -> DemState:
    order = sorted(states, key=inertial_number)
    return order[(len(order) - 1) // 2]


def box_rate(law: AnyStressLaw, state: DemState, P_wall: float) -> tuple[float, float]:
    """(p, γ̇_w): the 0-D pressure at T22 = -P_wall and the wall shear rate that give the state's I.

    sqrt(2)|D|_δ = sqrt(γ̇_w² + 2δ²) = I sqrt(p/ρ_s)/d_g, so the FE law sees μ(I)
    of the state; γ̇_w has the sign of the state's shear.
    """
    if state.I is None or state.I <= 0:
        raise ValueError(
            f"box_rate: the state at r_g = {state.r_g} has no inertial number; the box needs I > 0"
        )
    T_p = model_stress(law, state, normalisation="p")  # T/p at μ(I), independent of the rate otherwise
    p = P_wall / -T_p[1, 1]
    rate = state.I * math.sqrt(p / law.rho_s) / law.d_g
    return p, state.shear_sign * math.sqrt(rate**2 - 2.0 * law.delta**2)


def _steady_fabric(material: Material, gamma_w: float) -> np.ndarray | None:
    """The 0-D steady fabric of simple shear at rate γ̇_w (None without a fabric model)."""
    if material.fabric is None:
        return None
    L = np.zeros((3, 3))
    L[0, 1] = gamma_w
    return np.asarray(material.fabric.steady(L))


def _perturbed_shear(x: np.ndarray, gamma_dot: float, H: float, length: float) -> np.ndarray:
    """Newton's start: v = γ̇ (y + 0.3 H s, 0.1 H sin(πx/l) sin(πy/H), 0), s = sin(πx/l) sin(πy/H) sin(πz/l).

    Not the answer, but flowing everywhere (∂v1/∂y ≥ 0.05 γ̇): where the start
    has a resting region the first Newton step overshoots to p < 0, where the law
    has no stiffness (docs/steady_3d_scaling.md).
    """
    sx, sy, sz = (np.sin(np.pi * x[0] / length), np.sin(np.pi * x[1] / H), np.sin(np.pi * x[2] / length))
    return gamma_dot * np.vstack([x[1] + 0.3 * H * sx * sy * sz, 0.1 * H * sx * sy, 0 * x[0]])


def build_calibration_box(
    config: CalibrationBox,
    material: Material,
    state: DemState,
    domain: Domain | None = None,
    comm: MPI.Comm | None = None,
) -> SteadyFlow:
    """The steady sheared box at the DEM state's I, started from a perturbed shear and the 0-D fabric.

    Solve it with :func:`box_fixed_point` (the fabric) or ``.solve()`` (no fabric).
    """
    from mpi4py import MPI

    from ..fem import SolverOptions
    from .sheared_layer import ShearedLayer, build_sheared_layer

    _, gamma_w = box_rate(material.law, state, config.P_wall)
    layer = ShearedLayer(dim=3, gamma_dot=gamma_w, P_wall=config.P_wall, n=config.n, periodic=config.periodic)
    options = SolverOptions(
        linear_solver=config.linear_solver, petsc_options=BOX_PETSC_OPTIONS, fabric_tol=BOX_FABRIC_TOL
    )
    comm = MPI.COMM_WORLD if comm is None else comm
    problem = build_sheared_layer(layer, material, options=options, domain=domain, comm=comm)
    problem.set_initial(velocity=lambda x: _perturbed_shear(x, gamma_w, layer.height, layer.length))
    A0 = _steady_fabric(material, gamma_w)
    if problem.fabric is not None and A0 is not None:  # the 0-D fabric, not the isotropic one
        problem.fabric.set(np.broadcast_to(A0, (problem.fabric.num_nodes, 3, 3)))
    return problem


def _write_xdmf(problem: SteadyFlow, path: str | Path) -> None:
    import ufl

    from ..fem.output import FIELD_NAMES, XDMFSeries

    v, p = ufl.split(problem.w)
    fields = {FIELD_NAMES["velocity"]: v, FIELD_NAMES["pressure"]: p, FIELD_NAMES["stress"]: problem.stress}
    if problem.fabric is not None:
        fields[FIELD_NAMES["fabric"]] = problem.fabric.A
    XDMFSeries(path, problem.domain.mesh, fields).write(0.0)


def solve_box(
    law: AnyStressLaw,
    state: DemState,
    config: CalibrationBox,
    comm: MPI.Comm | None = None,
    xdmf_path: str | Path | None = None,
) -> BoxCase:
    """Solve the sheared box at the DEM state's I with ``law``; compare with its 0-D stress and fabric."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD if comm is None else comm
    t0 = time.perf_counter()
    material = Material.of_shape(law, GrainShape(state.r_g))
    p, gamma_w = box_rate(law, state, config.P_wall)
    T_0d = model_stress(law, state, gamma_dot=abs(gamma_w))
    problem = build_calibration_box(config, material, state, comm=comm)
    fixed: BoxFixedPoint | None = None
    if problem.fabric is None:
        newton, fabric_its = list(problem.solve().newton_iterations), 0
    else:
        fixed = box_fixed_point(problem)
        newton, fabric_its = fixed.newton_iterations, fixed.iterations
    T_fe = problem.mean_stress() / config.P_wall
    fabric_diff = None
    A0 = _steady_fabric(material, gamma_w)
    if problem.fabric is not None and A0 is not None:
        A = problem.fabric.values()[: problem.fabric.num_owned]
        fabric_diff = comm.allreduce(float(np.abs(A - A0).max(initial=0.0)), op=MPI.MAX)
    if xdmf_path is not None:
        _write_xdmf(problem, xdmf_path)
    dofs = int(problem.W.dofmap.index_map.size_global * problem.W.dofmap.index_map_bs)
    difference = float(np.abs(T_fe - T_0d).max())
    case = BoxCase(
        state.r_g,
        inertial_number(state),
        gamma_w,
        p,
        T_fe,
        T_0d,
        difference,
        fabric_diff,
        newton,
        fabric_its,
        dofs,
        0.0,
    )
    if fixed is not None:
        case.fixed_point_converged, case.fabric_changes = fixed.converged, fixed.changes
        case.fabric_method, case.final_fabric_change = fixed.method, fixed.final_change
        case.pseudo_time_steps, case.fabric_failure = fixed.pseudo_time_steps, fixed.failure
    if problem.fabric is not None and config.probe_fixed_point:
        probe = probe_fabric_fixed_point(problem, config.probe_iterations)
        case.fixed_point_gain, case.fixed_point_stable = probe.gain, probe.stable
        case.fixed_point_multiplier = probe.multiplier
        case.probe_iterations, case.probe_deviations = probe.iterations, probe.deviations
    where = {"all": True, "fallback": case.fabric_method == "pseudo_time", "none": False}
    if where[config.probe_transient] and case.fixed_point_converged:
        case.transient = probe_transient(problem, abs(gamma_w), config.krylov)
    case.wall_time = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    problem.solver.destroy()
    return case


def run_calibration_box(
    config: CalibrationBox = CalibrationBox(),
    comm: MPI.Comm | None = None,
    xdmf_path: str | Path | None = None,
    xdmf_r_g: float | None = None,
    progress: Callable[[str], None] | None = None,
) -> CalibrationBoxResult:
    """The whole scene: fit φ(r_g), η(r_g), then an FE box per state (or per r_g) against the 0-D model.

    Args:
        config: the settings.
        comm: MPI communicator (default COMM_WORLD); the fit runs on every rank.
        xdmf_path: write one FE case (velocity, pressure, stress, fabric) there.
        xdmf_r_g: the r_g of that case (default the largest); its median-I state.
        progress: called with a line of text after each step (e.g. ``print`` on rank 0).
    """
    from ..fem.solver import SolveError

    t0 = time.perf_counter()
    friction, fitted, shapes = calibrate(config)
    result = CalibrationBoxResult(
        config, data_source(config.data_file), friction, fitted, shapes, fit_time=time.perf_counter() - t0
    )
    say = progress or (lambda line: None)
    say(
        f"data: {result.source['kind']} ({Path(result.source['file']).name}); μ(I) = {friction} "
        f"({'fitted to the spheres' if fitted else 'given'}); fit {result.fit_time:.2f} s"
    )
    for r_g, s in shapes.items():
        say(fit_line(r_g, s))
    xdmf_r_g = max(shapes) if xdmf_r_g is None else xdmf_r_g
    t1 = time.perf_counter()
    for r_g, s in shapes.items():
        todo = s.states if config.fe_states == "all" else [_median_state(s.states)]
        for state in todo:
            out = xdmf_path if (r_g == xdmf_r_g and state is _median_state(s.states)) else None
            try:
                case = solve_box(s.box_law, state, config, comm, out)
            except SolveError as exc:
                result.cases.append(BoxCase.failed(state, str(exc)))
                if s.box_admissible:
                    say(f"FE r_g = {r_g:<5g} I = {state.I:<6g} FAILED (dissipative law): {exc}")
                    continue
                # outside the dissipation region the law is not monotone at fixed fabric and
                # the steady box need not have a unique (homogeneous) solution: the failure is a
                # property of the fit, recorded and reported; this shape's other states are skipped
                say(
                    f"FE r_g = {r_g:<5g} I = {state.I:<6g} FAILED for the non-dissipative fit "
                    f"(η = {s.law.eta:.3g} < {ETA_MIN[3]:g}): {exc}; the remaining states of "
                    f"r_g = {r_g:g} are skipped"
                )
                break
            result.cases.append(case)
            say(case_line(case))
    result.fe_time = time.perf_counter() - t1
    return result
