"""Weak-form terms of incompressible granular flow, one function per term.

The momentum balance ρ Dv/dt = div T + ρ g with T = -p 1 + τ(D, A, p) and
div v = 0, tested with (w, q), is the explicit sum

    F = inertia + stress_work - body_force_work - traction_work + incompressibility

with (∫ over the domain Ω, or its boundary part Γ_t):

* stress_work        ∫ T : grad w dx             (from -∫ div T · w, integrated by parts)
* body_force_work    ∫ ρ g · w dx
* traction_work      ∫ t · w ds                  (t = T n prescribed on Γ_t)
* incompressibility  -∫ q div v dx
* inertia            ∫ ρ (v - v_n)/Δt · w dx     (BDF1; see stepping for BDF2)

The stress is the core's law evaluated with the UFL namespace
(:func:`granular_fem.n1_stress.law_deviatoric_stress`: a
:class:`~granular_fem.stress.StressLaw` or an
:class:`~granular_fem.n1_stress.N1StressLaw`): the same function as the 0-D
model uses, not a copy.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeAlias

import ufl

from ..backend import UFL
from ..n1_stress import AnyStressLaw, law_deviatoric_stress, law_with_delta

# UFL is untyped: these name what a signature takes, and are Any to a type checker.
Expr: TypeAlias = Any
"""A UFL expression (scalar, vector or tensor)."""
Form: TypeAlias = Any
"""A UFL form (an integral, or a sum of integrals)."""
Measure: TypeAlias = Any
"""A UFL measure (dx, ds, dS), possibly with metadata."""

__all__ = [
    "positive_pressure",
    "law_with_constant_delta",
    "cauchy_stress",
    "stress_work",
    "body_force_work",
    "traction_work",
    "incompressibility",
    "inertia_bdf",
    "convection",
    "schur_preconditioner",
]


def positive_pressure(p: Expr, p_min: Expr | float) -> Expr:
    """p₊ = max(p, p_min): the pressure the law sees.

    μ(I) needs p > 0 (I = γ̇ d_g sqrt(ρ_s/p)); a Newton iterate may pass
    through p ≤ 0, where the law is undefined. The converged solution is
    checked to satisfy p > p_min wherever it matters (SteadyFlow.check_pressure).
    """
    return ufl.max_value(p, p_min)


def law_with_constant_delta(law: AnyStressLaw, delta: Expr | float) -> AnyStressLaw:
    """The law with δ held by a ``fem.Constant``, so continuation in δ needs no recompilation.

    A shallow copy (:func:`~granular_fem.n1_stress.law_with_delta`: the frozen
    dataclass's validation has run on the original; the Constant only enters UFL arithmetic).
    """
    return law_with_delta(law, delta)


def cauchy_stress(
    law: AnyStressLaw, v: Expr, p: Expr, A: Expr | None, delta: Expr | float, p_min: Expr | float
) -> Expr:
    """T = -p 1 + τ(law; grad v, A, p₊) (MODEL.md section 3; thesis 2.29 / 3.12; N1 forms: n1_stress).

    τ is :func:`granular_fem.n1_stress.law_deviatoric_stress` with the UFL namespace.
    """
    d = v.ufl_shape[0]
    tau = law_deviatoric_stress(
        law_with_constant_delta(law, delta), ufl.grad(v), A, positive_pressure(p, p_min), xp=UFL
    )
    return -p * ufl.Identity(d) + tau


def stress_work(T: Expr, w: Expr, dx: Measure) -> Form:
    """∫ T : grad w dx: the stress term of the momentum balance, integrated by parts."""
    return ufl.inner(T, ufl.grad(w)) * dx


def body_force_work(rho: Expr | float, g: Expr, w: Expr, dx: Measure) -> Form:
    """∫ ρ g · w dx (ρ the bulk density, g the body force per unit mass)."""
    return rho * ufl.dot(g, w) * dx


def traction_work(t: Expr, w: Expr, ds: Measure) -> Form:
    """∫ t · w ds on the boundary part where the traction t = T n is prescribed."""
    return ufl.dot(t, w) * ds


def incompressibility(v: Expr, q: Expr, dx: Measure) -> Form:
    """-∫ q div v dx (div v = 0, tested with the pressure test function)."""
    return -q * ufl.div(v) * dx


def inertia_bdf(
    rho: Expr | float,
    v: Expr,
    history: Sequence[Expr],
    coefficients: Sequence[Expr | float],
    dt: Expr | float,
    w: Expr,
    dx: Measure,
) -> Form:
    """∫ ρ (a₀ v + Σ aₖ vₖ)/Δt · w dx: the BDF approximation of ρ ∂v/∂t.

    BDF1: a = (1, -1); BDF2: a = (3/2, -2, 1/2) with ``history`` = (v_n, v_{n-1}).
    """
    dvdt = coefficients[0] * v
    for a_k, v_k in zip(coefficients[1:], history, strict=True):
        dvdt = dvdt + a_k * v_k
    return rho * ufl.dot(dvdt / dt, w) * dx


def convection(rho: Expr | float, v: Expr, w: Expr, dx: Measure) -> Form:
    """∫ ρ (grad v) v · w dx: the convective part of ρ Dv/dt (off in plane shear)."""
    return rho * ufl.dot(ufl.grad(v) * v, w) * dx


def schur_preconditioner(J_uu: Form, p: Expr, q: Expr, eta_eff: Expr | float, dx: Measure) -> Form:
    """The block preconditioner [[J_uu, 0], [0, M_p/η]].

    The velocity block of the Jacobian and the pressure mass matrix scaled by
    the inverse effective viscosity η = c p μ φ / (2 |D|_δ), which
    approximates the Schur complement.
    """
    return J_uu + (1.0 / eta_eff) * p * q * dx
