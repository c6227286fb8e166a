"""Linear-solver failures name their cause; MUMPS's workspace grows by itself on INFOG(1) = -9.

The case: a lid-driven cavity of spheres, the unit square on 8 x 8 cells, the
walls at rest, the lid sliding at 1 m/s under the confining stress P = 100 Pa
(its normal velocity free: the pressure datum). With the default
ICNTL(14) = 100 % MUMPS runs out of real workspace at the second Newton
iteration (INFOG(1) = -9, INFOG(2) = 42710 entries missing): before, Newton
failed with a bare DIVERGED_LINEAR_SOLVE; 200 % is enough. Other MUMPS
builds (the dolfinx 0.11 wheel's) estimate more workspace and solve the
cavity at 100 %: there the two MUMPS tests are skipped, saying so.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytestmark = pytest.mark.fem

pytest.importorskip("dolfinx")


def cavity(n: int = 8, **petsc):
    from mpi4py import MPI

    from granular_fem.fem import NormalStress, SolverOptions, SteadyFlow, Velocity, rectangle
    from granular_fem.friction import PowerLawFriction
    from granular_fem.stress import StressLaw

    dom = rectangle(MPI.COMM_SELF, 1.0, 1.0, n, n)
    law = StressLaw.isotropic(PowerLawFriction(0.4, 0.5, 0.4), d_g=0.02, delta=1e-3)
    walls = [Velocity(name, (0.0, 0.0)) for name in ("left", "right", "bottom")]
    lid = [Velocity("top", (1.0,), components=(0,)), NormalStress("top", 100.0)]
    return SteadyFlow(dom, law, walls + lid, options=SolverOptions(petsc_options=petsc or None))


def _needs_more_workspace() -> None:
    """Skip unless this MUMPS build fails the cavity at ICNTL(14) = 100 % (the defect being tested)."""
    from granular_fem.fem import solver

    probe = cavity()
    saved = solver.MUMPS_WORKSPACE_MAX
    solver.MUMPS_WORKSPACE_MAX = 100  # no growth
    try:
        probe.solver.solve()
    except solver.SolveError as exc:
        if "INFOG(1) = -9" in str(exc):
            return
        raise
    finally:
        solver.MUMPS_WORKSPACE_MAX = saved
    pytest.skip("this MUMPS build solves the cavity at ICNTL(14) = 100 %: no workspace error to recover from")


def test_mumps_workspace_grows_and_the_solve_converges():
    _needs_more_workspace()
    flow = cavity()
    with pytest.warns(RuntimeWarning, match=r"INFOG\(1\) = -9\): ICNTL\(14\) was raised from 100 to 200"):
        result = flow.solve()
    assert flow.solver.options["mat_mumps_icntl_14"] == 200
    # the same answer, by the same δ path, as a solve that starts with the larger workspace (on
    # Debian 12 at the target δ at once; the 0.11 wheel's Newton needs the δ continuation for both)
    ref = cavity(mat_mumps_icntl_14=200)
    assert result.delta_path == ref.solve().delta_path
    assert np.allclose(flow.w.x.array, ref.w.x.array, rtol=1e-9, atol=1e-9 * np.abs(ref.w.x.array).max())
    # said once: a second solve (already at 200 %) is silent
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        flow.solver.solve()


def test_mumps_failure_names_infog_and_the_remedy(monkeypatch):
    from granular_fem.fem import solver

    _needs_more_workspace()
    monkeypatch.setattr(solver, "MUMPS_WORKSPACE_MAX", 100)  # no growth: the failure must explain itself
    flow = cavity()
    with pytest.raises(solver.SolveError) as info:
        flow.solver.solve()
    message = str(info.value)
    assert "DIVERGED_LINEAR_SOLVE" in message
    assert "MUMPS INFOG(1) = -9, INFOG(2) = " in message
    assert "ICNTL(14) = 100 %" in message and "linear_solver='iterative'" in message


def test_krylov_failure_names_the_reason():
    """The iterative solver stopped at ksp_max_it: the message says so and what to change."""
    from granular_fem.fem import SolverOptions, solver
    from granular_fem.friction import PowerLawFriction
    from granular_fem.scenes.sheared_layer import ShearedLayer, build_sheared_layer
    from granular_fem.stress import StressLaw

    law = StressLaw.isotropic(PowerLawFriction(0.4, 0.5, 0.4), d_g=0.02, delta=1e-3)
    options = SolverOptions(linear_solver="iterative", petsc_options={"ksp_max_it": 1})
    problem = build_sheared_layer(ShearedLayer(dim=2, n=4), law, options=options)
    problem.set_initial(velocity=lambda x: 0.5 * np.vstack([x[1], 0 * x[0]]))  # not the exact solution
    with pytest.raises(solver.SolveError, match="KSP DIVERGED_MAX_IT after 1 iterations: raise ksp_max_it"):
        problem.solver.solve()
