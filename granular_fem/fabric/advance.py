"""Advancing a batch of fabrics over a step with a frozen velocity gradient: the public integrators.

Integrators (``FABRIC_METHODS``), all for a velocity gradient frozen over the call
-----------------------------------------------------------------------------------
``"euler"``
    Explicit Euler, the thesis's scheme (section 3.3.1.6), order 1.
``"ssprk3"``
    Shu-Osher strong-stability-preserving RK3, order 3; a convex combination of
    Euler steps, so it keeps every convex invariant set that Euler keeps.
``"rk4"``
    Classical Runge-Kutta, order 4 (not SSP).
``"exp"``
    The exact exponential update (:mod:`granular_fem.fabric.exponential`).

tr A = 1 is kept by dividing by the trace at the end of every call (every step
for "exp"); A ⪰ 0 by the a-priori bound or the a-posteriori check of
:mod:`granular_fem.fabric.explicit`. The points are processed in cache-sized
blocks on the component layout of :mod:`granular_fem.fabric.layout`; a uniform
L (a (d, d) array) is broadcast.
"""

from __future__ import annotations

import math
from typing import Literal, get_args

import numpy as np
from numpy.typing import ArrayLike

from .errors import FabricError, FabricStepError
from .explicit import _check_block, _Explicit
from .exponential import (
    _EXP_ACTION_MAX,
    _apply_exp,
    _apply_exp_action,
    _exp_action_plan,
    _exp_generator,
    _matrix_propagator,
    _uniform_propagator,
)
from .layout import _CHUNK, _EXP_CHUNK, SYM_COMPONENTS, _as_batch, _check_square

__all__ = [
    "FabricMethod",
    "FABRIC_METHODS",
    "METHOD_ORDERS",
    "advance_fabric",
    "advance_fabric_components",
]

FabricMethod = Literal["euler", "ssprk3", "rk4", "exp"]
"""Name of a pointwise fabric integrator (module docstring)."""

FABRIC_METHODS: tuple[str, ...] = get_args(FabricMethod)
"""Names accepted by ``method`` in :func:`advance_fabric`."""

METHOD_ORDERS: dict[str, float] = {"euler": 1, "ssprk3": 3, "rk4": 4, "exp": math.inf}
"""Design order of accuracy for a frozen L ("exp" is exact for frozen L)."""


def _validate_step(dt: float, lam: float, psi: float, method: str, substeps: int) -> float:
    if method not in FABRIC_METHODS:
        raise FabricError(f"advance_fabric: method = {method!r}; choose one of {FABRIC_METHODS}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise FabricError(f"advance_fabric: substeps = {substeps!r} must be an integer >= 1")
    dt = float(dt)
    if not math.isfinite(dt) or dt < 0.0:
        raise FabricError(f"advance_fabric: dt = {dt!r} must be finite and >= 0")
    for name, v in (("lam", lam), ("psi", psi)):
        if not math.isfinite(float(v)):
            raise FabricError(f"advance_fabric: {name} = {v!r} is not finite")
    return dt


class _Stepper:
    """One call's worth of stepping: frozen L, step h, method; works block by block."""

    def __init__(
        self, L3: np.ndarray, d: int, h: float, lam: float, psi: float, method: str, substeps: int, n: int
    ) -> None:
        self.L3, self.d, self.h, self.lam, self.psi = L3, d, h, lam, psi
        self.method, self.substeps = method, substeps
        self.uniform = L3.shape[0] == 1
        if method == "exp":
            self.block = _EXP_CHUNK[d] if not self.uniform else _CHUNK[d]
            self.E: tuple[np.ndarray, int] | None = (
                _uniform_propagator(L3[0].tobytes(), d, h, lam, psi) if self.uniform else None
            )
            return
        self.block = max(1, min(_CHUNK[d], n))
        self.ker = _Explicit(d, self.block)
        if self.uniform:
            self.ker.setup(L3, h, lam, psi)
            for name in ("G", "H", "S", "q", "qd"):  # broadcast the one-point coefficients
                arr = getattr(self.ker, name)
                arr[..., :] = arr[..., :1]

    def run(self, blk: np.ndarray, lo: int) -> None:
        """Advance the (m, nb) component block whose first point is point ``lo``."""
        d, nb = self.d, blk.shape[1]
        Lblk = self.L3 if self.uniform else self.L3[lo : lo + nb]
        if self.method == "exp":
            if self.uniform:
                assert self.E is not None  # made in __init__ for a uniform gradient
                E, r = self.E
                _apply_exp(E, blk, d, self.substeps * r)
            else:
                X, top = _exp_generator(Lblk, self.h, self.lam, self.psi, d)
                plan = _exp_action_plan(top)
                if plan is not None and plan[1] * self.substeps * plan[0] <= _EXP_ACTION_MAX:
                    p, pieces = plan
                    if pieces > 1:
                        X /= pieces
                    _apply_exp_action(X, blk, d, p, pieces * self.substeps)
                else:
                    E, r = _matrix_propagator(X, top)
                    _apply_exp(E, blk, d, self.substeps * r)
            _check_block(blk, d, lo, self.method, self.h, Lblk, self.lam, self.psi, self.substeps - 1)
            return
        ker = self.ker
        if not self.uniform:
            ker.setup(Lblk, self.h, self.lam, self.psi)
        verify = self.method == "rk4" or not ker.safe
        for k in range(self.substeps):
            ker.step(self.method, blk)
            if verify:
                _check_block(blk, d, lo, self.method, self.h, Lblk, self.lam, self.psi, k)
        tr = ker.t[:nb]
        np.add(blk[0], blk[1], out=tr)
        if d == 3:
            tr += blk[2]
        if not (tr.min() > 0.0 and np.isfinite(tr).all()):  # NaN anywhere reaches the trace
            k = int(np.flatnonzero(~(np.isfinite(tr) & (tr > 0.0)))[0])
            raise FabricStepError(
                f"advance_fabric(method={self.method!r}): point {lo + k} holds a non-finite or "
                "non-positive-trace fabric after the step; the input was not a fabric "
                "(see check_fabric) or L is not finite"
            )
        blk /= tr


def _stepper(
    L: ArrayLike,
    d_expected: int | None,
    n: int,
    dt: float,
    lam: float,
    psi: float,
    method: str,
    substeps: int,
) -> tuple[_Stepper | None, int]:
    """Validate a call; its stepper (None if there is nothing to do: dt = 0 or no points) and d."""
    dt = _validate_step(dt, lam, psi, method, substeps)
    L = np.asarray(L, dtype=float)
    L3 = L[None] if L.ndim == 2 else L
    d = _check_square(L3, "L")
    if (d_expected is not None and d != d_expected) or L3.shape[0] not in (1, n):
        raise FabricError(f"L of shape {L.shape} does not fit {n} points in {d_expected}-D")
    if not np.isfinite(L3).all():
        raise FabricError("advance_fabric: L holds non-finite values")
    if dt == 0.0 or n == 0:
        return None, d
    return _Stepper(L3, d, dt / substeps, float(lam), float(psi), method, substeps, n), d


def advance_fabric_components(
    a: np.ndarray,
    L: ArrayLike,
    dt: float,
    lam: float,
    psi: float,
    method: FabricMethod = "exp",
    substeps: int = 1,
) -> np.ndarray:
    """Advance fabric components in place by dt under a frozen velocity gradient (fast path).

    Same scheme, guarantees and errors as :func:`advance_fabric` (see the module
    docstring), on the component layout of :func:`pack_fabric`; no copies of
    the state are made.

    Args:
        a: (m, n) C-contiguous float64 components (m = 3 in 2-D, 6 in 3-D), each
            column a fabric with unit trace; overwritten.
        L: (n, d, d) velocity gradients, one per point, or one (d, d) for all (1/s).
        dt: time step (s), ≥ 0.
        lam: tumbling parameter λ.
        psi: rotary-diffusion parameter ψ.
        method: one of :data:`FABRIC_METHODS`.
        substeps: the step is taken as ``substeps`` steps of dt/substeps.

    Returns:
        a (the same array).

    Raises:
        FabricStepError: an explicit step left the PSD cone (the array then holds
            partly advanced values and must be discarded).
        FabricError: invalid arguments.
    """
    if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous and a.ndim == 2):
        raise FabricError("advance_fabric_components: a must be a C-contiguous (m, n) float64 array")
    m, n = a.shape
    d = {3: 2, 6: 3}.get(m)
    if d is None:
        raise FabricError(f"advance_fabric_components: a has {m} rows; 3 (2-D) or 6 (3-D) expected")
    st, _ = _stepper(L, d, n, dt, lam, psi, method, substeps)
    if st is None:
        return a
    for lo in range(0, n, st.block):
        st.run(a[:, lo : lo + st.block], lo)
    return a


def advance_fabric(
    A: ArrayLike,
    L: ArrayLike,
    dt: float,
    lam: float,
    psi: float,
    method: FabricMethod = "exp",
    substeps: int = 1,
) -> np.ndarray:
    """Advance a batch of fabrics by dt under a velocity gradient frozen over the step.

    Integrates Nadler's equation (thesis eq. 2.9), without advection, at every
    point independently; see the module docstring for the methods and for how
    tr A = 1 and A ⪰ 0 are kept (renormalisation; a-priori bound or a-posteriori
    check with refusal for the explicit methods; exact PSD-preserving
    exponential for "exp"). The points are processed in cache-sized blocks,
    each packed to components, advanced and unpacked into the result. The
    input should be fabrics (see :func:`check_fabric`; only the upper
    triangle is read, and the result is divided by its trace).

    Args:
        A: (n, d, d) fabrics (or one (d, d) fabric, broadcast over the points of L).
        L: (n, d, d) velocity gradients ``grad v`` (1/s), or one (d, d) for all.
        dt: time step (s), ≥ 0.
        lam: tumbling parameter λ.
        psi: rotary-diffusion parameter ψ.
        method: one of :data:`FABRIC_METHODS` (default "exp").
        substeps: number of equal substeps.

    Returns:
        The new fabric, shape (n, d, d), or (d, d) if A and L were both (d, d).

    Raises:
        FabricStepError: an explicit step would leave the PSD cone.
        FabricError: invalid arguments.
    """
    A3, L3, d, single = _as_batch(A, L)
    n = A3.shape[0]
    st, d = _stepper(L3, d, n, dt, lam, psi, method, substeps)
    out = np.empty((n, d, d))
    if n:
        comps = SYM_COMPONENTS[d]
        nb = st.block if st else _CHUNK[d]
        buf = np.empty((len(comps), nb))
        for lo in range(0, n, nb):
            hi = min(n, lo + nb)
            blk = buf[:, : hi - lo]
            Ab = A3[lo:hi]
            for c, (i, j) in enumerate(comps):
                blk[c] = Ab[:, i, j]
            if st:
                st.run(blk, lo)
            Ob = out[lo:hi]
            for c, (i, j) in enumerate(comps):
                Ob[:, i, j] = blk[c]
                if i != j:
                    Ob[:, j, i] = blk[c]
    return out[0] if single else out
