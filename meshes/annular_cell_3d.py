"""A 3-D annular shear cell R_i < r < R_o, 0 < z < height, meshed by gmsh.

Writes the mesh of :func:`granular_fem.fem.geometries.annular_cell_3d_model`
as a ``.msh`` file: surfaces "inner" (r = R_i), "outer" (r = R_o), "bottom"
(z = 0) and "top" (z = height), volume "granular"; second-order (curved)
tetrahedra by default. In-process: ``granular_fem.fem.meshes.annular_cell_3d``.

    python meshes/annular_cell_3d.py --h 0.1 -o annular_cell_3d.msh
"""

from __future__ import annotations

from granular_fem.fem.geometries import annular_cell_3d_model, command_line
from granular_fem.fem.meshes import write_msh

if __name__ == "__main__":
    cli = command_line(annular_cell_3d_model, "annular_cell_3d.msh", description=__doc__.splitlines()[0])
    args = vars(cli.parse_args())
    print(write_msh(annular_cell_3d_model, args.pop("output"), **args))
