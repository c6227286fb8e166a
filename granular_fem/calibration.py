"""Steady calibration of the stress law: fit φ, η (optionally ν) to DEM stresses (thesis 2.3, 3.2).

For each DEM state (steady simple shear of grains of shape r_g) the model is:

1. the fabric: the measured one if the data give it, else the steady fabric of
   simple shear ``v = ±γ̇ x2 e1`` (thesis eq. 2.30, solved directly by
   :func:`granular_fem.fabric.steady_fabric` with Nadler's λ(r_g), ψ(r_g));
   the shear direction is the sign of the data's T12;
2. the stress T/p of the law (:mod:`granular_fem.stress`, ``MODEL.md``
   section 3), with μ = μ(I) of the law's friction at the state's inertial
   number (I = 0, the quasi-static limit, when the data give none);
3. **normalisation**: the model stress is divided by its own |T22|, so that the
   model has ``T22 = -1`` exactly like the data (which are normalised by
   ``|T22| = P_applied``). Model and data are then compared at the same
   confining stress, as in the experiment; the thesis instead compared the
   model at p = 1 (its Table 3.1 lists a model T22 of -0.80).

The parameters minimise the thesis's cost (2.34), summed over the states::

    C = α (T12_m - T12_e)² + β (T11_m - T11_e)² + κ (T33_m - T33_e)²,   α = 3, β = κ = 1,

without the T33 term for 2-D data. ν follows the thesis unless fitted: ν = 0
in 3-D (eq. 2.29), ν = η in 2-D (eq. 3.11).

Since τ/p = φ [S0 + η S1 + ν S2] with S0, S1, S2 the stresses of the law at
(φ, η, ν) = (1, 0, 0), (1, 1, 0) - S0, (1, 0, 1) - S0 (evaluated once per state
with :func:`granular_fem.stress.deviatoric_stress`), the fit needs no further
calls of the law; the result is re-evaluated with the full law at the end.

DEM data (CSV)
--------------
One row per steady state; lines starting with ``#`` are comments (give the
source there). Columns (header names exact; ``[...]`` optional, empty cells
allowed)::

    dim            2 or 3
    r_g            shape ratio (l - d)/(l + d); or give aspect_ratio Q = l/d only
    [aspect_ratio] Q = l/d; checked against r_g when both are given
    [mu_p]         interparticle friction coefficient (metadata)
    [I]            inertial number of the state (μ(I) is evaluated there)
    T11, T12, T22  stresses normalised by |T22| (T22 = -1; rescaled if not)
    [T33]          3-D only
    [A11, A12, A22, A33, A13, A23]  measured fabric (A13 = A23 = 0 if absent)
    [<name>_se]    standard error of column <name> (for I, T11, T12, T33, the A
                   components, mu, N1_over_P, N2_over_P): > 0, of the normalised
                   value (T/|T22|), its value column must be present. mu_se,
                   N1_over_P_se, N2_over_P_se become T12_se, T11_se, T33_se
                   (T22 = -1 is exact by the normalisation).

Instead of T11, T12, T22, T33 a row may give ``mu`` (= T12/|T22|, thesis 2.31
with the sign of the shear), ``N1_over_P`` = (T11 - T22)/|T22| and
``N2_over_P`` = (T22 - T33)/|T22| (thesis 2.32-2.33; 2.32 prints T12 where T11
is meant: N1 = T11 - T22); the stresses are rebuilt with T22 = -1.

Standard errors, where the rows give them, weight the fit (``use_se``): each
term of (2.34) is divided by the variance of its datum,
``C_σ = Σ α (ΔT12/σ12)² + β (ΔT11/σ11)² + κ (ΔT33/σ33)²`` (α, β, κ still weight
the components; weights = (1, 1, 1) is the plain χ²), and the standard errors
of the fitted parameters propagate them (linearised, sandwich form
``H⁻¹ Jᵀ Σ J H⁻¹`` with J the Jacobian of the weighted residuals, H = JᵀJ).
Without standard errors the parameters' covariance uses the residual scatter.
:attr:`FitResult.cost` is always the unweighted thesis cost (2.34).

Beside the stress fit: :func:`fit_mu_of_I` fits μ(I) = μ_s + μ_1 I^α (weighted
least squares, α fixed or free) and :func:`fit_fabric_parameters` fits λ, ψ of
the fabric equation to measured steady fabrics.

The shipped data set ``data/trulsson2018_thesis_table31.csv`` is the one DEM
state the thesis quotes (its Table 3.1: Trulsson 2018, 2-D ellipses, Q = 3);
``data/dem_yade_clumps3d.csv`` is the project's own 3-D DEM data (Yade,
``benchmarks/dem``, docs/dem.md), with standard errors.
"""

from __future__ import annotations

import csv
import math
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np
from scipy.optimize import least_squares

from .fabric import check_fabric, steady_fabric
from .friction import ConstantFriction, FrictionLaw
from .options import NuWeight
from .shape import GrainShape
from .stress import (
    NonDissipativeWarning,
    StressLaw,
    cauchy_stress,
    deviatoric_stress,
    dissipation_density,
    dissipation_margin,
    dissipation_region,
    is_dissipative,
)
from .validate import is_real

Normalisation = Literal["T22", "p"]
"""How the model stress is compared with the data (:func:`model_stress`)."""

__all__ = [
    "DemState",
    "FitResult",
    "DATA_DIR",
    "TRULSSON_2018",
    "load_dem_csv",
    "stresses_from_ratios",
    "model_stress",
    "fit_parameters",
    "fit_by_shape",
    "MuIFit",
    "fit_mu_of_I",
    "FabricFit",
    "fit_fabric_parameters",
    "RelaxationFit",
    "fit_relaxation",
]

DATA_DIR = Path(__file__).resolve().parent / "data"
"""Directory of the data files shipped with the package."""

TRULSSON_2018 = DATA_DIR / "trulsson2018_thesis_table31.csv"
"""The thesis's Table 3.1 DEM state (Trulsson 2018, 2-D ellipses, r_g = 0.5)."""

DEM_CSV_COLUMNS = (
    "dim",
    "r_g",
    "aspect_ratio",
    "mu_p",
    "I",
    "T11",
    "T12",
    "T22",
    "T33",
    "A11",
    "A12",
    "A22",
    "A33",
    "A13",
    "A23",
)
"""Columns of a DEM state file in the stress form, in the order the project's writers use
(benchmarks/dem/analysis.py); :func:`load_dem_csv` also accepts the ratio form
(``mu``, ``N1_over_P``, ``N2_over_P`` instead of T11, T12, T33) and ``*_se`` columns."""

DEM_SE_COLUMNS = ("I", "T11", "T12", "T33", "A11", "A12", "A22", "A33", "A13", "A23")
"""Quantities whose standard errors (``<name>_se``) a :class:`DemState` carries."""

_COLUMNS = set(DEM_CSV_COLUMNS) | {"mu", "N1_over_P", "N2_over_P"}
_SE_OF = DEM_SE_COLUMNS + ("mu", "N1_over_P", "N2_over_P")
_COLUMNS |= {f"{n}_se" for n in _SE_OF}
_SE_KEYS = DEM_SE_COLUMNS


def stresses_from_ratios(mu: float, N1_over_P: float, N2_over_P: float | None = None) -> dict[str, float]:
    """DEM stresses from the ratios papers report (thesis 2.31-2.33), with T22 = -1.

    ``T12 = mu`` (its sign is the shear direction), ``T11 = T22 + N1/P``,
    ``T33 = T22 - N2/P``, where P = |T22| (2.32 prints T12 for T11: N1 = T11 - T22).

    Args:
        mu: T12/|T22|.
        N1_over_P: (T11 - T22)/|T22|.
        N2_over_P: (T22 - T33)/|T22| (3-D), or None.

    Returns:
        ``{"T11", "T12", "T22"[, "T33"]}``.
    """
    out = {"T11": -1.0 + N1_over_P, "T12": float(mu), "T22": -1.0}
    if N2_over_P is not None:
        out["T33"] = -1.0 - N2_over_P
    return out


@dataclass(frozen=True)
class DemState:
    """One steady simple-shear state measured by DEM, normalised so that T22 = -1.

    Attributes:
        dim: 2 or 3.
        r_g: shape ratio in (-1, 1).
        T11, T12, T22: stresses / |T22| (T22 becomes -1; others rescaled on construction).
        T33: stress / |T22| (3-D), or None.
        aspect_ratio: Q = l/d, or None.
        mu_p: interparticle friction (metadata), or None.
        I: inertial number, or None (quasi-static).
        A: measured fabric ((dim, dim), tr = 1, PSD), or None.
        pressure_scale: the |T22| the given stresses were divided by.
        se: standard errors ``{name: value}`` of some of I, T11, T12, T33 (of the
            normalised stresses) and the A components, or None. Rescaled with the
            stresses if T22 != -1.
    """

    dim: int
    r_g: float
    T11: float
    T12: float
    T22: float
    T33: float | None = None
    aspect_ratio: float | None = None
    mu_p: float | None = None
    I: float | None = None
    A: np.ndarray | None = field(default=None, compare=False)
    pressure_scale: float = 1.0
    se: dict[str, float] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise ValueError(f"DemState: dim = {self.dim!r}; must be 2 or 3")
        GrainShape(self.r_g)  # validates r_g
        vals = [self.T11, self.T12, self.T22] + ([self.T33] if self.T33 is not None else [])
        if not all(is_real(v) and math.isfinite(v) for v in vals):
            raise ValueError(f"DemState: stresses {vals} must be finite numbers")
        if not self.T22 < 0.0:
            raise ValueError(f"DemState: T22 = {self.T22!r} must be negative (compressive, T22 = -P_applied)")
        if self.dim == 2 and self.T33 is not None:
            raise ValueError("DemState: a 2-D state has no T33")
        if self.I is not None and not (math.isfinite(self.I) and self.I >= 0.0):
            raise ValueError(f"DemState: I = {self.I!r} must be >= 0")
        scale = -float(self.T22)
        se = None if self.se is None else dict(self.se)
        if se is not None:
            bad = sorted(set(se) - set(_SE_KEYS))
            if bad:
                raise ValueError(
                    f"DemState: standard errors of {bad} are not known; allowed: {list(_SE_KEYS)}"
                )
            for k, v in se.items():
                if not (is_real(v) and math.isfinite(v) and v > 0.0):
                    raise ValueError(
                        f"DemState: the standard error of {k} is {v!r}; it must be a positive number"
                    )
            if "T33" in se and self.T33 is None:
                raise ValueError("DemState: a standard error of T33 without T33")
        if scale != 1.0:
            for name in ("T11", "T12", "T22", "T33"):
                v = getattr(self, name)
                if v is not None:
                    object.__setattr__(self, name, float(v) / scale)
            object.__setattr__(self, "pressure_scale", self.pressure_scale * scale)
            if se is not None:
                se.update({k: v / scale for k, v in se.items() if k.startswith("T")})
        object.__setattr__(self, "se", se)
        if self.A is not None:
            A = np.array(self.A, dtype=float)
            if A.shape != (self.dim, self.dim):
                raise ValueError(f"DemState: A has shape {A.shape}; expected ({self.dim}, {self.dim})")
            check_fabric(A, tol=1e-6)
            A.setflags(write=False)
            object.__setattr__(self, "A", A)

    def stderr(self, name: str) -> float | None:
        """The standard error of ``name`` (e.g. "T12", "A11"), or None if not given."""
        return None if self.se is None else self.se.get(name)

    @property
    def shear_sign(self) -> float:
        """+1 if T12 ≥ 0 (∂v1/∂x2 > 0), else -1."""
        return 1.0 if self.T12 >= 0.0 else -1.0

    @property
    def stress(self) -> np.ndarray:
        """The normalised Cauchy stress, (dim, dim); T13 = T23 = 0 in simple shear."""
        T = np.zeros((self.dim, self.dim))
        T[0, 0], T[0, 1], T[1, 0], T[1, 1] = self.T11, self.T12, self.T12, self.T22
        if self.dim == 3:
            T[2, 2] = np.nan if self.T33 is None else self.T33
        return T


def _cell(row: dict, name: str) -> float | None:
    v = row.get(name)
    if v is None or str(v).strip() == "":
        return None
    try:
        return float(v)
    except ValueError:
        raise ValueError(f"load_dem_csv: column {name!r} holds {v!r}, not a number") from None


def load_dem_csv(path: str | Path) -> list[DemState]:
    """Read DEM steady states from a CSV file (schema in the module docstring).

    Args:
        path: the file.

    Returns:
        One :class:`DemState` per data row.

    Raises:
        ValueError: an unknown column, a missing required value, or an
            inconsistent r_g / aspect_ratio pair.
    """
    path = Path(path)
    with path.open(newline="", encoding="utf-8-sig") as fh:  # -sig: a spreadsheet's byte-order mark
        lines = [(n, ln) for n, ln in enumerate(fh, 1) if ln.strip() and not ln.lstrip().startswith("#")]
    reader = csv.DictReader(ln for _, ln in lines)
    cols = set(reader.fieldnames or ())
    unknown = cols - _COLUMNS
    if unknown:
        raise ValueError(
            f"load_dem_csv({path.name}): unknown column(s) {sorted(unknown)}; allowed: {sorted(_COLUMNS)}"
        )
    orphans = sorted(c for c in cols if c.endswith("_se") and c[:-3] not in cols)
    if orphans:
        raise ValueError(
            f"load_dem_csv({path.name}): standard-error column(s) {orphans} without their value column"
        )
    states = []
    for k, row in enumerate(reader):
        where = f"load_dem_csv({path.name}), data row {k + 1} (line {lines[reader.line_num - 1][0]})"
        if None in row:  # DictReader's key for the values beyond the header's columns
            assert reader.fieldnames is not None  # a data row implies a header
            extra, n_cols = len(row[None]), len(reader.fieldnames)
            raise ValueError(f"{where}: {extra} more values than the {n_cols} columns of the header")
        dim = _cell(row, "dim")
        if dim is None:
            raise ValueError(f"{where}: dim is missing")
        r_g, Q = _cell(row, "r_g"), _cell(row, "aspect_ratio")
        if r_g is None and Q is None:
            raise ValueError(f"{where}: give r_g or aspect_ratio")
        if r_g is None:
            assert Q is not None  # one of r_g, Q is given (checked above)
            r_g = (Q - 1.0) / (Q + 1.0)
        elif Q is not None and abs((Q - 1.0) / (Q + 1.0) - r_g) > 1e-3:
            raise ValueError(
                f"{where}: r_g = {r_g} and aspect_ratio = {Q} disagree "
                f"((Q-1)/(Q+1) = {(Q - 1) / (Q + 1):.4f})"
            )
        T = {n: _cell(row, n) for n in ("T11", "T12", "T22", "T33")}
        se_cells = {n: _cell(row, f"{n}_se") for n in _SE_KEYS}
        for ratio, comp in (("mu", "T12"), ("N1_over_P", "T11"), ("N2_over_P", "T33")):
            v = _cell(row, f"{ratio}_se")
            if v is not None and T["T11"] is None and T["T12"] is None:
                se_cells[comp] = v
        se: dict[str, float] = {n: v for n, v in se_cells.items() if v is not None}
        if int(dim) != 3:
            se.pop("T33", None)
        if T["T11"] is None and T["T12"] is None:
            mu, n1, n2 = _cell(row, "mu"), _cell(row, "N1_over_P"), _cell(row, "N2_over_P")
            if mu is None or n1 is None:
                raise ValueError(f"{where}: give T11, T12, T22 (normalised) or mu and N1_over_P")
            T.update(stresses_from_ratios(mu, n1, n2))
        missing = [n for n in ("T11", "T12", "T22") if T[n] is None]
        if missing:
            raise ValueError(f"{where}: missing {missing}")
        T11, T12, T22 = T["T11"], T["T12"], T["T22"]
        assert T11 is not None and T12 is not None and T22 is not None  # none is missing (above)
        A = None
        if _cell(row, "A11") is not None:
            d = int(dim)
            A = np.zeros((d, d))
            for n, (i, j) in (
                ("A11", (0, 0)),
                ("A12", (0, 1)),
                ("A22", (1, 1)),
                ("A33", (2, 2)),
                ("A13", (0, 2)),
                ("A23", (1, 2)),
            ):
                if max(i, j) < d:
                    v = _cell(row, n)
                    if v is None and n in ("A12", "A22") or (v is None and n == "A33" and d == 3):
                        raise ValueError(f"{where}: fabric column {n} is missing")
                    A[i, j] = A[j, i] = 0.0 if v is None else v
        try:
            state = DemState(
                dim=int(dim),
                r_g=float(r_g),
                T11=T11,
                T12=T12,
                T22=T22,
                T33=T["T33"] if int(dim) == 3 else None,
                aspect_ratio=Q,
                mu_p=_cell(row, "mu_p"),
                I=_cell(row, "I"),
                A=A,
                se=se or None,
            )
        except ValueError as err:
            raise ValueError(f"{where}: {err}") from None
        states.append(state)
    if not states:
        raise ValueError(f"load_dem_csv({path.name}): no data rows")
    return states


# ----------------------------------------------------------------------------
# Model
# ----------------------------------------------------------------------------


def _quiet_replace(law: StressLaw, **changes) -> StressLaw:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NonDissipativeWarning)
        return replace(law, **changes)


def _state_flow(state: DemState, gamma_dot: float) -> np.ndarray:
    L = np.zeros((state.dim, state.dim))
    L[0, 1] = state.shear_sign * abs(gamma_dot)
    return L


def _state_fabric(state: DemState, L: np.ndarray, shape: GrainShape | None) -> np.ndarray:
    if state.A is not None:
        return np.array(state.A)
    s = shape if shape is not None else GrainShape(state.r_g)
    A = s.fabric_model().steady(L)
    assert isinstance(A, np.ndarray)  # full_output=False
    return A


def model_stress(
    law: StressLaw,
    state: DemState,
    gamma_dot: float = 1.0,
    shape: GrainShape | None = None,
    normalisation: Normalisation = "T22",
) -> np.ndarray:
    """The law's steady simple-shear stress for a DEM state, normalised like the data.

    Args:
        law: the stress law (its friction is evaluated at ``state.I``, or I = 0).
        state: the DEM state (dimension, r_g, shear direction, optional fabric).
        gamma_dot: |∂v1/∂x2| of the model flow (1/s); matters only for the
            ``"rate"`` weight of the ν-term (w = |D|/γ̇_ref = γ̇/(sqrt(2) γ̇_ref)).
        shape: λ, ψ of the fabric equation; default Nadler's for ``state.r_g``.
        normalisation: ``"T22"`` (default): T/|T22| of the model, so that the
            model's T22 = -1 like the data's; ``"p"``: T/p, the model at
            p = |T22_DEM| (the thesis's Table 3.1 convention, model T22 ≠ -1).

    Returns:
        (dim, dim) array, ``T/|T22|`` or ``T/p``.

    Raises:
        ValueError: the model's T22 is not compressive (τ22/p ≥ 1).
    """
    _check_normalisation(normalisation)
    L = _state_flow(state, gamma_dot)
    A = _state_fabric(state, L, shape)
    return _law_stress(law, state, L, A, normalisation)


def _check_normalisation(normalisation: Normalisation) -> None:
    if normalisation not in ("T22", "p"):
        raise ValueError(
            f"normalisation = {normalisation!r}; use 'T22' (model T22 = -1) or 'p' (model at p = |T22|)"
        )


def _law_at_state(law: StressLaw, state: DemState) -> StressLaw:
    """The law with μ frozen at μ(I) of the state (I = 0 if not given)."""
    mu = float(law.friction.mu(0.0 if state.I is None else state.I))
    return _quiet_replace(law, friction=ConstantFriction(mu))


def _law_stress(
    law: StressLaw, state: DemState, L: np.ndarray, A: np.ndarray, normalisation: Normalisation = "T22"
) -> np.ndarray:
    T = cauchy_stress(_law_at_state(law, state), L, A, 1.0)
    if normalisation == "p":
        return T
    if not T[1, 1] < 0.0:
        raise ValueError(
            f"model_stress: the model's T22/p = {T[1, 1]:.3g} is not compressive; it cannot be normalised"
        )
    return T / -T[1, 1]


def _basis(law: StressLaw, state: DemState, L: np.ndarray, A: np.ndarray) -> np.ndarray:
    """(3, d, d): τ/p for (φ, η, ν) = (1, 0, 0); and the η and ν parts at unit coefficient."""
    base = _quiet_replace(_law_at_state(law, state), phi=1.0, eta=0.0, nu=0.0)
    S0 = deviatoric_stress(base, L, A, 1.0)
    S1 = deviatoric_stress(_quiet_replace(base, eta=1.0), L, A, 1.0) - S0
    S2 = deviatoric_stress(_quiet_replace(base, nu=1.0), L, A, 1.0) - S0
    return np.stack([S0, S1, S2])


@dataclass(frozen=True)
class FitResult:
    """Result of :func:`fit_parameters`.

    Attributes:
        phi: φ (library convention; ``phi_thesis = c φ``).
        eta: η.
        nu: ν (= η in 2-D and 0 in 3-D unless fitted).
        cost: the thesis's cost (2.34) summed over the states.
        residuals: (n, 3) model - data for (T11, T12, T33), normalised by |T22|
            (NaN where the data have no such component).
        relative_errors: (n, 3) |model - data| / |data| for (T11, T12, T33).
        model: (n, d, d) normalised model stresses.
        law: the fitted :class:`~granular_fem.stress.StressLaw`.
        fabric: (n, d, d) the fabrics used (measured or steady).
        weights: (α, β, κ).
        nu_weight: "unit" or "rate".
        fit_nu: whether ν was a free parameter.
        normalisation: "T22" or "p" (see :func:`model_stress`).
        dissipative: φ ≥ 0, (η, ν) inside the exact dissipation region of the law
            (:func:`~granular_fem.stress.is_dissipative`: T:D ≥ 0 for every fabric and
            flow; 3-D, ν = 0: η ≥ -3/4) and T:D ≥ 0 at every fitted state.
        success: the optimiser's flag.
        message: the optimiser's message.
        se_weighted: whether the residuals were divided by the data's standard errors.
        objective: the minimised cost (= cost unless se_weighted: then C_σ of the
            module docstring).
        covariance: covariance of the fitted parameters (φ, η[, ν]), linearised at
            the optimum: propagated from the data's standard errors if
            se_weighted, else from the residual scatter (NaN without spare data).
        reduced_chi2: Σ ((model - data)/σ)² / (n - p) over the fitted components
            if se_weighted (≫ 1: the model does not fit within the errors), else NaN.
        constrained: whether the fit was constrained (``eta_bounds`` or ``admissible``).
        at_bound: the optimum lies on a constraint (η on a bound, or |ν| = ν_max(η));
            the covariance is then the linearised one of the unconstrained problem
            at that point, not a confidence region of the constrained fit.
    """

    phi: float
    eta: float
    nu: float
    cost: float
    residuals: np.ndarray
    relative_errors: np.ndarray
    model: np.ndarray
    law: StressLaw
    fabric: np.ndarray
    weights: tuple[float, float, float]
    nu_weight: NuWeight
    fit_nu: bool
    normalisation: Normalisation
    dissipative: bool
    success: bool
    message: str
    se_weighted: bool = False
    objective: float = float("nan")
    covariance: np.ndarray | None = None
    reduced_chi2: float = float("nan")
    constrained: bool = False
    at_bound: bool = False

    @property
    def phi_thesis(self) -> float:
        """φ in the thesis's convention, c φ (= sqrt(2) φ by default)."""
        return self.law.c * self.phi

    @property
    def stderr(self) -> np.ndarray:
        """Standard errors of (φ, η[, ν]) from :attr:`covariance` (NaN if unknown)."""
        if self.covariance is None:
            return np.full(3 if self.fit_nu else 2, np.nan)
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))


def fit_parameters(
    rows: list[DemState],
    law_template: StressLaw | FrictionLaw | None = None,
    nu_weight: NuWeight | None = None,
    fit_nu: bool = False,
    weights: tuple[float, float, float] = (3.0, 1.0, 1.0),
    *,
    friction: FrictionLaw | None = None,
    gamma_dot: float = 1.0,
    shape: GrainShape | None = None,
    x0: tuple[float, ...] | None = None,
    normalisation: Normalisation = "T22",
    use_se: bool | None = None,
    eta_bounds: tuple[float, float] | None = None,
    admissible: bool = False,
) -> FitResult:
    """Fit φ, η (and optionally ν) of the stress law to DEM states by minimising (2.34).

    All rows share one set of parameters (fit one shape ratio at a time, or use
    :func:`fit_by_shape`). See the module docstring for the model and the
    normalisation (model T22 = -1).

    Args:
        rows: DEM states, all of one dimension.
        law_template: a :class:`StressLaw` whose other settings (friction, c,
            ν weight, γ̇_ref, δ, ...) are kept, or a friction law.
        nu_weight: "unit" or "rate"; overrides the template's.
        fit_nu: fit ν as a third parameter (else ν = η in 2-D, 0 in 3-D). In
            2-D simple shear the η-term equals η N for every fabric (2-D
            identity N A + A N = (N:A) 1 + N for traceless N and tr A = 1), so
            only φ(1 + η) and φν are identifiable (thesis section 3.2): with
            ``fit_nu`` a 2-D fit returns one point of a line of equal cost.
        weights: (α, β, κ) of the cost (2.34).
        friction: alternative to ``law_template``.
        gamma_dot: |γ̇| of the model shear (1/s), for the "rate" weight.
        shape: λ, ψ for the steady fabric (default Nadler's of each row's r_g).
        x0: starting point (φ, η[, ν]); default: several starts.
        normalisation: ``"T22"`` (default, model T22 = -1) or ``"p"`` (model at
            p = |T22_DEM|, the thesis's convention); see :func:`model_stress`.
        use_se: divide each residual by the datum's standard error (module
            docstring). None (default): if every fitted datum (T11, T12 and, in
            3-D, T33 of every row) has one; True: require them; False: ignore them.
        eta_bounds: (lower, upper) bounds on η (either may be ±inf).
        admissible: constrain (η, ν) to the exact dissipation region of the law
            (:func:`~granular_fem.stress.dissipation_region`: T:D ≥ 0 for every
            fabric and flow). With ν fixed it is a bound on η (3-D ν = 0: η ≥ -3/4;
            2-D ν = η, "unit": η ≥ -(2 - √2)); with ``fit_nu`` the fit runs in
            (φ, η, t), ν = t ν_max(η), |t| ≤ 1. The "rate" weight admits no ν ≠ 0,
            so it cannot be combined with a fitted or 2-D (ν = η) ν.

    Returns:
        A :class:`FitResult`.

    Raises:
        ValueError: no rows, mixed dimensions, bad weights, empty bounds, an
            admissible fit that cannot exist (the "rate" weight with ν ≠ 0), or
            standard errors given for some fitted data but not all (with
            ``use_se`` None or True).
    """
    rows = list(rows)
    if not rows:
        raise ValueError("fit_parameters: no DEM states given")
    dims = {r.dim for r in rows}
    if len(dims) != 1:
        raise ValueError(
            f"fit_parameters: the states mix dimensions {sorted(dims)}; fit each dimension separately"
        )
    d = dims.pop()
    if isinstance(law_template, StressLaw):
        template = law_template
    else:
        fr = law_template if law_template is not None else friction
        if fr is None:
            raise ValueError("fit_parameters: give law_template (a StressLaw or a friction law) or friction")
        template = StressLaw(fr)
    if nu_weight is not None:
        template = _quiet_replace(template, nu_weight=nu_weight)
    _check_normalisation(normalisation)
    a_w, b_w, k_w = (float(w) for w in weights)
    if min(a_w, b_w, k_w) < 0.0:
        raise ValueError(f"fit_parameters: weights {weights} must be >= 0")

    fabrics, bases, data_rows = [], [], []
    for r in rows:
        L = _state_flow(r, gamma_dot)
        A = _state_fabric(r, L, shape)
        fabrics.append(A)
        bases.append(_basis(template, r, L, A))
        data_rows.append((r.T11, r.T12, np.nan if r.T33 is None else r.T33))
    data = np.array(data_rows)
    sw = np.sqrt([b_w, a_w, k_w])
    sigma_rows, have = [], 0
    for r in rows:
        comps = ("T11", "T12") + (("T33",) if r.dim == 3 and r.T33 is not None else ())
        got = [r.stderr(c) for c in comps]
        have += sum(g is not None for g in got)
        sigma_rows.append([np.nan if g is None else g for g in got] + [np.nan] * (3 - len(got)))
    sigma = np.array(sigma_rows)
    n_fitted = sum(2 + (r.dim == 3 and r.T33 is not None) for r in rows)
    if use_se is None:
        if 0 < have < n_fitted:
            raise ValueError(
                f"fit_parameters: standard errors are given for {have} of the {n_fitted} fitted data "
                "(T11, T12, T33 of each row); give them for all, or pass use_se=False to ignore them"
            )
        use_se = have == n_fitted
    elif use_se and have < n_fitted:
        raise ValueError(
            f"fit_parameters: use_se=True but only {have} of the {n_fitted} fitted data have a standard error"
        )
    scale = sigma if use_se else np.ones_like(sigma)

    nx = 3 if fit_nu else 2
    lo = [0.0, -5.0, -10.0][:nx]
    hi = [1e3, 5.0, 10.0][:nx]
    if eta_bounds is not None:
        lo[1], hi[1] = max(lo[1], float(eta_bounds[0])), min(hi[1], float(eta_bounds[1]))
    region = dissipation_region(d, template.nu_weight)
    through_t = bool(admissible and fit_nu)  # ν = t ν_max(η), |t| ≤ 1
    if admissible:
        if template.nu_weight == "rate" and (fit_nu or d == 2):
            raise ValueError(
                "fit_parameters: admissible=True with the 'rate' weight allows only nu = 0 (no nu != 0 "
                "dissipates at every rate); use nu_weight='unit', or fit_nu=False in 3-D"
            )
        if d == 2 and not fit_nu:  # ν = η: 1 + η ≥ |η|/√2
            lo[1] = max(lo[1], -1.0 / (1.0 + 1.0 / math.sqrt(2.0)))
        else:
            lo[1] = max(lo[1], region.eta_min)
        if through_t:
            lo[2], hi[2] = -1.0, 1.0
    if lo[1] >= hi[1]:
        raise ValueError(f"fit_parameters: the bounds on eta [{lo[1]:g}, {hi[1]:g}] are empty")

    def params(x):
        phi, eta = x[0], x[1]
        if through_t:
            nu = x[2] * region.nu_max(eta)
        else:
            nu = x[2] if fit_nu else (eta if d == 2 else 0.0)
        return phi, eta, nu

    def residual_p(phi, eta, nu):
        out = []
        for S, (t11, t12, t33), sc in zip(bases, data, scale, strict=True):
            d_ = S.shape[-1]
            T = -np.eye(d_) + phi * (S[0] + eta * S[1] + nu * S[2])
            if normalisation == "T22":
                T = T / -min(T[1, 1], -1e-3)  # (kept finite where T22 >= 0)
            out += [sw[0] * (T[0, 0] - t11) / sc[0], sw[1] * (T[0, 1] - t12) / sc[1]]
            if d_ == 3 and not math.isnan(t33):
                out.append(sw[2] * (T[2, 2] - t33) / sc[2])
        return np.array(out)

    def residual(x):
        return residual_p(*params(x))

    def start(s):
        x = np.array(s[:nx], dtype=float)
        if through_t:
            x[2] = x[2] / max(region.nu_max(float(np.clip(x[1], lo[1], hi[1]))), 1e-12)
        return np.clip(x, lo, hi)

    starts = (
        [tuple(x0)]
        if x0 is not None
        else [s[:nx] for s in ((1.0, 0.0, 0.0), (2.0, -0.3, -0.3), (3.0, 0.3, 0.3), (0.5, -0.6, 0.5))]
    )
    best = None
    for s in starts:
        sol = least_squares(
            residual,
            start(s),
            bounds=(lo, hi),
            method="trf",
            x_scale="jac",
            ftol=1e-15,
            xtol=1e-15,
            gtol=1e-15,
            max_nfev=2000,
        )
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None  # starts is never empty
    phi, eta, nu = params(best.x)
    nu_checked = nu if template.nu_weight == "unit" else 0.0  # what StressLaw checks
    law = _quiet_replace(
        template,
        phi=float(phi),
        eta=float(eta),
        nu=float(nu),
        allow_non_dissipative=bool(
            template.allow_non_dissipative or dissipation_margin(eta, nu_checked, template.dim or 3) < 0.0
        ),
    )

    models, res_rows, rel, diss = [], [], [], []
    for r, A, (t11, t12, t33) in zip(rows, fabrics, data, strict=True):
        L = _state_flow(r, gamma_dot)
        T = _law_stress(law, r, L, A, normalisation)  # the full law, not the basis
        diss.append(float(dissipation_density(_law_at_state(law, r), L, A, 1.0)))
        models.append(T)
        m = np.array([T[0, 0], T[0, 1], T[2, 2] if r.dim == 3 else np.nan])
        e = np.array([t11, t12, t33])
        res_rows.append(m - e)
        with np.errstate(divide="ignore", invalid="ignore"):
            rel.append(np.abs(m - e) / np.abs(e))
    res = np.array(res_rows)
    cost = float(np.nansum(np.array([b_w, a_w, k_w]) * res**2))
    objective = float(np.nansum(np.array([b_w, a_w, k_w]) * (res / scale) ** 2))
    if not math.isclose(objective, 2.0 * best.cost, rel_tol=1e-8, abs_tol=1e-14):
        raise RuntimeError(
            f"fit_parameters: the law re-evaluated at the optimum gives cost {objective:.6g}, the fit "
            f"{2 * best.cost:.6g}: the stress law is not linear in (φ, φη, φν) as assumed"
        )
    # linearised covariance (sandwich): δx = -H⁻¹ Jᵀ δr, δr_k = -sqrt(w_k) δe_k / s_k
    J = np.asarray(best.jac) if not through_t else _jacobian(residual_p, (phi, eta, nu))
    wk = np.concatenate([[b_w, a_w] + ([k_w] if not math.isnan(t[2]) else []) for t in data])
    n_data, n_par = J.shape
    H_inv = np.linalg.pinv(J.T @ J)
    if use_se:
        var_r = wk  # Var(δe_k) = σ_k² = s_k²
        dof = n_data - n_par
        chi2 = float(np.nansum((res / sigma) ** 2))
        reduced = chi2 / dof if dof > 0 else float("nan")
    else:
        dof = n_data - n_par
        s2 = float(np.nansum(res**2)) / dof if dof > 0 else float("nan")
        var_r = wk * s2
        reduced = float("nan")
    covariance = H_inv @ (J.T @ (var_r[:, None] * J)) @ H_inv
    dissipative = bool(phi >= 0.0 and is_dissipative(eta, nu, d, template.nu_weight) and min(diss) >= 0.0)
    x = np.asarray(best.x)
    tight = 1e-9 * np.maximum(1.0, np.abs(x))
    on_bound = (np.abs(x - np.asarray(lo)) <= tight) | (np.abs(x - np.asarray(hi)) <= tight)
    constrained = bool(admissible or eta_bounds is not None)
    return FitResult(
        phi=float(phi),
        eta=float(eta),
        nu=float(nu),
        cost=cost,
        residuals=res,
        relative_errors=np.array(rel),
        model=np.array(models),
        law=law,
        fabric=np.array(fabrics),
        weights=(a_w, b_w, k_w),
        nu_weight=law.nu_weight,
        fit_nu=fit_nu,
        normalisation=normalisation,
        dissipative=dissipative,
        success=bool(best.success),
        message=str(best.message),
        se_weighted=bool(use_se),
        objective=objective,
        covariance=covariance,
        reduced_chi2=reduced,
        constrained=constrained,
        at_bound=bool(constrained and on_bound[1:].any()),
    )


def _jacobian(f, p, h: float = 1e-7) -> np.ndarray:
    """Central-difference Jacobian of the residual f(φ, η, ν) in (φ, η, ν)."""
    p = np.asarray(p, dtype=float)
    cols = []
    for k in range(p.size):
        e = np.zeros_like(p)
        e[k] = h * max(1.0, abs(p[k]))
        cols.append((f(*(p + e)) - f(*(p - e))) / (2.0 * e[k]))
    return np.column_stack(cols)


def fit_by_shape(
    rows: list[DemState], law_template: StressLaw | FrictionLaw | None = None, **kwargs
) -> dict[float, FitResult]:
    """Fit φ, η per shape ratio (the thesis's procedure, section 2.3): {r_g: FitResult}.

    Args:
        rows: DEM states (one dimension).
        law_template: as in :func:`fit_parameters`.
        **kwargs: passed to :func:`fit_parameters`.
    """
    groups: dict[float, list[DemState]] = {}
    for r in rows:
        groups.setdefault(float(r.r_g), []).append(r)
    return {rg: fit_parameters(g, law_template, **kwargs) for rg, g in sorted(groups.items())}


# ----------------------------------------------------------------------------
# μ(I) and the fabric parameters
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class MuIFit:
    """μ(I) = μ_s + μ_1 I^α fitted to steady states (:func:`fit_mu_of_I`).

    Attributes:
        mu_s, mu_1, alpha: the parameters (μ_s is the quasi-static limit I → 0).
        covariance: (3, 3) of (μ_s, μ_1, α); the α row and column are 0 if α was fixed.
        alpha_fixed: whether α was given rather than fitted.
        chi2: Σ ((μ_fit - μ)/σ)² (σ = the standard errors, or 1 without them).
        dof: data minus fitted parameters.
        se_weighted: whether the standard errors weighted the fit (and set the covariance;
            otherwise the residual scatter does, NaN if dof = 0).
        I, mu, mu_se: the data (mu_se None if not given).
    """

    mu_s: float
    mu_1: float
    alpha: float
    covariance: np.ndarray
    alpha_fixed: bool
    chi2: float
    dof: int
    se_weighted: bool
    I: np.ndarray
    mu: np.ndarray
    mu_se: np.ndarray | None

    @property
    def stderr(self) -> np.ndarray:
        """Standard errors of (μ_s, μ_1, α) (0 for a fixed α)."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    def __call__(self, I) -> np.ndarray:
        """μ at I."""
        return self.mu_s + self.mu_1 * np.asarray(I, dtype=float) ** self.alpha

    def friction(self):
        """The fit as a :class:`~granular_fem.friction.PowerLawFriction`."""
        from .friction import PowerLawFriction

        return PowerLawFriction(self.mu_s, self.mu_1, self.alpha)


def fit_mu_of_I(I, mu, mu_se=None, alpha: float | None = 0.4) -> MuIFit:
    """Fit μ(I) = μ_s + μ_1 I^α by (weighted) least squares.

    With α fixed the model is linear in (μ_s, μ_1): weighted linear least squares,
    covariance (Mᵀ W M)⁻¹ with W = diag(1/σ²) (exact for Gaussian errors). With
    α free (``alpha=None``) it is solved by non-linear least squares and the
    covariance is the linearised (JᵀJ)⁻¹ of the weighted residuals. Without
    standard errors the covariance is scaled by the residual variance χ²/dof.
    The error of I itself is neglected.

    Args:
        I: inertial numbers (> 0), at least 2 distinct (4 with α free).
        mu: μ = T12/|T22| at those I.
        mu_se: their standard errors (> 0), or None (unweighted).
        alpha: the exponent, or None to fit it.

    Returns:
        A :class:`MuIFit`.

    Raises:
        ValueError: too few or bad data.
    """
    I = np.asarray(I, dtype=float).ravel()
    mu = np.asarray(mu, dtype=float).ravel()
    if I.shape != mu.shape or not (np.all(np.isfinite(I)) and np.all(np.isfinite(mu))):
        raise ValueError(f"fit_mu_of_I: I {I} and mu {mu} must be finite arrays of one length")
    if np.any(I <= 0.0):
        raise ValueError(f"fit_mu_of_I: every I must be positive, got {I}")
    need = 2 if alpha is not None else 4
    if len(np.unique(I)) < need:
        raise ValueError(
            f"fit_mu_of_I: {len(np.unique(I))} distinct inertial numbers; "
            + (
                "μ_s and μ_1 need at least 2"
                if alpha is not None
                else "fitting α too needs at least 4 (3 parameters and one to check them): fix alpha"
            )
        )
    if mu_se is not None:
        sig = np.asarray(mu_se, dtype=float).ravel()
        if sig.shape != mu.shape or not np.all(np.isfinite(sig) & (sig > 0.0)):
            raise ValueError(f"fit_mu_of_I: mu_se {sig} must be positive numbers, one per mu")
    else:
        sig = np.ones_like(mu)
    if alpha is not None:
        if not alpha > 0.0:
            raise ValueError(f"fit_mu_of_I: alpha = {alpha!r} must be positive")
        M = np.column_stack([np.ones_like(I), I**alpha]) / sig[:, None]
        coef, *_ = np.linalg.lstsq(M, mu / sig, rcond=None)
        cov2 = np.linalg.inv(M.T @ M)
        x = np.array([coef[0], coef[1], alpha])
        cov = np.zeros((3, 3))
        cov[:2, :2] = cov2
    else:

        def res(x):
            return (x[0] + x[1] * I ** x[2] - mu) / sig

        best = None
        for a0 in (0.3, 0.5, 1.0):
            M = np.column_stack([np.ones_like(I), I**a0]) / sig[:, None]
            c0, *_ = np.linalg.lstsq(M, mu / sig, rcond=None)
            sol = least_squares(
                res, [c0[0], c0[1], a0], bounds=([-np.inf, -np.inf, 0.01], [np.inf, np.inf, 5.0]), xtol=1e-14
            )
            if best is None or sol.cost < best.cost:
                best = sol
        assert best is not None  # three starts
        x = best.x
        cov = np.linalg.pinv(best.jac.T @ best.jac)
    chi2 = float(np.sum(((x[0] + x[1] * I ** x[2] - mu) / sig) ** 2))
    dof = len(I) - (2 if alpha is not None else 3)
    if mu_se is None:
        cov = cov * (chi2 / dof if dof > 0 else np.nan)
    return MuIFit(
        mu_s=float(x[0]),
        mu_1=float(x[1]),
        alpha=float(x[2]),
        covariance=cov,
        alpha_fixed=alpha is not None,
        chi2=chi2,
        dof=dof,
        se_weighted=mu_se is not None,
        I=I,
        mu=mu,
        mu_se=None if mu_se is None else sig,
    )


_FABRIC_COMPONENTS = {"A11": (0, 0), "A12": (0, 1), "A22": (1, 1), "A33": (2, 2)}


@dataclass(frozen=True)
class FabricFit:
    """λ, ψ of Nadler's fabric equation fitted to measured steady fabrics (:func:`fit_fabric_parameters`).

    Attributes:
        lam, psi: the fitted tumbling and diffusion parameters.
        covariance: (2, 2) of (λ, ψ), linearised (from the standard errors if
            se_weighted, else scaled by the residual variance).
        chi2: Σ ((A_model - A)/σ)² over the fitted components (σ = 1 without errors).
        dof: data minus 2.
        se_weighted: whether the data's standard errors weighted the fit.
        components: the fitted components (e.g. A11, A12, A22).
        model: (n, 3, 3) steady fabrics of the fit at the states' flows.
        success: the optimiser's flag.
        at_bound: λ ended on its bound |λ| = 1 (the data want more alignment than the
            equation allows; the covariance is then not meaningful for λ).
    """

    lam: float
    psi: float
    covariance: np.ndarray
    chi2: float
    dof: int
    se_weighted: bool
    components: tuple[str, ...]
    model: np.ndarray
    success: bool
    at_bound: bool = False

    @property
    def stderr(self) -> np.ndarray:
        """Standard errors of (λ, ψ)."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))


def fit_fabric_parameters(
    rows: list[DemState],
    components: tuple[str, ...] = ("A11", "A12", "A22"),
    use_se: bool | None = None,
    x0: tuple[float, float] | None = None,
) -> FabricFit:
    """Fit λ, ψ so that the steady fabric of simple shear (thesis 2.30) matches measured fabrics.

    The model fabric is :func:`~granular_fem.fabric.steady_fabric` of
    ``v = ±γ̇ x2 e1`` (sign of each row's T12); it depends on the flow direction
    only, so all rows (e.g. several I of one shape) share it. The cost is
    Σ ((A_model - A)/σ)² over ``components`` (tr A = 1 makes A33 redundant given
    A11, A22; A13 = A23 = 0 in the model).

    Args:
        rows: 3-D states with a measured fabric (one shape).
        components: the fabric components fitted.
        use_se: weight by the standard errors (None: if all fitted components
            have one; True: require them; False: ignore them).
        x0: starting (λ, ψ); default Nadler's of the rows' mean r_g and two others.

    Returns:
        A :class:`FabricFit`.

    Raises:
        ValueError: no rows, a row without fabric, a 2-D row, an unknown
            component, or partial standard errors.
    """
    rows = list(rows)
    if not rows:
        raise ValueError("fit_fabric_parameters: no states given")
    bad = [c for c in components if c not in _FABRIC_COMPONENTS]
    if bad:
        raise ValueError(f"fit_fabric_parameters: unknown components {bad}; use {list(_FABRIC_COMPONENTS)}")
    measured: list[np.ndarray] = []
    for r in rows:
        if r.A is None or r.dim != 3:
            raise ValueError(
                f"fit_fabric_parameters: the state at r_g = {r.r_g}, I = {r.I} has no measured 3-D fabric"
            )
        measured.append(r.A)
    data = np.array([[A[_FABRIC_COMPONENTS[c]] for c in components] for A in measured])
    se = np.array([[np.nan if r.stderr(c) is None else r.stderr(c) for c in components] for r in rows])
    have = int(np.isfinite(se).sum())
    if use_se is None:
        if 0 < have < se.size:
            raise ValueError(
                f"fit_fabric_parameters: standard errors for {have} of {se.size} fitted components; "
                "give all or pass use_se=False"
            )
        use_se = have == se.size
    elif use_se and have < se.size:
        raise ValueError(f"fit_fabric_parameters: use_se=True but only {have} of {se.size} have errors")
    sig = se if use_se else np.ones_like(data)
    Ls = np.zeros((len(rows), 3, 3))
    Ls[:, 0, 1] = [r.shear_sign for r in rows]
    idx = [_FABRIC_COMPONENTS[c] for c in components]

    def model(x):
        A = steady_fabric(Ls, float(x[0]), float(x[1]))
        return A, np.stack([A[:, i, j] for i, j in idx], axis=1)

    def residual(x):
        try:
            _, m = model(x)
        except Exception:  # no stable steady state there: far from the data
            return np.full(data.size, 1e3)
        return ((m - data) / sig).ravel()

    s0 = GrainShape(float(np.mean([r.r_g for r in rows])))
    starts = [tuple(x0)] if x0 is not None else [(s0.lam, s0.psi), (0.9, 0.1), (0.5, 0.5)]
    best = None
    for st in starts:
        sol = least_squares(
            residual,
            np.clip(np.array(st, dtype=float), [-1.0, 1e-3], [1.0, 5.0]),
            bounds=([-1.0, 1e-3], [1.0, 5.0]),
            xtol=1e-12,
            ftol=1e-12,
        )
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None  # starts is never empty
    A, _ = model(best.x)
    chi2 = float(2.0 * best.cost)
    dof = data.size - 2
    cov = np.linalg.pinv(best.jac.T @ best.jac)
    if not use_se:
        cov = cov * (chi2 / dof if dof > 0 else np.nan)
    return FabricFit(
        lam=float(best.x[0]),
        psi=float(best.x[1]),
        covariance=cov,
        chi2=chi2,
        dof=dof,
        se_weighted=bool(use_se),
        components=tuple(components),
        model=A,
        success=bool(best.success),
        at_bound=bool(abs(best.x[0]) > 1.0 - 1e-6 or best.x[1] <= 1e-3 * (1 + 1e-6)),
    )


@dataclass(frozen=True)
class RelaxationFit:
    """An exponential relaxation ``y = y_inf + dy exp(-(γ - start)/gamma_r)`` (:func:`fit_relaxation`).

    Attributes:
        y_inf, dy, gamma_r: the fitted asymptote, amplitude and strain scale.
        y_inf_se, gamma_r_se: their standard errors from the fit's covariance
            (scaled by the residual scatter; optimistic for correlated data).
        start: the strain the fit starts at.
        span: the strain range fitted.
        rms: root-mean-square residual.
        resolved: whether the data pin the relaxation down: γ_r positive,
            shorter than the span and known to better than a factor 2. Where
            it is False there is no trend, or one whose end is not in sight,
            and ``y_inf`` is an extrapolation the data do not support.
    """

    y_inf: float
    dy: float
    gamma_r: float
    y_inf_se: float
    gamma_r_se: float
    start: float
    span: float
    rms: float
    resolved: bool

    def __call__(self, strain):
        """The fitted curve at the given strain(s)."""
        return self.y_inf + self.dy * np.exp(-(np.asarray(strain, dtype=float) - self.start) / self.gamma_r)


def fit_relaxation(strain, y, start: float = 0.0) -> RelaxationFit:
    """Fit ``y(γ) = y_inf + dy exp(-(γ - start)/γ_r)`` to the points with γ >= start (least squares).

    Used for the fabric and μ of the DEM shear runs along their strain (how far a
    window is from steady, and how fast the grains align) and for the same
    measure of a model's transient.

    Args:
        strain: (n,) strains γ.
        y: (n,) values.
        start: first strain fitted (to skip an initial layer).

    Returns:
        A :class:`RelaxationFit`; a fit the optimiser cannot close returns
        ``resolved=False`` with NaN errors.

    Raises:
        ValueError: fewer than 4 points past ``start``, or non-finite data.
    """
    from scipy.optimize import curve_fit

    x = np.asarray(strain, dtype=float)
    v = np.asarray(y, dtype=float)
    sel = x >= start
    x, v = x[sel], v[sel]
    if x.size < 4 or not (np.isfinite(x).all() and np.isfinite(v).all()):
        raise ValueError(f"fit_relaxation: needs >= 4 finite points past strain {start}; got {x.size}")
    span = float(x.max() - x.min())

    def model(g, y_inf, dy, gamma_r):
        return y_inf + dy * np.exp(-(g - start) / gamma_r)

    p0 = (v[-1], v[0] - v[-1], max(0.3 * span, 1e-3))
    try:
        popt, pcov = curve_fit(model, x, v, p0=p0, maxfev=20000)
        se = np.sqrt(np.diag(pcov))
    except RuntimeError:  # no convergence: a flat or noisy series
        popt, se = np.array([float(v.mean()), 0.0, np.inf]), np.full(3, np.nan)
    ok = bool(np.isfinite(se).all() and 0.0 < popt[2] < span and se[2] < 0.5 * popt[2])
    with np.errstate(over="ignore", invalid="ignore"):
        rms = float(np.sqrt(np.mean((model(x, *popt) - v) ** 2))) if np.isfinite(popt[2]) else float(v.std())
    return RelaxationFit(
        y_inf=float(popt[0]),
        dy=float(popt[1]),
        gamma_r=float(popt[2]),
        y_inf_se=float(se[0]),
        gamma_r_se=float(se[2]),
        start=float(start),
        span=span,
        rms=rms,
        resolved=ok,
    )
