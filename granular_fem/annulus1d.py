"""Independent 1-D reference for the steady annular shear cell (``scenes.annular_cell``).

The scene: grains in R_i < r < R_o, the inner wall pressing with P and driven
by the shear stress τ_w e_θ (T n = -P n + τ_w e_θ, n = -e_r), the outer wall at
rest; no gravity, no inertia (the steady problem). In the steady axisymmetric
flow v = v_θ(r) e_θ = r Ω(r) e_θ, p = p(r), and the fabric in the polar frame
depends on r only. Written at θ = 0, where (e_r, e_θ) = (e_1, e_2):

* the velocity gradient is ``L = [[0, -Ω], [Ω + r Ω', 0]]``;
* the fabric's transport is ``(v·∇)A = Ω (E A - A E)``, E = [[0, -1], [1, 0]]
  (A = R(θ) A_polar R(θ)ᵀ carried round at the rate Ω), so the steady fabric
  equation ``(v·∇)A = W A - A W + λ(D A + A D - 2(A:D)A) - ψ|D|(A - 1/2)`` is
  Nadler's steady equation for ``L' = L - Ω E = [[0, 0], [r Ω', 0]]``: simple
  shear at the rate γ̇ = r Ω'. Its right-hand side is homogeneous of degree one
  in L', so the steady polar fabric is one constant tensor A_ss(simple shear)
  at every radius, however slow the shear there (thesis 2.30;
  :meth:`~granular_fem.fabric.FabricModel.steady`);
* the torque balance ``d(r² T_rθ)/dr = 0`` with T_rθ(R_i) = -τ_w gives
  ``T_rθ(r) = -τ_w R_i²/r²`` exactly, whatever the law;
* the radial balance ``dT_rr/dr + (T_rr - T_θθ)/r = 0`` with T_rr(R_i) = -P;
* the stress ``T = -p 1 + τ(L', A_ss, p)`` (:func:`granular_fem.stress.deviatoric_stress`:
  τ depends on L through D = sym L = sym L' only).

At each r the two algebraic equations ``τ_rθ(γ̇, p) = -τ_w R_i²/r²`` and
``-p + τ_rr(γ̇, p) = T_rr`` give γ̇ and p; T_rr(r) is integrated from the inner
wall by the classical fourth-order Runge–Kutta scheme on ``n`` equal steps, and
``Ω(r) = -∫_r^{R_o} γ̇/s ds`` (Ω(R_o) = 0, no slip) by the trapezoidal rule on
the same nodes, r_k = R_i + (R_o - R_i)(k/n)² (fine in the shear band by the
inner wall). The error is O(1/n²), the trapezoid's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import fsolve

from .material import Material
from .stress import deviatoric_stress

__all__ = ["AnnulusSteady", "steady_annulus", "polar_fabric", "ring_mean"]


@dataclass(frozen=True)
class AnnulusSteady:
    """The steady 1-D solution on the nodes r (m).

    Attributes:
        r: the radii, R_i … R_o.
        omega: Ω = v_θ/r (rad/s); omega[0] is the inner wall's angular velocity.
        shear_rate: γ̇ = r dΩ/dr (1/s), negative (Ω falls outward).
        pressure: p (Pa).
        fabric: the steady fabric in the polar frame ((r, θ) components), the same at every r.
    """

    r: np.ndarray
    omega: np.ndarray
    shear_rate: np.ndarray
    pressure: np.ndarray
    fabric: np.ndarray

    @property
    def v_theta(self) -> np.ndarray:
        """v_θ = r Ω (m/s)."""
        return self.r * self.omega


def polar_fabric(material: Material) -> np.ndarray:
    """The steady fabric of simple shear with falling Ω, in the polar frame: A_ss([[0, 0], [-1, 0]])."""
    if material.fabric is None:
        return np.eye(2) / 2
    return np.asarray(material.fabric.steady(np.array([[0.0, 0.0], [-1.0, 0.0]])))


def _local_state(
    material: Material, A: np.ndarray, T_rt: float, T_rr: float, guess: tuple[float, float]
) -> tuple[float, float]:
    """γ̇ < 0 and p > 0 with τ_rθ(γ̇, p) = T_rθ and -p + τ_rr(γ̇, p) = T_rr (unknowns log|γ̇|, log p)."""

    def stress(x: np.ndarray) -> np.ndarray:
        gd, p = -math.exp(x[0]), math.exp(x[1])
        tau = deviatoric_stress(material.law, np.array([[0.0, 0.0], [gd, 0.0]]), A, p)
        return np.array([tau[0, 1] / T_rt - 1.0, (-p + tau[0, 0]) / T_rr - 1.0])

    x, info, _, msg = fsolve(stress, np.log([-guess[0], guess[1]]), full_output=True, xtol=1e-12)
    if np.abs(info["fvec"]).max() > 1e-10:  # fsolve's own flag also fires when already at round-off
        raise RuntimeError(f"steady_annulus: no local state at T_rθ = {T_rt:g}, T_rr = {T_rr:g}: {msg}")
    return -math.exp(x[0]), math.exp(x[1])


def steady_annulus(
    material: Material, R_i: float, R_o: float, P: float, tau_ratio: float, n: int = 4000
) -> AnnulusSteady:
    """The steady cell of the module docstring on ``n`` steps (``tau_ratio`` = τ_w/P)."""
    if not (0 < R_i < R_o and P > 0 and tau_ratio > 0 and n >= 2):
        raise ValueError(
            "steady_annulus: need 0 < R_i < R_o, P > 0, tau_ratio > 0 and n >= 2; "
            f"got R_i = {R_i}, R_o = {R_o}, P = {P}, tau_ratio = {tau_ratio}, n = {n}"
        )
    A = polar_fabric(material)
    tau_w = tau_ratio * P
    r = R_i + (R_o - R_i) * np.linspace(0.0, 1.0, n + 1) ** 2  # steps ∝ r - R_i: fine in the wall's band
    gd, p = np.empty(n + 1), np.empty(n + 1)
    guess = (-1.0, P)

    def slope(rk: float, T_rr: float) -> tuple[float, tuple[float, float]]:
        state = _local_state(material, A, -tau_w * R_i**2 / rk**2, T_rr, guess)
        tau = deviatoric_stress(material.law, np.array([[0.0, 0.0], [state[0], 0.0]]), A, state[1])
        return -(tau[0, 0] - tau[1, 1]) / rk, state

    T_rr = -P
    for k in range(n + 1):
        f1, state = slope(r[k], T_rr)
        gd[k], p[k] = state
        guess = state
        if k == n:
            break
        dr = r[k + 1] - r[k]
        f2, _ = slope(r[k] + dr / 2, T_rr + dr / 2 * f1)
        f3, _ = slope(r[k] + dr / 2, T_rr + dr / 2 * f2)
        f4, _ = slope(r[k + 1], T_rr + dr * f3)
        T_rr += dr / 6 * (f1 + 2 * f2 + 2 * f3 + f4)
    integrand = gd / r
    segments = 0.5 * (integrand[1:] + integrand[:-1]) * np.diff(r)
    omega = np.concatenate([-np.cumsum(segments[::-1])[::-1], [0.0]])
    return AnnulusSteady(r=r, omega=omega, shear_rate=gd, pressure=p, fabric=A)


def ring_mean(sol: AnnulusSteady, values: np.ndarray, r_j: float, width: float) -> float:
    """∫ w f r dr / ∫ w r dr with w = exp(-((r - r_j)/width)²): the 2-D runs' Gaussian ring mean."""
    w = np.exp(-(((sol.r - r_j) / width) ** 2)) * sol.r
    return _trapezoid(w * values, sol.r) / _trapezoid(w, sol.r)


def _trapezoid(f: np.ndarray, r: np.ndarray) -> float:
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(r)))
