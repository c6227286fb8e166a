"""A 3-D annular shear cell R_i < r < R_o, 0 < z < height, meshed by gmsh.

Physical groups (named): surfaces "inner" (r = R_i), "outer" (r = R_o),
"bottom" (z = 0) and "top" (z = height), volume "granular". Unstructured
tetrahedra of size h, second-order (curved walls) by default. The cell of
annular shear experiments: a rotating inner cylinder (or bottom ring), a
confining top plate.

    python meshes/annular_cell_3d.py --h 0.1 -o annular_cell_3d.msh
    from granular_fem.fem.meshes import annular_cell_3d
    domain = annular_cell_3d(MPI.COMM_WORLD, R_i=0.5, R_o=1.0, height=0.5, h=0.1)
"""

from __future__ import annotations

import argparse
import math

import gmsh
from mpi4py import MPI

from granular_fem.fem import Domain
from granular_fem.fem.meshes import gmsh_domain, mesh_options, write_msh

NAMES = ("inner", "outer", "bottom", "top")


def model(h: float = 0.2, R_i: float = 0.5, R_o: float = 1.0, height: float = 0.5, order: int = 2) -> None:
    """Build and mesh the annular cell in the current gmsh session.

    Args:
        h: mesh size (m).
        R_i: inner radius (m), > 0.
        R_o: outer radius (m), > R_i.
        height: cell height (m), > 0.
        order: 1 (flat faces) or 2 (mid-edge nodes on the cylinders).
    """
    if not (0 < R_i < R_o and height > 0):
        raise ValueError(
            f"annular_cell_3d: need 0 < R_i < R_o and height > 0, got {R_i!r}, {R_o!r}, {height!r}"
        )
    mesh_options(h, order)
    gmsh.model.add("annular_cell_3d")
    occ = gmsh.model.occ
    outer = occ.addCylinder(0.0, 0.0, 0.0, 0.0, 0.0, height, R_o)
    core = occ.addCylinder(0.0, 0.0, 0.0, 0.0, 0.0, height, R_i)
    (volume,), _ = occ.cut([(3, outer)], [(3, core)])
    occ.synchronize()
    faces = {}
    eps = 1e-6 * max(R_o, height)
    for _, face in gmsh.model.getBoundary([volume], oriented=False):
        face = abs(face)
        lo, hi = gmsh.model.getParametrizationBounds(2, face)
        x, y, z = gmsh.model.getValue(2, face, [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])])
        _, _, z0, _, _, z1 = gmsh.model.getBoundingBox(2, face)
        if abs(z1 - z0) < eps:  # a plane z = const (its parametric midpoint may fall in the hole)
            faces["bottom" if abs(z) < eps else "top"] = face
        else:
            faces["inner" if abs(math.hypot(x, y) - R_i) < eps else "outer"] = face
    missing = [n for n in NAMES if n not in faces]
    if missing:
        raise RuntimeError(f"annular_cell_3d: could not identify the faces {missing}")
    for tag, name in enumerate(NAMES, start=1):
        gmsh.model.addPhysicalGroup(2, [faces[name]], tag)
        gmsh.model.setPhysicalName(2, tag, name)
    gmsh.model.addPhysicalGroup(3, [volume[1]], 1)
    gmsh.model.setPhysicalName(3, 1, "granular")
    gmsh.model.mesh.generate(3)
    gmsh.model.mesh.setOrder(order)


def build(
    comm: MPI.Comm = MPI.COMM_WORLD,
    h: float = 0.2,
    R_i: float = 0.5,
    R_o: float = 1.0,
    height: float = 0.5,
    order: int = 2,
) -> Domain:
    """The annular cell as a granular_fem Domain (gmsh runs on rank 0 of ``comm``)."""
    return gmsh_domain(model, comm, gdim=3, h=h, R_i=R_i, R_o=R_o, height=height, order=order)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--h", type=float, default=0.2, help="mesh size")
    parser.add_argument("--R_i", type=float, default=0.5, help="inner radius")
    parser.add_argument("--R_o", type=float, default=1.0, help="outer radius")
    parser.add_argument("--height", type=float, default=0.5, help="cell height")
    parser.add_argument("--order", type=int, default=2, help="geometry order (1 or 2)")
    parser.add_argument("-o", "--output", default="annular_cell_3d.msh", help="the .msh file to write")
    a = parser.parse_args()
    print(write_msh(model, a.output, h=a.h, R_i=a.R_i, R_o=a.R_o, height=a.height, order=a.order))
