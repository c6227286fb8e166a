"""Domains with named boundaries from gmsh-Python builders and from mesh files.

Three ways to a :class:`~granular_fem.fem.domain.Domain` beyond the built-in
rectangle and box:

* the repository's geometries, :func:`annulus`, :func:`obstacle_channel` and
  :func:`annular_cell_3d`: the gmsh builders of
  :mod:`granular_fem.fem.geometries` run through :func:`gmsh_domain`
  (:func:`write_msh` writes them as ``.msh`` files; the repository's
  ``meshes/`` scripts are its command line);
* :func:`gmsh_domain` for a builder of one's own: the model is built on one
  rank only, checked there (every boundary physical group named, a mesh of
  the right dimension), and converted with
  :func:`~granular_fem.fem.domain.from_gmsh_model`. A failure on the building
  rank is broadcast, so every rank raises the same error instead of waiting;
* :func:`load_mesh`, for files gmsh does not write (``.vtu``, ``.xdmf``, ...):
  read by meshio on one rank, the facet cells (lines in 2-D, triangles in 3-D)
  and their integer tag field become named boundaries. A file without tagged
  facet cells is refused with an error that names what is missing;
* :func:`read_gmsh` (``load_gmsh``), for gmsh's ``.msh`` and ``.geo`` files.

Every mesh, built or read, is checked on the rank that holds it before
dolfinx sees it (:mod:`granular_fem.fem.mesh_checks`: duplicate nodes,
degenerate, inverted and folded cells, facets off the cells, missing
physical groups, cell types dolfinx does not read); the verdict is raised on
every rank.
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from mpi4py import MPI

from .domain import Domain, _gmsh_start, from_gmsh_model
from .geometries import (
    ANNULUS_H,
    ANNULUS_R_I,
    ANNULUS_R_O,
    MESH_SCRIPTS,
    annular_cell_3d_model,
    annulus_model,
    mesh_options,
    obstacle_channel_model,
)
from .mesh_checks import MeshFaultError, check_mesh, gmsh_mesh_arrays

__all__ = [
    "MESH_SCRIPTS",
    "ANNULUS_R_I",
    "ANNULUS_R_O",
    "ANNULUS_H",
    "gmsh_domain",
    "mesh_options",
    "write_msh",
    "annulus",
    "obstacle_channel",
    "annular_cell_3d",
    "load_mesh",
    "read_gmsh",
]

# exception types that cross ranks with their own class (others become RuntimeError)
_SHARED_ERRORS = {
    e.__name__: e for e in (ValueError, KeyError, TypeError, FileNotFoundError, RuntimeError, MeshFaultError)
}

# meshio cell type -> (topological dimension, gmsh element type)
_MESHIO_TO_GMSH = {
    "line": (1, 1),
    "line3": (1, 8),
    "triangle": (2, 2),
    "triangle6": (2, 9),
    "quad": (2, 3),
    "quad9": (2, 10),
    "tetra": (3, 4),
    "tetra10": (3, 11),
    "hexahedron": (3, 5),
    "hexahedron27": (3, 12),
}
# cell-data fields that commonly carry facet tags, tried in this order
_TAG_FIELDS = ("gmsh:physical", "facet_tags", "boundaries", "boundary", "tags", "markers", "medit:ref")
_FACET_WORD = {2: "line cells", 3: "triangle or quadrilateral cells"}


# -- gmsh builders on one rank ----------------------------------------------------
def _check_model(gmsh: Any, gdim: int) -> None:
    """Raise unless the current model has named facet groups and a mesh of dimension gdim."""
    model = gmsh.model
    cells = model.getPhysicalGroups(dim=gdim)
    facets = model.getPhysicalGroups(dim=gdim - 1)
    if not cells:
        raise ValueError(f"the gmsh model has no physical group of dimension {gdim} (its cells)")
    if not facets:
        raise ValueError(
            f"the gmsh model has no physical group of dimension {gdim - 1}: no boundary would have a name"
        )
    unnamed = [tag for dim, tag in facets if not model.getPhysicalName(dim, tag)]
    if unnamed:
        raise ValueError(f"the gmsh model's boundary physical groups {unnamed} have no name")
    for dim, tag in cells + facets:
        for entity in model.getEntitiesForPhysicalGroup(dim, tag):
            types, _, _ = model.mesh.getElements(dim, entity)
            if len(types) != 1:
                raise ValueError(
                    f"physical group {model.getPhysicalName(dim, tag) or tag!r} (dimension {dim}): entity "
                    f"{entity} has {len(types)} element types, dolfinx reads exactly one (mesh it first)"
                )


def _message(exc: BaseException) -> str:
    """The message of an exception (a KeyError's without the quotes str() adds)."""
    if isinstance(exc, KeyError) and exc.args:
        return str(exc.args[0])
    return str(exc)


def _raise_shared(error: tuple[str, str] | None) -> None:
    if error is not None:
        kind, message = error
        raise _SHARED_ERRORS.get(kind, RuntimeError)(message)


def gmsh_domain(
    model: Callable[..., object],
    comm: MPI.Comm = MPI.COMM_WORLD,
    gdim: int = 2,
    rank: int = 0,
    **params: Any,
) -> Domain:
    """A Domain from a gmsh-Python builder, run on one rank.

    ``model(**params)`` must build and mesh a gmsh model in the current gmsh
    session (``gmsh.model.add`` first), with one physical group per boundary,
    named. On ``rank`` the model is built and checked (named groups, then the
    mesh itself: :mod:`granular_fem.fem.mesh_checks`); any error there is
    raised on every rank (with the same type for ValueError, KeyError,
    TypeError, FileNotFoundError, MeshFaultError). The model is removed
    afterwards, and gmsh finalized if this call started it (restarted after
    a failure: :class:`_GmshSession`).

    Args:
        model: the builder (e.g. :func:`~granular_fem.fem.geometries.annulus_model`).
        comm: MPI communicator of the mesh.
        gdim: geometric (= topological) dimension, 2 or 3.
        rank: the rank that runs gmsh.
        **params: passed to ``model``.
    """
    import gmsh

    def build() -> int:
        model(**params)
        _check_model(gmsh, gdim)
        return gdim

    return _domain_on_rank(comm, rank, build, f"{_describe(model)}({_fmt(params)})", prefix_build_errors=True)


def _domain_on_rank(
    comm: MPI.Comm,
    rank: int,
    build: Callable[[], int],
    where: str,
    prefix_build_errors: bool = False,
    **arrays: Any,
) -> Domain:
    """Build a gmsh model on ``rank``, check its mesh there, and convert it on every rank.

    ``build()`` makes the model in a fresh :class:`_GmshSession` and returns
    its dimension (its errors say where, unless ``prefix_build_errors``);
    then :func:`~granular_fem.fem.mesh_checks.check_mesh` checks what dolfinx
    would read (``arrays``: options of
    :func:`~granular_fem.fem.mesh_checks.gmsh_mesh_arrays`), its errors
    prefixed with ``where``. A failure on ``rank`` is broadcast and raised on
    every rank, with its type, before dolfinx sees the mesh.
    """
    import gmsh

    error, session, gdim = None, None, None
    if comm.rank == rank:
        try:
            session = _GmshSession(gmsh)
            try:
                gdim = build()
            except Exception as exc:  # gmsh raises bare Exceptions
                if prefix_build_errors:
                    raise _Prefixed(type(exc).__name__, f"{where}: {_message(exc)}") from exc
                raise
            try:
                check_mesh(gmsh_mesh_arrays(gmsh, gdim, **arrays))
            except MeshFaultError as exc:
                raise MeshFaultError(f"{where}: {exc}") from exc
            tags = gmsh.model.mesh.getNodes()[0]
            if tags.min() != 1 or tags.max() != len(tags):
                gmsh.model.mesh.renumberNodes()  # dolfinx reads node tags 1..N only
        except _Prefixed as exc:
            error = exc.args
        except Exception as exc:  # gmsh and meshio raise bare Exceptions too
            error = (type(exc).__name__, _message(exc))
    error, gdim = comm.bcast((error, gdim), root=rank)
    try:
        _raise_shared(error)
        return from_gmsh_model(gmsh.model, comm, gdim, rank)
    finally:
        if session is not None:
            session.close(failed=error is not None)


class _Prefixed(Exception):
    """An error of a build, as (type name, message with where it happened)."""


class _GmshSession:
    """A gmsh session for one build, left as it was found.

    gmsh is started if needed. On close, the models the build added are
    removed and the caller's current model restored, or gmsh is finalized if
    it was started here. After a failed build or read gmsh is restarted
    (finalized, and initialized again if it was running before): a read
    error leaves gmsh's file lock set, and it then refuses every later file
    ("I'm busy! Ask me that later"), so a bad file would fail every later
    load; a running session's models are lost then.
    """

    def __init__(self, gmsh: Any) -> None:
        self.gmsh = gmsh
        self.started = _gmsh_start(gmsh)
        gmsh.option.setNumber("General.Terminal", 0)
        self.models = set(gmsh.model.list())
        self.current = gmsh.model.getCurrent()

    def close(self, failed: bool = False) -> None:
        gmsh = self.gmsh
        if self.started or failed:
            gmsh.finalize()
            if not self.started:
                gmsh.initialize()
                gmsh.option.setNumber("General.Terminal", 0)
            return
        for name in set(gmsh.model.list()) - self.models:
            gmsh.model.setCurrent(name)
            gmsh.model.remove()
        if self.current in gmsh.model.list():
            gmsh.model.setCurrent(self.current)


def _describe(model: Callable[..., object]) -> str:
    """'gmsh builder geometries.py: annulus_model' for a builder defined in geometries.py."""
    code = getattr(model, "__code__", None)
    where = f"{pathlib.Path(code.co_filename).name}: " if code is not None else ""
    return f"gmsh builder {where}{getattr(model, '__name__', 'model')}"


def _fmt(params: Mapping) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in params.items())


def write_msh(model: Callable[..., object], path: str | pathlib.Path, **params: Any) -> pathlib.Path:
    """Build ``model(**params)`` with gmsh (this process only) and write it to ``path`` (.msh).

    Only elements in physical groups are written, with the physical names,
    so :func:`~granular_fem.fem.domain.load_gmsh` and meshio read the named
    boundaries back.
    """
    import gmsh

    path = pathlib.Path(path)
    session = _GmshSession(gmsh)
    try:
        model(**params)
        gmsh.write(str(path))
    finally:
        session.close()
    return path


# -- the repository's geometries (builders: geometries.py) -----------------------
def annulus(
    comm: MPI.Comm = MPI.COMM_WORLD,
    R_i: float = ANNULUS_R_I,
    R_o: float = ANNULUS_R_O,
    h: float = ANNULUS_H,
    order: int = 2,
    h_inner: float | None = None,
    grading: float | None = None,
) -> Domain:
    """The 2-D annular Couette cell R_i < r < R_o (:func:`~granular_fem.fem.geometries.annulus_model`).

    Boundaries "inner" (r = R_i) and "outer" (r = R_o); cells "granular".

    Args:
        comm: MPI communicator.
        R_i: inner radius (m).
        R_o: outer radius (m), > R_i.
        h: mesh size (m).
        order: geometry order (1 straight edges, 2 curved).
        h_inner: mesh size on the inner wall (m), graded to h; default h (uniform).
        grading: distance from the inner wall over which the size reaches h (m);
            default (R_o - R_i)/2.
    """
    if h_inner is None:  # uniform: no size field
        return gmsh_domain(annulus_model, comm, gdim=2, h=h, R_i=R_i, R_o=R_o, order=order)
    return gmsh_domain(
        annulus_model, comm, gdim=2, h=h, R_i=R_i, R_o=R_o, order=order, h_inner=h_inner, grading=grading
    )


def obstacle_channel(
    comm: MPI.Comm = MPI.COMM_WORLD,
    length: float = 4.0,
    height: float = 1.0,
    centre: tuple[float, float] | None = None,
    radius: float = 0.2,
    h: float = 0.1,
    h_obstacle: float | None = None,
    order: int = 2,
    periodic: bool = True,
) -> Domain:
    """The channel [0, length] x [0, height] around a cylinder (:func:`~.geometries.obstacle_channel_model`).

    Boundaries "bottom", "top", "left", "right", "obstacle". With
    ``periodic`` (the default) "left" and "right" are meshed periodically
    (matching nodes under x -> x + length), for
    ``PeriodicConstraint(domain, W, "right", "left", (-length, 0))``;
    ``periodic=False`` for inflow/outflow problems with fabric advection
    (:mod:`granular_fem.scenes.obstacle_channel`).

    Args:
        comm: MPI communicator.
        length: channel length (m), the period.
        height: channel height (m).
        centre: obstacle centre; default the channel's centre.
        radius: obstacle radius (m).
        h: mesh size (m).
        h_obstacle: mesh size on the obstacle (default h).
        order: geometry order.
        periodic: mesh "right" as the image of "left" (False: independently, for inflow/outflow).
    """
    shape: dict[str, Any] = dict(
        h=h, length=length, height=height, centre=centre, radius=radius, h_obstacle=h_obstacle
    )
    return gmsh_domain(obstacle_channel_model, comm, gdim=2, **shape, order=order, periodic=periodic)


def annular_cell_3d(
    comm: MPI.Comm = MPI.COMM_WORLD,
    R_i: float = 0.5,
    R_o: float = 1.0,
    height: float = 0.5,
    h: float = 0.2,
    order: int = 2,
) -> Domain:
    """The 3-D annular shear cell R_i < r < R_o, 0 < z < height (:func:`~.geometries.annular_cell_3d_model`).

    Boundaries "inner", "outer" (the cylinder walls), "bottom" (z = 0) and
    "top" (z = height); cells "granular".
    """
    return gmsh_domain(annular_cell_3d_model, comm, gdim=3, h=h, R_i=R_i, R_o=R_o, height=height, order=order)


# -- files through meshio -------------------------------------------------------------
def _facet_tag_field(mesh: Any, facet_blocks: list[int], tag_field: str | None, path: pathlib.Path) -> str:
    fields = sorted(mesh.cell_data)
    if tag_field is not None:
        if tag_field not in mesh.cell_data:
            raise KeyError(
                f"load_mesh: {str(path)!r} has no cell-data field {tag_field!r}; its fields: {fields}"
            )
        return tag_field

    def integer(name: str) -> bool:
        return all(np.issubdtype(np.asarray(mesh.cell_data[name][i]).dtype, np.integer) for i in facet_blocks)

    preferred = [f for f in _TAG_FIELDS if f in mesh.cell_data and integer(f)]
    if preferred:
        return preferred[0]
    candidates = [f for f in fields if integer(f)]
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        raise ValueError(
            f"load_mesh: {str(path)!r} has facet cells but no integer cell-data field to tag them "
            f"(its cell-data fields: {fields}); the boundaries need a facet tag field, e.g. gmsh's "
            "'gmsh:physical', or pass tag_field="
        )
    raise ValueError(
        f"load_mesh: {str(path)!r}: several cell-data fields could carry the facet tags ({candidates}); "
        "pass tag_field= to choose one"
    )


def _boundary_names(
    mesh: Any, fdim: int, tags: np.ndarray, names: Mapping[str, int] | None
) -> dict[str, int]:
    if names is not None:
        names = {str(k): int(v) for k, v in names.items()}
        absent = {k: v for k, v in names.items() if v not in tags}
        if absent:
            raise KeyError(
                f"load_mesh: no facet carries the tags {absent}; the facet tags are {sorted(tags)}"
            )
        return names
    found = {}
    for name, data in (mesh.field_data or {}).items():  # gmsh convention: name -> [tag, dim]
        data = np.atleast_1d(np.asarray(data)).ravel()
        if len(data) >= 2 and int(data[1]) == fdim and int(data[0]) in tags:
            found[str(name)] = int(data[0])
    for tag in sorted(set(tags) - set(found.values())):
        found[f"tag{tag}"] = int(tag)
    return found


def _meshio_to_gmsh(
    gmsh: Any,
    path: pathlib.Path,
    gdim: int | None,
    tag_field: str | None,
    names: Mapping[str, int] | None,
) -> int:
    """Read ``path`` with meshio into a discrete gmsh model; return its dimension.

    The gmsh element tags are the cells' indices in the file plus one, so the
    mesh checks name cells as the file (and ParaView) numbers them.
    """
    import meshio

    try:
        mesh = meshio.read(str(path))
    except (Exception, SystemExit) as exc:  # meshio 5 exits when no reader takes the file
        reason = "no meshio reader takes it" if isinstance(exc, SystemExit) else exc
        raise ValueError(f"load_mesh: meshio cannot read {str(path)!r}: {reason}") from None
    offsets = np.cumsum([0] + [len(b.data) for b in mesh.cells])
    blocks = [(i, b.type, np.asarray(b.data)) for i, b in enumerate(mesh.cells)]
    if not blocks or len(mesh.points) == 0:
        raise ValueError(f"load_mesh: {str(path)!r} is empty (no points or no cells)")
    unknown = sorted({t for _, t, _ in blocks if t not in _MESHIO_TO_GMSH and t != "vertex"})
    if unknown:
        raise ValueError(
            f"load_mesh: {str(path)!r} has cells of types {unknown}, which granular_fem does not read; it "
            f"reads {sorted(_MESHIO_TO_GMSH)} (one cell type, with its facet type for the boundaries)"
        )
    known = [(i, t, c) for i, t, c in blocks if t in _MESHIO_TO_GMSH]
    if not known:
        raise ValueError(f"load_mesh: {str(path)!r} has no cells granular_fem reads (only vertices)")
    for i, t, c in known:
        if c.size and (c.min() < 0 or c.max() >= len(mesh.points)):
            bad = offsets[i] + np.flatnonzero((c < 0).any(axis=1) | (c >= len(mesh.points)).any(axis=1))
            raise ValueError(
                f"load_mesh: {str(path)!r}: {t} cells {bad[:10].tolist()} (indices in the file, from 0) "
                f"refer to points that do not exist (the file has {len(mesh.points)} points)"
            )
    tdim = max(_MESHIO_TO_GMSH[t][0] for _, t, _ in known)
    if tdim < 2:
        raise ValueError(f"load_mesh: {str(path)!r} has only line cells; it reads 2-D and 3-D meshes")
    gdim = gdim or tdim
    if tdim != gdim:
        raise ValueError(f"load_mesh: {str(path)!r} has cells of dimension {tdim}, not {gdim}")
    cell_blocks = [(i, t, c) for i, t, c in known if _MESHIO_TO_GMSH[t][0] == tdim]
    facet_blocks = [(i, t, c) for i, t, c in known if _MESHIO_TO_GMSH[t][0] == tdim - 1]
    for kind, group in (("cell", cell_blocks), ("facet", facet_blocks)):
        if len({t for _, t, _ in group}) > 1:
            raise ValueError(
                f"load_mesh: {str(path)!r} mixes {kind} types {sorted({t for _, t, _ in group})}; "
                "dolfinx meshes have one cell type"
            )
    if not facet_blocks:
        raise ValueError(
            f"load_mesh: {str(path)!r} has no {_FACET_WORD[tdim]}: its boundary facets and their tags are "
            f"missing (cells: {sorted({t for _, t, _ in blocks})}), so no boundary can be named. Export the "
            "tagged boundary facets with the mesh (gmsh: physical groups of the boundary curves/surfaces)"
        )
    field = _facet_tag_field(mesh, [i for i, _, _ in facet_blocks], tag_field, path)
    facet_tags = np.concatenate([np.asarray(mesh.cell_data[field][i]).ravel() for i, _, _ in facet_blocks])
    facet_tags = facet_tags.astype(np.int64)
    facet_ids = np.concatenate([offsets[i] + np.arange(len(c)) for i, _, c in facet_blocks])
    boundaries = _boundary_names(mesh, tdim - 1, np.unique(facet_tags), names)

    points = np.zeros((len(mesh.points), 3))
    points[:, : mesh.points.shape[1]] = mesh.points
    gmsh.model.add(f"meshio:{pathlib.Path(path).name}")
    body = gmsh.model.addDiscreteEntity(tdim)
    gmsh.model.mesh.addNodes(tdim, body, np.arange(1, len(points) + 1), points.ravel())

    def add(entity: int, cell_type: str, cells: np.ndarray, ids: np.ndarray) -> None:
        element = _MESHIO_TO_GMSH[cell_type][1]
        gmsh.model.mesh.addElementsByType(entity, element, ids + 1, (cells + 1).ravel())

    for i, t, c in cell_blocks:
        add(body, t, c, offsets[i] + np.arange(len(c)))
    gmsh.model.addPhysicalGroup(tdim, [body], 1)
    gmsh.model.setPhysicalName(tdim, 1, "cells")
    facet_type = facet_blocks[0][1]
    facets = np.concatenate([c for _, _, c in facet_blocks])
    for name, tag in boundaries.items():
        entity = gmsh.model.addDiscreteEntity(tdim - 1)
        add(entity, facet_type, facets[facet_tags == tag], facet_ids[facet_tags == tag])
        gmsh.model.addPhysicalGroup(tdim - 1, [entity], tag)
        gmsh.model.setPhysicalName(tdim - 1, tag, name)
    return gdim


def _require_file(path: pathlib.Path, loader: str) -> None:
    """Raise unless ``path`` is a file with content (``loader`` names the caller in the message)."""
    if not path.is_file():
        raise FileNotFoundError(f"{loader}: no mesh file at {str(path)!r}")
    if path.stat().st_size == 0:
        raise MeshFaultError(f"{loader}: {str(path)!r} is empty (0 bytes)")


def load_mesh(
    path: str | pathlib.Path,
    comm: MPI.Comm = MPI.COMM_WORLD,
    gdim: int | None = None,
    tag_field: str | None = None,
    names: Mapping[str, int] | None = None,
) -> Domain:
    """A Domain from any mesh file meshio reads (.vtu, .xdmf, .msh, .mesh, ...).

    The cells of the highest dimension form the mesh; the facet cells (lines
    in 2-D, triangles in 3-D) with the integer cell-data field ``tag_field``
    are the boundaries. Boundary names come from ``names`` (name -> tag; then
    only the facets with those tags are kept), else from the file's field data
    in gmsh's convention (name -> [tag, dim]), else "tag<N>". The file is read
    on rank 0 and distributed; an error there is raised on every rank.

    Args:
        path: the mesh file.
        comm: MPI communicator.
        gdim: dimension (default: that of the highest-dimensional cells).
        tag_field: the facet tag field; default the first of "gmsh:physical",
            "facet_tags", "boundaries", ... present, or the only integer field.
        names: boundary name -> tag, for files that carry no names.

    Raises:
        ValueError: the file has no facet cells or no tag field on them, or
            cells of a type granular_fem does not read.
        MeshFaultError: the file is empty, or the mesh fails a check of
            :mod:`granular_fem.fem.mesh_checks` (names the cells or nodes).
        KeyError: ``tag_field`` or a tag of ``names`` is not in the file.
        FileNotFoundError: no file at ``path``.
    """
    import gmsh

    path = pathlib.Path(path)

    def build() -> int:
        _require_file(path, "load_mesh")
        return _meshio_to_gmsh(gmsh, path, gdim, tag_field, names)

    return _domain_on_rank(comm, 0, build, f"load_mesh: {str(path)!r}", numbering="file", tag_offset=1)


def read_gmsh(path: str | pathlib.Path, comm: MPI.Comm = MPI.COMM_WORLD, gdim: int | None = None) -> Domain:
    """:func:`~granular_fem.fem.domain.load_gmsh`: a ``.msh`` or ``.geo`` file, read by gmsh on rank 0.

    The dimension is the highest of the file's physical groups (a ``.geo``
    is meshed in ``gdim``, default 3). The mesh is checked before dolfinx
    reads it (:mod:`granular_fem.fem.mesh_checks`); gmsh is restarted after
    a file it cannot read, so the next load starts clean.
    """
    import gmsh

    path = pathlib.Path(path)

    def build() -> int:
        _require_file(path, "load_gmsh")
        try:
            gmsh.open(str(path))
            if path.suffix == ".geo":
                gmsh.model.mesh.generate(gdim or 3)
        except Exception as exc:  # gmsh raises a bare Exception
            raise ValueError(f"load_gmsh: gmsh cannot read {str(path)!r}: {exc}") from exc
        dims = [d for d, _ in gmsh.model.getPhysicalGroups()] or [d for d, _ in gmsh.model.getEntities()]
        return gdim or max(dims, default=2)

    return _domain_on_rank(comm, 0, build, f"load_gmsh: {str(path)!r}")
