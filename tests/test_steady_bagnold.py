"""Bagnold flow down an incline: the FE velocity against the analytic profile.

Isotropic μ(I) (Jop et al. 2006), slope θ, layer depth h, no-slip base,
traction-free surface; x runs down the slope, y normal to it. With solid
fraction 1, p = ρ g cos θ (h - y), I_θ = I_0 (tan θ - μ_s)/(μ_2 - tan θ) and

    u(y) = (2/3) (I_θ/d) sqrt(g cos θ) [h^{3/2} - (h - y)^{3/2}]

(reference/README.md; Basilisk's bagnold_periodic.c check values;
:mod:`granular_fem.verification.bagnold`). The lateral sides carry the exact
traction (t = ±(-p, τ_xy), τ_xy = tan θ p), so the 1-D solution is the exact
solution of the 2-D problem. The solution has
a (h - y)^{3/2} singularity at the surface, so P2 converges in L2 at a rate
limited by that regularity; the observed rate is asserted.
"""

from __future__ import annotations

import numpy as np
import pytest

from granular_fem.verification.bagnold import I_THETA, H, solve_bagnold, u_exact

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")


def test_bagnold_check_values():
    assert I_THETA == pytest.approx(0.13004, abs=5e-6)
    assert u_exact(H) == pytest.approx(2.06631, abs=5e-6)


@pytest.mark.mpi
def test_bagnold_profile_and_surface_velocity():
    rel, u_top, res = solve_bagnold(16)
    assert rel < 2e-3
    assert u_top == pytest.approx(2.06631, rel=2e-3)


def test_bagnold_converges_in_h():
    errors = [solve_bagnold(ny)[0] for ny in (4, 8, 16, 32)]
    rates = np.diff(-np.log(errors)) / np.log(2.0)
    # the (h - y)^{3/2} surface singularity limits P2 (best case 3) to about 2
    assert np.all(rates[1:] > 1.7), (errors, rates)


def test_delta_continuation_rescues_a_failed_direct_solve():
    """From rest at δ = 1e-8 Newton fails; continuation from 1e4 δ reaches the same profile."""
    rel, u_top, res = solve_bagnold(16, delta=1e-8, initial_velocity=False)
    assert len(res.delta_path) > 2 and res.delta_path[0] > res.delta_path[-1] == 1e-8
    assert all(a > b for a, b in zip(res.delta_path, res.delta_path[1:], strict=False))
    assert rel < 2e-3
