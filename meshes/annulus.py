"""The 2-D annular Couette shear cell: the annulus R_i < r < R_o, meshed by gmsh.

Writes the mesh of :func:`granular_fem.fem.geometries.annulus_model` as a
``.msh`` file: curves "inner" (r = R_i, the rotating wall) and "outer"
(r = R_o), surface "granular"; second-order (curved) triangles by default.
The defaults (R_i = 1, R_o = 1.5, h = 0.1: ``granular_fem.fem.geometries.ANNULUS_*``)
are those of demos/custom_geometry.py, so its ``--mesh`` reads the same cell.

    python meshes/annulus.py --h 0.08 -o annulus.msh       # write the mesh
    from granular_fem.fem.meshes import annulus             # or build it in-process
    domain = annulus(MPI.COMM_WORLD, R_i=1.0, R_o=1.5, h=0.08)
"""

from __future__ import annotations

import argparse

from granular_fem.fem.geometries import annulus_model, command_line
from granular_fem.fem.meshes import write_msh


def parser() -> argparse.ArgumentParser:
    """The command line: the builder's parameters with its defaults, and -o."""
    title = __doc__.split("\n\n")[0] + " Writes the mesh as a .msh file (gmsh, in seconds)."
    return command_line(annulus_model, "annulus.msh", description=title)


if __name__ == "__main__":
    args = vars(parser().parse_args())
    print(write_msh(annulus_model, args.pop("output"), **args))
