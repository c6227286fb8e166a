"""Set-ups that several test files share (plain functions: tests import them, benchmarks do not)."""

from __future__ import annotations


def counter_sheared_strip(law, shape, stepping, width: float, height: float, ny: int):
    """A periodic strip whose walls slide at v1 = ±1 under the normal stress 0.1: a TransientFlow.

    The bottom wall (y = 0) moves at +1, the top (y = ``height``) at -1, each with its
    normal velocity free and e2·T e2 = -0.1; the x-faces are periodic, one cell across
    ``width`` and ``ny`` across the height. The initial state is left to the caller.
    """
    from mpi4py import MPI

    from granular_fem.fem import NormalStress, Velocity, rectangle
    from granular_fem.fem.transient import TransientFlow

    return TransientFlow(
        rectangle(MPI.COMM_WORLD, width, height, 1, ny),
        law,
        [
            Velocity("bottom", (1.0,), (0,)),
            Velocity("top", (-1.0,), (0,)),
            NormalStress("bottom", 0.1),
            NormalStress("top", 0.1),
        ],
        stepping,
        shape=shape,
        periodic=("right", "left", (-width, 0.0)),
    )
