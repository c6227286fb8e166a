"""Checks of a mesh before dolfinx sees it: the faults that crash or silently corrupt a load.

dolfinx trusts its input. A mesh file with duplicate nodes, a boundary facet
that is not a face of any cell, cells listed twice, a cell type it does not
read or a gmsh model without physical groups makes it crash (a segmentation
fault or heap corruption inside the C++ layer, no message), stop on one rank
while the others wait, or build a wrong mesh without a word; degenerate and
inverted cells give NaN or wrong integrals later. So every mesh that comes
from gmsh or a file is checked here first, in NumPy, on the rank that holds
it; the loaders in :mod:`granular_fem.fem.meshes` broadcast the verdict, so
every rank raises the same error.

The checks, in order (each error names the cells or nodes, at most ten):

* **cells**: one cell type of the mesh's dimension, a first- or
  second-order triangle, quadrilateral, tetrahedron or hexahedron; elements
  referring to nodes the file does not define; cells listed twice (an
  entity in two physical groups);
* **nodes**: finite coordinates; no two nodes of the cells within
  ``1e-10`` of the mesh's diameter of each other (duplicate nodes tear the
  mesh apart along a seam, and the boundary facets there then belong to no
  cell);
* **Jacobian** ``J = ∂x/∂ξ`` of each cell's geometry map, at its reference
  nodes and centroid: a cell where ``det J`` changes sign is inverted
  (folded over itself: a curved or non-convex cell), one where
  ``|det J| <= 1e-10 h_K^d`` (h_K the cell's extent) is degenerate. A cell
  whose ``det J`` is negative everywhere is only listed with its nodes in the
  other order, which dolfinx handles;
* **neighbours** (simplices): an interior facet shared by more than two
  cells, or two cells on the same side of their shared facet (one of them is
  inverted: the mesh folds over itself, e.g. after a node was moved across
  its neighbours);
* **boundary facets**: each tagged facet is a facet of some cell, with the
  cells' facet type.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

__all__ = ["MeshFaultError", "MeshArrays", "check_mesh", "gmsh_mesh_arrays"]

#: gmsh element type -> (cell kind, geometry order) of the cells granular_fem reads
CellKind = Literal["triangle", "quadrilateral", "tetrahedron", "hexahedron"]
CELL_TYPES: dict[int, tuple[CellKind, int]] = {
    2: ("triangle", 1),
    9: ("triangle", 2),
    3: ("quadrilateral", 1),
    10: ("quadrilateral", 2),
    4: ("tetrahedron", 1),
    11: ("tetrahedron", 2),
    5: ("hexahedron", 1),
    12: ("hexahedron", 2),
}
#: cell kind -> (topological dimension, vertices, facet kind, facets as local vertices in gmsh's order);
#: a simplex's local facet i is the one opposite its vertex i
_KINDS = {
    "triangle": (2, 3, "line", ((1, 2), (0, 2), (0, 1))),
    "quadrilateral": (2, 4, "line", ((0, 1), (1, 2), (2, 3), (3, 0))),
    "tetrahedron": (3, 4, "triangle", ((1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2))),
    "hexahedron": (
        3,
        8,
        "quadrilateral",
        ((0, 3, 2, 1), (0, 1, 5, 4), (0, 4, 7, 3), (1, 2, 6, 5), (2, 3, 7, 6), (4, 5, 6, 7)),
    ),
}
#: relative tolerances: duplicate nodes (of the mesh's diameter), degenerate cells (of h_K^d)
DUPLICATE_TOL = 1e-10
DEGENERATE_TOL = 1e-10
_SHOWN = 10  # cells or nodes named in a message
_CHUNK = 20000  # cells per Jacobian evaluation (bounds the memory)


class MeshFaultError(ValueError):
    """A mesh that dolfinx must not be given: the message names the fault, the cells and the fix."""


@dataclass(frozen=True)
class MeshArrays:
    """A mesh as arrays, in gmsh's node ordering.

    Attributes:
        x: (N, 3) node coordinates.
        node_ids: (N,) the nodes' numbers for messages.
        cells: (n, k) rows of ``x`` of each cell's nodes (vertices first).
        cell_ids: (n,) the cells' numbers for messages (gmsh element tags, or file indices).
        kind: "triangle", "quadrilateral", "tetrahedron" or "hexahedron".
        grads: (q, k, tdim) gradients of the cell's geometry basis at q reference points.
        facets: (m, v) rows of ``x`` of the tagged boundary facets' vertices.
        facet_ids: (m,) the facets' numbers for messages.
        numbering: what the ids are, for messages: "gmsh" (gmsh tags) or "file" (indices from 0).

    The coordinates beyond the cells' dimension are ignored, as dolfinx does.
    """

    x: np.ndarray
    node_ids: np.ndarray
    cells: np.ndarray
    cell_ids: np.ndarray
    kind: CellKind
    grads: np.ndarray
    facets: np.ndarray
    facet_ids: np.ndarray
    numbering: Literal["gmsh", "file"]


def _listed(ids: Iterable[int], numbering: str, what: str = "element") -> str:
    """'[3, 7] (gmsh element tags)': the first ids, with what numbers they are."""
    ids = [int(i) for i in ids]
    more = f" and {len(ids) - _SHOWN} more" if len(ids) > _SHOWN else ""
    if numbering == "gmsh":
        words = f"gmsh {what} tags"
    else:
        words = f"{'cell' if what == 'element' else 'point'} indices in the file, from 0"
    return f"{ids[:_SHOWN]}{more} ({words})"


def _at(x: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in x) + ")"


def check_mesh(mesh: MeshArrays) -> None:
    """Raise :class:`MeshFaultError` on the first fault found (see the module docstring).

    Args:
        mesh: the mesh as arrays.
    """
    tdim, n_vertices, _, _ = _KINDS[mesh.kind]
    x = mesh.x[:, :tdim]
    used = np.unique(mesh.cells)
    _check_nodes(mesh, x, used)
    _check_cells_listed_once(mesh, n_vertices)
    _check_jacobians(mesh, x, n_vertices)
    _check_neighbours_and_facets(mesh, x, n_vertices)


def _check_nodes(mesh: MeshArrays, x: np.ndarray, used: np.ndarray) -> None:
    bad = used[~np.all(np.isfinite(x[used]), axis=1)]
    if len(bad):
        raise MeshFaultError(
            f"the coordinates of nodes {_listed(mesh.node_ids[bad], mesh.numbering, 'node')} are not finite"
        )
    from scipy.spatial import cKDTree

    points = x[used]
    diameter = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    pairs = cKDTree(points).query_pairs(DUPLICATE_TOL * diameter, output_type="ndarray")
    if len(pairs):
        a, b = used[pairs[0, 0]], used[pairs[0, 1]]
        raise MeshFaultError(
            f"{len(pairs)} pairs of duplicate nodes (closer than {DUPLICATE_TOL:g} of the mesh's "
            f"size), e.g. nodes {_listed(mesh.node_ids[[a, b]], mesh.numbering, 'node')} at {_at(x[a])}: the "
            "cells on either side are not connected there. Merge them (gmsh: "
            "gmsh.model.mesh.removeDuplicateNodes(), or Coherence Mesh; build adjacent surfaces or "
            "volumes with occ.fragment so that they share their nodes)"
        )


def _check_cells_listed_once(mesh: MeshArrays, n_vertices: int) -> None:
    keys = np.sort(mesh.cells[:, :n_vertices], axis=1)
    _, first, counts = np.unique(keys, axis=0, return_index=True, return_counts=True)
    twice = first[counts > 1]
    if len(twice):
        raise MeshFaultError(
            f"cells {_listed(mesh.cell_ids[twice], mesh.numbering)} are listed more than once "
            "(an entity in two physical groups of the cells?); give each cell one physical group"
        )


def _check_jacobians(mesh: MeshArrays, x: np.ndarray, n_vertices: int) -> None:
    tdim = mesh.grads.shape[2]
    inverted, degenerate = [], []
    for start in range(0, len(mesh.cells), _CHUNK):
        nodes = x[mesh.cells[start : start + _CHUNK]]  # (c, k, d)
        J = np.tensordot(nodes, mesh.grads, axes=([1], [1])).transpose(0, 2, 1, 3)  # (c, q, d, tdim)
        det = np.linalg.det(J)  # (c, q)
        vertices = nodes[:, :n_vertices]
        size = np.linalg.norm(vertices.max(axis=1) - vertices.min(axis=1), axis=1)
        flips = (det.min(axis=1) < 0) & (det.max(axis=1) > 0)
        flat = ~flips & (np.abs(det).min(axis=1) <= DEGENERATE_TOL * size**tdim)
        inverted.append(start + np.flatnonzero(flips))
        degenerate.append(start + np.flatnonzero(flat))
    for found, what, fix in (
        (
            np.concatenate(degenerate),
            "degenerate (zero Jacobian: collapsed to a line or a plane, or a node used twice)",
            "remesh, or remove the collapsed cells",
        ),
        (
            np.concatenate(inverted),
            "inverted (the Jacobian changes sign inside them: a curved or non-convex cell folded "
            "over itself)",
            "remesh with a smaller size near curved boundaries, or use straight cells (order 1)",
        ),
    ):
        if len(found):
            centre = x[mesh.cells[found[0], :n_vertices]].mean(axis=0)
            raise MeshFaultError(
                f"cells {_listed(mesh.cell_ids[found], mesh.numbering)} are {what}; the first "
                f"is at {_at(centre)}. {fix[0].upper()}{fix[1:]}"
            )


def _facet_keys(mesh: MeshArrays, n_vertices: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(keys (n * f, v) sorted vertex rows, cell index, local facet) of every cell facet."""
    local = np.array(_KINDS[mesh.kind][3])
    n, f = len(mesh.cells), len(local)
    keys = np.sort(mesh.cells[:, :n_vertices][:, local].reshape(n * f, -1), axis=1)
    return keys, np.repeat(np.arange(n), f), np.tile(np.arange(f), n)


def _check_neighbours_and_facets(mesh: MeshArrays, x: np.ndarray, n_vertices: int) -> None:
    keys, cell, local = _facet_keys(mesh, n_vertices)
    tagged = np.sort(mesh.facets, axis=1) if len(mesh.facets) else np.empty((0, keys.shape[1]), int)
    if tagged.shape[1] != keys.shape[1]:
        raise MeshFaultError(
            f"the boundary facets have {tagged.shape[1]} vertices; {mesh.kind} cells have "
            f"{_KINDS[mesh.kind][2]} facets with {keys.shape[1]}"
        )
    _, inverse, counts = np.unique(
        np.concatenate([keys, tagged]), axis=0, return_inverse=True, return_counts=True
    )
    inverse = inverse.ravel()
    of_cells, of_tagged = inverse[: len(keys)], inverse[len(keys) :]
    per_key = np.bincount(of_cells, minlength=len(counts))
    crowded = np.flatnonzero(per_key > 2)
    if len(crowded):
        cells = np.unique(cell[np.isin(of_cells, crowded)])
        raise MeshFaultError(
            f"{len(crowded)} facets are shared by more than two cells (cells "
            f"{_listed(mesh.cell_ids[cells], mesh.numbering)}): the mesh is not a manifold; remesh"
        )
    if mesh.kind in ("triangle", "tetrahedron"):
        _check_folds(mesh, x, n_vertices, keys, cell, local, of_cells, per_key)
    orphans = np.flatnonzero(per_key[of_tagged] == 0)
    if len(orphans):
        first = tagged[orphans[0]]
        raise MeshFaultError(
            f"boundary facets {_listed(mesh.facet_ids[orphans], mesh.numbering)} are not facets of "
            f"any cell (the first has its vertices at {', '.join(_at(x[v]) for v in first)}): the boundary "
            "and the cells do not share their nodes. Export the facets from the same mesh as the cells"
        )


def _check_folds(
    mesh: MeshArrays,
    x: np.ndarray,
    n_vertices: int,
    keys: np.ndarray,
    cell: np.ndarray,
    local: np.ndarray,
    of_cells: np.ndarray,
    per_key: np.ndarray,
) -> None:
    """Two simplices on the same side of their shared facet: the mesh folds over itself."""
    shared = np.flatnonzero(per_key[of_cells] == 2)
    order = shared[np.argsort(of_cells[shared], kind="stable")]
    a, b = order[0::2], order[1::2]

    # the side of the opposite vertex (local vertex i is opposite local facet i) of the facet,
    # with the facet's vertices in one order (sorted rows) for both cells
    def side(rows: np.ndarray) -> np.ndarray:
        facet = x[keys[rows]]  # (m, d, d)
        opposite = x[mesh.cells[cell[rows], local[rows]]]
        return np.sign(
            np.linalg.det(np.concatenate([facet[:, 1:], opposite[:, None]], axis=1) - facet[:, :1])
        )

    folded = side(a) * side(b) > 0
    if np.any(folded):
        cells = np.unique(np.concatenate([cell[a[folded]], cell[b[folded]]]))
        centre = x[mesh.cells[cell[a[folded][0]], :n_vertices]].mean(axis=0)
        raise MeshFaultError(
            f"cells {_listed(mesh.cell_ids[cells], mesh.numbering)} are inverted: pairs of them lie "
            f"on the same side of their shared facet, so the mesh folds over itself (near {_at(centre)}). "
            "Move the nodes back or remesh"
        )


def gmsh_mesh_arrays(
    gmsh: Any, tdim: int, numbering: Literal["gmsh", "file"] = "gmsh", tag_offset: int = 0
) -> MeshArrays:
    """The current gmsh model's mesh as dolfinx would read it: the elements of its physical groups.

    Raises :class:`MeshFaultError` for what dolfinx cannot read: no nodes, no
    physical groups (dolfinx reads only the elements in them), none of the
    cells or the boundary facets, an entity with several element types,
    cells of a type granular_fem does not read or of two types, elements on
    nodes the model does not define.

    Args:
        gmsh: the gmsh module, its current model meshed.
        tdim: the dimension of the cells.
        numbering: what the numbers in messages are to the user (see :class:`MeshArrays`).
        tag_offset: subtracted from the gmsh element tags to give those numbers.
    """
    model = gmsh.model
    node_tags, coords, _ = model.mesh.getNodes()
    if len(node_tags) == 0:
        raise MeshFaultError("the mesh is empty (no nodes); is the file a mesh, and was it meshed?")
    groups = model.getPhysicalGroups()
    if not groups:
        raise MeshFaultError(
            f"the mesh has no physical groups; dolfinx reads only the elements of physical groups, "
            f"and the boundaries take their names from them. Add one for the cells (dimension {tdim}) and a "
            f"named one per boundary (dimension {tdim - 1}: gmsh's Physical Curve/Surface) and save again"
        )
    blocks: dict[int, list[Any]] = {d: [] for d in (tdim, tdim - 1)}
    for dim, tag in groups:
        if dim not in blocks:
            continue
        for entity in model.getEntitiesForPhysicalGroup(dim, tag):
            types, tags, nodes = model.mesh.getElements(dim, entity)
            if len(types) != 1:
                name = model.getPhysicalName(dim, tag) or tag
                raise MeshFaultError(
                    f"physical group {name!r} (dimension {dim}): entity {entity} has "
                    f"{len(types)} element types; dolfinx reads exactly one (is it meshed?)"
                )
            blocks[dim].append((int(types[0]), np.asarray(tags[0]), np.asarray(nodes[0])))
    for dim, word in ((tdim, "cells"), (tdim - 1, "boundary facets")):
        if not blocks[dim]:
            raise MeshFaultError(
                f"no physical group of dimension {dim} (the {word}); "
                + (
                    "no boundary would have a name: add a named physical group per boundary"
                    if dim < tdim
                    else "add one for the cells"
                )
            )
    kinds = sorted({t for t, _, _ in blocks[tdim]})
    names = [model.mesh.getElementProperties(t)[0] for t in kinds]
    unknown = [n for t, n in zip(kinds, names, strict=True) if t not in CELL_TYPES]
    if unknown:
        raise MeshFaultError(
            f"cells of type {unknown}; granular_fem reads first- and second-order triangles, "
            "quadrilaterals, tetrahedra and hexahedra (gmsh types 2, 9, 3, 10, 4, 11, 5, 12)"
        )
    if len(kinds) > 1:
        raise MeshFaultError(f"cells of several types {names}; dolfinx meshes have one cell type")
    cell_type = kinds[0]
    order = np.argsort(node_tags)
    node_tags, x = node_tags[order], np.asarray(coords).reshape(-1, 3)[order]

    def rows(tags: np.ndarray, what: str) -> np.ndarray:
        index = np.minimum(np.searchsorted(node_tags, tags), len(node_tags) - 1)
        missing = np.unique(tags[node_tags[index] != tags])
        if len(missing):
            raise MeshFaultError(
                f"{what} refer to nodes {_listed(missing, 'gmsh', 'node')} it does not define"
            )
        return index

    _, _, _, n_nodes, reference, _ = model.mesh.getElementProperties(cell_type)
    cells = np.concatenate([rows(n, "cells") for _, _, n in blocks[tdim]]).reshape(-1, n_nodes)
    cell_ids = np.concatenate([t for _, t, _ in blocks[tdim]])
    facets, facet_ids = [], []
    for facet_type, tags, nodes in blocks[tdim - 1]:
        _, _, _, n_facet_nodes, _, n_primary = model.mesh.getElementProperties(facet_type)
        facets.append(rows(nodes, "boundary facets").reshape(-1, n_facet_nodes)[:, :n_primary])
        facet_ids.append(tags)
    widths = {f.shape[1] for f in facets}
    if len(widths) > 1:
        raise MeshFaultError("boundary facets of several types; dolfinx meshes have one facet type")
    points = np.asarray(reference, dtype=float).reshape(n_nodes, tdim)
    n_vertices = _KINDS[CELL_TYPES[cell_type][0]][1]
    points = np.vstack([points, points[:n_vertices].mean(axis=0)])
    padded = np.zeros((len(points), 3))
    padded[:, :tdim] = points
    _, grads, _ = model.mesh.getBasisFunctions(cell_type, padded.ravel(), "GradIsoParametric")
    grads = np.asarray(grads).reshape(len(points), n_nodes, 3)[:, :, :tdim]
    return MeshArrays(
        x=x,
        node_ids=node_tags - tag_offset,
        cells=cells,
        cell_ids=cell_ids - tag_offset,
        kind=CELL_TYPES[cell_type][0],
        grads=grads,
        facets=np.concatenate(facets),
        facet_ids=np.concatenate(facet_ids) - tag_offset,
        numbering=numbering,
    )
