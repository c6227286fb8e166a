"""The one module that knows which dolfinx version is installed.

granular_fem runs on Debian 12's dolfinx 0.5.2, Debian 13's 0.9.0 and the
0.10/0.11 API (the PyPI wheel ``dolfinx-solver-real``). Every difference
between them that the package meets is wrapped here; no other module tests
versions. The differences, by topic:

* spaces: 0.5 builds UFL elements (``ufl.VectorElement``, ``ufl.MixedElement``)
  and ``fem.FunctionSpace``; 0.7+ builds basix.ufl elements and
  ``fem.functionspace``;
* a Function's PETSc vector: ``u.vector`` (0.5) or ``u.x.petsc_vec`` (0.8+);
* ``fem.Expression.eval(cells)`` (0.5) or ``eval(mesh, cells)`` (0.8+);
  ``element.interpolation_points()`` is a method up to 0.9, a property after;
* lifting and boundary values: keyword ``scale`` (0.5) or ``alpha`` (0.7+);
  ``apply_lifting`` needs ``x0=[]`` rather than None up to 0.9;
* ``W.sub(i).collapse()`` returns the dof map as a list of ints, or (0.11) a
  list holding one array (:func:`collapse`);
* ``Expression.eval`` returns (cells, points * values) up to 0.9 and
  (cells, points, *shape) on 0.11 (:func:`eval_expression` flattens);
* XDMF cannot write a P2 field on 0.9+ (interpolate to P1 first); 0.5
  silently writes vertex values; VTXWriter needs ADIOS2 (absent on Debian 12);
* ``fem.form``: ``jit_params`` (0.5) or ``jit_options`` (0.6+);
* gmsh I/O: ``dolfinx.io.gmshio`` returning a tuple (0.5-0.9) or
  ``dolfinx.io.gmsh`` returning ``MeshData`` (0.10+);
* the coordinate element: ``mesh.geometry.cmap`` up to 0.9, ``cmaps[0]`` on
  0.10+ (``cmap`` deprecated) (:func:`geometry_degree`); XDMF on 0.9+ writes
  a continuous field only in the geometry's degree (P2 on curved meshes);
* plotting: ``dolfinx.plot.create_vtk_mesh`` (0.5) or ``vtk_mesh`` (0.7+)
  (:func:`vtk_mesh`);
* quadrature elements: 0.5 has no interpolation points for them, so
  pointwise data is evaluated at basix quadrature points with
  ``Expression.eval`` (see :func:`quadrature_points`);
* cell-to-dof maps: ``V.dofmap.list`` and ``mesh.geometry.dofmap`` are
  AdjacencyLists on 0.5 and (num_cells, dofs_per_cell) arrays on 0.7+;
  0.11 deprecates ``geometry.dofmap`` for ``geometry.dofmaps[0]``
  (:func:`cell_dofs`, :func:`geometry_dofs`, :func:`cell_nodes`). The input cell numbering,
  ``mesh.topology.original_cell_index`` (owned cells, then ghosts), has the
  same name on 0.5-0.11; 0.10+ refuse it on mixed-topology meshes
  (:func:`original_cell_index`).
* logging of the form compiler: every version's JIT builds its C code through
  setuptools' distutils, which logs each compiler command at INFO on the root
  logger (and sets the root level to INFO while it builds); FFCx 0.5 also calls
  ``logging.basicConfig()`` and ``logging.captureWarnings(True)`` at import, so
  a first run printed hundreds of ``INFO:root:`` lines and every Python warning
  as a ``WARNING:py.warnings:`` line. :func:`quiet_form_compiler` (run once,
  at import) drops the build's INFO records and gives warnings back to the
  ``warnings`` module; a user's own loggers and levels are left as they are.

Importing this module imports dolfinx (it sits on the finite-element floor).
"""

from __future__ import annotations

import logging
import pathlib
import warnings
from typing import Any, TypeAlias

import basix
import dolfinx
import dolfinx.fem.petsc
import mpi4py  # noqa: F401  (the PyPI lane needs mpi4py imported before dolfinx)
import numpy as np
import ufl
from dolfinx import fem
from petsc4py import PETSc

Mesh: TypeAlias = Any
"""A dolfinx mesh (``dolfinx.mesh.Mesh``; its class differs between versions)."""

__all__ = [
    "DOLFINX_VERSION",
    "ScalarType",
    "element",
    "mixed_element",
    "functionspace",
    "petsc_vec",
    "interpolation_points",
    "quadrature_points",
    "expression",
    "eval_expression",
    "form",
    "apply_lifting",
    "set_bc",
    "create_matrix",
    "assemble_matrix",
    "assemble_vector",
    "gmsh_model_to_mesh",
    "basix_cell",
    "collapse",
    "cell_dofs",
    "geometry_dofs",
    "original_cell_index",
    "atan2",
    "cell_sizes",
    "geometry_degree",
    "vtk_mesh",
    "versions",
    "quiet_form_compiler",
    "cell_nodes",
    "geometry_index_map",
]

DOLFINX_VERSION: tuple[int, ...] = tuple(
    int("".join(c for c in x if c.isdigit()) or 0) for x in dolfinx.__version__.split(".")[:2]
)
_V = DOLFINX_VERSION
_OLD = _V < (0, 7)  # the UFL-element API of Debian 12's 0.5.2

ScalarType = PETSc.ScalarType


def versions() -> dict[str, str]:
    """Versions of dolfinx, PETSc, petsc4py, basix, UFL and Python, for logs."""
    import platform

    import petsc4py

    return {
        "dolfinx": dolfinx.__version__,
        "petsc": ".".join(str(v) for v in PETSc.Sys.getVersion()),
        "petsc4py": petsc4py.__version__,
        "basix": basix.__version__,
        "ufl": ufl.__version__,
        "python": platform.python_version(),
    }


def basix_cell(mesh: Mesh) -> basix.CellType:
    """The basix cell type of a mesh's cells."""
    name = dolfinx.mesh.to_string(mesh.topology.cell_type)
    return getattr(basix.CellType, name)  # basix.cell.string_to_type is gone in 0.11


def _cellname(mesh: Mesh) -> str:
    return dolfinx.mesh.to_string(mesh.topology.cell_type)


def element(family: str, mesh: Mesh, degree: int, shape: tuple[int, ...] = ()) -> Any:
    """A finite element of ``family`` ("Lagrange", "DG") on the mesh's cell.

    Args:
        family: "Lagrange" (continuous) or "DG" (discontinuous Lagrange).
        mesh: the dolfinx mesh.
        degree: polynomial degree.
        shape: value shape: () scalar, (d,) vector, (d, d) tensor.
    """
    if _OLD:
        fam = {"Lagrange": "Lagrange", "DG": "DG"}[family]
        cell = mesh.ufl_cell()
        if shape == ():
            return ufl.FiniteElement(fam, cell, degree)
        if len(shape) == 1:
            return ufl.VectorElement(fam, cell, degree, dim=shape[0])
        return ufl.TensorElement(fam, cell, degree, shape=shape)
    import basix.ufl

    discontinuous = family == "DG"
    return basix.ufl.element("Lagrange", _cellname(mesh), degree, shape=shape, discontinuous=discontinuous)


def mixed_element(elements: list) -> Any:
    """A mixed element (e.g. Taylor-Hood [P2 vector, P1])."""
    if _OLD:
        return ufl.MixedElement(elements)
    import basix.ufl

    return basix.ufl.mixed_element(elements)


def functionspace(mesh: Mesh, el: Any) -> fem.FunctionSpace:
    """The function space of element ``el`` (from :func:`element`) on ``mesh``."""
    if _OLD:
        return fem.FunctionSpace(mesh, el)
    return fem.functionspace(mesh, el)


def collapse(sub: fem.FunctionSpace) -> tuple[fem.FunctionSpace, np.ndarray]:
    """The collapsed space of a sub-space and its dof map into the parent (an int32 array).

    0.11 returns the map as a list holding one array; earlier versions a list of ints.
    """
    V, m = sub.collapse()
    if isinstance(m, (list, tuple)) and len(m) and isinstance(m[0], np.ndarray):
        m = np.concatenate(m)
    return V, np.asarray(m, dtype=np.int32)


def _as_table(adjacency: Any) -> np.ndarray:
    """A constant-degree adjacency (AdjacencyList on 0.5, 2-D array on 0.7+) as a 2-D int array."""
    if isinstance(adjacency, np.ndarray):
        return adjacency.reshape(adjacency.shape[0], -1)
    n = adjacency.num_nodes
    flat = np.asarray(adjacency.array)
    return flat.reshape(n, -1) if n else flat.reshape(0, 0)


def cell_dofs(V: fem.FunctionSpace) -> np.ndarray:
    """The (num_local_cells, dofs_per_cell) table of V's dof blocks per cell (owned cells, then ghosts).

    Entries are block indices: dof ``block * V.dofmap.bs + k`` is component k.
    """
    return _as_table(V.dofmap.list)


def geometry_dofs(mesh: Mesh) -> np.ndarray:
    """The (num_local_cells, nodes_per_cell) table of geometry nodes (rows of ``mesh.geometry.x``)."""
    geometry = mesh.geometry
    dofmaps = getattr(geometry, "dofmaps", None)  # 0.11 (which deprecates dofmap)
    if dofmaps is not None:
        return _as_table(dofmaps[0])
    return _as_table(geometry.dofmap)


def original_cell_index(mesh: Mesh) -> np.ndarray:
    """Each local cell's index in the mesh as it was input (owned cells, then ghosts), as int64.

    This numbering does not depend on the partition, so data keyed by it can be
    read on any number of ranks.
    """
    return np.asarray(mesh.topology.original_cell_index, dtype=np.int64)


def petsc_vec(u: fem.Function) -> PETSc.Vec:
    """The PETSc vector that wraps a Function's degrees of freedom."""
    if _V < (0, 8):
        return u.vector
    return u.x.petsc_vec


def interpolation_points(V: fem.FunctionSpace) -> np.ndarray:
    """Reference interpolation points of V's element (method up to 0.9, property after)."""
    X = V.element.interpolation_points
    return X() if callable(X) else X


def quadrature_points(mesh: Mesh, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Reference points and weights of basix's default quadrature of ``degree``.

    On 0.5.2 a quadrature element has no interpolation points, so pointwise
    fields are evaluated at these points with :func:`eval_expression`.
    """
    pts, wts = basix.make_quadrature(basix_cell(mesh), degree)
    return np.asarray(pts), np.asarray(wts)


def expression(expr: Any, X: np.ndarray, mesh: Mesh | None = None) -> fem.Expression:
    """A compiled ``fem.Expression`` of ``expr`` at reference points ``X``."""
    if mesh is not None and _V >= (0, 8):
        return fem.Expression(expr, X, comm=mesh.comm)
    return fem.Expression(expr, X)


def eval_expression(e: fem.Expression, mesh: Mesh, cells: np.ndarray) -> np.ndarray:
    """Values of a compiled expression on ``cells``: shape (ncells, npoints * value_size)."""
    cells = np.asarray(cells, dtype=np.int32)
    if _V < (0, 8):
        values = e.eval(cells)
    else:
        values = e.eval(mesh, cells)
    return np.asarray(values).reshape(len(cells), -1)


def cell_sizes(mesh: Mesh) -> np.ndarray:
    """The size h (largest vertex distance) of every local cell (owned and ghost).

    ``dolfinx.cpp.mesh.h(mesh, dim, cells)`` on 0.5, the method ``mesh.h`` after;
    unlike UFL's CellDiameter it works on curved (higher-order) geometry.
    """
    tdim = mesh.topology.dim
    im = mesh.topology.index_map(tdim)
    cells = np.arange(im.size_local + im.num_ghosts, dtype=np.int32)
    if _V < (0, 7):
        import dolfinx.cpp

        return np.asarray(dolfinx.cpp.mesh.h(getattr(mesh, "_mesh", mesh), tdim, cells))
    return np.asarray(mesh.h(tdim, cells))


def geometry_degree(mesh: Mesh) -> int:
    """The polynomial degree of the mesh geometry (1 straight cells, 2 curved)."""
    geometry = mesh.geometry
    cmaps = getattr(geometry, "cmaps", None)  # 0.10+ (cmap is deprecated there)
    cmap = cmaps[0] if cmaps is not None else geometry.cmap
    return int(cmap.degree)


def cell_nodes(mesh: Mesh, V: fem.FunctionSpace | None = None) -> np.ndarray:
    """Per local cell, its geometry nodes (V None) or its dofs in V: an int32 array (cells, nodes).

    With a Lagrange V of the geometry's degree both lists follow the same
    reference ordering, so column j of one is the node of column j of the other.
    """
    table = geometry_dofs(mesh) if V is None else cell_dofs(V)
    return table.astype(np.int32, copy=False)


def geometry_index_map(mesh: Mesh) -> Any:
    """The index map of the geometry nodes (owned first, then ghosts), a method or a property by version."""
    im = mesh.geometry.index_map
    return im() if callable(im) else im


def vtk_mesh(mesh_or_space: Mesh | fem.FunctionSpace) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """VTK topology, cell types and points of a mesh or a Lagrange space (for pyvista).

    ``dolfinx.plot.create_vtk_mesh`` on 0.5-0.6, ``dolfinx.plot.vtk_mesh`` after;
    only the owned cells of this rank.
    """
    import dolfinx.plot

    make = getattr(dolfinx.plot, "vtk_mesh", None) or dolfinx.plot.create_vtk_mesh
    return make(mesh_or_space)


def atan2(y: Any, x: Any) -> Any:
    """UFL's two-argument arctangent (``atan_2`` up to UFL 2023, ``atan2`` after)."""
    f = getattr(ufl, "atan2", None) or ufl.atan_2
    return f(y, x)


def form(a: Any, jit_options: dict | None = None) -> Any:
    """Compile a UFL form (``jit_params`` on 0.5, ``jit_options`` after)."""
    if jit_options is None:
        return fem.form(a)
    if _V < (0, 6):
        return fem.form(a, jit_params=jit_options)
    return fem.form(a, jit_options=jit_options)


def apply_lifting(b: PETSc.Vec, a: list, bcs: list, x0: list | None = None, alpha: float = 1.0) -> None:
    """B -= alpha * A (g - x0) for the Dirichlet conditions (``scale`` on 0.5)."""
    x0 = [] if x0 is None else x0  # 0.5-0.9 need a list (None raises); 0.10+ accept both
    if _OLD:
        dolfinx.fem.petsc.apply_lifting(b, a, bcs=bcs, x0=x0, scale=alpha)
    else:
        dolfinx.fem.petsc.apply_lifting(b, a, bcs=bcs, x0=x0, alpha=alpha)


def set_bc(b: PETSc.Vec, bcs: list, x0: PETSc.Vec | None = None, alpha: float = 1.0) -> None:
    """Set b = alpha * (g - x0) at constrained dofs (``scale`` on 0.5)."""
    dolfinx.fem.petsc.set_bc(b, bcs, x0, alpha)  # positional: 'scale' on 0.5, 'alpha' after


def create_matrix(a: Any) -> PETSc.Mat:
    """A PETSc matrix with the sparsity of compiled bilinear form ``a``."""
    return dolfinx.fem.petsc.create_matrix(a)


def assemble_matrix(A: PETSc.Mat, a: Any, bcs: list) -> None:
    """Assemble ``a`` into ``A`` (zeroed first), with ones on constrained diagonals."""
    A.zeroEntries()
    dolfinx.fem.petsc.assemble_matrix(A, a, bcs)
    A.assemble()


def assemble_vector(b: PETSc.Vec, L: Any) -> None:
    """Assemble ``L`` into ``b`` after zeroing it (owned and ghost entries)."""
    with b.localForm() as bl:
        bl.set(0.0)
    dolfinx.fem.petsc.assemble_vector(b, L)


def gmsh_model_to_mesh(model: Any, comm: Any, rank: int, gdim: int) -> tuple[Mesh, Any, Any]:
    """Mesh, cell tags and facet tags from a gmsh model (built on ``rank``)."""
    # 0.6+ create gmsh meshes without ghost cells unless told; interior-facet (DG
    # upwind) integrals need ghosts, so ask for the built-in meshes' shared_facet
    kwargs = {}
    if _V >= (0, 11):  # 0.11 also asks for the facet-to-cell bound (2: a manifold mesh)
        kwargs["partitioner"] = dolfinx.mesh.create_cell_partitioner(dolfinx.mesh.GhostMode.shared_facet, 2)
    elif _V >= (0, 6):
        kwargs["partitioner"] = dolfinx.mesh.create_cell_partitioner(dolfinx.mesh.GhostMode.shared_facet)
    if _V < (0, 10):
        from dolfinx.io import gmshio

        m, ct, ft = gmshio.model_to_mesh(model, comm, rank, gdim=gdim, **kwargs)
        return m, ct, ft
    from dolfinx.io import gmsh as gmshio

    data = gmshio.model_to_mesh(model, comm, rank, gdim=gdim, **kwargs)
    return data.mesh, data.cell_tags, data.facet_tags


class _BuildLogFilter(logging.Filter):
    """Drop the INFO/DEBUG records that distutils logs on the root logger while the JIT compiles."""

    _PACKAGES = frozenset({"distutils", "_distutils", "setuptools"})

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno >= logging.WARNING or record.name != "root":
            return True
        return not self._PACKAGES.intersection(pathlib.PurePath(record.pathname).parts)


def quiet_form_compiler() -> None:
    """Silence the form compiler's build log and let Python warnings be warnings (idempotent).

    A filter on the root logger drops the records below WARNING that come from
    distutils/setuptools (the C compiler commands of the JIT): a logger's filter
    sees only records logged on that logger itself, so records of the user's
    named loggers, the user's own root-logger records and every warning or error
    pass unchanged, and no level is changed. On dolfinx 0.5 (FFCx 0.5, whose
    import turns ``logging.captureWarnings`` on) warnings are handed back to
    the ``warnings`` module, so they print as ``UserWarning: ...`` and follow
    the warning filters.
    """
    root = logging.getLogger()
    if not any(isinstance(f, _BuildLogFilter) for f in root.filters):
        root.addFilter(_BuildLogFilter())
    if _OLD and getattr(warnings.showwarning, "__module__", None) == "logging":
        logging.captureWarnings(False)


quiet_form_compiler()
