"""The command line the demos share: quick mode, output folder, mesh file, pictures, solver options.

``demo_parser(description, out_default)`` makes the parser; ``parse_demo_args``
reads it (``--quick`` also from the environment, ``GRANULAR_FEM_QUICK=1``),
and ``solver_options(args)`` turns ``--linear-solver`` and the repeatable
``--petsc-option KEY=VALUE`` into the :class:`~granular_fem.fem.SolverOptions`
every problem of the demo takes, so that e.g.

    mpirun -n 4 python3 demos/obstacle_channel.py --linear-solver iterative --petsc-option ksp_rtol=1e-8

reaches PETSc.
"""

from __future__ import annotations

import argparse
import os
import pathlib
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, get_args

if TYPE_CHECKING:
    from .fem import SolverOptions

__all__ = ["QUICK_ENV", "demo_parser", "parse_demo_args", "solver_options"]

#: The environment variable that puts every demo in quick mode (for CI).
QUICK_ENV = "GRANULAR_FEM_QUICK"


def demo_parser(
    description: str, out_default: str, *, mesh: str | None = None, png: bool = False, solver: bool = True
) -> argparse.ArgumentParser:
    """The parser of a demo: --quick, --out; --mesh FILE (with its help text), --no-png, the solver options.

    Args:
        description: what the demo does and writes (its ``--help``).
        out_default: the default output folder.
        mesh: the help text of ``--mesh FILE`` (None: no such option).
        png: offer ``--no-png`` (skip the pyvista quick-looks).
        solver: offer ``--linear-solver`` and ``--petsc-option`` (:func:`solver_options`).
    """
    from .fem.problem import LinearSolver

    parser = argparse.ArgumentParser(description=description)
    parser.add_argument(
        "--quick", action="store_true", help=f"coarse and short, for tests (or {QUICK_ENV}=1)"
    )
    parser.add_argument("--out", default=out_default, help=f"output folder (default {out_default})")
    if mesh is not None:
        parser.add_argument("--mesh", default=None, help=mesh)
    if png:
        parser.add_argument("--no-png", action="store_true", help="skip the pyvista quick-looks")
    if solver:
        parser.add_argument(
            "--linear-solver",
            choices=get_args(LinearSolver),
            default="direct",
            help="direct (MUMPS LU, the default) or iterative (FGMRES, Schur fieldsplit with AMG)",
        )
        parser.add_argument(
            "--petsc-option",
            action="append",
            default=[],
            metavar="KEY=VALUE",
            help="a PETSc option without the dash and the prefix, e.g. ksp_rtol=1e-8, or a flag such as "
            "ksp_converged_reason (repeatable)",
        )
    return parser


def parse_demo_args(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line: ``quick`` also set by ``GRANULAR_FEM_QUICK=1``, ``out`` a Path."""
    args = parser.parse_args(argv)
    args.quick = args.quick or os.environ.get(QUICK_ENV) == "1"
    args.out = pathlib.Path(args.out)
    return args


def solver_options(args: argparse.Namespace, **fields: Any) -> SolverOptions:
    """The SolverOptions of --linear-solver and --petsc-option, with the demo's ``fields`` beside them."""
    from .fem import SolverOptions
    from .fem.solver import parse_petsc_options

    petsc = parse_petsc_options(getattr(args, "petsc_option", []))
    return SolverOptions(linear_solver=args.linear_solver, petsc_options=petsc or None, **fields)
