"""The steady 3-D calibration scene (MODEL.md 6.1, thesis section 2.3): fit, then check on a 3-D mesh.

For every shape ratio r_g of a 3-D DEM data set (steady simple shear, stresses
normalised by |T22|; schema in :mod:`granular_fem.calibration`):

1. **fit** φ(r_g), η(r_g) of the thesis's 3-D law (2.29, ν = 0) with the core's
   :func:`~granular_fem.calibration.fit_by_shape` (cost 2.34, α = 3, β = κ = 1,
   steady Nadler fabric of simple shear, μ evaluated at each state's I),
   constrained by default to the exact dissipation bound η ≥ -3/4
   (:func:`~granular_fem.stress.dissipation_region`; docs/calibration.md), with
   the unconstrained fit reported beside it. μ(I) is
   ``config.friction`` or, by default, μ_s + μ_1 I^α fitted (linear least squares
   in μ_s, μ_1 at fixed α) to the spheres' T12: with φ(0) = 1 the spheres define
   μ(I), as in the thesis, where φ, η only describe what shape adds;
2. **solve** the steady sheared 3-D box
   (:func:`~granular_fem.scenes.sheared_layer.build_sheared_layer`: v = γ̇ y e1,
   bottom at rest, top moving with the confining stress e2·T e2 = -P_wall,
   periodic x-faces, free-slip z-faces) with the fitted law, the shear rate chosen
   so that the FE inertial number is the DEM state's I, from a perturbed shear
   profile that is not the answer and the 0-D steady fabric, every momentum solve
   taking at least one Newton step (``snes_force_iteration``), so that a fabric
   update is never absorbed by the SNES absolute tolerance;
4. **probe** the steady fabric fixed point (local equilibrium A = A_ss(L), no
   advection) at the converged state: perturb the fabric by ε = 1e-6 and iterate
   the fixed point (momentum solve, A ← A_ss(L)); the ratio of successive fabric
   changes is its gain. Gain < 1: the fixed point converges back (reported
   with its iterations); gain > 1: the homogeneous state is an unstable fixed
   point of the iteration, reported as such (the state itself is still the
   solution the box found);
5. **compare** the FE volume-averaged stress T/P_wall with the calibration's 0-D
   stress (:func:`~granular_fem.calibration.model_stress`) and the FE fabric with
   the 0-D steady fabric: the flow is homogeneous, so they must agree to solver
   tolerance.

Two things the data cannot give, reported rather than hidden:

* **spheres** (r_g = 0): the steady fabric is isotropic (λ = 0), where
  N A + A N - (2/3)(N:A) 1 = (2/3) N, so only φ(1 + 2η/3) is identifiable; the
  scene reports that product as φ with η = 0 (the same stress in every flow);
* **T11**: with ν = 0 the 3-D law gives N1 = T11 - T22 = 0 for every fabric
  (MODEL.md section 7), so the model's T11/|T22| is -1 whatever φ, η are; the
  data's N1/P is the "T11 deficit", reported per state.

The data file defaults to the project's Yade data (``data/dem_yade_clumps3d.csv``)
where it exists, else the SYNTHETIC set made by ``benchmarks/make_synthetic_dem.py``;
every output names the file and says which.

The fit needs no dolfinx (it is imported only by the FE steps).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ..calibration import (
    DATA_DIR,
    DemState,
    FitResult,
    fit_by_shape,
    fit_mu_of_I,
    load_dem_csv,
    model_stress,
)
from ..friction import FrictionLaw, PowerLawFriction
from ..shape import GrainShape
from ..stress import ETA_MIN, StressLaw, eta_min_at_fabric, is_dissipative

if TYPE_CHECKING:
    from ..fem import SteadyResult
    from ..fem.problem import LinearSolver

FeStates = Literal["all", "one"]
"""Which DEM states of each shape the scene solves in the FE box: all, or the median-I one."""

__all__ = [
    "REAL_DEM",
    "SYNTHETIC_DEM",
    "CalibrationBox",
    "ShapeFit",
    "BoxCase",
    "CalibrationBoxResult",
    "default_data_file",
    "data_source",
    "load_states",
    "fit_friction",
    "calibrate",
    "solve_box",
    "FixedPointProbe",
    "probe_fabric_fixed_point",
    "BoxFixedPoint",
    "box_fixed_point",
    "run_calibration_box",
    "plot_calibration",
]

REAL_DEM = DATA_DIR / "dem_yade_clumps3d.csv"
"""The project's own 3-D DEM data (Yade, benchmarks/dem), used by default once it exists."""

SYNTHETIC_DEM = DATA_DIR / "synthetic_3d_calibration.csv"
"""The SYNTHETIC stand-in (benchmarks/make_synthetic_dem.py, parameters in its header)."""

_COMPONENTS = {"T11": (0, 0), "T12": (0, 1), "T22": (1, 1), "T33": (2, 2)}
_SPHERE_NOTE = "spheres: only phi (1 + 2 eta/3) is identifiable; reported as phi, eta = 0"


def default_data_file() -> Path:
    """The real DEM file if it exists, else the synthetic one."""
    return REAL_DEM if REAL_DEM.exists() else SYNTHETIC_DEM


def data_source(path: str | Path) -> dict[str, str]:
    """What a data file is: ``{"file", "kind" ("SYNTHETIC" or "DEM"), "description"}`` from its header."""
    path = Path(path)
    comments = []
    with path.open() as fh:
        for line in fh:
            if line.lstrip().startswith("#"):
                comments.append(line.strip().lstrip("#").strip())
            elif line.strip():
                break
    kind = "SYNTHETIC" if any("SYNTHETIC" in c for c in comments) else "DEM"
    return {"file": str(path), "kind": kind, "description": comments[0] if comments else ""}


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
        constraint: ``"admissible"`` (default): the law the FE box runs is fitted
            inside the exact dissipation region (η ≥ -3/4); ``"none"``: the
            unconstrained fit. Both fits are reported either way.
        probe_fixed_point: run the fixed-point stability probe after each box.
        probe_iterations: the probe's iteration limit.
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
    constraint: Literal["admissible", "none"] = "admissible"
    probe_fixed_point: bool = True
    probe_iterations: int = 8

    def __post_init__(self) -> None:
        if self.constraint not in ("admissible", "none"):
            raise ValueError(f"CalibrationBox: constraint = {self.constraint!r}; use 'admissible' or 'none'")
        if self.fe_states not in ("all", "one"):
            raise ValueError(f"CalibrationBox: fe_states = {self.fe_states!r}; use 'all' or 'one'")
        if self.linear_solver not in ("direct", "iterative"):
            raise ValueError(
                f"CalibrationBox: linear_solver = {self.linear_solver!r}; use 'direct' or 'iterative'"
            )
        if self.linear_solver == "iterative" and self.periodic:
            raise ValueError(
                "CalibrationBox: periodic x-faces work with the direct solver only; set periodic=False"
            )
        for name in ("P_wall", "d_g", "alpha"):
            if not getattr(self, name) > 0:
                raise ValueError(f"CalibrationBox: {name} = {getattr(self, name)!r} must be positive")
        if int(self.n) != self.n or self.n < 1:
            raise ValueError(f"CalibrationBox: n = {self.n!r} must be a positive integer")

    @property
    def data_file(self) -> Path:
        """The data file used."""
        return Path(self.data) if self.data is not None else default_data_file()


@dataclass
class ShapeFit:
    """The calibration of one shape ratio.

    Attributes:
        r_g: shape ratio.
        law: the calibrated law (for spheres: φ(1 + 2η/3) as φ, η = 0).
        fit: the core's :class:`~granular_fem.calibration.FitResult`.
        states: the DEM states of this r_g.
        model: (n, 3, 3) the law's 0-D stresses T/|T22| at those states.
        identifiable: False for spheres (only φ(1 + 2η/3) is).
        unconstrained: the fit without the dissipation constraint (the same as
            ``fit`` when ``constraint="none"``).
    """

    r_g: float
    law: StressLaw
    fit: FitResult
    states: list[DemState]
    model: np.ndarray
    identifiable: bool = True
    unconstrained: FitResult | None = None

    @property
    def dissipative(self) -> bool:
        """φ ≥ 0 and (η, ν) in the exact dissipation region of the 3-D law (η ≥ -3/4 for ν = 0)."""
        return bool(self.law.phi >= 0.0 and is_dissipative(self.law.eta, self.law.nu, 3, self.law.nu_weight))

    @property
    def stderr(self) -> tuple[float, float]:
        """Standard errors of the reported (φ, η), from the fit's covariance (see FitResult).

        For spheres, of φ(1 + 2η/3) (reported as φ) and 0 for η: the gradient of the
        product lies in the identifiable direction, so the pseudo-inverse covariance
        gives its variance correctly.
        """
        C = self.fit.covariance
        if C is None:
            return float("nan"), float("nan")
        if self.identifiable:
            se = self.fit.stderr
            return float(se[0]), float(se[1])
        g = np.array([1.0 + 2.0 * self.fit.eta / 3.0, 2.0 * self.fit.phi / 3.0])
        return float(np.sqrt(max(g @ C[:2, :2] @ g, 0.0))), 0.0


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
        fixed_point_gain: the probe's gain of the steady fabric fixed point at the
            converged state (NaN if not probed or no fabric).
        fixed_point_converged: the box's fabric fixed point from the 0-D fabric met
            its tolerance (:func:`box_fixed_point`); None without fabric. If not, the
            stresses are those of the first momentum solve, at the 0-D fabric.
        fabric_changes: max |ΔA| of each fixed-point iteration.
        fixed_point_multiplier: the probe's signed multiplier (:class:`FixedPointProbe`).
        fixed_point_stable: the probe's verdict (:class:`FixedPointProbe`);
            None if not probed.
        probe_iterations: fixed-point iterations of the probe.
        probe_deviations: ε, then the fabric change of each probe iteration.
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
            rows = []
            for st, T in zip(s.states, s.model, strict=True):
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
                rows.append(
                    {
                        "I": st.I,
                        "data": data,
                        "model": model,
                        "relative_error": rel,
                        "T11_deficit": data["T11"] - model["T11"],
                    }
                )
            fe = [
                {
                    "I": c.I,
                    "gamma_dot": c.gamma_dot,
                    "pressure": c.pressure,
                    "fe_stress": {k: c.T_fe[i, j] for k, (i, j) in _COMPONENTS.items()},
                    "fe_minus_0d": c.stress_difference,
                    "fabric_difference": c.fabric_difference,
                    "newton_iterations": c.newton_iterations,
                    "fabric_iterations": c.fabric_iterations,
                    "dofs": c.dofs,
                    "wall_time_s": c.wall_time,
                    "failure": c.failure,
                    "converged": c.failure is None and c.fixed_point_converged is not False,
                    "fixed_point_converged": c.fixed_point_converged,
                    "fabric_changes": c.fabric_changes,
                    "fixed_point_gain": c.fixed_point_gain,
                    "fixed_point_multiplier": c.fixed_point_multiplier,
                    "fixed_point_stable": c.fixed_point_stable,
                    "probe_iterations": c.probe_iterations,
                    "probe_deviations": c.probe_deviations,
                }
                for c in self.cases
                if c.r_g == r_g
            ]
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
                "unconstrained": _fit_summary(s.unconstrained, s.identifiable),
                "states": rows,
                "fe": fe,
            }
        out["worst_relative_error"] = worst
        return out


def _fit_summary(fit: FitResult | None, identifiable: bool) -> dict | None:
    if fit is None:
        return None
    phi, eta = fit.phi, fit.eta
    if not identifiable:
        phi, eta = fit.phi * (1.0 + 2.0 * fit.eta / 3.0), 0.0
    se = fit.stderr
    return {
        "phi": phi,
        "eta": eta,
        "phi_se": float(se[0]) if identifiable else float("nan"),
        "eta_se": float(se[1]) if identifiable else 0.0,
        "cost": fit.cost,
        "objective": fit.objective,
        "reduced_chi2": fit.reduced_chi2,
        "dissipative": bool(phi >= 0.0 and is_dissipative(eta, fit.nu, 3, fit.nu_weight)),
    }


def load_states(config: CalibrationBox) -> list[DemState]:
    """The 3-D states the scene fits: the mu_p filter applied, the fabric dropped unless measured is used."""
    states = [s for s in load_dem_csv(config.data_file) if s.dim == 3]
    if config.mu_p is not None:
        states = [s for s in states if s.mu_p is None or math.isclose(s.mu_p, config.mu_p)]
    if not states:
        raise ValueError(f"load_states: no 3-D states with mu_p = {config.mu_p} in {config.data_file}")
    if not config.use_measured_fabric:
        states = [replace(s, A=None) for s in states]
    return states


def fit_friction(states: list[DemState], alpha: float = 0.4) -> PowerLawFriction:
    """μ_s, μ_1 of μ(I) = μ_s + μ_1 I^α at fixed α, fitted to the spheres' T12 (= μ at T22 = -1).

    Linear least squares (:func:`~granular_fem.calibration.fit_mu_of_I`), weighted by
    the standard errors of T12 where every sphere state gives one; negative
    coefficients are clipped to 0 (the law needs μ_s, μ_1 >= 0).

    Raises:
        ValueError: fewer than two sphere states with distinct I.
    """
    spheres = [s for s in states if s.r_g == 0.0 and s.I is not None]
    I = np.array([s.I for s in spheres])
    if len(set(I.tolist())) < 2:
        raise ValueError(
            "fit_friction: μ(I) needs sphere (r_g = 0) states at two or more inertial numbers; "
            "give CalibrationBox(friction=...) instead"
        )
    se = [s.stderr("T12") for s in spheres]
    fit = fit_mu_of_I(I, [abs(s.T12) for s in spheres], None if None in se else se, alpha)
    return PowerLawFriction(float(max(fit.mu_s, 0.0)), float(max(fit.mu_1, 0.0)), alpha)


def calibrate(
    config: CalibrationBox, states: list[DemState] | None = None
) -> tuple[FrictionLaw, bool, dict[float, ShapeFit]]:
    """Fit φ(r_g), η(r_g): (friction, whether it was fitted, {r_g: ShapeFit})."""
    states = load_states(config) if states is None else states
    friction, fitted = config.friction, False
    if friction is None:
        friction, fitted = fit_friction(states, config.alpha), True
    template = StressLaw.thesis_3d(friction, 1.0, 0.0, d_g=config.d_g)
    free = fit_by_shape(states, template, weights=config.weights)
    fits = (
        fit_by_shape(states, template, weights=config.weights, admissible=True)
        if config.constraint == "admissible"
        else free
    )
    shapes = {}
    for r_g, fit in fits.items():
        rows = [s for s in states if float(s.r_g) == r_g]
        law, identifiable = fit.law, not GrainShape(r_g).is_sphere
        if not identifiable:
            phi = fit.phi * (1.0 + 2.0 * fit.eta / 3.0)
            law = replace(law, phi=phi, eta=0.0, allow_non_dissipative=False)
        model = np.array([model_stress(law, s) for s in rows])
        shapes[r_g] = ShapeFit(r_g, law, fit, rows, model, identifiable, unconstrained=free[r_g])
    return friction, fitted, shapes


def _inertial_number(state: DemState) -> float:
    """The state's I; the box needs one (:func:`solve_box`)."""
    if state.I is None:
        raise ValueError(
            f"CalibrationBox: the state at r_g = {state.r_g} has no inertial number; the box needs I > 0"
        )
    return state.I


def _median_state(states: list[DemState]) -> DemState:
    order = sorted(states, key=_inertial_number)
    return order[(len(order) - 1) // 2]


def solve_box(
    law: StressLaw,
    state: DemState,
    config: CalibrationBox,
    comm=None,
    xdmf_path: str | Path | None = None,
) -> BoxCase:
    """Solve the sheared box at the DEM state's I with ``law``; compare with the 0-D stress and fabric.

    The wall shear rate γ̇_w gives sqrt(2)|D|_δ = sqrt(γ̇_w² + 2δ²) = I sqrt(p/ρ_s)/d_g
    with p the 0-D pressure at T22 = -P_wall, so the FE law sees μ(I) of the state.
    """
    from mpi4py import MPI

    from ..fem import SolverOptions
    from .sheared_layer import ShearedLayer, build_sheared_layer, mean_stress

    comm = MPI.COMM_WORLD if comm is None else comm
    if state.I is None or state.I <= 0:
        raise ValueError(
            f"solve_box: the state at r_g = {state.r_g} has no inertial number; the box needs I > 0"
        )
    t0 = time.perf_counter()
    T_p = model_stress(law, state, normalisation="p")  # T/p at μ(I), independent of the rate otherwise
    p = config.P_wall / -T_p[1, 1]
    rate = state.I * math.sqrt(p / law.rho_s) / law.d_g
    gamma_w = state.shear_sign * math.sqrt(rate**2 - 2.0 * law.delta**2)
    T_0d = model_stress(law, state, gamma_dot=abs(gamma_w))
    shape = GrainShape(state.r_g)
    box = ShearedLayer(dim=3, gamma_dot=gamma_w, P_wall=config.P_wall, n=config.n, periodic=config.periodic)
    options = SolverOptions(
        linear_solver=config.linear_solver, petsc_options=BOX_PETSC_OPTIONS, fabric_tol=BOX_FABRIC_TOL
    )
    problem = build_sheared_layer(box, law, shape if law.needs_fabric else None, options, comm)
    problem.set_initial(velocity=lambda x: _perturbed_shear(x, gamma_w, box.height, box.length))
    L = np.zeros((3, 3))
    L[0, 1] = gamma_w
    A0 = shape.fabric_model().steady(L)
    assert isinstance(A0, np.ndarray)  # full_output=False
    if problem.fabric is not None:  # start from the 0-D fabric, not the isotropic one
        problem.fabric.set(np.broadcast_to(A0, (problem.fabric.num_nodes, 3, 3)))
    result: SteadyResult | SimpleNamespace
    if problem.fabric is None:
        result = problem.solve()
        newton, fabric_its, fixed = list(result.newton_iterations), 0, None
    else:
        fixed = box_fixed_point(problem, shape)
        result = SimpleNamespace(fabric=problem.fabric.A)
        newton, fabric_its = fixed.newton_iterations, fixed.iterations
    T_fe = mean_stress(problem) / config.P_wall
    fabric_diff = None
    if problem.fabric is not None:
        A = problem.fabric.values()[: problem.fabric.num_owned]
        fabric_diff = comm.allreduce(float(np.abs(A - A0).max(initial=0.0)), op=MPI.MAX)
    if xdmf_path is not None:
        _write_xdmf(problem, result, xdmf_path)
    dofs = problem.W.dofmap.index_map.size_global * problem.W.dofmap.index_map_bs
    case = BoxCase(
        r_g=state.r_g,
        I=state.I,
        gamma_dot=gamma_w,
        pressure=p,
        T_fe=T_fe,
        T_0d=T_0d,
        stress_difference=float(np.abs(T_fe - T_0d).max()),
        fabric_difference=fabric_diff,
        newton_iterations=newton,
        fabric_iterations=fabric_its,
        dofs=int(dofs),
        wall_time=0.0,
    )
    if fixed is not None:
        case.fixed_point_converged, case.fabric_changes = fixed.converged, fixed.changes
    if problem.fabric is not None and config.probe_fixed_point:
        probe = probe_fabric_fixed_point(problem, shape, config.probe_iterations)
        case.fixed_point_gain, case.fixed_point_stable = probe.gain, probe.stable
        case.fixed_point_multiplier = probe.multiplier
        case.probe_iterations, case.probe_deviations = probe.iterations, probe.deviations
    case.wall_time = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    problem.solver.destroy()
    return case


BOX_PETSC_OPTIONS = {"snes_force_iteration": True, "snes_atol": 1e-12}
"""SNES options of the box: at least one Newton step per momentum solve (a fabric update
changes the residual by less than the default absolute tolerance 1e-10 near the solution,
which would otherwise end the solve at once and stop the fixed point without iterating it)."""

PROBE_EPSILON = 1e-6
"""Size of the fabric perturbation of the fixed-point probe (max |δA|)."""

PROBE_RTOL = 1e-4
"""The probe stops once the fabric change is below PROBE_RTOL · PROBE_EPSILON (it came back)."""

BOX_FABRIC_TOL = 1e-9
"""The box's fixed-point tolerance on max |ΔA| (A is O(1), so it is a relative test). Tighter is not
reachable: with the momentum solved to the SNES tolerances the fabric change stagnates at 1e-10 to
2e-10 where the fixed point contracts slowly (gain 0.93 at r_g = 0.2, I = 0.1)."""


@dataclass(frozen=True)
class FixedPointProbe:
    """The steady fabric fixed point perturbed at its converged state (:func:`probe_fabric_fixed_point`).

    Attributes:
        gain: geometric mean of the ratios of the last three successive fabric
            changes max |A_{k+1} - A_k| (the first iterations carry the
            perturbation's non-dominant modes).
        multiplier: the signed ratio ⟨ΔA_{k+1}, ΔA_k⟩/⟨ΔA_k, ΔA_k⟩ of the last
            iteration: the dominant eigenvalue of the fixed-point map if it is real.
            Below -1 the iteration overshoots and under-relaxation would converge;
            above 1 no under-relaxation helps (1 + ω(μ - 1) > 1), and a fabric
            relaxing towards A_ss(L) at one scalar rate would move away from the
            homogeneous state (whether Nadler's equation itself does depends on its
            Jacobian in A, which the probe does not measure).
        stable: gain < 1 (the fixed point contracts), or the change fell below
            :data:`PROBE_RTOL` ε; False also if a momentum solve failed.
        iterations: fixed-point iterations run.
        deviations: ε, then the fabric change max |A_{k+1} - A_k| of each iteration.
        failure: why the probe stopped early (a momentum solve failed), or None.
    """

    gain: float
    stable: bool
    iterations: int
    deviations: list[float]
    multiplier: float = float("nan")
    failure: str | None = None


@dataclass(frozen=True)
class BoxFixedPoint:
    """The box's steady fabric fixed point (:func:`box_fixed_point`).

    Attributes:
        converged: max |ΔA| ≤ :data:`BOX_FABRIC_TOL` was reached.
        iterations: fabric updates made.
        changes: max |ΔA| of each update.
        newton_iterations: Newton iterations of each momentum solve.
    """

    converged: bool
    iterations: int
    changes: list[float]
    newton_iterations: list[int]


def box_fixed_point(problem, shape: GrainShape, max_it: int = 25) -> BoxFixedPoint:
    """The steady fabric fixed point of the box, from the fabric already set (the 0-D one).

    Momentum solve (at least one Newton step, :data:`BOX_PETSC_OPTIONS`), then
    A ← A_ss(L) and another momentum solve, until max |ΔA| ≤ :data:`BOX_FABRIC_TOL`.
    It stops early when the change has grown three times in a row to 100 times the
    tolerance (the fixed point is unstable there, :func:`probe_fabric_fixed_point`),
    and then restores the state of the first momentum solve (the homogeneous flow at
    the 0-D fabric), so that the stresses reported are those, flagged as unconverged.
    This is the loop of ``SteadyFlow.solve`` with the start, the Newton step after
    every fabric update and the stop on divergence that the box needs.
    """
    from mpi4py import MPI

    comm = problem.domain.comm
    field = problem.fabric
    n_own = field.num_owned
    newton = [problem.solver.solve()]
    first_w, first_A = problem.w.x.array.copy(), field.values()
    changes: list[float] = []
    converged = False
    for _ in range(max_it):
        A_old = field.values()
        A_new = shape.fabric_model().steady(field.velocity_gradient())
        change = comm.allreduce(float(np.abs(A_new - A_old)[:n_own].max(initial=0.0)), op=MPI.MAX)
        field.set(A_new)
        newton.append(problem.solver.solve())
        changes.append(change)
        if change <= BOX_FABRIC_TOL:
            converged = True
            break
        growing = len(changes) >= 4 and all(b > a for a, b in zip(changes[-4:-1], changes[-3:], strict=True))
        if growing and change > 100.0 * BOX_FABRIC_TOL:
            break
    if not converged:
        field.set(first_A)
        problem.w.x.array[:] = first_w
        problem.w.x.scatter_forward()
    return BoxFixedPoint(converged, len(changes), changes, newton)


def _hash_field(X: np.ndarray) -> np.ndarray:
    """A deterministic pseudo-random number in [-1, 1) per point (the same on any number of ranks)."""
    h = np.sin(X @ np.array([12.9898, 78.233, 37.719]) + 0.5) * 43758.5453
    return 2.0 * (h - np.floor(h)) - 1.0


def probe_fabric_fixed_point(problem, shape: GrainShape, max_it: int = 8) -> FixedPointProbe:
    """Perturb the converged fabric by ε and iterate the steady fixed point: does it come back?

    The steady solver's fabric is the local equilibrium A = A_ss(L) reached by the
    fixed point A_{k+1} = A_ss(L(v(A_k))) (:mod:`granular_fem.fem.steady`). Near its
    converged state the deviation δA_k obeys δA_{k+1} ≈ G δA_k; the ratio of
    successive max |δA_k| tends to the spectral radius of G (power iteration).
    The perturbation is traceless, symmetric, ε = :data:`PROBE_EPSILON` in size,
    pseudo-random per DG node (from its coordinates). Each momentum solve takes at
    least one Newton step (:data:`BOX_PETSC_OPTIONS`). The problem's velocity and
    fabric are restored afterwards.

    Returns:
        A :class:`FixedPointProbe`.
    """
    from mpi4py import MPI

    from ..fem.solver import SolveError

    comm = problem.domain.comm
    field = problem.fabric
    n_own = field.num_owned
    A_h = field.values()
    w_backup = problem.w.x.array.copy()
    X = field.space.tabulate_dof_coordinates()[: field.num_nodes]
    dA = np.zeros_like(A_h)
    for k, (i, j) in enumerate(((0, 0), (1, 1), (0, 1), (0, 2), (1, 2))):
        r = _hash_field(X + 0.37 * k)
        dA[:, i, j] += r
        if i != j:
            dA[:, j, i] += r
    dA[:, 2, 2] -= dA[:, 0, 0] + dA[:, 1, 1]
    dA *= PROBE_EPSILON / comm.allreduce(float(np.abs(dA[:n_own]).max(initial=0.0)), op=MPI.MAX)
    field.set(A_h + dA)
    changes, failure, multiplier = [PROBE_EPSILON], None, float("nan")
    prev = dA[:n_own]
    for _ in range(max_it):
        try:
            problem.solver.solve()
        except SolveError as exc:
            failure = f"momentum solve failed in the probe: {exc}"
            break
        A_old = field.values()
        A_new = shape.fabric_model().steady(field.velocity_gradient())
        delta = (A_new - A_old)[:n_own]
        change = comm.allreduce(float(np.abs(delta).max(initial=0.0)), op=MPI.MAX)
        num = comm.allreduce(float(np.sum(delta * prev)), op=MPI.SUM)
        den = comm.allreduce(float(np.sum(prev * prev)), op=MPI.SUM)
        multiplier, prev = num / den if den > 0 else float("nan"), delta
        field.set(A_new)
        changes.append(change)
        if change < PROBE_RTOL * PROBE_EPSILON or change > 1e4 * PROBE_EPSILON:
            break
    field.set(A_h)
    problem.w.x.array[:] = w_backup
    problem.w.x.scatter_forward()
    n = len(changes) - 1
    if n >= 4:
        gain = (changes[-1] / changes[-4]) ** (1.0 / 3.0)
    elif n >= 1:
        gain = (changes[-1] / changes[0]) ** (1.0 / n)
    else:
        gain = float("nan")
    stable = failure is None and (gain < 1.0 or changes[-1] < PROBE_RTOL * PROBE_EPSILON)
    deviations = changes
    return FixedPointProbe(float(gain), bool(stable), n, deviations, float(multiplier), failure)


def _failed_case(state, message: str) -> BoxCase:
    nan = float("nan")
    full = np.full((3, 3), nan)
    return BoxCase(state.r_g, state.I, nan, nan, full, full, nan, None, [], 0, 0, nan, failure=message)


def _perturbed_shear(x: np.ndarray, gamma_dot: float, H: float, length: float) -> np.ndarray:
    """Newton's start: v = γ̇ (y + 0.3 H s, 0.1 H sin(πx/l) sin(πy/H), 0), s = sin(πx/l) sin(πy/H) sin(πz/l).

    Not the answer, but flowing everywhere (∂v1/∂y ≥ 0.05 γ̇): from a start with a
    resting region (e.g. v1 = γ̇ y²/H) the first Newton step overshoots to p < 0
    there, where the law has no stiffness; the direct solver steps through that,
    the iterative one stagnates (docs/steady_3d_scaling.md).
    """
    sx, sy, sz = (np.sin(np.pi * x[0] / length), np.sin(np.pi * x[1] / H), np.sin(np.pi * x[2] / length))
    return gamma_dot * np.vstack([x[1] + 0.3 * H * sx * sy * sz, 0.1 * H * sx * sy, 0 * x[0]])


def _write_xdmf(problem, result, path) -> None:
    import ufl

    from ..fem.output import FIELD_NAMES, XDMFSeries

    v, p = ufl.split(problem.w)
    fields = {FIELD_NAMES["velocity"]: v, FIELD_NAMES["pressure"]: p, FIELD_NAMES["stress"]: problem.stress}
    if result.fabric is not None:
        fields[FIELD_NAMES["fabric"]] = result.fabric
    XDMFSeries(path, problem.domain.mesh, fields).write(0.0)


def run_calibration_box(
    config: CalibrationBox = CalibrationBox(),
    comm=None,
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
        say(
            f"r_g = {r_g:<5g} φ = {s.law.phi:.4f} ± {s.stderr[0]:.4f} "
            f" η = {s.law.eta:+.4f} ± {s.stderr[1]:.4f}"
            f"  cost = {s.fit.cost:.2e}"
            + ("" if s.identifiable else "  (spheres: φ(1 + 2η/3), η = 0)")
            + (
                f"  [unconstrained: η = {s.unconstrained.eta:+.4f}, cost = {s.unconstrained.cost:.2e}]"
                if s.identifiable and s.unconstrained is not None and s.unconstrained is not s.fit
                else ""
            )
        )
    xdmf_r_g = max(shapes) if xdmf_r_g is None else xdmf_r_g
    t1 = time.perf_counter()
    for r_g, s in shapes.items():
        todo = s.states if config.fe_states == "all" else [_median_state(s.states)]
        for state in todo:
            out = xdmf_path if (r_g == xdmf_r_g and state is _median_state(s.states)) else None
            try:
                case = solve_box(s.law, state, config, comm, out)
            except SolveError as exc:
                result.cases.append(_failed_case(state, str(exc)))
                if s.dissipative:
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
            fab = "" if case.fabric_difference is None else f", fabric {case.fabric_difference:.1e}"
            fp = ""
            if case.fixed_point_converged is False:
                fp = f"; fabric fixed point NOT CONVERGED (changes {case.fabric_changes[0]:.1e} -> "
                fp += f"{case.fabric_changes[-1]:.1e}; stresses at the 0-D fabric)"
            if case.fixed_point_stable is not None:
                fp += (
                    f"; fixed point {'stable' if case.fixed_point_stable else 'UNSTABLE'} "
                    f"(gain {case.fixed_point_gain:.3g}, multiplier {case.fixed_point_multiplier:+.3g}, "
                    f"{case.probe_iterations} probe iterations)"
                )
            say(
                f"FE r_g = {r_g:<5g} I = {state.I:<6g} max|T_fe - T_0d| = {case.stress_difference:.1e}{fab} "
                f"(Newton {case.newton_iterations}, {case.dofs} dofs, {case.wall_time:.1f} s){fp}"
            )
    result.fe_time = time.perf_counter() - t1
    return result


def plot_calibration(result: CalibrationBoxResult, out_dir: str | Path) -> list[Path]:
    """The thesis's Figures 2.1-2.4: T12, T11, T33 (data and model) and φ, η against r_g, as PNGs."""
    import matplotlib.pyplot as plt  # no display: matplotlib falls back to Agg itself

    from ..plots import save_figure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    r = np.array(sorted(result.shapes))
    Is = sorted({_inertial_number(st) for s in result.shapes.values() for st in s.states})
    colours = plt.cm.viridis(np.linspace(0.1, 0.85, len(Is)))
    tag = f"{result.source['kind']} data ({Path(result.source['file']).name})"
    paths = []
    for fig_no, (comp, (i, j)) in enumerate((("T12", (0, 1)), ("T11", (0, 0)), ("T33", (2, 2))), start=1):
        fig, ax = plt.subplots(figsize=(6.2, 4.4))
        for I, col in zip(Is, colours, strict=True):
            pick = [
                (s.r_g, st, T)
                for s in result.shapes.values()
                for st, T in zip(s.states, s.model, strict=True)
                if st.I == I
            ]
            rg = [x[0] for x in pick]
            ax.plot(rg, [getattr(x[1], comp) for x in pick], "o", color=col, label=f"data, I = {I:g}")
            ax.plot(rg, [x[2][i, j] for x in pick], "-", color=col, label=f"model, I = {I:g}")
        for c in result.cases:
            first = c is result.cases[0]
            ax.plot(c.r_g, c.T_fe[i, j], "x", color="k", ms=7, label="FE box" if first else None)
        title = f"{comp} against r_g (thesis Fig. 2.{fig_no})\n{tag}"
        ax.set(xlabel="r_g", ylabel=f"{comp} / |T22|", title=title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        paths.append(save_figure(fig, out_dir / f"fig2_{fig_no}_{comp}.png"))
    fig, ax = plt.subplots(figsize=(6.2, 4.4))
    ax.plot(r, [result.shapes[x].law.phi for x in r], "o-", label="φ (library, = φ_thesis/√2)")
    ax.plot(r, [result.shapes[x].law.eta for x in r], "s-", label="η")
    unconstrained = {
        x: u for x in r if result.shapes[x].identifiable and (u := result.shapes[x].unconstrained) is not None
    }
    free = list(unconstrained)
    if free and any(unconstrained[x] is not result.shapes[x].fit for x in free):
        ax.plot(
            free,
            [unconstrained[x].eta for x in free],
            "s--",
            mfc="none",
            label="η unconstrained",
        )
    ax.axhline(ETA_MIN[3], color="k", lw=0.8, ls="--", label="η = -3/4 (exact dissipation bound)")
    ax.set(xlabel="r_g", ylabel="parameter", title=f"fitted φ and η (thesis Fig. 2.4)\n{tag}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    paths.append(save_figure(fig, out_dir / "fig2_4_phi_eta.png"))
    return paths
