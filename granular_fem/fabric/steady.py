"""The steady fabric of a steady velocity gradient, solved directly (thesis eq. 2.30).

The steady fabric is the trace-normalised dominant (Perron) eigenvector of the
linear operator 𝓛 of :mod:`granular_fem.fabric.equation`; :func:`steady_fabric`
starts from it and polishes it by Newton's method, vectorised over points,
and reports its stability.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .equation import PSD_TOL, fabric_linear_operator
from .errors import FabricError, FabricSteadyStateError
from .layout import SYM_COMPONENTS, _check_square, pack_fabric, unpack_fabric

__all__ = ["SteadyFabric", "steady_fabric"]


@dataclass(frozen=True)
class SteadyFabric:
    """Steady fabric of a batch of velocity gradients, with its diagnostics.

    Attributes:
        A: (n, d, d) steady fabrics (1/d where the flow is at rest).
        stable: (n,) True where every eigenvalue of the Jacobian on the trace-one
            tangent space has a negative real part (below -1e-9 |D|).
        at_rest: (n,) True where D = 0 (|D| ≤ 1e-14 |L|): any A is then steady;
            1/d is returned by convention (rate independence) and the point is
            not counted as unstable.
        jacobian_eigenvalues: (n, m-1) complex eigenvalues of that Jacobian (1/s).
        residual: (n,) max |RHS(A)| / |D| (dimensionless).
        iterations: Newton iterations taken.
    """

    A: np.ndarray
    stable: np.ndarray
    at_rest: np.ndarray
    jacobian_eigenvalues: np.ndarray
    residual: np.ndarray
    iterations: int


def _solve_batched(J: np.ndarray, F: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.solve(J, F[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return np.einsum("nij,nj->ni", np.linalg.pinv(J), F)


def steady_fabric(
    L: ArrayLike,
    lam: float,
    psi: float,
    A0: ArrayLike | None = None,
    *,
    tol: float = 1e-13,
    max_iter: int = 30,
    check_stability: bool = True,
    full_output: bool = False,
) -> np.ndarray | SteadyFabric:
    """Steady fabric of a steady velocity gradient, solved directly (thesis eq. 2.30).

    Solves ``0 = W A - A W + λ(D A + A D - 2(A:D)A) - ψ|D|(A - 1/d)`` with
    tr A = 1 by Newton's method on the symmetric components, vectorised over
    points: the unknowns are all components but A_dd (= 1 - the other diagonal
    entries) and the equations all components of RHS but the dd one (tr RHS = 0
    on tr A = 1). The Jacobian is exact: ``J = K - (kᵀa) 1 - a kᵀ``, K the
    matrix of 𝓛 (:func:`fabric_linear_operator`), k its trace row.

    Without A0 the initial guess is the trace-normalised eigenvector of 𝓛 with
    the largest real eigenvalue (the attracting steady state, see
    :mod:`granular_fem.fabric.equation`), which Newton then polishes to ``tol``. The equation is
    homogeneous of degree one in L, so L is scaled to |D| = 1 first and the
    result depends only on the flow direction. Stability: the eigenvalues of
    the Jacobian restricted to the tangent space {tr δA = 0} must have negative
    real parts; they equal μ_k - μ_max for the other eigenvalues μ_k of 𝓛.

    Args:
        L: (n, d, d) or (d, d) velocity gradient (1/s).
        lam: tumbling parameter λ.
        psi: rotary-diffusion parameter ψ.
        A0: optional initial guess, (n, d, d) or (d, d).
        tol: Newton tolerance on max |RHS|/|D|.
        max_iter: Newton iteration limit.
        check_stability: raise if a moving point has no stable steady state.
        full_output: return a :class:`SteadyFabric` instead of the array.

    Returns:
        A with the shape of L, or a :class:`SteadyFabric`.

    Raises:
        FabricSteadyStateError: Newton did not converge, or (with
            ``check_stability``) the steady state found is not asymptotically
            stable (e.g. ψ = 0 with |λ| < 1: Jeffery orbits, no steady state).
    """
    L = np.asarray(L, dtype=float)
    single = L.ndim == 2
    L3 = L[None] if single else L
    d = _check_square(L3, "L")
    n = L3.shape[0]
    comps = SYM_COMPONENTS[d]
    m = len(comps)
    last = d - 1  # A_dd is eliminated
    free = [c for c in range(m) if c != last]

    Dn = np.sqrt(np.einsum("nij,nij->n", *(2 * [0.5 * (L3 + np.swapaxes(L3, 1, 2))])))
    Ln = np.sqrt(np.einsum("nij,nij->n", L3, L3))
    if not np.all(np.isfinite(Ln)):
        raise FabricError("steady_fabric: L holds non-finite values")
    at_rest = Dn <= 1e-14 * Ln
    at_rest |= Ln == 0.0
    mov = np.flatnonzero(~at_rest)

    a_all = np.zeros((n, m))
    a_all[:, :d] = 1.0 / d
    eig_all = np.zeros((n, m - 1), dtype=complex)
    res_all = np.zeros(n)
    stable = np.zeros(n, dtype=bool)
    iters = 0
    if mov.size:
        Ls = L3[mov] / Dn[mov, None, None]
        K = fabric_linear_operator(Ls, lam, psi)  # (nm, m, m), |D| = 1
        kt = K[:, :d, :].sum(axis=1)  # trace row: tr(K a) = kt · a
        if A0 is None:
            w, V = np.linalg.eig(K)
            top = np.argmax(w.real, axis=1)
            v = np.take_along_axis(V, top[:, None, None], axis=2)[..., 0].real
            tr = v[:, :d].sum(axis=1)
            good = np.abs(tr) > 1e-8 * np.abs(v).max(axis=1)
            a = np.where(good[:, None], v / np.where(good, tr, 1.0)[:, None], a_all[mov])
        else:
            A0 = np.asarray(A0, dtype=float)
            A03 = np.broadcast_to(A0[None] if A0.ndim == 2 else A0, (n, d, d))
            a = pack_fabric(A03[mov]).T.copy()
            a /= a[:, :d].sum(axis=1, keepdims=True)
        T = np.zeros((m, m - 1))
        for col, c in enumerate(free):
            T[c, col] = 1.0
            if c < d:
                T[last, col] = -1.0

        def residual(a: np.ndarray) -> np.ndarray:
            Ka = np.einsum("nij,nj->ni", K, a)
            return Ka - np.einsum("ni,ni->n", kt, a)[:, None] * a

        def jacobian(a: np.ndarray, idx: slice | np.ndarray = slice(None)) -> np.ndarray:
            # the Jacobian at the points idx (a holds those points' components only)
            Ki, ki = K[idx], kt[idx]
            s = np.einsum("ni,ni->n", ki, a)
            J = Ki - s[:, None, None] * np.eye(m) - a[:, :, None] * ki[:, None, :]
            return J[:, free, :] @ T

        F = residual(a)
        err = np.abs(F).max(axis=1)
        while iters < max_iter and (err > tol).any():
            act = np.flatnonzero(err > tol)
            dy = _solve_batched(jacobian(a[act], act), -F[act][:, free])
            a[act] += dy @ T.T
            a[act] /= a[act, :d].sum(axis=1, keepdims=True)
            F = residual(a)
            err = np.abs(F).max(axis=1)
            iters += 1
        if not np.all(err <= max(tol, 1e3 * np.finfo(float).eps)):
            k = int(np.argmax(err))
            raise FabricSteadyStateError(
                f"steady_fabric: Newton did not converge in {max_iter} iterations at "
                f"{int((err > tol).sum())} point(s) (worst: point {int(mov[k])}, "
                f"|RHS|/|D| = {err[k]:.3g}); give a better A0 or integrate in time"
            )
        eig = np.linalg.eigvals(jacobian(a))
        lmin = np.linalg.eigvalsh(unpack_fabric(a.T, d))[:, 0]
        stab = (eig.real.max(axis=1) < -1e-9) & (lmin >= -PSD_TOL)
        a_all[mov] = a
        eig_all[mov] = eig * Dn[mov, None]
        res_all[mov] = err
        stable[mov] = stab
        if check_stability and not stab.all():
            k = int(np.flatnonzero(~stab)[0])
            raise FabricSteadyStateError(
                f"steady_fabric: the steady fabric at {int((~stab).sum())} moving point(s) "
                f"is not asymptotically stable (first: point {int(mov[k])}, largest real part "
                f"of the tangent Jacobian's eigenvalues {eig[k].real.max():.3g} |D|, smallest "
                f"eigenvalue of A {lmin[k]:.3g}); with ψ = {psi:g}, λ = {lam:g} the flow may have "
                "no attracting steady fabric (ψ = 0 and |λ| < 1 gives Jeffery orbits). "
                "Pass check_stability=False to obtain it anyway."
            )
    A = unpack_fabric(a_all.T, d)
    if single:
        A = A[0]
    if not full_output:
        return A
    return SteadyFabric(
        A=A if not single else A[None],
        stable=stable,
        at_rest=at_rest,
        jacobian_eigenvalues=eig_all,
        residual=res_all,
        iterations=iters,
    )
