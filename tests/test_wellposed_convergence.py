"""Mesh convergence of well-posed configurations of the annulus and the shear channel from rest.

Elongated grains (r_g = 0.5, η = ν = -0.26) with φ = 1/(1 + η) and Barker &
Gray's regularised μ(I): well-posed at fixed fabric at every state the runs
reach (``state_verdict`` of benchmarks/convergence.py; docs/stability.md,
section 11). Two scenes that do not converge as configured converge with it:

* the annular cell (``demos/custom_geometry.py``), on meshes graded towards
  the torque-driven inner wall (``granular_fem.fem.meshes.annulus(h_inner=...)``):
  on uniform meshes the wall's angular velocity creeps by a constant 0.003 per
  refinement (the wall layer is thinner than a cell); refining the wall's
  size at a fixed bulk size, its Cauchy differences contract at order 2;
* the shear channel from rest (``scenes.shear_channel``, nx = 1, Δt = 0.4 h):
  the wall stress converges at second order towards the independent 1-D
  reference (``granular_fem.channel1d``), which itself converges at order 2.

The ladders are the short ones of ``benchmarks/convergence.py --quick``; the
long ones and their numbers are in docs/validation.md.
"""

from __future__ import annotations

import importlib.util
import math
import pathlib

import pytest

_PATH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "convergence.py"

#: The graded annulus of docs/validation.md: size h·INNER_RATIO on the inner wall, h from GRADING on.
INNER_RATIO, GRADING = 1 / 16, 0.1
#: Its law and load (τ_w = 0.45 P, below μ_2 P), and the time at which the transient is compared.
PHI, TAU, DT, T_END = 1 / 0.74, 0.45, 0.05, 0.5
#: The channel's strain of comparison (the wall stress is still changing there: a transient value).
STRAIN = 1.0


def _bench():
    spec = importlib.util.spec_from_file_location("convergence_bench", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _graded_annulus(h: float, inner_ratio: float = INNER_RATIO, comm=None):
    from mpi4py import MPI

    bench = _bench()
    material = bench.rods_material(phi=PHI, friction=bench.WELL_POSED_FRICTION)
    return bench.run_annulus(
        h,
        material,
        tau_ratio=TAU,
        dt=DT,
        t_end=T_END,
        steady_tol=0.0,
        comm=comm or MPI.COMM_WORLD,
        inner_ratio=inner_ratio,
        grading=GRADING,
    )


@pytest.mark.fem
def test_the_graded_annulus_mesh_has_the_inner_size_on_the_inner_wall():
    """h_inner = h/4 on r = R_i: 2π R_i/h_inner facets there (to 5 %), h's count on the outer wall."""
    pytest.importorskip("dolfinx")
    pytest.importorskip("gmsh")
    from mpi4py import MPI

    from granular_fem.fem.meshes import annulus

    uniform = annulus(MPI.COMM_WORLD, h=0.2)
    graded = annulus(MPI.COMM_WORLD, h=0.2, h_inner=0.05, grading=0.1)

    def facets(domain, name):
        return MPI.COMM_WORLD.allreduce(len(domain.facets(name)), op=MPI.SUM)

    n_inner, n_outer = facets(graded, "inner"), facets(graded, "outer")
    print("inner", n_inner, "outer", n_outer, "uniform inner", facets(uniform, "inner"))
    assert n_inner == pytest.approx(2 * math.pi * 1.0 / 0.05, rel=0.05)
    assert n_outer == pytest.approx(facets(uniform, "outer"), rel=0.1)
    with pytest.raises(ValueError, match="h_inner"):
        annulus(MPI.COMM_WORLD, h=0.1, h_inner=0.2)


@pytest.mark.fem
def test_the_inner_wall_layer_converges_under_wall_refinement():
    """h = 0.1, h_inner = 0.025, 0.0125, 0.00625: no ill-posed cell, the imposed torque, ω at order > 1.5.

    Measured (docs/validation.md): ω = 0.15378, 0.15594, 0.15644 (differences
    2.2e-3, 5.0e-4: order 2.1 per halving of h_inner); on uniform meshes ω's
    increments are 3.3e-3, 2.8e-3, 3.2e-3 from h = 0.071 on (no contraction):
    the layer by the torque-driven wall is what those meshes do not resolve.
    """
    pytest.importorskip("dolfinx")
    pytest.importorskip("gmsh")
    bench = _bench()
    rows = [_graded_annulus(0.1, h_inner / 0.1) for h_inner in (0.025, 0.0125, 0.00625)]
    for r in rows:
        print(r["h"], r["h_inner"], r["cells"], r["status"], f"cpu {r['cpu_s']:.1f} s", r["verdict"])
        assert r["status"].startswith("not steady"), r["status"]  # ran to t_end without a failure
        assert r["verdict"]["ill_posed_fraction"] == 0.0, r["verdict"]
        assert r["torque_inner"] == pytest.approx(r["imposed_torque"], rel=1e-3)
    o = bench.observed_orders(rows, ["omega_inner", "v_theta(1.05)"], ratio=2.0)
    for k, v in o.items():
        print(k, v)
    assert o["omega_inner"]["order"][0] > 1.5, o["omega_inner"]
    assert max(o["v_theta(1.05)"]["differences"]) < 2e-4, o["v_theta(1.05)"]  # the profile off the wall


def test_the_1d_reference_of_the_well_posed_channel_converges_at_second_order():
    """channel1d, 32, 64, 128 cells: the wall stress at strain 1 converges at observed order > 1.8."""
    bench = _bench()
    material = bench.channel_material()
    rows = [bench.channel_reference(n, material, strains=(STRAIN,)) for n in (32, 64, 128)]
    o = bench.observed_orders(rows, [f"T12/P({STRAIN:g})"], ratio=2.0)[f"T12/P({STRAIN:g})"]
    print(o)  # measured: differences 6.0e-3, 1.4e-3 (order 2.1)
    assert o["order"][0] > 1.8, o


@pytest.mark.fem
def test_well_posed_channel_from_rest_converges_to_the_1d_reference():
    """ny = 8, 16, 32, Δt = 0.4 h, to strain 1: well-posed states, wall stress at order > 1.8, near 1-D.

    Measured (docs/validation.md): T12/P = -1.31554, -1.28574, -1.27885
    (differences 2.98e-2, 6.89e-3: order 2.11); the 1-D reference on 128 cells
    -1.27659, its Richardson limit -1.27705. The scene's own law from rest
    gives -0.912 on 16 and -0.524 on 32 cells.
    """
    pytest.importorskip("dolfinx")
    bench = _bench()
    material = bench.channel_material()
    key = f"T12/P({STRAIN:g})"
    rows = [bench.run_channel_rest(ny, material, dt=0.8 / ny, strains=(STRAIN,)) for ny in (8, 16, 32)]
    for r in rows:
        print(r)
        assert r["status"] == "completed" and not r["events"], (r["status"], r["events"])
        assert r["ill_posed_fraction_max"] == 0.0 and r["min_modulus"] > 0.0, r
    o = bench.observed_orders(rows, [key], ratio=2.0)[key]
    print(o)
    assert o["order"][0] > 1.8, o
    ref = bench.channel_reference(128, material, strains=(STRAIN,))[key]
    errors = [abs(r[key] - ref) for r in rows]
    print("errors against the 1-D reference", errors)
    assert errors[2] < errors[1] / 3 < errors[0] / 9, errors  # contracting towards the independent solution
    assert errors[2] < 3e-3, errors


@pytest.mark.fem
@pytest.mark.mpi
def test_graded_annulus_on_all_ranks_equals_serial():
    """The coarse graded annulus (h = 0.2, h/16 on the inner wall) on all ranks equals the serial run."""
    pytest.importorskip("dolfinx")
    pytest.importorskip("gmsh")
    from mpi4py import MPI

    world = _graded_annulus(0.2, comm=MPI.COMM_WORLD)
    serial = _graded_annulus(0.2, comm=MPI.COMM_SELF)
    assert world["cells"] == serial["cells"]
    for k in ["torque_inner", "torque_outer", "omega_inner", "v_theta(1.05)", "A_rr(1.05)", "A_rt(1.1)"]:
        print(k, world[k], serial[k])
        assert world[k] == pytest.approx(serial[k], rel=1e-7, abs=1e-10)
