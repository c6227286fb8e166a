"""Mesh convergence of the annular shear cell with elongated grains (r_g = 0.5, fabric advected).

The law of demos/custom_geometry.py (thesis_2d φ = 2.836, η = ν = -0.26,
μ = 0.4 + 0.5 I^0.4) is Hadamard ill-posed at fixed fabric wherever the cell
shears: its effective friction c φ μ exceeds 1, and a short wave's pressure
is then undetermined (docs/stability.md, section 11). A well-posed law for
the same grains: Barker & Gray's regularised μ(I) with φ = 1/(1 + η), well
posed for 1e-6 < I < 10 at the plane-shear and the isotropic fabric. Its
transient from rest converges in h on the Cauchy ladder h, h/√2, h/2 at a
fixed time on the coarse ladder (the wall's angular velocity and the outer
wall's torque; the finer ladder in benchmarks/convergence.py shows where that
stops); the inner wall's torque is the imposed 2π R_i² τ_w and the torque on
the outer wall closes the angular-momentum balance. The numbers, for both
laws, are in docs/validation.md.
"""

from __future__ import annotations

import importlib.util
import math
import pathlib

import numpy as np
import pytest

_PATH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "convergence.py"


def _bench():
    spec = importlib.util.spec_from_file_location("convergence_bench", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _plane_shear(law, r_g: float, I: float, fabric: str):
    from granular_fem.fabric.steady import steady_fabric
    from granular_fem.shape import GrainShape

    shape = GrainShape(r_g)
    L = np.array([[0.0, I / law.d_g], [0.0, 0.0]])  # p = 1, ρ_s = 1: I = γ̇ d_g
    A = steady_fabric(L, shape.lam, shape.psi) if fabric == "steady" else np.eye(2) / 2
    return L, A


@pytest.mark.parametrize("I", [1e-3, 1e-2, 0.1, 1.0])
def test_demo_rods_law_is_ill_posed_where_the_cell_shears(I):
    """φ = 2.836, η = -0.26, power-law μ(I): ill-posed at the plane-shear fabric for 1e-3 ≤ I ≤ 1."""
    from granular_fem.wellposed import short_wave_stability

    bench = _bench()
    law = bench.rods_material().law
    L, A = _plane_shear(law, 0.5, I, "steady")
    s = short_wave_stability(law, L, A, 1.0)
    assert not s.well_posed, s.reason
    if I >= 0.1:  # the stress ratio exceeds 1: the pressure of a short wave is not determined
        assert s.min_pressure_denominator <= 0.0, s.reason


@pytest.mark.parametrize("fabric", ["steady", "isotropic"])
def test_barker_gray_rods_are_well_posed_over_the_whole_range_of_I(fabric):
    """Barker-Gray μ(I), φ = 1/(1 + η), η = -0.26, r_g = 0.5: every short wave decays for 1e-6 ≤ I ≤ 10."""
    from granular_fem.wellposed import short_wave_stability

    bench = _bench()
    law = bench.rods_material(phi=1 / 0.74, friction=bench.WELL_POSED_FRICTION).law
    for I in np.logspace(-6, 1, 8):
        L, A = _plane_shear(law, 0.5, I, fabric)
        s = short_wave_stability(law, L, A, 1.0, n_directions=180)
        assert s.well_posed, f"I = {I:.2g}: {s.reason}"
    # the same fabric with the demo's power law is ill-posed at small I (Barker et al.: ν̂ -> 0)
    power = bench.rods_material(phi=1 / 0.74).law
    L, A = _plane_shear(power, 0.5, 1e-3, fabric)  # γ̇ = 25 δ
    assert not short_wave_stability(power, L, A, 1.0, n_directions=180).well_posed


WELL_POSED = {"phi": 1 / 0.74, "tau_ratio": 0.45}
T_LADDER, DT = 0.5, 0.05


def _ladder_run(h: float, comm=None):
    from mpi4py import MPI

    bench = _bench()
    material = bench.rods_material(phi=WELL_POSED["phi"], friction=bench.WELL_POSED_FRICTION)
    return bench.run_annulus(
        h,
        material,
        tau_ratio=WELL_POSED["tau_ratio"],
        dt=DT,
        t_end=T_LADDER,
        steady_tol=0.0,
        comm=comm or MPI.COMM_WORLD,
        angular_momentum=True,
    )


@pytest.mark.fem
def test_well_posed_rods_balance_the_torque_and_converge_on_the_coarse_ladder():
    """h = 0.2, 0.2/√2, 0.1 at t = 0.5: no ill-posed cell, exact torques, ω's differences contract.

    Only the wall quantities are asserted: on this ladder the band by the inner
    wall is one to three cells wide and the profile and fabric inside it have
    not reached their asymptotic range (docs/validation.md: on h = 0.071 and
    0.05 ω's increments stop contracting).
    """
    pytest.importorskip("dolfinx")
    pytest.importorskip("gmsh")
    bench = _bench()
    rows = [_ladder_run(h) for h in (0.2, 0.2 / math.sqrt(2), 0.1)]
    for r in rows:
        print(r["h"], r["status"], f"cpu {r['cpu_s']:.1f} s", r["verdict"])
        assert r["status"].startswith("not steady"), r["status"]  # ran to t_end without a failure
        assert r["verdict"]["ill_posed_fraction"] == 0.0, r["verdict"]
        # the inner wall's torque is the imposed one (the wall carries the traction)
        assert r["torque_inner"] == pytest.approx(r["imposed_torque"], rel=1e-3)
        # the two walls' torques add up to the rate of change of the angular momentum
        balance = r["torque_inner"] + r["torque_outer"] - r["dJ_dt"]
        print(f"  M_in {r['torque_inner']:.5f} M_out {r['torque_outer']:.5f} dJ/dt {r['dJ_dt']:.5f}")
        assert abs(balance) < 1e-3 * r["imposed_torque"]  # dJ/dt itself is 0.8-1.5 % of M here
    for k, o in bench.observed_orders(rows, ["omega_inner", "torque_outer"]).items():
        print(k, o)
        assert o["order"][0] > 1.5, f"{k}: observed order {o['order'][0]:.2f} ({o['differences']})"


@pytest.mark.fem
@pytest.mark.mpi
def test_two_ranks_equal_serial():
    """The coarse well-posed run on all ranks equals the serial one (to solver tolerance)."""
    pytest.importorskip("dolfinx")
    pytest.importorskip("gmsh")
    from mpi4py import MPI

    world = _ladder_run(0.2, MPI.COMM_WORLD)
    serial = _ladder_run(0.2, MPI.COMM_SELF)
    for k in ["torque_inner", "torque_outer", "omega_inner", "v_theta(1.1)", "A_rr(1.05)", "A_rt(1.1)"]:
        print(k, world[k], serial[k])
        assert world[k] == pytest.approx(serial[k], rel=1e-7, abs=1e-10)
