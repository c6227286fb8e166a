"""The steady annular cell with elongated grains: the 1-D reference and the graded 2-D meshes.

The well-posed rods of docs/validation.md (r_g = 0.5, φ = 1/(1 + η), Barker &
Gray's μ(I), τ_w = 0.45 P). :mod:`granular_fem.annulus1d` is the steady
axisymmetric solution; its claims are checked here against independent
evaluations (the fabric equation with its transport term by a finite
difference in θ, the radial balance), then the 2-D graded meshes against it.
"""

from __future__ import annotations

import importlib.util
import math
import pathlib

import numpy as np
import pytest

from granular_fem.annulus1d import polar_fabric, ring_mean, steady_annulus
from granular_fem.friction import BarkerGrayFriction
from granular_fem.material import Material
from granular_fem.shape import GrainShape
from granular_fem.stress import StressLaw, deviatoric_stress

_BENCH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "annulus_steady.py"
R_I, R_O, P, TAU = 1.0, 1.5, 1.0, 0.45


def _rods() -> Material:
    friction = BarkerGrayFriction(0.342, 0.557, 0.05, 1.9, 0.069)
    law = StressLaw.thesis_2d(friction, phi=1 / 0.74, eta=-0.26, d_g=0.04, rho_s=1.0, delta=1e-3)
    return Material.of_shape(law, GrainShape(0.5))


def _rotation(theta: float) -> np.ndarray:
    return np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])


def test_the_polar_fabric_is_steady_with_its_transport_at_any_angle_and_rate():
    """(v·∇)A = RHS(A, L) for A = R(θ) A_polar R(θ)ᵀ: the transport by a finite difference in θ."""
    material = _rods()
    A_p = polar_fabric(material)
    for theta, omega, gamma in ((0.7, 0.3, -2.0), (-2.1, 1e-3, -4e-3), (2.9, 0.05, -1e-4)):
        R = _rotation(theta)
        # L = grad v of v = r Ω(r) e_θ, with r Ω' = γ̇: polar components [[0, -Ω], [Ω + γ̇, 0]], rotated
        L = R @ np.array([[0.0, -omega], [omega + gamma, 0.0]]) @ R.T
        dtheta = 1e-5
        A = [_rotation(theta + s * dtheta) @ A_p @ _rotation(theta + s * dtheta).T for s in (-1, 1)]
        transport = omega * (A[1] - A[0]) / (2 * dtheta)  # (v·∇)A = (v_θ/r) ∂A/∂θ
        rhs = material.fabric.rhs(R @ A_p @ R.T, L)
        assert np.abs(rhs - transport).max() < 1e-9 * max(abs(omega), abs(gamma))


def test_the_1d_reference_balances_the_radial_stress_and_converges_at_second_order():
    """dT_rr/dr + (T_rr - T_θθ)/r = 0 by differences of its own solution; ω at order 2 in 1/n."""
    material = _rods()
    sols = [steady_annulus(material, R_I, R_O, P, TAU, n=n) for n in (20, 40, 80)]
    omegas = [s.omega[0] for s in sols]
    order = math.log2(abs(omegas[0] - omegas[1]) / abs(omegas[1] - omegas[2]))
    assert 1.9 < order < 2.1
    s = sols[-1]
    L = [np.array([[0.0, 0.0], [g, 0.0]]) for g in s.shear_rate]
    T = np.array(
        [deviatoric_stress(material.law, Lk, s.fabric, p) for Lk, p in zip(L, s.pressure, strict=True)]
    )
    T_rr, T_tt, T_rt = T[:, 0, 0] - s.pressure, T[:, 1, 1] - s.pressure, T[:, 0, 1]
    residual = np.gradient(T_rr, s.r, edge_order=2) + (T_rr - T_tt) / s.r
    assert np.abs(residual).max() < 1e-3 * TAU
    assert np.allclose(T_rt * s.r**2, -TAU * P * R_I**2, rtol=1e-10, atol=0)  # the torque balance
    assert abs(T_rr[0] + P) < 1e-12
    assert s.omega[-1] == 0.0 and np.all(np.diff(s.omega) < 0)
    assert ring_mean(s, s.v_theta, 1.05, 0.03) < s.v_theta[0]


def _bench():
    spec = importlib.util.spec_from_file_location("annulus_steady_bench", _BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.fem
def test_the_graded_annulus_from_the_steady_fabric_passes_its_steady_test_near_the_1d_state():
    """h = 0.2 (h/8 on the inner wall), marched 30 s from the 1-D steady fabric: steady, ω within 1.5 %.

    Measured (docs/validation.md, "The annulus's steady state"): relative variations over the last
    10 s 2.5e-4 (ω), 5.5e-4 (v_θ(1.05)), 3.6e-4 (A_rθ(1.05)) against the test's 1e-3; ω 0.6 % below
    the 1-D reference; the outer wall's torque -2π R_i² τ_w to 1.4e-6.
    """
    row = _bench().march(0.2, t_end=30.0, window=10.0, tol=1e-3, polar_start=True)
    assert row["steady_state"]["reached"], row["steady_state"]
    reference = steady_annulus(_rods(), R_I, R_O, P, TAU, n=80)
    assert abs(row["omega_inner"] / reference.omega[0] - 1) < 1.5e-2
    imposed = 2 * math.pi * R_I**2 * TAU * P
    assert abs(row["torque_inner"] / imposed - 1) < 1e-6
    assert abs(row["torque_outer"] / imposed + 1) < 1e-5
    assert row["verdict"]["ill_posed_fraction"] == 0.0
