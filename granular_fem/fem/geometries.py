"""The repository's gmsh geometries: builders of named, meshed gmsh models.

Each builder (:func:`annulus_model`, :func:`obstacle_channel_model`,
:func:`annular_cell_3d_model`) builds and meshes one geometry in the current
gmsh session, with a *named* physical group per boundary and one named
"granular" for the cells. They are what
:func:`~granular_fem.fem.meshes.gmsh_domain` runs to make a
:class:`~granular_fem.fem.domain.Domain` (:func:`granular_fem.fem.meshes.annulus`,
...) and what :func:`~granular_fem.fem.meshes.write_msh` writes to a ``.msh``
file (the repository's ``meshes/`` scripts: :func:`command_line` and
:func:`~granular_fem.fem.meshes.write_msh`, nothing more). A
builder of one's own follows the same pattern: ``gmsh.model.add``,
:func:`mesh_options`, the geometry, named physical groups, ``generate``,
``setOrder``.

Curved boundaries are meshed with second-order geometry by default
(``order=2``: gmsh places the edge mid-nodes on the true curve), so the
geometric error O(h³) does not limit a P2 velocity.

Only gmsh is needed here (imported when a builder runs), not dolfinx.
"""

from __future__ import annotations

import argparse
import inspect
import math
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "MESH_SCRIPTS",
    "ANNULUS_R_I",
    "ANNULUS_R_O",
    "ANNULUS_H",
    "mesh_options",
    "command_line",
    "annulus_model",
    "obstacle_channel_model",
    "annular_cell_3d_model",
]

#: The geometries, each a builder ``<name>_model`` here and a wrapper ``meshes/<name>.py``.
MESH_SCRIPTS = ("annulus", "obstacle_channel", "annular_cell_3d")

#: The annular shear cell's default radii and mesh size (m): one source for :func:`annulus_model`,
#: :func:`granular_fem.fem.meshes.annulus`, ``meshes/annulus.py``'s command line and
#: ``demos/custom_geometry.py``, so that a mesh written with the defaults is the demo's own cell.
ANNULUS_R_I, ANNULUS_R_O, ANNULUS_H = 1.0, 1.5, 0.1


def mesh_options(h: float, order: int = 2, h_min: float | None = None) -> None:
    """The gmsh options the geometry builders share: size h, fixed algorithm and seed.

    Sizes come from h alone (not from points or curvature), so the mesh is a
    function of the parameters: the same on every run and every machine.
    Call it in a builder after ``gmsh.model.add``; it sets global gmsh options.

    Args:
        h: mesh size (m).
        order: geometry order the builder will ``setOrder`` to (checked here): 1 or 2.
        h_min: smallest size a size field may ask for (default h: uniform size).
    """
    import gmsh

    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"mesh size h = {h!r} must be positive")
    if order not in (1, 2):
        raise ValueError(f"geometry order = {order!r}; use 1 (straight edges) or 2 (curved)")
    gmsh.option.setNumber("Mesh.MeshSizeMin", h if h_min is None else h_min)
    gmsh.option.setNumber("Mesh.MeshSizeMax", h)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.Algorithm", 6)  # Frontal-Delaunay (2-D)
    gmsh.option.setNumber("Mesh.Algorithm3D", 1)  # Delaunay (3-D)
    gmsh.option.setNumber("Mesh.RandomSeed", 1)
    gmsh.option.setNumber("General.NumThreads", 1)
    gmsh.option.setNumber("Mesh.ElementOrder", 1)  # setOrder raises it after meshing


def command_line(builder: Callable[..., None], output: str, **parser: Any) -> argparse.ArgumentParser:
    """The command line of a builder (a script of ``meshes/``): an option per parameter, and ``-o``.

    Each option takes the builder's default and the help text of its
    docstring, so a script cannot drift from the package. Lower-case names
    take dashes (``--h-obstacle``), names with capitals keep the thesis's
    spelling (``--R_i``); a pair (``centre``) takes two numbers, a switch on by
    default (``periodic``) is turned off by ``--no-periodic``. ``--help``
    lists the defaults.

    Args:
        builder: a gmsh builder, e.g. :func:`annulus_model`.
        output: the default file of ``-o/--output``.
        **parser: keywords of ``argparse.ArgumentParser`` (``description``, ...).
    """
    args = (inspect.getdoc(builder) or "").partition("Args:")[2]
    helps = {
        name: " ".join(text.split())
        for name, text in re.findall(r"^ {4}(\w+): (.*(?:\n {8}.*)*)", args, re.M)
    }
    cli = argparse.ArgumentParser(**{"formatter_class": argparse.ArgumentDefaultsHelpFormatter, **parser})
    for name, param in inspect.signature(builder).parameters.items():
        flag = "--" + (name.replace("_", "-") if name.islower() else name)
        given: dict[str, Any] = dict(dest=name, default=param.default, help=helps.get(name, name))
        if param.default is True:
            given["help"] = f"turns off: {given['help']}"
            cli.add_argument(f"--no-{flag[2:]}", action="store_false", **given)
        elif "tuple" in str(param.annotation):
            cli.add_argument(flag, type=float, nargs=2, **given)
        else:
            cli.add_argument(flag, type=float if param.default is None else type(param.default), **given)
    cli.add_argument("-o", "--output", default=output, help="the .msh file to write")
    return cli


# -- steps the builders share ------------------------------------------------------
def _cut(dim: int, body: int, tool: int) -> tuple[int, int]:
    """The OCC entity ``body`` minus ``tool`` (both of dimension dim), synchronized."""
    import gmsh

    (entity,), _ = gmsh.model.occ.cut([(dim, body)], [(dim, tool)])
    gmsh.model.occ.synchronize()
    return entity


def _boundary_points(entity: tuple[int, int]) -> Iterator[tuple[int, Any]]:
    """(tag, a point on it) for each boundary entity of ``entity``: its parametric midpoint."""
    import gmsh

    for _, tag in gmsh.model.getBoundary([entity], oriented=False):
        tag = abs(tag)
        lo, hi = gmsh.model.getParametrizationBounds(entity[0] - 1, tag)
        midpoint = [0.5 * (a + b) for a, b in zip(lo, hi, strict=True)]
        yield tag, gmsh.model.getValue(entity[0] - 1, tag, midpoint)


def _graded_towards(
    curve: int, size_min: float, size_max: float, distance: float, points: int | None = None
) -> None:
    """A background size field: size_min on ``curve``, growing linearly to size_max at ``distance``.

    The distance is measured to ``points`` equally spaced points of the curve
    (gmsh's default 20 if None); between them it is overestimated, so a
    size_min finer than the points' spacing needs points ~ 2 x length/size_min.
    """
    import gmsh

    field = gmsh.model.mesh.field
    dist = field.add("Distance")
    field.setNumbers(dist, "CurvesList", [curve])
    if points is not None:
        field.setNumber(dist, "NumPointsPerCurve", points)  # gmsh >= 4.11 also calls it "Sampling"
    ramp = field.add("Threshold")
    field.setNumber(ramp, "InField", dist)
    field.setNumber(ramp, "SizeMin", size_min)
    field.setNumber(ramp, "SizeMax", size_max)
    field.setNumber(ramp, "DistMin", 0.0)
    field.setNumber(ramp, "DistMax", distance)
    field.setAsBackgroundMesh(ramp)


def _name_groups(
    where: str, entity: tuple[int, int], facets: Mapping[str, int], names: Sequence[str]
) -> None:
    """Physical groups 1, 2, ... for the boundaries ``names`` (in order) and 1, "granular", for the cells."""
    import gmsh

    missing = [n for n in names if n not in facets]
    if missing:
        raise RuntimeError(f"{where}: could not identify the boundaries {missing}")
    dim = entity[0]
    for tag, name in enumerate(names, start=1):
        gmsh.model.addPhysicalGroup(dim - 1, [facets[name]], tag)
        gmsh.model.setPhysicalName(dim - 1, tag, name)
    gmsh.model.addPhysicalGroup(dim, [entity[1]], 1)
    gmsh.model.setPhysicalName(dim, 1, "granular")


# -- the geometries ----------------------------------------------------------------
def annulus_model(
    h: float = ANNULUS_H,
    R_i: float = ANNULUS_R_I,
    R_o: float = ANNULUS_R_O,
    order: int = 2,
    h_inner: float | None = None,
    grading: float | None = None,
) -> None:
    """Build and mesh the 2-D annular Couette cell R_i < r < R_o in the current gmsh session.

    Physical groups: curves "inner" (r = R_i, the rotating wall) and "outer"
    (r = R_o), surface "granular". Unstructured triangles of size h, or, with
    ``h_inner``, graded from h_inner on the inner wall to h at the distance
    ``grading`` from it (a gmsh Distance/Threshold size field: the size grows
    linearly with r - R_i). The torque-driven inner wall carries the thin shear
    layer of a weakly rate-sensitive law; refining h and h_inner by the same
    factor keeps the grading's shape, so the meshes form a refinement ladder.

    Args:
        h: mesh size (m).
        R_i: inner radius (m), > 0.
        R_o: outer radius (m), > R_i.
        order: 1 (straight edges) or 2 (edge mid-nodes on the circles).
        h_inner: mesh size on the inner wall (m), <= h; default h (uniform).
        grading: distance from the inner wall (m) over which the size grows from
            h_inner to h; default (R_o - R_i)/2.
    """
    import gmsh

    if not 0 < R_i < R_o:
        raise ValueError(f"annulus: need 0 < R_i < R_o, got R_i = {R_i!r}, R_o = {R_o!r}")
    if h_inner is not None and not 0 < h_inner <= h:
        raise ValueError(f"annulus: need 0 < h_inner <= h, got h_inner = {h_inner!r}, h = {h!r}")
    if grading is not None and not 0 < grading:
        raise ValueError(f"annulus: grading = {grading!r} must be positive")
    h_inner = h if h_inner is None else h_inner
    grading = 0.5 * (R_o - R_i) if grading is None else grading
    mesh_options(h, order, h_min=h_inner)
    gmsh.model.add("annulus")
    occ = gmsh.model.occ
    disk = occ.addDisk(0.0, 0.0, 0.0, R_o, R_o)
    surface = _cut(2, disk, occ.addDisk(0.0, 0.0, 0.0, R_i, R_i))
    walls = {}
    for curve, (x, y, _) in _boundary_points(surface):
        walls["inner" if abs(math.hypot(x, y) - R_i) < 1e-6 * R_o else "outer"] = curve
    _name_groups("annulus", surface, walls, ("inner", "outer"))
    if h_inner != h:
        _graded_towards(
            walls["inner"], h_inner, h, grading, points=math.ceil(4 * math.pi * R_i / h_inner) + 1
        )
    gmsh.model.mesh.generate(2)
    gmsh.model.mesh.setOrder(order)


def obstacle_channel_model(
    h: float = 0.1,
    length: float = 4.0,
    height: float = 1.0,
    centre: tuple[float, float] | None = None,
    radius: float = 0.2,
    h_obstacle: float | None = None,
    order: int = 2,
    periodic: bool = True,
) -> None:
    """Build and mesh the 2-D channel [0, L] x [0, H] around a cylinder in the current gmsh session.

    Physical groups: curves "bottom" (y = 0), "top" (y = H), "left" (x = 0),
    "right" (x = L), "obstacle" (the circle), surface "granular". With
    ``periodic`` "right" is meshed as the image of "left" (gmsh
    ``setPeriodic``, the translation x -> x + L), so their nodes match one to
    one and ``PeriodicConstraint(domain, W, "right", "left", (-L, 0))`` pairs
    every dof; ``periodic=False`` meshes them independently, for
    inflow/outflow problems (DG fabric transport has no periodic coupling).
    Unstructured triangles of size h, graded to h_obstacle on the circle.

    Args:
        h: mesh size (m).
        length: channel length L (m), the period of left/right.
        height: channel height H (m).
        centre: obstacle centre (x, y); default (L/2, H/2).
        radius: obstacle radius (m); the disk must lie inside the channel.
        h_obstacle: mesh size on the obstacle (default h), graded to h away from it.
        order: 1 (straight edges) or 2 (edge mid-nodes on the circle).
        periodic: mesh "right" as the image of "left" (False: independently, for inflow/outflow).
    """
    import gmsh

    xc, yc = centre if centre is not None else (0.5 * length, 0.5 * height)
    if not (length > 0 and height > 0 and radius > 0):
        raise ValueError(
            f"obstacle_channel: length, height, radius must be positive ({length}, {height}, {radius})"
        )
    if not (radius < xc < length - radius and radius < yc < height - radius):
        raise ValueError(
            f"obstacle_channel: the obstacle (centre ({xc}, {yc}), radius {radius}) must lie inside "
            f"[0, {length}] x [0, {height}] without touching its sides"
        )
    h_obstacle = h if h_obstacle is None else h_obstacle
    mesh_options(h, order, h_min=min(h, h_obstacle))
    gmsh.model.add("obstacle_channel")
    occ = gmsh.model.occ
    channel = occ.addRectangle(0.0, 0.0, 0.0, length, height)
    surface = _cut(2, channel, occ.addDisk(xc, yc, 0.0, radius, radius))
    curves = {}
    eps = 1e-9 * max(length, height)
    for curve, (x, y, _) in _boundary_points(surface):
        if abs(y) < eps:
            curves["bottom"] = curve
        elif abs(y - height) < eps:
            curves["top"] = curve
        elif abs(x) < eps:
            curves["left"] = curve
        elif abs(x - length) < eps:
            curves["right"] = curve
        else:
            curves["obstacle"] = curve
    _name_groups("obstacle_channel", surface, curves, ("bottom", "top", "left", "right", "obstacle"))
    # the right side is the image of the left one under x -> x + L (a 4x4 affine map, row-major)
    if periodic:
        shift = [1, 0, 0, length, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
        gmsh.model.mesh.setPeriodic(1, [curves["right"]], [curves["left"]], shift)
    if h_obstacle != h:
        _graded_towards(curves["obstacle"], h_obstacle, h, 4 * radius)
    gmsh.model.mesh.generate(2)
    gmsh.model.mesh.setOrder(order)


def annular_cell_3d_model(
    h: float = 0.2, R_i: float = 0.5, R_o: float = 1.0, height: float = 0.5, order: int = 2
) -> None:
    """Build and mesh the 3-D annular shear cell R_i < r < R_o, 0 < z < height in the current gmsh session.

    Physical groups: surfaces "inner" (r = R_i), "outer" (r = R_o), "bottom"
    (z = 0) and "top" (z = height), volume "granular". Unstructured
    tetrahedra of size h. The cell of annular shear experiments: a rotating
    inner cylinder (or bottom ring), a confining top plate.

    Args:
        h: mesh size (m).
        R_i: inner radius (m), > 0.
        R_o: outer radius (m), > R_i.
        height: cell height (m), > 0.
        order: 1 (flat faces) or 2 (mid-edge nodes on the cylinders).
    """
    import gmsh

    if not (0 < R_i < R_o and height > 0):
        raise ValueError(
            f"annular_cell_3d: need 0 < R_i < R_o and height > 0, got {R_i!r}, {R_o!r}, {height!r}"
        )
    mesh_options(h, order)
    gmsh.model.add("annular_cell_3d")
    occ = gmsh.model.occ
    outer = occ.addCylinder(0.0, 0.0, 0.0, 0.0, 0.0, height, R_o)
    volume = _cut(3, outer, occ.addCylinder(0.0, 0.0, 0.0, 0.0, 0.0, height, R_i))
    faces = {}
    eps = 1e-6 * max(R_o, height)
    for face, (x, y, z) in _boundary_points(volume):
        _, _, z0, _, _, z1 = gmsh.model.getBoundingBox(2, face)
        if abs(z1 - z0) < eps:  # a plane z = const (its parametric midpoint may fall in the hole)
            faces["bottom" if abs(z) < eps else "top"] = face
        else:
            faces["inner" if abs(math.hypot(x, y) - R_i) < eps else "outer"] = face
    _name_groups("annular_cell_3d", volume, faces, ("inner", "outer", "bottom", "top"))
    gmsh.model.mesh.generate(3)
    gmsh.model.mesh.setOrder(order)
