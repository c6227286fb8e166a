"""The DEM data of the calibration: steady simple-shear states and their CSV files.

A :class:`DemState` is one steady simple-shear state measured by DEM, with its
stresses normalised by |T22| (T22 = -1); :func:`load_dem_csv` reads them from a
CSV file.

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

The shipped data set ``data/trulsson2018_thesis_table31.csv`` is the one DEM
state the thesis quotes (its Table 3.1: Trulsson 2018, 2-D ellipses, Q = 3);
``data/dem_yade_clumps3d.csv`` is the project's own 3-D DEM data (Yade,
``benchmarks/dem``, docs/dem.md), with standard errors.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..fabric import check_fabric
from ..shape import GrainShape
from ..validate import is_real

__all__ = [
    "DATA_DIR",
    "TRULSSON_2018",
    "FABRIC_INDEX",
    "FABRIC_COLUMNS",
    "DEM_CSV_COLUMNS",
    "DEM_SE_COLUMNS",
    "DemState",
    "load_dem_csv",
    "stresses_from_ratios",
]

DATA_DIR = Path(__file__).resolve().parent.parent / "data"
"""Directory of the data files shipped with the package."""

TRULSSON_2018 = DATA_DIR / "trulsson2018_thesis_table31.csv"
"""The thesis's Table 3.1 DEM state (Trulsson 2018, 2-D ellipses, r_g = 0.5)."""

FABRIC_INDEX = {"A11": (0, 0), "A12": (0, 1), "A22": (1, 1), "A33": (2, 2), "A13": (0, 2), "A23": (1, 2)}
"""The fabric's columns and their (row, column) in A, in the order of the DEM files."""

FABRIC_COLUMNS = tuple(FABRIC_INDEX)
"""The fabric's columns, ``("A11", "A12", "A22", "A33", "A13", "A23")``."""

DEM_CSV_COLUMNS = ("dim", "r_g", "aspect_ratio", "mu_p", "I", "T11", "T12", "T22", "T33", *FABRIC_COLUMNS)
"""Columns of a DEM state file in the stress form, in the order the project's writers use
(benchmarks/dem/analysis.py); :func:`load_dem_csv` also accepts the ratio form
(``mu``, ``N1_over_P``, ``N2_over_P`` instead of T11, T12, T33) and ``*_se`` columns."""

DEM_SE_COLUMNS = ("I", "T11", "T12", "T33", *FABRIC_COLUMNS)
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
            for n, (i, j) in FABRIC_INDEX.items():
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
