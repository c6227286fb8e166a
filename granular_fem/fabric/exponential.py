"""The exact exponential update of the fabric for a velocity gradient frozen over a step.

By the projective linearisation (:mod:`granular_fem.fabric.equation`) the
exact update is ``A(t + dt) = E A / tr(E A)``, ``E = exp(dt 𝓛)`` (method
``"exp"``). For the moderate strain steps of a time loop (‖dt 𝓛‖_1 up to
about 1.5) E A is evaluated as the action of a Taylor polynomial of degree 6
to 16 (chosen by the norm, remainder below 2^-53) on the component vector, in
at most 32 matrix-vector products per point, without forming E; for larger
steps E = exp(dt 𝓛) is formed from the same polynomials (Paterson-Stockmeyer),
applied as up to 16 factors and beyond that by scaling and squaring (scipy's
Padé expm for a single L). Exact to round-off for any strain step when L is
frozen over the step, second order (exponential midpoint) when the caller
freezes L at the midpoint of a smooth L(t). The trace is normalised after
every step, which is part of the method.

The exact flow is PSD-preserving and E is computed to ~1e-16 relative to its
norm; the final state is checked like the explicit methods
(:func:`granular_fem.fabric.explicit._check_block`). Only a nearly singular
fabric in a strongly contracting flow without diffusion (ψ ≈ 0) is
ill-conditioned enough for round-off to push an eigenvalue below -1e-12;
eigenvalues in [-1e-8, 0) are then projected onto the PSD cone (clipped,
renormalised), anything below is refused.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np

from .equation import _grad_components, _operator_entries
from .errors import FabricStepError

__all__: list[str] = []

# (degree, power block, largest ‖X‖_1) of the Taylor polynomials for exp
_EXP_DEGREES = ((6, 3, 0.0176), (9, 3, 0.1123), (12, 4, 0.3197), (16, 4, 0.7564))
_EXP_APPLY = 0.7564  # target ‖h𝓛‖_1 of one applied factor ...
_EXP_MAX_APPLY = 16  # ... with at most this many factors (beyond: squaring)
_EXP_ACTION_MAX = 32  # most matrix-vector products of the Taylor action (beyond: the matrix)


def _mm(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    return np.einsum("ikn,kjn->ijn", X, Y)


def _expm_blocks(X: np.ndarray) -> np.ndarray:
    """exp(X) up to a positive factor per point, for X of shape (m, m, nb).

    Taylor polynomial of degree p evaluated by Paterson-Stockmeyer with powers
    up to X^k, (p, k) = (6, 3), (9, 3), (12, 4) or (16, 4) for 3, 4, 5 or 6 matrix
    products: the smallest degree whose remainder bound e^{2θ} θ^{p+1}/(p+1)!
    is below 2^-53 for θ = ‖X‖_1 (largest over the block); beyond θ = 0.756,
    scaling and squaring with p = 16. Each squaring is followed by a division by
    the largest entry (a positive factor, removed later by the trace
    normalisation). The 6 x 6 products (3-D) run as stacked ``matmul`` on an
    (nb, m, m) copy, the 3 x 3 ones (2-D) as ``einsum`` on (m, m, nb): the faster
    of the two for each size.
    """
    m, _, nb = X.shape
    top = float(np.abs(X).sum(axis=0).max()) if nb else 0.0  # max ‖X‖_1
    p, k, theta = next((row for row in _EXP_DEGREES if top <= row[2]), _EXP_DEGREES[-1])
    s = 0 if top <= theta else math.ceil(math.log2(top / theta))
    stacked = m >= 6
    mm: Callable[[np.ndarray, np.ndarray], np.ndarray]
    if stacked:
        Y, mm, eye, axes = np.ascontiguousarray(X.transpose(2, 0, 1)), np.matmul, np.eye(m), (1, 2)
    else:
        Y, mm, eye, axes = X, _mm, np.eye(m)[:, :, None], (0, 1)
    if s:
        Y = Y * 2.0**-s
    P = [eye, Y]
    for _ in range(2, k + 1):
        P.append(mm(P[-1], Y))
    Yk = P.pop()  # Y^k; P = [1, Y, ..., Y^(k-1)]
    c = [1.0 / math.factorial(j) for j in range(p + 1)]

    def block(j: int) -> np.ndarray:
        B = c[j * k] * P[0]
        for i in range(1, k):
            if j * k + i <= p:
                B = B + c[j * k + i] * P[i]
        return B

    J = p // k
    E = block(J - 1) + c[p] * Yk if p % k == 0 else block(J)
    for j in range(J - 2 if p % k == 0 else J - 1, -1, -1):
        E = block(j) + mm(Yk, E)
    for _ in range(s):
        E = mm(E, E)
        E /= np.abs(E).max(axis=axes, keepdims=True)
    return np.ascontiguousarray(E.transpose(1, 2, 0)) if stacked else E


def _exp_generator(Lblk: np.ndarray, h: float, lam: float, psi: float, d: int) -> tuple[np.ndarray, float]:
    """X = h𝓛 without its mean eigenvalue (a positive factor exp(shift)), (m, m, nb), and max ‖X‖_1."""
    G, q = _grad_components(Lblk, lam, psi)
    X = _operator_entries(G, q, d, diffusion_identity=False)
    X *= h
    m = X.shape[0]
    shift = np.einsum("iin->n", X) / m
    for i in range(m):
        X[i, i] -= shift
    top = float(np.abs(X).sum(axis=0).max()) if X.shape[-1] else 0.0
    if not math.isfinite(top):
        raise FabricStepError("advance_fabric(method='exp'): non-finite velocity gradient or step")
    return X, top


def _exp_propagator(Lblk: np.ndarray, h: float, lam: float, psi: float, d: int) -> tuple[np.ndarray, int]:
    """E = exp(h𝓛/r) (up to a positive factor) and the number r of its applications.

    The exact update exp(h𝓛) is applied as r ≤ 16 factors exp(h𝓛/r) (after
    removing the mean eigenvalue, a positive factor), r ≈ ‖h𝓛‖_1/0.76: a
    matrix-vector product per factor is cheaper than the squarings it saves
    (an m x m product per squaring). Beyond r = 16 the factor is computed by
    more squarings, so the cost grows only logarithmically with the strain step.
    """
    return _matrix_propagator(*_exp_generator(Lblk, h, lam, psi, d))


def _matrix_propagator(X: np.ndarray, top: float) -> tuple[np.ndarray, int]:
    """:func:`_exp_propagator` from X = h𝓛 (mean eigenvalue removed; overwritten) and max ‖X‖_1."""
    r = min(_EXP_MAX_APPLY, max(1, math.ceil(top / _EXP_APPLY)))
    if r > 1:
        X /= r
    if X.shape[-1] == 1:  # one velocity gradient: scipy's Padé-13 expm (Al-Mohy & Higham)
        from scipy.linalg import expm

        return expm(X[:, :, 0])[:, :, None], r
    return _expm_blocks(X), r


def _exp_action_plan(top: float) -> tuple[int, int] | None:
    """(degree p, pieces s) of the cheapest Taylor action for max ‖X‖_1 = top, or None.

    exp(X) a is evaluated as s pieces exp(X/s) a, each a degree-p Taylor
    polynomial applied to the vector (p matrix-vector products, Horner), with
    the same remainder bound as :func:`_expm_blocks` (e^{2θ} θ^{p+1}/(p+1)! below
    2^-53 for θ = ‖X/s‖_1; the relative error of the vector obeys the same bound).
    Cost s·p products; None when that exceeds ``_EXP_ACTION_MAX`` (very large
    strain steps, where forming the matrix and squaring is cheaper).
    """
    best = min(((max(1, math.ceil(top / theta)) * p, p) for p, _, theta in _EXP_DEGREES), default=None)
    if best is None or best[0] > _EXP_ACTION_MAX:
        return None
    cost, p = best
    return p, cost // p


def _apply_exp_action(X: np.ndarray, a: np.ndarray, d: int, p: int, pieces: int) -> None:
    """Overwrite a with exp(X)^pieces a / trace, by Horner's Taylor action (see :func:`_exp_action_plan`).

    X (m, m, nb) is already divided by the number of pieces; the trace is
    normalised after every piece (a positive factor; it keeps the scale bounded).
    """
    coef = [0.0] + [1.0 / j for j in range(1, p + 1)]
    for _ in range(pieces):
        b = a.copy()
        for j in range(p, 0, -1):  # b = a + X b / j: after j = 1, Σ_{i ≤ p} X^i a / i!
            b = np.einsum("ijn,jn->in", X, b)
            b *= coef[j]
            b += a
        tr = b[:d].sum(axis=0)
        np.divide(b, tr, out=a)


@functools.lru_cache(maxsize=64)
def _uniform_propagator(L_bytes: bytes, d: int, h: float, lam: float, psi: float) -> tuple[np.ndarray, int]:
    """:func:`_exp_propagator` of one velocity gradient, cached (0-D runs repeat it every step)."""
    L = np.frombuffer(L_bytes, dtype=float).reshape(1, d, d)
    E, r = _exp_propagator(L, h, lam, psi, d)
    E.setflags(write=False)
    return E, r


def _apply_exp(E: np.ndarray, a: np.ndarray, d: int, substeps: int) -> None:
    for _ in range(substeps):
        if E.shape[-1] == 1:
            b = E[:, :, 0] @ a
        else:
            b = np.einsum("ijn,jn->in", E, a)
        tr = b[:d].sum(axis=0)
        np.divide(b, tr, out=a)
