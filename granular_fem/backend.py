"""Array namespaces that let one law be evaluated on NumPy arrays and as UFL.

Every constitutive function in granular_fem takes a keyword ``xp`` that is one
of the two namespaces below (the dolfinx tutorial's ``u_ex(mod)`` trick, made
explicit for tensors). A law is written once against this small vocabulary:

* NumPy: a tensor is an array of shape ``(..., d, d)`` (a batch of points), a
  scalar is an array of shape ``(...)`` or a float.
* UFL: a tensor is a UFL expression of shape ``(d, d)``, a scalar a UFL scalar.

The only operation that differs between the two beyond the function names is
``smul`` (scalar times tensor), which needs broadcasting in NumPy.

UFL is imported lazily so that the mesh-free modules load without FEniCS.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any, TypeAlias

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["NUMPY", "UFL", "Namespace", "ArrayNamespace", "Tensor", "Scalar", "get_namespace"]

Tensor: TypeAlias = Any
"""A tensor of either namespace: a NumPy array (..., d, d) (a batch of points) or a
UFL expression of shape (d, d). UFL is untyped, so this is ``Any`` to a type
checker (a union with NumPy's array would be no narrower); it names the
NumPy-or-UFL contract in signatures."""

Scalar: TypeAlias = Any
"""A scalar field of either namespace: a float, a NumPy array (...) or a UFL scalar."""


def _np_identity(d: int, like: object = None) -> np.ndarray:
    return np.eye(d)


def _np_smul(s: ArrayLike, T: np.ndarray) -> np.ndarray:
    s = np.asarray(s)
    return s[..., None, None] * T


def _np_inner(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...ij->...", A, B)


def _np_transpose(A: np.ndarray) -> np.ndarray:
    return np.swapaxes(A, -1, -2)


def _np_tr(A: np.ndarray) -> np.ndarray:
    return np.trace(A, axis1=-2, axis2=-1)


NUMPY = SimpleNamespace(
    name="numpy",
    sqrt=np.sqrt,
    exp=np.exp,
    log=np.log,
    atan=np.arctan,
    abs=np.abs,
    power=np.power,
    dot=np.matmul,
    inner=_np_inner,
    tr=_np_tr,
    transpose=_np_transpose,
    identity=_np_identity,
    smul=_np_smul,
    where=np.where,
    lt=np.less,
    gt=np.greater,
    max=np.maximum,
    min=np.minimum,
)


class _LazyUFL(SimpleNamespace):
    """UFL namespace, filled on first attribute access."""

    _filled = False

    def __getattr__(self, item: str) -> Any:  # only called when the attribute is missing
        if item.startswith("__") or _LazyUFL._filled:
            raise AttributeError(item)
        import ufl

        self.__dict__.update(
            name="ufl",
            sqrt=ufl.sqrt,
            exp=ufl.exp,
            log=ufl.ln,
            atan=ufl.atan,
            abs=abs,
            power=lambda a, b: a**b,
            dot=ufl.dot,
            inner=ufl.inner,
            tr=ufl.tr,
            transpose=ufl.transpose,
            identity=lambda d, like=None: ufl.Identity(d),
            smul=lambda s, T: s * T,
            where=ufl.conditional,
            lt=ufl.lt,
            gt=ufl.gt,
            max=ufl.max_value,
            min=ufl.min_value,
        )
        _LazyUFL._filled = True
        return self.__dict__[item]


UFL = _LazyUFL()

Namespace = SimpleNamespace
ArrayNamespace: TypeAlias = SimpleNamespace
"""The type of :data:`NUMPY` and :data:`UFL`, the ``xp`` argument of every law."""


def get_namespace(name: str) -> SimpleNamespace:
    """Return the namespace called ``"numpy"`` or ``"ufl"``."""
    if name == "numpy":
        return NUMPY
    if name == "ufl":
        return UFL
    raise ValueError(f"unknown array namespace {name!r}: use 'numpy' or 'ufl'")
