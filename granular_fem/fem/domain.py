"""Meshes with named boundaries: the built-in rectangle and box, and gmsh files.

A :class:`Domain` holds a dolfinx mesh, its facet tags and the mapping
boundary name -> tag, made once. Everything downstream (boundary conditions,
traction integrals, wall diagnostics) refers to boundaries by these names.
"""

from __future__ import annotations

import pathlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import ufl
from dolfinx import mesh as dmesh
from mpi4py import MPI

from .. import _compat as C
from ..options import check_choice
from ..validate import positive, positive_int

__all__ = [
    "Domain",
    "rectangle",
    "box",
    "from_gmsh_model",
    "load_gmsh",
    "RectangleCell",
    "BoxCell",
    "Diagonal",
]

RectangleCell = Literal["triangle", "quadrilateral"]
"""Cells of :func:`rectangle`."""
BoxCell = Literal["tetrahedron", "hexahedron"]
"""Cells of :func:`box`."""
Diagonal = Literal["crossed", "right", "left", "left_right", "right_left"]
"""dolfinx's DiagonalType names: the triangles' diagonal in a rectangle."""


@dataclass(frozen=True)
class Domain:
    """A mesh whose boundary facets carry names.

    Attributes:
        mesh: the dolfinx mesh.
        facet_tags: dolfinx MeshTags of the boundary facets.
        boundaries: boundary name -> tag value in ``facet_tags``.
    """

    mesh: Any
    facet_tags: Any
    boundaries: Mapping[str, int]

    @property
    def dim(self) -> int:
        """Spatial dimension of the mesh (2 or 3)."""
        return self.mesh.geometry.dim

    @property
    def comm(self) -> MPI.Intracomm:
        """The mesh's MPI communicator."""
        return self.mesh.comm

    def tag(self, name: str) -> int:
        """The facet tag of boundary ``name``; a clear error if the mesh lacks it."""
        try:
            return self.boundaries[name]
        except KeyError:
            raise KeyError(
                f"the mesh has no boundary named {name!r}; its boundaries are "
                f"{sorted(self.boundaries)} (name them when building the mesh, or give the "
                "gmsh physical group that name)"
            ) from None

    def facets(self, name: str) -> np.ndarray:
        """Local indices of the facets of boundary ``name``."""
        return self.facet_tags.find(self.tag(name))

    def require(self, names: Iterable[str]) -> None:
        """Raise before any work if a boundary a scene needs is missing."""
        missing = [n for n in names if n not in self.boundaries]
        if missing:
            raise KeyError(
                f"the mesh lacks the boundaries {missing} that this problem needs; it has "
                f"{sorted(self.boundaries)}"
            )

    def ds(self, name: str | None = None) -> Any:
        """The exterior-facet measure, restricted to boundary ``name`` if given."""
        measure = ufl.Measure("ds", domain=self.mesh, subdomain_data=self.facet_tags)
        return measure if name is None else measure(self.tag(name))


def _tag_planes(msh: Any, planes: dict[str, tuple[int, float]]) -> Domain:
    """Tag the boundary facets that lie on the planes x[axis] = value."""
    fdim = msh.topology.dim - 1
    names, indices, values = {}, [], []
    for tag, (name, (axis, value)) in enumerate(planes.items(), start=1):
        facets = dmesh.locate_entities_boundary(msh, fdim, lambda x, a=axis, v=value: np.isclose(x[a], v))
        names[name] = tag
        indices.append(facets)
        values.append(np.full(len(facets), tag, dtype=np.int32))
    flat = np.concatenate(indices).astype(np.int32)
    flat_values = np.concatenate(values)
    # a facet on two planes (none for boxes: facets are not edges) keeps its first tag
    unique, first = np.unique(flat, return_index=True)
    tags = dmesh.meshtags(msh, fdim, unique, flat_values[first])
    return Domain(msh, tags, names)


def rectangle(
    comm: MPI.Comm,
    length: float,
    height: float,
    nx: int,
    ny: int,
    cell: RectangleCell = "triangle",
    origin: tuple[float, float] = (0.0, 0.0),
    diagonal: Diagonal = "crossed",
) -> Domain:
    """The rectangle [x0, x0 + length] x [y0, y0 + height], boundaries named.

    The boundaries are "left", "right", "bottom" and "top".

    Args:
        comm: MPI communicator.
        length: extent in x (m).
        height: extent in y (m).
        nx: cells along x.
        ny: cells along y.
        cell: "triangle" or "quadrilateral".
        origin: lower-left corner.
        diagonal: triangle diagonal ("crossed" is symmetric, "right", "left").
    """
    for name, value in (("length", length), ("height", height)):
        positive("rectangle", name, value)
    for name, value in (("nx", nx), ("ny", ny)):
        positive_int("rectangle", name, value)
    check_choice("rectangle", "cell", cell, RectangleCell)
    check_choice("rectangle", "diagonal", diagonal, Diagonal)
    x0, y0 = origin
    cell_type = {"triangle": dmesh.CellType.triangle, "quadrilateral": dmesh.CellType.quadrilateral}[cell]
    kwargs = {}
    if cell == "triangle":
        kwargs["diagonal"] = getattr(dmesh.DiagonalType, diagonal)
    msh = dmesh.create_rectangle(
        comm, [np.array([x0, y0]), np.array([x0 + length, y0 + height])], [nx, ny], cell_type, **kwargs
    )
    return _tag_planes(
        msh,
        {
            "left": (0, x0),
            "right": (0, x0 + length),
            "bottom": (1, y0),
            "top": (1, y0 + height),
        },
    )


def box(
    comm: MPI.Comm,
    extent: tuple[float, float, float],
    n: tuple[int, int, int],
    cell: BoxCell = "tetrahedron",
) -> Domain:
    """The box [0, Lx] x [0, Ly] x [0, Lz], boundaries named.

    The boundaries are "left"/"right" (x), "bottom"/"top" (y, the
    shear-gradient direction) and "back"/"front" (z).
    """
    if any((not np.isfinite(v)) or v <= 0 for v in extent):
        raise ValueError(f"box: extent = {extent!r} must be three positive lengths")
    check_choice("box", "cell", cell, BoxCell)
    cell_type = {"tetrahedron": dmesh.CellType.tetrahedron, "hexahedron": dmesh.CellType.hexahedron}[cell]
    msh = dmesh.create_box(comm, [np.zeros(3), np.array(extent, dtype=float)], list(n), cell_type)
    Lx, Ly, Lz = extent
    return _tag_planes(
        msh,
        {
            "left": (0, 0.0),
            "right": (0, Lx),
            "bottom": (1, 0.0),
            "top": (1, Ly),
            "back": (2, 0.0),
            "front": (2, Lz),
        },
    )


def from_gmsh_model(model: Any, comm: MPI.Comm, gdim: int, rank: int = 0) -> Domain:
    """A Domain from a gmsh model whose boundary physical groups have names.

    The physical groups of dimension gdim - 1 become the boundaries, named by
    their physical names (unnamed groups are called "tag<N>").
    """
    names = None
    if comm.rank == rank:
        names = {}
        for dim, tag in model.getPhysicalGroups(dim=gdim - 1):
            names[model.getPhysicalName(dim, tag) or f"tag{tag}"] = int(tag)
    names = comm.bcast(names, root=rank)
    msh, _, facet_tags = C.gmsh_model_to_mesh(model, comm, rank, gdim)
    return Domain(msh, facet_tags, names)


def _gmsh_start(gmsh: Any) -> bool:
    """Make sure a gmsh session is running; True if this call started it (then finalize it).

    gmsh >= 4.9 tells (``gmsh.isInitialized``); Debian 12's gmsh 4.8 cannot, so
    there the session is (re)initialised, which gmsh accepts with a warning,
    and never reported as started here (it is left running: a user's session
    is not finalized under them).
    """
    is_initialized = getattr(gmsh, "isInitialized", None)
    if is_initialized is not None:
        if is_initialized():
            return False
        gmsh.initialize()
        return True
    gmsh.initialize()
    return False


def load_gmsh(path: str | pathlib.Path, comm: MPI.Comm = MPI.COMM_WORLD, gdim: int | None = None) -> Domain:
    """Load a gmsh ``.msh`` or ``.geo`` file; physical-group names name the boundaries.

    Read by gmsh on rank 0 and checked there before dolfinx sees it
    (duplicate nodes, degenerate or inverted cells, missing physical groups,
    unknown cell types: :mod:`granular_fem.fem.mesh_checks`); an error is
    raised on every rank. Implemented in :func:`granular_fem.fem.meshes.read_gmsh`.

    Args:
        path: the file.
        comm: MPI communicator.
        gdim: dimension (default the highest of the file's physical groups).
    """
    from .meshes import read_gmsh  # meshes builds on this module

    return read_gmsh(path, comm, gdim)
