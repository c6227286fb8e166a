"""The demos' shared command line (granular_fem/cli.py): the options reach SolverOptions and PETSc."""

from __future__ import annotations

import pathlib

import pytest

from granular_fem.cli import QUICK_ENV, demo_parser, parse_demo_args, solver_options


def test_defaults_give_the_default_solver_options(monkeypatch):
    """Without solver flags the demo's problems get SolverOptions() (so their outputs are unchanged)."""
    pytest.importorskip("dolfinx")
    from granular_fem.fem import SolverOptions

    monkeypatch.delenv(QUICK_ENV, raising=False)
    args = parse_demo_args(demo_parser("a demo", "results/demo"), [])
    assert args.quick is False and args.out == pathlib.Path("results/demo")
    assert solver_options(args) == SolverOptions()
    assert solver_options(args, p_min=0.01) == SolverOptions(p_min=0.01)


def test_linear_solver_and_petsc_options_reach_solver_options():
    pytest.importorskip("dolfinx")
    argv = ["--linear-solver", "iterative", "--petsc-option", "ksp_rtol=1e-8", "--petsc-option", "ksp_view"]
    options = solver_options(parse_demo_args(demo_parser("a demo", "out"), argv), p_min=0.5)
    assert options.linear_solver == "iterative" and options.p_min == 0.5
    assert dict(options.petsc_options) == {"ksp_rtol": "1e-8", "ksp_view": ""}


def test_quick_from_the_environment_and_the_optional_flags(monkeypatch):
    monkeypatch.setenv(QUICK_ENV, "1")
    plain = demo_parser("a demo", "out", solver=False)
    args = parse_demo_args(plain, ["--out", "elsewhere"])
    assert args.quick and args.out == pathlib.Path("elsewhere")
    assert not hasattr(args, "mesh") and not hasattr(args, "no_png") and not hasattr(args, "linear_solver")
    full = demo_parser("a demo", "out", mesh="your mesh", png=True)
    args = parse_demo_args(full, ["--mesh", "m.msh", "--no-png"])
    assert args.mesh == "m.msh" and args.no_png and args.linear_solver == "direct"
    with pytest.raises(SystemExit):  # argparse refuses a solver it does not know
        parse_demo_args(full, ["--linear-solver", "amg"])


@pytest.mark.fem
def test_a_problem_built_with_them_runs_krylov_with_the_users_tolerance():
    """The annulus's steady problem with --linear-solver iterative --petsc-option ksp_rtol=1e-9."""
    pytest.importorskip("gmsh")
    from mpi4py import MPI

    from granular_fem.fem.meshes import annulus
    from granular_fem.friction import PowerLawFriction
    from granular_fem.material import Material
    from granular_fem.scenes.annular_cell import AnnularCell, build_annular_cell
    from granular_fem.stress import StressLaw

    argv = ["--linear-solver", "iterative", "--petsc-option", "ksp_rtol=1e-9"]
    options = solver_options(parse_demo_args(demo_parser("a demo", "out"), argv))
    cell = AnnularCell(h=0.25)
    law = StressLaw.isotropic(PowerLawFriction(0.4, 0.5, 0.4), d_g=0.04, rho_s=1.0, delta=1e-3)
    domain = annulus(MPI.COMM_WORLD, R_i=cell.R_i, R_o=cell.R_o, h=cell.h)
    problem = build_annular_cell(cell, Material(law), options=options, domain=domain)
    problem.solve()
    ksp = problem.solver.snes.getKSP()
    assert ksp.getType() == "fgmres" and ksp.getPC().getType() == "fieldsplit"
    assert ksp.getTolerances()[0] == pytest.approx(1e-9)
    assert problem.solver.snes.getLinearSolveIterations() > 0
