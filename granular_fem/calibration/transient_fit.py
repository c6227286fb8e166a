"""The fit of λ, ψ (and a rate factor k) of the fabric equation to steady fabrics and transients together.

The model is :class:`~granular_fem.fabric.RateFactorFabric`,
``dA/dt = k RHS_Nadler(A, L; λ, ψ)`` (k = 1: Nadler's equation). Its steady
fabric is Nadler's whatever k, so the steady states pin λ, ψ; a measured
transient (a fabric series along a simple shear from a known fabric, e.g. the
isotropic start of a DEM run) adds how fast the fabric gets there, which only
k can change without moving the steady state. The cost is one χ²::

    χ² = Σ_states Σ_c ((A_c^model - A_c)/σ_c)² + Σ_series Σ_bins Σ_c ((A_c^model(γ) - A_c(γ))/σ_c)²,

with the steady states' standard errors (the fit of
:mod:`~granular_fem.calibration.fabric_fit`, whose data and solver this module
reuses) and each series' per-bin scatter. The information criteria of a
Gaussian likelihood with known errors compare the two-parameter equation with
the three-parameter one: AIC = χ² + 2p, BIC = χ² + p ln n (n data, p
parameters); a lower value is the better model.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ..fabric import RateFactorFabric, isotropic_fabric
from ..shape import GrainShape
from .dem import DATA_DIR, FABRIC_INDEX, DemState
from .fabric_fit import fit_fabric_parameters, least_squares_from_starts, steady_fabric_data

__all__ = [
    "FabricTransient",
    "TransientFit",
    "fit_transient_parameters",
    "transient_fabric",
    "strain_to_fraction",
    "load_dem_transients",
    "K_BOUNDS",
    "DEM_TRANSIENTS_CSV",
    "DEM_STATS_CSV",
]

K_BOUNDS = (0.05, 5.0)
"""Bounds of the fitted rate factor k."""

DEM_TRANSIENTS_CSV = DATA_DIR / "dem_yade_clumps3d_transients.csv"
"""The project's DEM start-up series: A along the I* = 0.1 stay from the isotropic start (``docs/dem.md``)."""
DEM_STATS_CSV = DATA_DIR / "dem_yade_clumps3d_stats.csv"
"""The DEM states' statistics, with the strain window of each state along its ladder."""

_COMPONENTS = ("A11", "A12", "A22")


@dataclass(frozen=True)
class FabricTransient:
    """A measured fabric series along a simple shear ``v = sign γ̇ x2 e1`` from a known fabric.

    Attributes:
        strain: (n,) strains γ > 0 from the start (increasing).
        values: (n, 3) measured A11, A12, A22 at those strains.
        sigma: (3,) standard error of one value of each component (e.g. the
            scatter of the bins of the same run in its steady window), > 0.
        A0: (3, 3) fabric at γ = 0 (default isotropic 1/3).
        shear_sign: +1 or -1, the sign of ∂v1/∂x2.
    """

    strain: np.ndarray
    values: np.ndarray
    sigma: np.ndarray
    A0: np.ndarray | None = None
    shear_sign: float = 1.0

    def __post_init__(self) -> None:
        x = np.asarray(self.strain, dtype=float)
        v = np.asarray(self.values, dtype=float)
        s = np.asarray(self.sigma, dtype=float)
        if x.ndim != 1 or x.size < 2 or not np.all(np.diff(x) > 0) or x[0] <= 0:
            raise ValueError("FabricTransient: strain must be an increasing 1-D array of >= 2 values > 0")
        if v.shape != (x.size, 3) or not np.isfinite(v).all():
            raise ValueError(f"FabricTransient: values must be finite, shape ({x.size}, 3); got {v.shape}")
        if s.shape != (3,) or not (np.isfinite(s).all() and (s > 0).all()):
            raise ValueError(f"FabricTransient: sigma must be 3 finite values > 0; got {s}")
        if self.shear_sign not in (1.0, -1.0):
            raise ValueError(f"FabricTransient: shear_sign = {self.shear_sign!r}; use +1 or -1")
        A0 = isotropic_fabric(3) if self.A0 is None else np.asarray(self.A0, dtype=float)
        if A0.shape != (3, 3):
            raise ValueError(f"FabricTransient: A0 has shape {A0.shape}; expected (3, 3)")
        for name, val in (("strain", x), ("values", v), ("sigma", s), ("A0", A0)):
            object.__setattr__(self, name, val)

    @classmethod
    def from_series(
        cls,
        strain: ArrayLike,
        values: ArrayLike,
        steady_from: float,
        A0: ArrayLike | None = None,
        shear_sign: float = 1.0,
    ) -> FabricTransient:
        """The bins before ``steady_from``, with σ the per-bin scatter (std, ddof 1) of the bins from it on.

        The bins from ``steady_from`` on are the run's steady window (already a
        steady state of the fit, so not fitted twice); their scatter about
        their mean is the error of one bin.

        Args:
            strain: (n,) bin strains.
            values: (n, 3) A11, A12, A22 of the bins.
            steady_from: first strain of the steady window.
            A0: fabric at γ = 0 (default 1/3).
            shear_sign: sign of the shear.

        Raises:
            ValueError: fewer than 3 bins in the steady window or 2 before it.
        """
        x = np.asarray(strain, dtype=float)
        v = np.asarray(values, dtype=float)
        late = x >= steady_from
        if late.sum() < 3 or (~late).sum() < 2:
            raise ValueError(
                f"FabricTransient.from_series: {int((~late).sum())} bins before and {int(late.sum())} "
                f"from strain {steady_from}; need >= 2 and >= 3"
            )
        sigma = v[late].std(axis=0, ddof=1)
        return cls(x[~late], v[~late], sigma, None if A0 is None else np.asarray(A0, dtype=float), shear_sign)

    @property
    def size(self) -> int:
        """Number of fitted values (bins × 3)."""
        return int(self.values.size)


def transient_fabric(
    model: RateFactorFabric, strain: ArrayLike, A0: ArrayLike | None = None, shear_sign: float = 1.0
) -> np.ndarray:
    """A(γ) of the model in simple shear ``v = sign γ̇ x2 e1`` (γ̇ = 1) from A0 (default 1/3): (n, 3, 3).

    Stepped from strain to strain with the model's exact exponential update
    (``advance``, L constant), so the result is exact to round-off at any spacing.
    """
    x = np.asarray(strain, dtype=float)
    L = np.zeros((3, 3))
    L[0, 1] = shear_sign
    A = isotropic_fabric(3) if A0 is None else np.asarray(A0, dtype=float)
    out = np.empty((x.size, 3, 3))
    g = 0.0
    for n, gn in enumerate(x):
        if gn > g:
            A = model.advance(A, L, float(gn - g))
            g = float(gn)
        out[n] = A
    return out


def _series_residual(model: RateFactorFabric, tr: FabricTransient) -> np.ndarray:
    A = transient_fabric(model, tr.strain, tr.A0, tr.shear_sign)
    m = np.stack([A[:, i, j] for i, j in (FABRIC_INDEX[c] for c in _COMPONENTS)], axis=1)
    return ((m - tr.values) / tr.sigma).ravel()


@dataclass(frozen=True)
class TransientFit:
    """λ, ψ (and k) fitted to steady fabrics and transients together (:func:`fit_transient_parameters`).

    Attributes:
        lam, psi, k: the fitted parameters (k = 1, not fitted, without the rate factor).
        covariance: (p, p) linearised covariance of the fitted parameters
            ((λ, ψ) or (λ, ψ, k)), from the data's errors.
        chi2: the total χ² (module docstring); chi2_steady, chi2_transient its parts.
        n_data: number of fitted values; n_params: 2 or 3.
        success: the optimiser's flag.
        at_bound: a parameter ended on its bound (|λ| = 1, ψ or k at a bound).
    """

    lam: float
    psi: float
    k: float
    covariance: np.ndarray
    chi2: float
    chi2_steady: float
    chi2_transient: float
    n_data: int
    n_params: int
    success: bool
    at_bound: bool

    @property
    def rate_factor_fitted(self) -> bool:
        """Whether k was a free parameter."""
        return self.n_params == 3

    @property
    def stderr(self) -> np.ndarray:
        """Standard errors of the fitted parameters ((λ, ψ) or (λ, ψ, k))."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    @property
    def stderr_scaled(self) -> np.ndarray:
        """The standard errors times sqrt(χ²/dof) (at least 1): what they are if the misfit is noise."""
        return self.stderr * math.sqrt(max(1.0, self.chi2 / self.dof)) if self.dof > 0 else self.stderr

    @property
    def dof(self) -> int:
        """Degrees of freedom, n_data - n_params."""
        return self.n_data - self.n_params

    @property
    def aic(self) -> float:
        """Akaike's criterion χ² + 2p (Gaussian errors, known σ, up to a constant)."""
        return self.chi2 + 2.0 * self.n_params

    @property
    def bic(self) -> float:
        """Schwarz's criterion χ² + p ln n."""
        return self.chi2 + self.n_params * math.log(self.n_data)

    def model(self) -> RateFactorFabric:
        """The fitted fabric model."""
        return RateFactorFabric(self.lam, self.psi, self.k)


def fit_transient_parameters(
    rows: list[DemState],
    transients: list[FabricTransient],
    rate_factor: bool = True,
    components: tuple[str, ...] = _COMPONENTS,
    use_se: bool | None = None,
    x0: tuple[float, ...] | None = None,
) -> TransientFit:
    """Fit λ, ψ (and k if ``rate_factor``) to measured steady fabrics and transients of one shape.

    Minimises the χ² of the module docstring over λ ∈ [-1, 1], ψ ∈ [1e-3, 5]
    and k ∈ :data:`K_BOUNDS`, from several starts (the steady-only fit of
    :func:`~granular_fem.calibration.fit_fabric_parameters` with k = 1 and
    k = 0.5, Nadler's λ(r_g), ψ(r_g)).

    Args:
        rows: steady 3-D states with a measured fabric (one shape), as for
            :func:`~granular_fem.calibration.fit_fabric_parameters`.
        transients: the shape's measured transients (may be empty).
        rate_factor: fit k as well (else k = 1, Nadler's equation).
        components: the steady fabric components fitted.
        use_se: weight the steady states by their standard errors (see
            :func:`~granular_fem.calibration.fit_fabric_parameters`).
        x0: a single start ((λ, ψ) or (λ, ψ, k)) instead of the default ones.

    Returns:
        A :class:`TransientFit`.

    Raises:
        ValueError: invalid rows (as :func:`fit_fabric_parameters`) or a start of the wrong length.
    """
    steady = steady_fabric_data(rows, components, use_se, "fit_transient_parameters")
    transients = list(transients)
    p = 3 if rate_factor else 2
    lo = [-1.0, 1e-3, K_BOUNDS[0]][:p]
    hi = [1.0, 5.0, K_BOUNDS[1]][:p]

    def parts(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lam, psi = float(x[0]), float(x[1])
        k = float(x[2]) if rate_factor else 1.0
        r_s = steady.residual(lam, psi)
        if not transients:
            return r_s, np.zeros(0)
        model = RateFactorFabric(lam, psi, k)
        return r_s, np.concatenate([_series_residual(model, t) for t in transients])

    def residual(x: np.ndarray) -> np.ndarray:
        return np.concatenate(parts(x))

    if x0 is not None:
        if len(x0) != p:
            raise ValueError(f"fit_transient_parameters: x0 has {len(x0)} values; expected {p}")
        starts = [tuple(x0)]
    else:
        f0 = fit_fabric_parameters(list(rows), components, use_se)
        s0 = GrainShape(float(np.mean([r.r_g for r in steady.rows])))
        assert s0.lam is not None and s0.psi is not None  # GrainShape fills them
        starts = [(f0.lam, f0.psi, 1.0)[:p], (f0.lam, f0.psi, 0.5)[:p], (s0.lam, s0.psi, 1.0)[:p]]
    best = least_squares_from_starts(residual, starts, lo, hi)
    r_s, r_t = parts(best.x)
    x = best.x
    at_bound = bool(np.any(np.isclose(x, lo, rtol=1e-6, atol=1e-9) | np.isclose(x, hi, rtol=1e-6, atol=1e-9)))
    return TransientFit(
        lam=float(x[0]),
        psi=float(x[1]),
        k=float(x[2]) if rate_factor else 1.0,
        covariance=np.linalg.pinv(best.jac.T @ best.jac),
        chi2=float(r_s @ r_s + r_t @ r_t),
        chi2_steady=float(r_s @ r_s),
        chi2_transient=float(r_t @ r_t),
        n_data=int(r_s.size + r_t.size),
        n_params=p,
        success=bool(best.success),
        at_bound=at_bound,
    )


def strain_to_fraction(
    strain: ArrayLike, y: ArrayLike, y0: float, y_inf: float, fraction: float = 0.95
) -> float:
    """First strain at which y has made ``fraction`` of its change from y0 to y_inf (linear between points).

    The transient's time constant in strain: for an exponential relaxation of
    scale γ_r the 95 % strain is γ_r ln 20 ≈ 3 γ_r. NaN if the series never
    gets there (or y_inf = y0).
    """
    x = np.asarray(strain, dtype=float)
    span = float(y_inf - y0)
    if span == 0.0:
        return float("nan")
    f = (np.asarray(y, dtype=float) - y0) / span
    idx = np.nonzero(f >= fraction)[0]
    if not idx.size:
        return float("nan")
    k = int(idx[0])
    if k == 0:
        return float(x[0])
    return float(x[k - 1] + (x[k] - x[k - 1]) * (fraction - f[k - 1]) / (f[k] - f[k - 1]))


def _csv_rows(path: Path) -> list[dict[str, str]]:
    with Path(path).open() as fh:
        return list(csv.DictReader(ln for ln in fh if not ln.startswith("#")))


def load_dem_transients(
    path: Path = DEM_TRANSIENTS_CSV, stats: Path = DEM_STATS_CSV, I_target: float = 0.1
) -> dict[tuple[float, float], FabricTransient]:
    """The DEM start-up series as :class:`FabricTransient` per (μ_p, aspect ratio Q), isotropic start.

    Each series is split at the start of the steady window of its stay (the
    ``ladder_strain_from`` of the state at ``I_target`` in ``stats``): the bins
    before it are fitted, those from it on give the per-bin σ
    (:meth:`FabricTransient.from_series`) and are the steady state already fitted.

    Raises:
        ValueError: a series without its steady window in ``stats``.
    """
    windows = {
        (float(r["mu_p"]), float(r["aspect_ratio"])): float(r["ladder_strain_from"])
        for r in _csv_rows(stats)
        if math.isclose(float(r["I_target"]), I_target)
    }
    series: dict[tuple[float, float], list[list[float]]] = {}
    for r in _csv_rows(path):
        key = (float(r["mu_p"]), float(r["aspect_ratio"]))
        series.setdefault(key, []).append([float(r[c]) for c in ("strain", *_COMPONENTS)])
    out = {}
    for key, rows in sorted(series.items()):
        if key not in windows:
            raise ValueError(f"load_dem_transients: no steady window for (mu_p, Q) = {key} in {stats}")
        a = np.array(rows)
        out[key] = FabricTransient.from_series(a[:, 0], a[:, 1:], windows[key])
    return out
