"""The 2-D annular Couette shear cell: the annulus R_i < r < R_o, meshed by gmsh.

Physical groups (named): curves "inner" (r = R_i, the rotating wall) and
"outer" (r = R_o), surface "granular". Unstructured triangles of size h,
second-order (curved) by default. Used by the annular Couette verification
(tests/test_annular_couette.py).

    python meshes/annulus.py --h 0.08 -o annulus.msh       # write the mesh
    from granular_fem.fem.meshes import annulus             # or build it in-process
    domain = annulus(MPI.COMM_WORLD, R_i=1.0, R_o=1.5, h=0.08)

The defaults (R_i = 1, R_o = 1.5, h = 0.1: granular_fem.fem.meshes.ANNULUS_*) are
those of demos/custom_geometry.py, so its ``--mesh`` reads the same cell.
"""

from __future__ import annotations

import argparse
import math

import gmsh
from mpi4py import MPI

from granular_fem.fem import Domain
from granular_fem.fem.meshes import (
    ANNULUS_H,
    ANNULUS_R_I,
    ANNULUS_R_O,
    gmsh_domain,
    mesh_options,
    write_msh,
)


def model(h: float = ANNULUS_H, R_i: float = ANNULUS_R_I, R_o: float = ANNULUS_R_O, order: int = 2) -> None:
    """Build and mesh the annulus in the current gmsh session.

    Args:
        h: mesh size (m).
        R_i: inner radius (m), > 0.
        R_o: outer radius (m), > R_i.
        order: 1 (straight edges) or 2 (edge mid-nodes on the circles).
    """
    if not 0 < R_i < R_o:
        raise ValueError(f"annulus: need 0 < R_i < R_o, got R_i = {R_i!r}, R_o = {R_o!r}")
    mesh_options(h, order)
    gmsh.model.add("annulus")
    occ = gmsh.model.occ
    disk = occ.addDisk(0.0, 0.0, 0.0, R_o, R_o)
    hole = occ.addDisk(0.0, 0.0, 0.0, R_i, R_i)
    (surface,), _ = occ.cut([(2, disk)], [(2, hole)])
    occ.synchronize()
    walls = {}
    for _, curve in gmsh.model.getBoundary([surface], oriented=False):
        lo, hi = gmsh.model.getParametrizationBounds(1, curve)
        x, y, _ = gmsh.model.getValue(1, curve, [0.5 * (lo[0] + hi[0])])
        walls["inner" if abs(math.hypot(x, y) - R_i) < 1e-6 * R_o else "outer"] = abs(curve)
    for tag, name in enumerate(("inner", "outer"), start=1):
        gmsh.model.addPhysicalGroup(1, [walls[name]], tag)
        gmsh.model.setPhysicalName(1, tag, name)
    gmsh.model.addPhysicalGroup(2, [surface[1]], 1)
    gmsh.model.setPhysicalName(2, 1, "granular")
    gmsh.model.mesh.generate(2)
    gmsh.model.mesh.setOrder(order)


def build(
    comm: MPI.Comm = MPI.COMM_WORLD,
    h: float = ANNULUS_H,
    R_i: float = ANNULUS_R_I,
    R_o: float = ANNULUS_R_O,
    order: int = 2,
) -> Domain:
    """The annulus as a granular_fem Domain (gmsh runs on rank 0 of ``comm``)."""
    return gmsh_domain(model, comm, gdim=2, h=h, R_i=R_i, R_o=R_o, order=order)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0] + " Writes the mesh as a .msh file (gmsh, in seconds).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--h", type=float, default=ANNULUS_H, help="mesh size (m)")
    parser.add_argument("--R_i", type=float, default=ANNULUS_R_I, help="inner radius (m)")
    parser.add_argument("--R_o", type=float, default=ANNULUS_R_O, help="outer radius (m)")
    parser.add_argument("--order", type=int, default=2, help="geometry order (1 or 2)")
    parser.add_argument("-o", "--output", default="annulus.msh", help="the .msh file to write")
    a = parser.parse_args()
    print(write_msh(model, a.output, h=a.h, R_i=a.R_i, R_o=a.R_o, order=a.order))
