"""Kinematics of the flow: D, W, |D|, the regularised |D|_δ, γ̇ and the inertial number.

Conventions (``MODEL.md`` section 1), for a velocity gradient ``L = grad v`` of
the spatial dimension d = 2 or 3 (``L[i, j] = ∂v_i/∂x_j``):

* ``D = (L + Lᵀ)/2``, ``W = (L - Lᵀ)/2``;
* ``|D| = sqrt(D:D)`` (Euclidean norm, as in the thesis);
* ``|D|_δ = sqrt(D:D + δ²)``, δ > 0, so laws that divide by |D| are defined at rest;
* ``γ̇ = sqrt(2) |D|_δ`` (equals |∂v1/∂x2| in simple shear as δ → 0);
* ``I = γ̇ d_g / sqrt(p/ρ_s)`` (Jop et al. 2006; the thesis's
  ``|D^dev| d / sqrt(P/ρ)`` differs by the factor sqrt(2)).

Every function takes ``xp`` (:data:`granular_fem.backend.NUMPY` or ``UFL``).
"""

from __future__ import annotations

import math

import numpy as np

from .backend import NUMPY, ArrayNamespace, Scalar, Tensor

__all__ = [
    "strain_rate",
    "spin",
    "norm",
    "regularised_norm",
    "shear_rate",
    "inertial_number",
    "simple_shear_gradient",
]

SQRT2 = math.sqrt(2.0)


def strain_rate(L: Tensor, xp: ArrayNamespace = NUMPY) -> Tensor:
    """D = sym L = (L + Lᵀ)/2."""
    return 0.5 * (L + xp.transpose(L))


def spin(L: Tensor, xp: ArrayNamespace = NUMPY) -> Tensor:
    """W = skew L = (L - Lᵀ)/2."""
    return 0.5 * (L - xp.transpose(L))


def norm(D: Tensor, xp: ArrayNamespace = NUMPY) -> Scalar:
    """|D| = sqrt(D:D)."""
    return xp.sqrt(xp.inner(D, D))


def regularised_norm(D: Tensor, delta: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
    """|D|_δ = sqrt(D:D + δ²) (δ > 0 a small rate, 1/s)."""
    return xp.sqrt(xp.inner(D, D) + delta * delta)


def shear_rate(D: Tensor, delta: Scalar, xp: ArrayNamespace = NUMPY) -> Scalar:
    """γ̇ = sqrt(2) |D|_δ (1/s); |∂v1/∂x2| in simple shear."""
    return SQRT2 * regularised_norm(D, delta, xp)


def inertial_number(
    gamma_dot: Scalar, p: Scalar, d_g: Scalar, rho_s: Scalar, xp: ArrayNamespace = NUMPY
) -> Scalar:
    """I = γ̇ d_g / sqrt(p/ρ_s) (Jop et al. 2006), for p > 0."""
    return gamma_dot * d_g * xp.sqrt(rho_s / p)


def simple_shear_gradient(gamma_dot: float, d: int) -> np.ndarray:
    """L of the simple shear v = γ̇ x2 e1 (L[0, 1] = γ̇), as a (d, d) NumPy array."""
    if d not in (2, 3):
        raise ValueError(f"simple_shear_gradient: d = {d!r}; the dimension must be 2 or 3")
    L = np.zeros((d, d))
    L[0, 1] = gamma_dot
    return L
