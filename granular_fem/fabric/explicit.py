"""Explicit block kernels (Euler, SSPRK3, RK4) and the PSD check of a step.

How the explicit methods keep the invariants of a fabric
---------------------------------------------------------
* tr A = 1: the RK methods conserve this linear invariant exactly in exact
  arithmetic (``tr RHS(A) = (2λ A:D + ψ|D|)(1 - tr A)`` vanishes on tr A = 1);
  the round-off drift is removed by dividing A by its trace at the end of every
  call (a positive scaling, so it cannot break PSD).
* PSD: forward Euler maps {PSD, tr A = 1} into itself whenever (proof: for unit
  v, ``vᵀ A⁺ v ≥ h q/d - h² |A^{1/2} Gᵀ v|²/c``)::

      h ‖G‖² ≤ c q / d,    c = 1 - h (2|λ| |D| + q) > 0       (a-priori bound)

  (``G = W + λ D``, ``q = ψ|D|``, ‖G‖ the Frobenius norm). SSPRK3, a convex
  combination of Euler steps, inherits the bound. Where every point of a block
  satisfies it, PSD is guaranteed and no check is made; elsewhere, and always
  for RK4, every step is checked a posteriori (the invariants e2 = Σ principal
  2x2 minors and e3 = det must be ≥ -tol, confirmed by ``eigvalsh`` on the
  suspects) and a violating step is refused with
  :class:`~granular_fem.fabric.FabricStepError`, which names the points, the
  strain step and the a-priori bound. :func:`psd_safe_timestep` returns the bound.

The kernels work in place on (m, nb) component blocks
(:mod:`granular_fem.fabric.layout`), with coefficients built once per block
and in-place ufuncs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .equation import PSD_TOL, _grad_components, _project_eigen
from .errors import FabricError, FabricStepError
from .layout import _IDX, SYM_COMPONENTS, _check_square, pack_fabric, unpack_fabric

__all__ = ["EXP_ROUNDOFF_TOL", "psd_safe_timestep"]

EXP_ROUNDOFF_TOL = 1e-8
"""Negative eigenvalues down to this are round-off of "exp" and are projected away."""


def psd_safe_timestep(L: ArrayLike, lam: float, psi: float) -> np.ndarray:
    """Largest dt for which an explicit Euler or SSPRK3 step provably keeps A PSD.

    The a-priori bound of the module docstring, ``h ‖G‖² ≤ c q/d`` with
    ``c = 1 - h(2|λ||D| + q)``, solved for h:
    ``h* = q / (d ‖G‖² + q (2|λ||D| + q))`` (inf where G = 0, 0 where q = 0 < ‖G‖).
    It is sufficient, not necessary; larger steps are checked a posteriori.

    Args:
        L: (n, d, d) or (d, d) velocity gradient (1/s).
        lam: tumbling parameter λ.
        psi: rotary-diffusion parameter ψ.

    Returns:
        h* in seconds, shape (n,) (or a 0-d array for a single L).
    """
    L = np.asarray(L, dtype=float)
    L3 = L[None] if L.ndim == 2 else L
    d = _check_square(L3, "L")
    G, q = _grad_components(L3, lam, psi)
    g2 = np.einsum("ijn,ijn->n", G, G)
    D = 0.5 * (L3 + np.swapaxes(L3, 1, 2))
    nD = np.sqrt(np.einsum("nij,nij->n", D, D))
    q = np.maximum(q, 0.0)  # no guarantee without diffusion (ψ ≤ 0)
    denom = d * g2 + q * (2.0 * abs(lam) * nD + q)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = np.where(g2 > 0.0, q / denom, np.inf)
    return h[0] if L.ndim == 2 else h


# ----------------------------------------------------------------------------
# Block kernels (explicit methods): increments R = h RHS(y) on (m, nb) blocks
# ----------------------------------------------------------------------------


class _Explicit:
    """Coefficients (pre-multiplied by h) and workspace for one block of points.

    The increment is split as ``h RHS(y) = P(y) - t(y) y`` with
    ``P = h[(G y + y Gᵀ) + q/d 1]`` (linear in y) and the scalar
    ``t = h(2λ D:y + q)``, obtained for free as the trace of the G-part of P.
    An Euler-type update is then ``y(1 - t) + P``.
    """

    def __init__(self, d: int, nb: int) -> None:
        self.d = d
        m = len(SYM_COMPONENTS[d])
        self.m = m
        self.G = np.empty((d, d, nb))  # off-diagonal entries of hG
        self.H = np.empty((d, d, nb))  # 2hG (diagonal too), for the diagonal components
        self.S = np.empty((m - d, nb))  # hG_ii + hG_jj, for the off-diagonal ones
        self.q = np.empty(nb)
        self.qd = np.empty(nb)
        self.t = np.empty(nb)
        self.w = np.empty(nb)
        self.P = np.empty((m, nb))
        self.T = np.empty((m, nb))
        self.U = np.empty((m, nb))
        self.K = np.empty((m, nb))
        self.safe = False

    def _coefficients(self, nb: int) -> tuple[np.ndarray, ...]:
        """Views of the first nb points of the coefficients and scratch: G, H, S, q, qd, w, t."""
        return (
            self.G[..., :nb],
            self.H[..., :nb],
            self.S[:, :nb],
            self.q[:nb],
            self.qd[:nb],
            self.w[:nb],
            self.t[:nb],
        )

    def setup(self, Lblk: np.ndarray, h: float, lam: float, psi: float) -> None:
        """Coefficients from the (nb, d, d) velocity gradients of the block.

        Also sets ``safe``: every point satisfies the a-priori PSD bound
        ``‖hG‖² ≤ c hq/d``, ``c = 1 - h(2|λ||D| + q) > 0``.
        """
        d, nb = self.d, Lblk.shape[0]
        Lc = Lblk.transpose(1, 2, 0)
        G, H, S, q, qd, w, t = self._coefficients(nb)
        u, v = self.T[0, :nb], self.T[1, :nb]
        sD, sW = self.U[0, :nb], self.U[1, :nb]  # running sums for |D|², |W|²
        hl2 = 0.5 * h * lam
        np.multiply(Lc[0, 0], Lc[0, 0], out=sD)
        for i in range(d):
            np.multiply(Lc[i, i], 2.0 * h * lam, out=H[i, i])
            if i:
                np.multiply(Lc[i, i], Lc[i, i], out=w)
                sD += w
        sW.fill(0.0)
        for c, (i, j) in enumerate(SYM_COMPONENTS[d][d:]):
            np.add(Lc[i, j], Lc[j, i], out=u)  # 2 D_ij
            np.subtract(Lc[i, j], Lc[j, i], out=v)  # 2 W_ij
            np.multiply(u, u, out=w)
            w *= 0.5
            sD += w
            np.multiply(v, v, out=w)
            w *= 0.5
            sW += w
            u *= hl2
            v *= 0.5 * h
            np.add(u, v, out=G[i, j])  # h(λ D_ij + W_ij)
            np.subtract(u, v, out=G[j, i])
            np.add(G[i, j], G[i, j], out=H[i, j])
            np.add(G[j, i], G[j, i], out=H[j, i])
            np.add(Lc[i, i], Lc[j, j], out=S[c])
            S[c] *= h * lam
        np.multiply(sD, (h * lam) ** 2, out=u)  # ‖hG‖² = h²(λ²|D|² + |W|²)
        sW *= h * h
        u += sW
        np.sqrt(sD, out=t)  # |D|
        np.multiply(t, h * psi, out=q)
        np.multiply(q, 1.0 / d, out=qd)
        np.multiply(t, -2.0 * abs(lam) * h, out=v)
        v += 1.0
        v -= q  # c
        self.safe = bool(v.min() > 0.0) if nb else True
        if self.safe:
            v *= qd
            self.safe = bool(np.all(u <= v))

    def linear(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """P(y) and t(y) (views of the workspace) for a block y of shape (m, nb)."""
        d, nb = self.d, y.shape[1]
        G, H, S, q, qd, w, t = self._coefficients(nb)
        P = self.P[:, :nb]
        if d == 2:
            # components 11, 22, 12: 2(GA)_11, 2(GA)_22, (GA + AGᵀ)_12
            np.multiply(H[0, 0], y[0], out=P[0])
            np.multiply(H[0, 1], y[2], out=w)
            P[0] += w
            np.multiply(H[1, 1], y[1], out=P[1])
            np.multiply(H[1, 0], y[2], out=w)
            P[1] += w
            np.multiply(S[0], y[2], out=P[2])
            np.multiply(G[0, 1], y[1], out=w)
            P[2] += w
            np.multiply(G[1, 0], y[0], out=w)
            P[2] += w
            np.add(P[0], P[1], out=t)
        else:
            idx = _IDX[3]
            for i in range(3):
                r = P[i]
                np.multiply(H[i, 0], y[idx[0][i]], out=r)
                np.multiply(H[i, 1], y[idx[1][i]], out=w)
                r += w
                np.multiply(H[i, 2], y[idx[2][i]], out=w)
                r += w
            for c, (i, j) in enumerate(((1, 2), (0, 2), (0, 1))):
                k = 3 - i - j
                r = P[3 + c]
                np.multiply(S[c], y[3 + c], out=r)
                np.multiply(G[i, j], y[j], out=w)
                r += w
                np.multiply(G[j, i], y[i], out=w)
                r += w
                np.multiply(G[i, k], y[idx[k][j]], out=w)
                r += w
                np.multiply(G[j, k], y[idx[k][i]], out=w)
                r += w
            np.add(P[0], P[1], out=t)
            t += P[2]
        t += q  # t = tr(h(Gy + yGᵀ)) + hq = h(2λ D:y + q)
        P[:d] += qd
        return P, t

    def euler_into(self, y: np.ndarray, out: np.ndarray) -> None:
        """Euler update: out = y + h RHS(y) = y (1 - t) + P (out may be y)."""
        P, t = self.linear(y)
        np.subtract(1.0, t, out=t)
        np.multiply(y, t, out=out)
        out += P

    def increment(self, y: np.ndarray, out: np.ndarray) -> None:
        """Increment: out = h RHS(y) = P - t y."""
        P, t = self.linear(y)
        np.multiply(y, t, out=out)
        np.subtract(P, out, out=out)

    def step(self, method: str, a: np.ndarray) -> None:
        """Advance the block a (m, nb) by one step of size h, in place."""
        nb = a.shape[1]
        T, U, K = self.T[:, :nb], self.U[:, :nb], self.K[:, :nb]
        if method == "euler":
            self.euler_into(a, a)
        elif method == "ssprk3":
            self.euler_into(a, U)  # u1 = a + h f(a)
            self.euler_into(U, U)
            U *= 0.25
            np.multiply(a, 0.75, out=T)
            U += T  # u2 = 3/4 a + 1/4 (u1 + h f(u1))
            self.euler_into(U, U)
            U *= 2.0 / 3.0
            a *= 1.0 / 3.0
            a += U  # a = 1/3 a + 2/3 (u2 + h f(u2))
        elif method == "rk4":
            self.increment(a, K)  # k1
            np.multiply(K, 0.5, out=U)
            U += a
            self.increment(U, T)  # k2
            np.multiply(T, 0.5, out=U)
            U += a
            T *= 2.0
            K += T
            self.increment(U, T)  # k3
            np.add(a, T, out=U)
            T *= 2.0
            K += T
            self.increment(U, T)  # k4
            K += T
            K *= 1.0 / 6.0
            a += K
        else:  # pragma: no cover - validated by the caller
            raise FabricError(f"unknown explicit method {method!r}")


def _psd_suspects(a: np.ndarray, d: int, tol: float) -> np.ndarray:
    """Indices of block points whose invariants do not prove PSD (or are not finite)."""
    if d == 2:
        e3 = a[0] * a[1] - a[2] * a[2]
        ok = e3 >= -tol
    else:
        a11, a22, a33, a23, a13, a12 = a
        m23 = a22 * a33 - a23 * a23
        e2 = m23 + a11 * a33 - a13 * a13 + a11 * a22 - a12 * a12
        e3 = a11 * m23 - a12 * (a12 * a33 - a13 * a23) + a13 * (a12 * a23 - a13 * a22)
        ok = (e2 >= -tol) & (e3 >= -tol * np.maximum(e2, 0.0))
    return np.flatnonzero(~ok)


def _check_block(
    a: np.ndarray, d: int, lo: int, method: str, h: float, Lblk: np.ndarray, lam: float, psi: float, step: int
) -> None:
    """Refuse the step (FabricStepError) if a point of the block left the PSD cone.

    For "exp" the exact flow is PSD, so a negative eigenvalue is round-off: a
    nearly singular fabric carried by a strongly contracting flow without
    diffusion can lose digits in proportion to the conditioning of the flow
    map (an input perturbation of 1e-16 moves its eigenvalues by up to ~1e-10
    at strain steps ~10 with ψ = 0). Eigenvalues in [-EXP_ROUNDOFF_TOL, 0) are
    therefore projected onto the PSD cone (clipped to 0, trace renormalised);
    below that the step is refused like an explicit one.
    """
    sus = _psd_suspects(a, d, PSD_TOL)
    if sus.size == 0:
        return
    Ab = unpack_fabric(a[:, sus], d)
    finite = np.isfinite(Ab).all(axis=(1, 2))
    if not finite.all():
        raise FabricStepError(
            f"advance_fabric(method={method!r}): point {lo + int(sus[np.argmin(finite)])} holds "
            "non-finite values after the step; the input was not a fabric (see check_fabric)"
        )
    lmin = np.full(sus.size, -np.inf)
    if finite.any():
        w, V = np.linalg.eigh(Ab[finite])
        lmin[finite] = w[:, 0]
    bad = lmin < -PSD_TOL
    if not bad.any():
        return
    if method == "exp" and lmin.min() >= -EXP_ROUNDOFF_TOL:
        fix = np.flatnonzero(finite)[bad[finite]]
        a[:, sus[fix]] = pack_fabric(_project_eigen(w[bad[finite]], V[bad[finite]]))
        return
    k = int(np.argmin(lmin))
    p = int(sus[k])
    Lp = Lblk[p] if Lblk.shape[0] > 1 else Lblk[0]
    Dp = 0.5 * (Lp + Lp.T)
    nD = float(np.sqrt((Dp * Dp).sum()))
    hstar = float(psd_safe_timestep(Lp, lam, psi))
    advice = (
        f"A-priori PSD-safe step there: dt <= {hstar:.4g} s; use more substeps or method='exp' "
        "(exact and PSD for any step)."
        if method != "exp"
        else "The exact flow is PSD: the input fabric was probably not PSD."
    )
    raise FabricStepError(
        f"advance_fabric(method={method!r}): step {step + 1} of size dt = {h:.4g} s "
        f"(strain step dt·|D| = {h * nD:.4g}) leaves the PSD cone at {int(bad.sum())} "
        f"point(s) of a block; worst: point {lo + p}, smallest eigenvalue {lmin[k]:.3g}. "
        f"The step is refused. {advice}"
    )
