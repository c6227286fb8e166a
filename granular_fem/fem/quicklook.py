"""PNG quick-looks of a solution, rendered off-screen with pyvista.

* :func:`render_field`: a scalar field on the mesh (a vector field as its
  magnitude or one component), coloured, with a scalar bar;
* :func:`render_fabric`: the fabric's principal directions as line glyphs
  (centred at cell midpoints, along the eigenvector of the largest
  eigenvalue, length proportional to the eigenvalue difference λ1 - λ2) over
  the field λ1 - λ2 (2-D; A11 in 3-D).

Both take dolfinx Functions or UFL expressions of the state (e.g.
``flow.fabric.A``, :func:`granular_fem.fem.output.inertial_number_field`).

Parallel runs: the calls are collective. Each rank samples its owned cells
(2-D: a DG1 field, so discontinuous fields are drawn as they are; 3-D: P1,
whose outer surface is drawn), the pieces are
gathered on rank 0 and rank 0 renders the whole mesh into one PNG (the ranks'
pieces touch along the partition, so no seam shows). The other ranks return
None.

Rendering runs in a child process (``python granular_fem/_render.py``):
loaded after dolfinx, the PyPI vtk wheel's scalar bar aborts (its std::regex
binds to symbols that dolfinx's libraries made global), and a VTK that
cannot reach a display aborts rather than raising; in a child, either
becomes a clear :class:`QuicklookUnavailable` and the run goes on.
Off-screen rendering needs a VTK that can render without a display: the
PyPI ``vtk`` wheel (Debian 12's set-up) renders through EGL (Mesa's
``libegl-mesa0``), selected here so that VTK does not try X first; Debian
13's VTK renders through X only, so a private virtual X server is started
(``Xvfb``, package ``xvfb``) when there is no ``DISPLAY``. Without pyvista or
a way to render, the functions raise :class:`QuicklookUnavailable` saying
what to install, and :func:`available` says so in advance, so scripts can
skip the pictures and keep the run.
"""

from __future__ import annotations

import atexit
import os
import pathlib
import shutil
import subprocess
import sys
from typing import Any

import numpy as np
import ufl
from dolfinx import fem

from .. import _compat as C

__all__ = ["QuicklookUnavailable", "available", "render_field", "render_fabric"]


class QuicklookUnavailable(RuntimeError):
    """pyvista is missing or cannot render off-screen on this machine (the message says what to install)."""


_STATE: dict = {}

# the probe: exit 4 if this VTK needs an X server and there is none, else a tiny render
_PROBE = """
import os
from vtkmodules.vtkRenderingCore import vtkRenderWindow
import vtkmodules.vtkRenderingOpenGL2
if not os.environ.get("DISPLAY") and vtkRenderWindow().GetClassName() == "vtkXOpenGLRenderWindow":
    raise SystemExit(4)
import numpy as np
import pyvista as pv
pv.OFF_SCREEN = True
s = pv.Sphere()
s.point_data["a"] = np.arange(s.n_points, dtype=float)
p = pv.Plotter(off_screen=True, window_size=(64, 64))
p.add_mesh(s, scalars="a")
img = p.screenshot(return_img=True)
p.close()
raise SystemExit(0 if img.std() > 0 else 3)
"""


def _child(args: list[str], timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, timeout=timeout, env=os.environ.copy()
    )


def _tail(run: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in (run.stderr or run.stdout or "").strip().splitlines() if ln.strip()]
    return " / ".join(lines[-3:]) or "no output"


def _start_xvfb() -> str | None:
    """Start a private Xvfb on a free display and point DISPLAY at it; the reason on failure."""
    read, write = os.pipe()
    try:
        proc = subprocess.Popen(
            ["Xvfb", "-displayfd", str(write), "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
            pass_fds=(write,),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    except OSError as exc:
        os.close(read)
        os.close(write)
        return f"Xvfb could not be started: {exc}"
    os.close(write)
    import select

    # Xvfb writes the number, then a newline, when it accepts connections; the pipe stays
    # open for its lifetime (a closed pipe is a fatal error for it)
    data, deadline = b"", 30.0
    while not data.endswith(b"\n"):
        ready, _, _ = select.select([read], [], [], deadline)
        chunk = os.read(read, 64) if ready else b""
        if not chunk:
            break
        data += chunk
    number = data.decode().strip()
    _STATE["xvfb_pipe"] = read
    if not number:
        proc.terminate()
        return "Xvfb started but reported no display within 30 s"
    os.environ["DISPLAY"] = f":{number}"
    atexit.register(proc.terminate)
    _STATE["xvfb"] = proc
    return None


def _check() -> str | None:
    """Why this process cannot render off-screen (None if it can); cached."""
    if "reason" in _STATE:
        return _STATE["reason"]
    import importlib.util

    reason = None
    if importlib.util.find_spec("pyvista") is None:
        reason = (
            "pyvista is not installed; install it with `pip install pyvista` (Debian 13: "
            "`apt-get install python3-pyvista xvfb`), or skip the PNGs"
        )
    else:
        if not os.environ.get("DISPLAY"):
            # VTK >= 9.4 wheels choose their window at run time: EGL directly, not X first
            os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
        try:
            run = _child(["-c", _PROBE], timeout=120)
            if run.returncode == 4:
                if shutil.which("Xvfb") is None:
                    reason = (
                        "this VTK renders only through an X server and there is no DISPLAY; install xvfb "
                        "(`apt-get install xvfb`; scripts/setup.sh does) or the PyPI vtk wheel (EGL)"
                    )
                else:
                    reason = _start_xvfb()
                    if reason is None:
                        run = _child(["-c", _PROBE], timeout=120)
            if reason is None and run.returncode != 0:
                reason = f"a test render failed (exit {run.returncode}): {_tail(run)}"
        except subprocess.TimeoutExpired:
            reason = "a test render did not finish in 120 s"
    _STATE["reason"] = reason
    return reason


def available(comm: Any = None) -> str | None:
    """None if PNG quick-looks can be rendered here, else the reason (collective; same on every rank).

    Rank 0 checks (pyvista importable, a display or EGL, a test render in a
    child process) and may start an Xvfb; the answer is broadcast.
    """
    from mpi4py import MPI

    comm = comm or MPI.COMM_WORLD
    reason = _check() if comm.rank == 0 else None
    return comm.bcast(reason, root=0)


def _require(comm: Any) -> None:
    reason = available(comm)
    if reason is not None:
        raise QuicklookUnavailable(f"quick-look PNGs cannot be rendered: {reason}")


def _render(comm: Any, path: str | pathlib.Path, arrays: dict, meta: dict) -> pathlib.Path | None:
    """Rank 0 writes the job and renders it in a child process; the outcome is shared by every rank."""
    import json
    import tempfile

    path = pathlib.Path(path)
    error = None
    if comm.rank == 0:
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(meta, path=str(path.resolve()))
        with tempfile.TemporaryDirectory(prefix="granular_fem_render_") as tmp:
            job = pathlib.Path(tmp) / "job.npz"
            np.savez(job, meta=np.array(json.dumps(meta)), **arrays)
            try:
                # the module by its path: it needs only NumPy and pyvista, not an installed package
                run = _child([str(pathlib.Path(__file__).resolve().parents[1] / "_render.py"), str(job)])
                if run.returncode != 0 or not path.is_file():
                    error = f"the renderer failed (exit {run.returncode}): {_tail(run)}"
            except subprocess.TimeoutExpired:
                error = "the renderer did not finish in 300 s"
    error = comm.bcast(error, root=0)
    if error:
        raise QuicklookUnavailable(f"{path.name}: {error}")
    return path if comm.rank == 0 else None


def _scalar(expr: Any, component: int | tuple[int, int] | None) -> Any:
    shape = tuple(expr.ufl_shape)
    if shape == ():
        return expr
    if len(shape) == 1:
        return ufl.sqrt(ufl.inner(expr, expr)) if component is None else expr[component]
    if component is None:
        raise ValueError(f"render_field: a tensor field (shape {shape}) needs component=(i, j)")
    return expr[component]


def _bound(expr: Any, mesh: Any) -> Any:
    """The expression tied to the mesh (a constant UFL expression has no domain to compile on)."""
    x = ufl.SpatialCoordinate(mesh)[0]
    return expr * (1.0 + x - x)  # (UFL folds 0 * x to a domain-less zero, not x - x)


def _gathered_piece(expr: Any, mesh: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The linear samples of a scalar expression on the owned cells, gathered on rank 0.

    Returns (topology, cell types, points, values) on rank 0, None elsewhere.
    """
    expr = _bound(expr, mesh)
    # 2-D: DG1, so discontinuous fields are drawn as they are; 3-D: P1, whose shared
    # points let the renderer find the outer surface (DG1 cells would all be "surface")
    family = "DG" if mesh.topology.dim == 2 else "Lagrange"
    V = C.functionspace(mesh, C.element(family, mesh, 1, ()))
    f = fem.Function(V)
    f.interpolate(C.expression(expr, C.interpolation_points(V), mesh))
    topology, types, points = C.vtk_mesh(V)
    topology = np.asarray(topology)
    n_cells = len(types)
    per_cell = topology.size // max(n_cells, 1)
    piece = (topology.reshape(n_cells, per_cell), np.asarray(types), np.asarray(points), f.x.array.copy())
    pieces = mesh.comm.gather(piece, root=0)
    if mesh.comm.rank != 0:
        return None
    tops, offset = [], 0
    for top, _, pts, _ in pieces:
        top = top.copy()
        top[:, 1:] += offset
        tops.append(top)
        offset += len(pts)
    return (
        np.concatenate(tops).ravel(),
        np.concatenate([p[1] for p in pieces]),
        np.concatenate([p[2] for p in pieces]),
        np.concatenate([p[3] for p in pieces]),
    )


def _mesh_of(expr: Any, mesh: Any) -> Any:
    if mesh is not None:
        return mesh
    if isinstance(expr, fem.Function):
        return expr.function_space.mesh
    raise ValueError("quicklook: pass mesh= for a UFL expression (only a Function knows its mesh)")


def render_field(
    field: Any,
    path: str | pathlib.Path,
    mesh: Any = None,
    title: str | None = None,
    label: str | None = None,
    component: int | tuple[int, int] | None = None,
    cmap: str = "viridis",
    window_size: tuple[int, int] = (1000, 750),
    show_edges: bool = False,
) -> pathlib.Path | None:
    """Render a field on the mesh into a PNG (collective; rank 0 writes it and returns its path).

    Args:
        field: a dolfinx Function or UFL expression; scalar, vector (drawn as
            its magnitude, or ``component``) or tensor (needs ``component=(i, j)``).
        path: the PNG file.
        mesh: the mesh (needed for UFL expressions that are not Functions).
        title: text at the top.
        label: the scalar bar's title (default the Function's name).
        component: an index (vector) or (i, j) (tensor).
        cmap: matplotlib colour map name.
        window_size: image size in pixels.
        show_edges: draw the cell edges.

    Raises:
        QuicklookUnavailable: pyvista is missing or cannot render here.
    """
    mesh = _mesh_of(field, mesh)
    _require(mesh.comm)
    piece = _gathered_piece(_scalar(field, component), mesh)
    arrays, meta = {}, {}
    if piece is not None:
        topology, types, points, values = piece
        arrays = {"topology": topology, "types": types, "points": points, "values": values}
        meta = {
            "label": label or (field.name if isinstance(field, fem.Function) else "value"),
            "title": title,
            "cmap": cmap,
            "dim": mesh.geometry.dim,
            "window_size": list(window_size),
            "show_edges": show_edges,
        }
    return _render(mesh.comm, path, arrays, meta)


def _fabric_glyphs(A: Any, mesh: Any, max_glyphs: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Cell midpoints, principal directions and eigenvalue differences (rank 0; None elsewhere)."""
    d = mesh.geometry.dim
    V0 = C.functionspace(mesh, C.element("DG", mesh, 0, (d, d)))
    f = fem.Function(V0)
    f.interpolate(C.expression(_bound(A, mesh), C.interpolation_points(V0), mesh))
    n_own = V0.dofmap.index_map.size_local
    x = V0.tabulate_dof_coordinates()[:n_own]
    values = f.x.array.reshape(-1, d, d)[:n_own]
    xs, As = mesh.comm.gather(x, root=0), mesh.comm.gather(values, root=0)
    if mesh.comm.rank != 0:
        return None
    x, values = np.concatenate(xs), np.concatenate(As)
    lam, vec = np.linalg.eigh(0.5 * (values + np.swapaxes(values, 1, 2)))
    spread = lam[:, -1] - lam[:, -2]
    direction = vec[:, :, -1]
    if len(x) > max_glyphs:  # an even subset, reproducible (no random choice)
        keep = np.unique(np.linspace(0, len(x) - 1, max_glyphs).round().astype(int))
        x, direction, spread = x[keep], direction[keep], spread[keep]
    return x, direction, spread


def render_fabric(
    A: Any,
    path: str | pathlib.Path,
    mesh: Any = None,
    title: str | None = None,
    max_glyphs: int = 900,
    glyph_length: float | None = None,
    window_size: tuple[int, int] = (1000, 750),
) -> pathlib.Path | None:
    """The fabric's principal directions as line glyphs over λ1 - λ2 (collective; rank 0 writes the PNG).

    Each glyph sits at a cell midpoint along the eigenvector of A's largest
    eigenvalue λ1; its length is ``glyph_length`` (λ1 - λ2)/max(λ1 - λ2), so an
    isotropic fabric draws nothing. At most ``max_glyphs`` cells get one (an
    even subset of the cells).

    Args:
        A: the fabric (a tensor Function such as ``flow.fabric.A``, or UFL).
        path: the PNG file.
        mesh: the mesh (default that of A).
        title: text at the top.
        max_glyphs: the most glyphs drawn.
        glyph_length: the longest glyph (m); default 1.5 times the mean glyph spacing.
        window_size: image size in pixels.
    """
    mesh = _mesh_of(A, mesh)
    d = mesh.geometry.dim
    if tuple(A.ufl_shape) != (d, d):
        raise ValueError(f"render_fabric: A has shape {A.ufl_shape}; the fabric is a {d} x {d} tensor")
    _require(mesh.comm)
    if d == 2:
        background, label = 2.0 * ufl.sqrt(((A[0, 0] - A[1, 1]) / 2) ** 2 + A[0, 1] ** 2), "lambda1 - lambda2"
    else:
        background, label = A[0, 0], "A11"
    piece = _gathered_piece(background, mesh)
    glyphs = _fabric_glyphs(A, mesh, max_glyphs)
    arrays, meta = {}, {}
    if piece is not None:
        topology, types, points, values = piece
        assert glyphs is not None  # rank 0 holds both the piece and the glyphs
        x, direction, spread = glyphs
        top = float(spread.max(initial=0.0))
        segments = np.zeros((0, 3))
        if top > 1e-12:
            if glyph_length is None:
                extent = np.ptp(points[:, :d], axis=0)
                glyph_length = 1.5 * (np.prod(extent[extent > 0]) / len(x)) ** (1.0 / d)
            half = 0.5 * glyph_length * (spread / top)[:, None] * direction
            segments = np.zeros((2 * len(x), 3))
            segments[0::2, :d], segments[1::2, :d] = x[:, :d] - half, x[:, :d] + half
            if d == 2:  # just above the surface, towards the camera, so no depth fight hides them
                segments[:, 2] = 1e-3 * float(np.ptp(points[:, :2], axis=0).max())
        arrays = {
            "topology": topology,
            "types": types,
            "points": points,
            "values": values,
            "segments": segments,
        }
        meta = {
            "label": label,
            "title": title,
            "cmap": "Greys",
            "dim": d,
            "window_size": list(window_size),
            "opacity": 1.0 if d == 2 else 0.3,  # 3-D: see the glyphs inside through the surface
        }
    return _render(mesh.comm, path, arrays, meta)
