"""Off-screen pyvista rendering of prepared arrays, run as a child process (no dolfinx here).

:mod:`granular_fem.fem.quicklook` samples the fields, writes one ``.npz`` job
per picture and runs ``python .../granular_fem/_render.py job.npz ...`` (by path: it needs
NumPy and pyvista only, not an installed granular_fem). VTK is kept out of the solver's
process: loaded after dolfinx, the PyPI vtk wheel's
scalar bar aborts (its std::regex binds to symbols dolfinx's libraries made
global), and a VTK that cannot reach a display aborts instead of raising.

A job holds ``topology``, ``types``, ``points``, ``values`` (a DG1 scalar
field), optionally ``segments`` (2 n x 3 glyph end points), and ``meta``, a
JSON string: path, label, title, cmap, dim, window_size, show_edges,
opacity, glyph_color.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["render_job", "main"]


def render_job(job: Mapping[str, Any]) -> str:
    """Render one job (a mapping of arrays and the JSON ``meta``) to its PNG; return the path."""
    import pyvista as pv

    pv.OFF_SCREEN = True
    meta = json.loads(str(job["meta"]))
    grid = pv.UnstructuredGrid(
        np.asarray(job["topology"]), np.asarray(job["types"]).astype(np.uint8), np.asarray(job["points"])
    )
    label = meta["label"]
    values = np.asarray(job["values"])
    grid.point_data[label] = values
    lo, hi = (float(values.min()), float(values.max())) if values.size else (0.0, 1.0)
    if hi - lo <= 1e-12 * max(1.0, abs(hi)):  # a uniform field: a readable scalar bar around it
        pad = 1e-3 * max(1.0, abs(hi))
        lo, hi = lo - pad, hi + pad
    plotter = pv.Plotter(off_screen=True, window_size=list(meta["window_size"]))
    if int(meta["dim"]) == 3:  # the outer surface only (a translucent volume would show every cell face)
        grid = grid.extract_surface()
    plotter.add_mesh(
        grid,
        scalars=label,
        cmap=meta.get("cmap", "viridis"),
        show_edges=bool(meta.get("show_edges", False)),
        opacity=float(meta.get("opacity", 1.0)),
        clim=(lo, hi),
        scalar_bar_args={"title": label},
    )
    segments = np.asarray(job["segments"]) if "segments" in job else np.zeros((0, 3))
    if len(segments):
        n = len(segments) // 2
        lines = np.column_stack([np.full(n, 2), 2 * np.arange(n), 2 * np.arange(n) + 1]).ravel()
        plotter.add_mesh(
            pv.PolyData(segments, lines=lines), color=meta.get("glyph_color", "crimson"), line_width=2.5
        )
    if meta.get("title"):
        plotter.add_text(meta["title"], font_size=11)
    if int(meta["dim"]) == 2:
        plotter.view_xy()
    else:
        plotter.view_isometric()
    plotter.screenshot(meta["path"])
    plotter.close()
    return meta["path"]


def main(argv: list[str]) -> int:
    """Render every job file named in argv; exit code 0 when all were written."""
    for name in argv:
        with np.load(name, allow_pickle=False) as data:
            render_job({k: data[k] for k in data.files})
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
