"""The pressure at a given normal stress: one solve for the channel, the 0-D model and the stability analysis.

Mesh-free. A wall that presses with the normal stress ``e2·T e2 = -P_n`` fixes
the pressure through ``-p + τ22(p; L, A) = -P_n`` (thesis eqs. 3.30 and 3.40,
read with the sign of ``MODEL.md``). The law is τ = p μ(I(p)) S(L, A) with
``S = τ/(p μ)`` independent of p (:func:`granular_fem.stress.deviatoric_stress`),
so the equation is

    g(p) = p (1 - μ(I(p)) S22) - P_n = 0,

linear in p for constant μ, ``p = P_n/(1 - μ S22)``; otherwise Newton's method,
vectorised over the batch, with ``g'(p) = 1 - S22 (μ - I μ'(I)/2)`` (because
``dI/dp = -I/(2p)``). ``g' <= 0`` means that the normal stress falls as the
pressure rises: the confined pressure is then not unique, and the solve refuses.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any

import numpy as np

from .friction import ConstantFriction
from .stress import NonDissipativeWarning, StressLaw, deviatoric_stress, inertial_number_of

__all__ = ["quiet_replace", "unit_friction_law", "confining_pressure"]


def quiet_replace(law: StressLaw, **changes: Any) -> StressLaw:
    """``dataclasses.replace(law, **changes)`` without the non-dissipation warning.

    For laws derived from one the caller already built (and so already warned
    about), e.g. the same law with μ ≡ 1.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NonDissipativeWarning)
        return dataclasses.replace(law, **changes)


def unit_friction_law(law: StressLaw) -> StressLaw:
    """The same law with μ ≡ 1: its τ at p = 1 is S(L, A) = τ/(p μ), independent of p."""
    return quiet_replace(law, friction=ConstantFriction(1.0), allow_non_dissipative=True)


def confining_pressure(
    law: StressLaw,
    L: np.ndarray,
    A: np.ndarray | None,
    P_n: float | np.ndarray,
    *,
    S: np.ndarray | None = None,
    p0: np.ndarray | None = None,
    tol: float = 1e-14,
    max_iter: int = 60,
) -> np.ndarray:
    """Pressure p with -T22 = p - τ22(p; L, A) = P_n at every point (module docstring).

    Args:
        law: the stress law.
        L: (..., d, d) velocity gradients (1/s); e2 is the wall normal.
        A: fabrics broadcasting with L (None if the law does not need them).
        P_n: the confining normal stress (Pa), > 0, a scalar or an array broadcasting
            with the batch.
        S: τ/(p μ) if already known (:func:`unit_friction_law`'s τ at p = 1).
        p0: Newton initial guess (default P_n); non-constant μ only.
        tol: relative tolerance on the Newton step.
        max_iter: Newton iteration limit.

    Returns:
        p (Pa), shape of the batch.

    Raises:
        ValueError: no positive pressure exists (1 - μ S22 <= 0), the confined pressure
            is not unique (g' <= 0), or Newton did not converge.
    """
    if S is None:
        S = deviatoric_stress(unit_friction_law(law), L, A, 1.0)
    s22 = S[..., 1, 1]
    f = law.friction
    if isinstance(f, ConstantFriction):
        den = 1.0 - f.mu_s * s22
        if np.any(den <= 0.0):
            raise ValueError(
                f"confining_pressure: 1 - μ S22 = {float(np.min(den)):.3g} <= 0 at "
                f"{int(np.count_nonzero(den <= 0))} point(s): no positive pressure gives -T22 = P_n "
                "(the normal stress of the ν-term outgrows p)"
            )
        return P_n / den
    if p0 is None:
        P_b = np.asarray(P_n, dtype=float)
        p = np.array(np.broadcast_to(P_b, np.broadcast_shapes(P_b.shape, np.shape(s22))))
    else:
        p = np.array(p0, dtype=float)
    for _ in range(max_iter):
        I = inertial_number_of(law, L, p)
        mu = f.mu(I)
        dmu = f.dmu_dI(I)
        Imu = np.where(np.isfinite(dmu), I * dmu, 0.0)  # I μ'(I) → 0 where μ' is singular at I = 0
        g = p * (1.0 - mu * s22) - P_n
        slope = 1.0 - s22 * (mu - 0.5 * Imu)
        if np.any(slope <= 0.0):
            raise ValueError(
                "confining_pressure: d(-T22)/dp <= 0 at some point: the confined pressure is not unique "
                "(the normal stress falls as the pressure rises at this shear rate and fabric)"
            )
        step = g / slope
        new = p - step
        while np.any(new <= 0.0):  # keep p > 0
            step = np.where(new <= 0.0, 0.5 * step, step)
            new = p - step
        p = new
        if np.all(np.abs(step) <= tol * p):
            return p
    raise ValueError(f"confining_pressure: Newton did not converge in {max_iter} iterations")
