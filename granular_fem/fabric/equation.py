"""Nadler's fabric equation: its right-hand side, the linear operator behind it, fabric checks.

The structure tensor A (symmetric, tr A = 1, positive semi-definite) of a grain
population evolves by (Nadler, Guillard & Einav 2018; thesis eq. 2.9 and 3.32,
``MODEL.md`` section 4), for d = 2 or 3::

    dA/dt = W A - A W + λ (D A + A D - 2 (A:D) A) - ψ |D| (A - 1/d)

with ``D = sym L``, ``W = skew L``, ``|D| = sqrt(D:D)`` and the shape parameters
λ(r_g), ψ(r_g) of :mod:`granular_fem.shape`. The advection term (v·grad)A is
not part of this package (it is zero in homogeneous flow; the FE layer adds it).

Projective linearisation (the fact that every integrator builds on)
-------------------------------------------------------------------
With ``G = W + λ D`` and ``q = ψ |D|``, let B solve the *linear* equation::

    dB/dt = 𝓛 B,    𝓛 B = G B + B Gᵀ + q (tr(B)/d · 1 - B).

Then ``A = B / tr B`` solves Nadler's equation exactly, because
``d tr B/dt = tr(𝓛 B) = 2 λ D:B``. So Nadler's equation with the quadratic
closure is the normalisation of a linear flow; for a velocity gradient frozen
over a step the exact update is ``A(t + dt) = E A / tr(E A)``,
``E = exp(dt 𝓛)`` (:mod:`granular_fem.fabric.exponential`).

``exp(t 𝓛)`` maps positive semi-definite (PSD) tensors to PSD tensors (it is
the limit of products of the congruence ``B -> M B Mᵀ``, ``M = exp(t G/n)``,
and of the diffusion ``B -> e^{-qt/n} B + (1 - e^{-qt/n}) tr(B)/d · 1``), so the
exact update is PSD for any step, and the steady fabric of a steady flow is
the trace-normalised dominant (Perron) eigenvector of 𝓛, whose eigenvalue is
``2 λ D:A`` (:mod:`granular_fem.fabric.steady`). The same algebra gives the
right-hand side in the form the fast kernels use: ``RHS(A) = 𝓛 A - tr(𝓛 A) A``.

All functions are mesh-free (NumPy only; :func:`fabric_rhs` also accepts UFL).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..backend import NUMPY, ArrayNamespace, Tensor
from ..kinematics import spin, strain_rate
from .errors import FabricError
from .layout import _DIAG, _IDX, SYM_COMPONENTS, _check_square

__all__ = [
    "PSD_TOL",
    "fabric_rhs",
    "fabric_linear_operator",
    "isotropic_fabric",
    "check_fabric",
    "project_psd",
    "smallest_eigenvalue",
]

PSD_TOL = 1e-12
"""Smallest eigenvalue of A accepted after a step (A has unit trace)."""


# ----------------------------------------------------------------------------
# The equation, written once (NumPy batches and UFL)
# ----------------------------------------------------------------------------


def _dim(A: Tensor, xp: ArrayNamespace) -> int:
    if xp is NUMPY:
        return int(np.shape(A)[-1])
    return int(A.ufl_shape[0])


def fabric_rhs(
    A: Tensor, L: Tensor, lam: float, psi: float, xp: ArrayNamespace = NUMPY, delta: float = 0.0
) -> Tensor:
    """Right-hand side of Nadler's fabric equation (thesis eq. 2.9 / 3.32).

    ``RHS = W A - A W + λ (D A + A D - 2 (A:D) A) - ψ |D| (A - 1/d)``,
    ``D = sym L``, ``W = skew L``, ``|D| = sqrt(D:D)`` (``MODEL.md`` section 4).

    Args:
        A: fabric, (..., d, d) NumPy array or a UFL (d, d) expression.
        L: velocity gradient ``grad v`` (1/s), same kind (NumPy batches broadcast).
        lam: tumbling parameter λ (dimensionless).
        psi: rotary-diffusion parameter ψ (dimensionless).
        xp: :data:`granular_fem.backend.NUMPY` or ``UFL``.
        delta: if > 0, |D| is replaced by ``sqrt(D:D + δ²) - δ`` (δ a rate, 1/s):
            zero at rest like |D| and smooth there. The default 0 is the exact
            equation (|D| is written as a conditional, so that its UFL
            derivative at D = 0 is 0 rather than 0/0).

    Returns:
        dA/dt (1/s), same shape and kind as A.
    """
    d = _dim(A, xp)
    D = strain_rate(L, xp)
    W = spin(L, xp)
    DD = xp.inner(D, D)
    if delta > 0.0:
        nD = xp.sqrt(DD + delta * delta) - delta
    else:  # |D|, written so that its UFL derivative at rest is 0 instead of 0/0
        nD = xp.where(xp.gt(DD, 0.0), xp.sqrt(DD), 0.0)
    one = xp.identity(d)
    jaumann = xp.dot(W, A) - xp.dot(A, W)
    tumbling = xp.dot(D, A) + xp.dot(A, D) - 2.0 * xp.smul(xp.inner(A, D), A)
    diffusion = xp.smul(nD, A - one / d)
    return jaumann + lam * tumbling - psi * diffusion


# ----------------------------------------------------------------------------
# Fabric tensors: the isotropic one, the check, the projection onto the cone
# ----------------------------------------------------------------------------


def isotropic_fabric(d: int, n: int | None = None) -> np.ndarray:
    """The isotropic fabric 1/d, as (d, d) or, with n, as (n, d, d)."""
    if d not in (2, 3):
        raise FabricError(f"isotropic_fabric: d = {d!r}; the dimension must be 2 or 3")
    one = np.eye(d) / d
    return one if n is None else np.broadcast_to(one, (n, d, d)).copy()


def check_fabric(A: ArrayLike, tol: float = 1e-10) -> None:
    """Check that every tensor of a batch is a fabric: finite, symmetric, tr = 1, PSD.

    Args:
        A: (n, d, d) or (d, d) array.
        tol: tolerance on the asymmetry, on |tr A - 1| and on the smallest
            eigenvalue (which must be ≥ -tol).

    Raises:
        FabricError: naming how many points fail, the first of them, and why.
    """
    A = np.asarray(A, dtype=float)
    A3 = A[None] if A.ndim == 2 else A
    _check_square(A3, "A")
    problems = []
    finite = np.isfinite(A3).all(axis=(1, 2))
    if not finite.all():
        bad = np.flatnonzero(~finite)
        problems.append(f"{bad.size} point(s) hold non-finite values (first: point {bad[0]})")
    Af = np.where(finite[:, None, None], A3, 0.0)
    asym = np.abs(Af - np.swapaxes(Af, 1, 2)).max(axis=(1, 2))
    if (asym > tol).any():
        k = int(np.argmax(asym))
        problems.append(
            f"{int((asym > tol).sum())} point(s) are not symmetric "
            f"(worst: point {k}, |A - Aᵀ| = {asym[k]:.3g})"
        )
    tr_err = np.abs(np.trace(Af, axis1=1, axis2=2) - 1.0)
    tr_err[~finite] = 0.0
    if (tr_err > tol).any():
        k = int(np.argmax(tr_err))
        problems.append(
            f"{int((tr_err > tol).sum())} point(s) have tr A != 1 "
            f"(worst: point {k}, |tr A - 1| = {tr_err[k]:.3g})"
        )
    lmin = np.linalg.eigvalsh(0.5 * (Af + np.swapaxes(Af, 1, 2)))[:, 0]
    if (lmin < -tol).any():
        k = int(np.argmin(lmin))
        problems.append(
            f"{int((lmin < -tol).sum())} point(s) are not positive semi-definite "
            f"(worst: point {k}, smallest eigenvalue {lmin[k]:.3g})"
        )
    if problems:
        raise FabricError(f"check_fabric (tol = {tol:g}): " + "; ".join(problems))


def _project_eigen(w: np.ndarray, V: np.ndarray) -> np.ndarray:
    """PSD unit-trace tensors from eigen-decompositions: ``V diag(max(w, 0)) Vᵀ / Σ max(w, 0)``."""
    w = np.maximum(w, 0.0)
    w /= w.sum(axis=1, keepdims=True)
    return np.einsum("nik,nk,njk->nij", V, w, V)


def project_psd(A: ArrayLike) -> np.ndarray:
    """Nearest fabric in the PSD cone: negative eigenvalues clipped to 0, the trace renormalised to 1.

    Used where round-off (or a transport scheme) has pushed an eigenvalue of A
    slightly below zero; the eigenvectors are kept, so the result is the
    Frobenius-nearest PSD tensor, divided by its trace.

    Args:
        A: (n, d, d) symmetric tensors with a positive trace.

    Returns:
        (n, d, d) fabrics: symmetric, PSD, tr = 1.
    """
    w, V = np.linalg.eigh(np.asarray(A, dtype=float))
    return _project_eigen(w, V)


def _smallest_eigenvalue_closed_form(A: np.ndarray) -> np.ndarray:
    """Smallest eigenvalue of each symmetric A (n, d, d), in closed form (d = 2, 3)."""
    d = A.shape[-1]
    if d == 2:
        m = 0.5 * (A[:, 0, 0] + A[:, 1, 1])
        return m - np.hypot(0.5 * (A[:, 0, 0] - A[:, 1, 1]), A[:, 0, 1])
    # trigonometric solution of the characteristic cubic (Smith 1961)
    q = np.einsum("nii->n", A) / 3.0
    off = A[:, 0, 1] ** 2 + A[:, 0, 2] ** 2 + A[:, 1, 2] ** 2
    diag = (A[:, 0, 0] - q) ** 2 + (A[:, 1, 1] - q) ** 2 + (A[:, 2, 2] - q) ** 2
    p = np.sqrt((diag + 2.0 * off) / 6.0)
    safe = np.where(p > 0, p, 1.0)
    B = (A - q[:, None, None] * np.eye(3)) / safe[:, None, None]
    r = np.clip(0.5 * np.linalg.det(B), -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    return np.where(p > 0, q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0), q)


def smallest_eigenvalue(A: np.ndarray) -> np.ndarray:
    """Smallest eigenvalue of each symmetric A (n, d, d), d = 2 or 3, exact to LAPACK's accuracy near 0.

    The closed form (:func:`_smallest_eigenvalue_closed_form`) is cheap but only a
    filter: near repeated eigenvalues its error can reach ~1e-8 in 3-D. Where it
    is below 1e-6, the value is recomputed by LAPACK (``eigvalsh``), so a PSD
    decision at the PSD_TOL level is LAPACK's.
    """
    lmin = _smallest_eigenvalue_closed_form(A)
    cand = np.flatnonzero(lmin < 1e-6)
    if cand.size:
        lmin[cand] = np.linalg.eigvalsh(A[cand])[:, 0]
    return lmin


# ----------------------------------------------------------------------------
# The linear operator 𝓛 in components
# ----------------------------------------------------------------------------


def _grad_components(L3: np.ndarray, lam: float, psi: float) -> tuple[np.ndarray, np.ndarray]:
    """G = W + λD and q = ψ|D| of (nL, d, d) velocity gradients (G as (d, d, nL))."""
    Lc = np.ascontiguousarray(np.moveaxis(L3, 0, -1))  # (d, d, nL): contiguous along the points
    Lt = Lc.transpose(1, 0, 2)
    G = 0.5 * (1.0 + lam) * Lc
    G += 0.5 * (lam - 1.0) * Lt
    D = Lc + Lt
    D *= 0.5
    D *= D
    q = psi * np.sqrt(D.reshape(-1, Lc.shape[-1]).sum(axis=0))
    return G, q


def _operator_tables(d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Incidence of 𝓛 in components: K[c, b] = Σ_r G_flat[T[r, c*m + b]] + q (P_trace - P_identity).

    T lists, for each entry of K, the (at most R) entries of G that add up to it,
    padded with the index d*d of an extra zero row; no BLAS call is needed.
    """
    comps = SYM_COMPONENTS[d]
    idx = _IDX[d]
    m = len(comps)
    terms: list[list[int]] = [[] for _ in range(m * m)]
    for c, (i, j) in enumerate(comps):
        for k in range(d):
            terms[c * m + idx[k][j]].append(i * d + k)  # (G A)_ij = G_ik A_kj
            terms[c * m + idx[i][k]].append(j * d + k)  # (A Gᵀ)_ij = A_ik G_jk
    R = max(len(t) for t in terms)
    T = np.full((R, m * m), d * d)
    for e, t in enumerate(terms):
        T[: len(t), e] = t
    trace = np.zeros((m, m))
    for c in _DIAG[d]:
        trace[c, list(_DIAG[d])] = 1.0 / d
    return T, trace.reshape(-1), np.eye(m).reshape(-1)


_OP_TABLES = {d: _operator_tables(d) for d in (2, 3)}


def _operator_entries(G: np.ndarray, q: np.ndarray, d: int, diffusion_identity: bool = True) -> np.ndarray:
    """Matrix of 𝓛 on the component vector: K[c, b, :] for (d, d, n) G and (n,) q.

    ``𝓛 B = G B + B Gᵀ + q (tr(B)/d · 1 - B)``; with ``diffusion_identity=False``
    the ``-q B`` part (a multiple of the identity, which only rescales B) is left out.
    """
    T, trace, ident = _OP_TABLES[d]
    m = len(SYM_COMPONENTS[d])
    n = G.shape[-1]
    Gz = np.concatenate([G.reshape(d * d, n), np.zeros((1, n))])
    K = Gz[T[0]]
    for r in range(1, T.shape[0]):
        K += Gz[T[r]]
    q = np.broadcast_to(np.asarray(q, dtype=float), (n,))
    pattern = trace - ident if diffusion_identity else trace
    K += pattern[:, None] * q
    return K.reshape(m, m, n)


def fabric_linear_operator(L: ArrayLike, lam: float, psi: float) -> np.ndarray:
    """Matrix of the linear operator 𝓛 whose normalised flow is Nadler's equation.

    ``𝓛 B = G B + B Gᵀ + ψ|D| (tr(B)/d · 1 - B)``, ``G = W + λ D``, acting on the
    component vector of :func:`pack_fabric`; ``RHS(A) = 𝓛 A - tr(𝓛 A) A``.

    Args:
        L: (n, d, d) or (d, d) velocity gradient (1/s).
        lam: tumbling parameter λ.
        psi: rotary-diffusion parameter ψ.

    Returns:
        (n, m, m) (or (m, m) for a single L) array, in 1/s.
    """
    L = np.asarray(L, dtype=float)
    L3 = L[None] if L.ndim == 2 else L
    d = _check_square(L3, "L")
    G, q = _grad_components(L3, lam, psi)
    K = np.moveaxis(_operator_entries(G, q, d), -1, 0)
    return K[0] if L.ndim == 2 else K
