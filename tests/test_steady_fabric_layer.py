"""The anisotropic inclined layer (Bagnold flow of elongated grains): the steady fabric on triangles.

The problem and its 1-D reference (uniform fabric, uniform stress ratio) are
granular_fem.verification.inclined_layer. The local-equilibrium fixed point diverges from
the exact state (max |ΔA| grows from the surface down, docs/stability.md "Steady fabric");
the pseudo-time mode converges.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")

from granular_fem.verification.inclined_layer import (  # noqa: E402
    A_SS,
    D_G,
    I_REF,
    MU,
    MU_2,
    MU_S,
    THETA,
    G,
    S,
    build_layer,
    layer_material,
)
from granular_fem.verification.inclined_layer import layer_errors as errors  # noqa: E402

LADDER, LADDER_UNSTRUCTURED = (8, 16, 32), (8, 12, 16, 24)
# left diagonals: u_s is pre-asymptotic below 40 cells (orders 1.33 ... 1.40 from 16 to 40,
# e ≈ a h^1.5 + b h² with b < 0; docs/validation.md); at 64 the march meets the growing mode
LADDER_LEFT = (40, 48, 56)


def test_reference_balances_the_law():
    """The 1-D state's stress from the library's law: T12/(-T22) = tan θ, T11/T22 = (1 - s)/(1 + s)."""
    from granular_fem.stress import cauchy_stress

    law = layer_material(delta=1e-12).law
    p = 0.3
    gd = I_REF * math.sqrt(p) / D_G
    T = cauchy_stress(law, np.array([[0.0, gd], [0.0, 0.0]]), A_SS, p)
    assert T[0, 1] / -T[1, 1] == pytest.approx(math.tan(THETA), rel=1e-12)
    assert -T[1, 1] == pytest.approx(p * (1 + S), rel=1e-12)
    assert T[0, 0] / T[1, 1] == pytest.approx((1 - S) / (1 + S), rel=1e-12)
    assert MU_S < MU < MU_2  # the layer flows


def assert_orders(runs: list[dict[str, float]], ny: tuple[int, ...], surface_pairwise: float = 1.4) -> None:
    """Observed orders between successive meshes: >= 1.4 for v, T11/T22, A and u_s.

    ``surface_pairwise`` < 1.4 (gmsh's unstructured meshes, which are not nested) bounds
    u_s's order between successive meshes, and u_s's least-squares order over the whole
    ladder must then be >= 1.4.
    """
    for key, bound in (("velocity", 1.4), ("stress", 1.4), ("fabric", 1.4), ("surface", surface_pairwise)):
        e = np.array([r[key] for r in runs])
        rates = np.diff(-np.log(e)) / np.diff(np.log(ny))
        assert np.all(rates > bound), (key, e, rates)
    e = np.array([r["surface"] for r in runs])
    fitted = -np.polyfit(np.log(ny), np.log(e), 1)[0]
    assert fitted > 1.4, ("surface, least-squares order", e, fitted)


def test_local_fixed_point_refuses_from_the_exact_state():
    """The defect: from the exact state the local-equilibrium fixed point diverges; it says so early."""
    from granular_fem.fem.solver import SolveError

    problem = build_layer(8, fabric_solver="local")
    with pytest.raises(SolveError, match="diverges.*fabric_solver='pseudo_time'"):
        problem.solve()


@pytest.mark.parametrize(
    ("cell", "diagonal"),
    [("triangle", "crossed"), ("triangle", "right"), ("triangle", "left"), ("quadrilateral", "crossed")],
)
def test_pseudo_time_converges_on_structured_meshes(cell, diagonal):
    """Pseudo-time steady fabric: v, T11/T22, A and u_s converge to the 1-D solution (order >= 1.4).

    8, 16, 32 cells across the depth: on 4 the stress error is pre-asymptotic (rate 1.2 from
    4 to 8 on crossed triangles, docs/validation.md). Left diagonals: 40, 48, 56 cells, where
    the surface velocity's order has reached 1.4 (LADDER_LEFT).
    """
    ladder = LADDER_LEFT if diagonal == "left" else LADDER
    runs = []
    for ny in ladder:
        problem = build_layer(ny, cell=cell, diagonal=diagonal)
        res = problem.solve()
        assert res.pseudo_time.velocity_change < 1e-6 and res.pseudo_time.fabric_change < 1e-6
        runs.append(errors(problem, res))
    assert_orders(runs, ladder)
    assert runs[-1]["velocity"] < 2e-5 and runs[-1]["surface"] < 2e-4, runs


def test_pseudo_time_converges_on_an_unstructured_mesh():
    """The same on gmsh's Frontal-Delaunay triangles of size h = H/8 ... H/24.

    Not H/32: there the march meets a growing mode (docs/validation.md: a mode of the
    semi-discrete transient, growing at about 100/s there and 50/s on H/24, as the
    law is ill-posed at fixed fabric in this state) and stops with a SolveError.

    The meshes are not nested and differ between gmsh versions, so the surface
    velocity's error carries mesh noise: its order between successive meshes was
    1.57, 1.48, 1.66 with Debian 12's gmsh and 1.65, 1.35, 1.68 with the PyPI lane's.
    Bounded by 1.25 pairwise and >= 1.4 by least squares over the ladder (1.57 on both).
    """
    runs = []
    for ny in LADDER_UNSTRUCTURED:
        problem = build_layer(ny, cell="unstructured")
        res = problem.solve()
        assert res.pseudo_time.velocity_change < 1e-6 and res.pseudo_time.fabric_change < 1e-6
        runs.append(errors(problem, res))
    assert_orders(runs, LADDER_UNSTRUCTURED, surface_pairwise=1.25)


@pytest.mark.mpi
@pytest.mark.parametrize("cell", ["triangle", "unstructured"])
def test_pseudo_time_layer_on_ranks(cell):
    """The same errors on any number of ranks (compared with a serial solve on COMM_SELF).

    Crossed triangles and gmsh's unstructured triangles (h = H/8: the same gmsh mesh,
    partitioned over the ranks or not).
    """
    from mpi4py import MPI

    problem = build_layer(8, cell=cell)
    here = errors(problem, problem.solve())
    serial = build_layer(8, cell=cell, comm=MPI.COMM_SELF)
    ref = errors(serial, serial.solve())
    for key in here:
        assert here[key] == pytest.approx(ref[key], rel=1e-6, abs=1e-12), (key, here, ref)


def test_pseudo_time_stops_where_the_state_moves_away():
    """On unstructured h = H/32 the march meets a growing mode: it stops early and says so."""
    from granular_fem.fem.solver import SolveError

    problem = build_layer(32, cell="unstructured")
    with pytest.raises(SolveError, match="grew over 12 successive steps"):
        problem.solve()


def test_the_layer_state_is_ill_posed_at_fixed_fabric():
    """Why a march can leave the steady state: at fixed fabric short waves grow (Hadamard), every depth.

    docs/validation.md cites this: the transient that pseudo-time marches is ill-posed
    here, so its growth appears first on fine meshes.
    """
    from granular_fem.wellposed import short_wave_stability

    law = layer_material().law
    for depth in (0.9, 0.5, 0.1):
        p = G * math.cos(THETA) * depth / (1 + S)
        rate = I_REF * math.sqrt(p) / D_G
        r = short_wave_stability(law, np.array([[0.0, rate], [0.0, 0.0]]), A_SS, p)
        assert not r.well_posed and r.min_modulus == pytest.approx(-0.203, abs=5e-3)


def test_settings_are_validated():
    from granular_fem.fem import SolverOptions
    from granular_fem.fem.steady import PseudoTime

    with pytest.raises(ValueError, match="fabric_solver"):
        SolverOptions(fabric_solver="transport")
    for bad in ({"tol": 0.0}, {"max_strain_step": -1.0}, {"max_steps": 0}, {"max_rising": 1.5}):
        with pytest.raises(ValueError, match="PseudoTime"):
            PseudoTime(**bad)
