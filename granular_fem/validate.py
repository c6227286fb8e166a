"""Checks of configuration values, with messages that name the owner, the value and the fix.

Mesh-free (NumPy only). Every frozen configuration dataclass calls these from
``__post_init__`` so that bad input is refused before any work is done.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from typing import TypeGuard

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "is_real",
    "real",
    "positive",
    "finite",
    "integer",
    "positive_int",
    "index",
    "finite_vector",
    "fabric",
    "positive_fields",
    "instance_of",
]

#: Tolerance of :func:`fabric` on symmetry, trace and eigenvalues (absolute; |A| <= 1).
FABRIC_TOL = 1e-8


def is_real(value: object) -> TypeGuard[float | np.integer | np.floating]:
    """Whether ``value`` is a real number: a Python or NumPy int or float (e.g. np.float32), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def real(owner: str, name: str, value: object) -> float:
    """``value`` as a float; a ValueError naming ``owner.name`` if it is not a real number."""
    if not is_real(value):
        raise ValueError(f"{owner}: {name} = {value!r} must be a real number")
    return float(value)


def positive(owner: str, name: str, value: object, allow_inf: bool = False) -> float:
    """``value`` > 0 and finite (or +inf when ``allow_inf``), as a float."""
    value = real(owner, name, value)
    if math.isnan(value) or value <= 0.0 or (math.isinf(value) and not allow_inf):
        raise ValueError(f"{owner}: {name} = {value!r} must be positive and finite")
    return value


def finite(owner: str, name: str, value: object) -> float:
    """``value`` finite, as a float."""
    value = real(owner, name, value)
    if not math.isfinite(value):
        raise ValueError(f"{owner}: {name} = {value!r} must be finite")
    return value


def integer(owner: str, name: str, value: object, minimum: int = 1) -> int:
    """``value`` an integer (int or NumPy integer, not a bool or a float) ≥ ``minimum``, as an int."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{owner}: {name} = {value!r} must be an integer >= {minimum}")
    return int(value)


def positive_int(owner: str, name: str, value: object) -> int:
    """``value`` a whole number ≥ 1 (1.0 is accepted), as an int."""
    if not is_real(value):
        raise ValueError(f"{owner}: {name} = {value!r} must be a positive integer")
    if not math.isfinite(value) or int(value) != value or value < 1:
        raise ValueError(f"{owner}: {name} = {value!r} must be a positive integer")
    return int(value)


def index(owner: str, name: str, value: object, size: int) -> int:
    """``value`` an integer index 0 <= value < ``size`` (Python or NumPy int), as an int."""
    if not isinstance(value, numbers.Integral) or isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{owner}: {name} = {value!r} must be an integer index in 0..{size - 1}")
    if not 0 <= int(value) < size:
        raise ValueError(f"{owner}: {name} = {value!r} is out of range; valid: 0..{size - 1}")
    return int(value)


def finite_vector(owner: str, name: str, value: object, sizes: Iterable[int]) -> np.ndarray:
    """``value`` a 1-D sequence of finite real numbers with one of the lengths ``sizes``, as floats."""
    sizes = tuple(sizes)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}: {name} = {value!r} must be a sequence of real numbers") from None
    arr = np.atleast_1d(arr)
    if arr.ndim != 1 or arr.size not in sizes:
        want = " or ".join(str(n) for n in sizes)
        raise ValueError(f"{owner}: {name} = {value!r} has {arr.size} entries; it needs {want}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}: {name} = {tuple(arr.tolist())} has NaN or Inf entries")
    return arr


def fabric(owner: str, A: ArrayLike, dim: int, tol: float = FABRIC_TOL) -> np.ndarray:
    """``A`` (d, d) or (n, d, d) a fabric tensor at every point: finite, symmetric, tr A = 1, PSD.

    The fabric is the second moment of the grain orientation, A = <p ⊗ p>
    with |p| = 1 (MODEL.md section 4): symmetric, positive semi-definite and
    of unit trace. Each condition is checked to ``tol``; the message names
    the first point that fails and by how much.
    """
    arr = np.asarray(A, dtype=float)
    if arr.shape[-2:] != (dim, dim) or arr.ndim not in (2, 3):
        raise ValueError(
            f"{owner}: the fabric has shape {arr.shape}; it needs ({dim}, {dim}) or (n, {dim}, {dim})"
        )
    pts = arr.reshape(-1, dim, dim)
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"{owner}: the initial fabric has NaN or Inf entries")
    checks = (
        ("is not symmetric: max |A - Aᵀ|", np.abs(pts - np.swapaxes(pts, 1, 2)).max(axis=(1, 2))),
        ("has tr A ≠ 1: |tr A - 1|", np.abs(np.trace(pts, axis1=1, axis2=2) - 1.0)),
        (
            "is not positive semi-definite: smallest eigenvalue",
            -np.linalg.eigvalsh(0.5 * (pts + np.swapaxes(pts, 1, 2)))[:, 0],
        ),
    )
    for what, defect in checks:
        bad = np.flatnonzero(defect > tol)
        if bad.size:
            i = int(bad[0])
            value = -defect[i] if "eigenvalue" in what else defect[i]
            where = f" at point {i} of {len(pts)}" if len(pts) > 1 else ""
            raise ValueError(
                f"{owner}: the fabric{where} {what} = {value:.3g} (tolerance {tol:g}); a fabric A = <p ⊗ p> "
                "is symmetric, positive semi-definite and of unit trace (MODEL.md section 4), e.g. the "
                f"isotropic np.eye({dim}) / {dim}"
            )
    return arr


def positive_fields(obj: object, names: Iterable[str]) -> None:
    """Check that each named attribute of the dataclass ``obj`` is positive and finite."""
    owner = type(obj).__name__
    for name in names:
        positive(owner, name, getattr(obj, name))


def instance_of(owner: str, name: str, value: object, cls: type, hint: str = "") -> None:
    """Raise ValueError unless ``value`` is an instance of ``cls``; ``hint`` suggests a valid value."""
    if not isinstance(value, cls):
        suggestion = f" ({hint})" if hint else ""
        raise ValueError(f"{owner}: {name} = {value!r} must be a {cls.__name__}{suggestion}")
