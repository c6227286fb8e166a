"""Charts (matplotlib, off-screen): the channel's Figures 3.5-3.10, the calibration's 2.1-2.4, histories.

Figures are ``matplotlib.figure.Figure`` objects drawn straight to PNG, outside
pyplot: no backend is selected and no global state changes, so the charts work
without a display, on any rank (call them on rank 0 only) and beside a user's
interactive session.
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .scenes.calibration_box import CalibrationBoxResult
    from .scenes.obstacle_channel import ObstacleChannel

__all__ = [
    "channel_figure",
    "plot_calibration",
    "work_precision",
    "history_chart",
    "save_figure",
    "fabric_figure",
]

_COLOURS = {0.0: "tab:gray", 0.2: "tab:blue", 0.5: "tab:red"}
_STYLES = {"unit": "-", "rate": "--"}


def _figure(**kwargs: Any) -> Any:
    """A matplotlib Figure that belongs to no pyplot window (matplotlib imported lazily)."""
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def save_figure(fig: Any, path: str | pathlib.Path, dpi: int = 110) -> pathlib.Path:
    """Lay out and write (creating the folder) a matplotlib figure, closing it if pyplot made it."""
    fig.tight_layout()
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    if getattr(fig.canvas, "manager", None) is not None:  # a pyplot figure: free its window
        import matplotlib.pyplot as plt

        plt.close(fig)
    return path


def channel_figure(runs: dict, path: str | pathlib.Path, title: str) -> pathlib.Path:
    """Four panels: wall T12/P_wall and the fabric against strain, T12 against A11 and A12.

    Args:
        runs: label -> :class:`~granular_fem.scenes.shear_channel.ChannelRun`.
        path: PNG file to write.
        title: figure title.
    """
    fig = _figure(figsize=(11, 8))
    ax = fig.subplots(2, 2)
    for label, run in runs.items():
        h = run.arrays()
        if len(h["t"]) < 2:
            continue
        cfg = run.config
        c = _COLOURS.get(cfg.r_g, None)
        ls = _STYLES.get(cfg.nu_weight, "-") if cfg.r_g != 0.0 else ":"
        s, T12, A = h["strain"], h["wall_T12"] / cfg.P_wall, h["A"]
        ax[0, 0].plot(s, T12, ls, color=c, label=label)
        ax[0, 1].plot(s, A[:, 0, 0], ls, color=c, label=f"{label}: A11")
        ax[0, 1].plot(s, A[:, 1, 1], ls, color=c, alpha=0.6)
        ax[0, 1].plot(s, A[:, 0, 1], ls, color=c, alpha=0.35)
        ax[1, 0].plot(A[:, 0, 0], T12, ls, color=c, label=label)
        ax[1, 1].plot(A[:, 0, 1], T12, ls, color=c, label=label)
        if run.reversal_strain is not None:
            for a in ax[0]:
                a.axvline(run.reversal_strain, color="k", lw=0.5, alpha=0.3)
    ax[0, 0].set(
        xlabel="strain |ΔV| t / H", ylabel="wall T12 / P_wall", title="shear stress (thesis Fig. 3.5)"
    )
    ax[0, 1].set(xlabel="strain", ylabel="A11 (dark), A22, A12 (light)", title="fabric (Figs. 3.7-3.8)")
    ax[1, 0].set(xlabel="A11", ylabel="wall T12 / P_wall", title="T12 against A11 (Fig. 3.9)")
    ax[1, 1].set(xlabel="A12", ylabel="wall T12 / P_wall", title="T12 against A12 (Fig. 3.10)")
    for a in ax.ravel():
        a.grid(alpha=0.3)
    ax[0, 0].legend(fontsize=7)
    fig.suptitle(title)
    return save_figure(fig, path)


def work_precision(
    curves: dict, path: str | pathlib.Path, xlabel: str, ylabel: str, title: str, loglog: bool = True
) -> pathlib.Path:
    """A work-precision chart: label -> (x values, y values), one curve each."""
    fig = _figure(figsize=(6.5, 4.5))
    ax = fig.subplots()
    for label, (x, y) in curves.items():
        ax.plot(np.asarray(x), np.asarray(y), "o-", label=label)
    if loglog:
        ax.set_xscale("log")
        ax.set_yscale("log")
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def history_chart(
    t: Sequence[float] | np.ndarray,
    series: dict,
    path: str | pathlib.Path,
    title: str = "",
    xlabel: str = "time t [s]",
    ncols: int = 2,
) -> pathlib.Path:
    """Histories against time, one panel per entry of ``series``.

    Args:
        t: the times (or strains), 1-D.
        series: panel title (with units) -> values of the same length as t, or
            panel title -> {curve label: values} for several curves in one panel.
        path: PNG file to write.
        title: figure title.
        xlabel: the x axis label.
        ncols: panels per row.
    """
    t = np.asarray(t, dtype=float)
    n = max(len(series), 1)
    ncols = min(ncols, n)
    nrows = -(-n // ncols)
    fig = _figure(figsize=(5.5 * ncols, 3.4 * nrows))
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax, (name, values) in zip(axes.ravel(), series.items(), strict=False):
        curves = values if isinstance(values, dict) else {None: values}
        for label, y in curves.items():
            y = np.asarray(y, dtype=float)
            if y.shape[0] != t.shape[0]:
                raise ValueError(f"history_chart: {name!r} has {y.shape[0]} values for {t.shape[0]} times")
            ax.plot(t, y, ".-", label=label, ms=3)
        ax.set(xlabel=xlabel, title=name)
        ax.grid(alpha=0.3)
        if any(label is not None for label in curves):
            ax.legend(fontsize=7)
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)


def plot_calibration(result: CalibrationBoxResult, out_dir: str | pathlib.Path) -> list[pathlib.Path]:
    """The thesis's Figures 2.1-2.4: T12, T11, T33 (data and model) and φ, η against r_g, as PNGs.

    Args:
        result: what :func:`~granular_fem.scenes.calibration_box.run_calibration_box` returned.
        out_dir: folder of the PNGs (fig2_1_T12.png ... fig2_4_phi_eta.png).
    """
    from matplotlib import colormaps

    from .scenes.calibration_fit import inertial_number
    from .stress import ETA_MIN

    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    r = np.array(sorted(result.shapes))
    Is = sorted({inertial_number(st) for s in result.shapes.values() for st in s.states})
    colours = colormaps["viridis"](np.linspace(0.1, 0.85, len(Is)))
    tag = f"{result.source['kind']} data ({pathlib.Path(result.source['file']).name})"
    paths = []
    for fig_no, (comp, (i, j)) in enumerate((("T12", (0, 1)), ("T11", (0, 0)), ("T33", (2, 2))), start=1):
        fig = _figure(figsize=(6.2, 4.4))
        ax = fig.subplots()
        for I, col in zip(Is, colours, strict=True):
            pick = [
                (s.r_g, st, T)
                for s in result.shapes.values()
                for st, T in zip(s.states, s.model, strict=True)
                if st.I == I
            ]
            rg = [x[0] for x in pick]
            ax.plot(rg, [getattr(x[1], comp) for x in pick], "o", color=col, label=f"data, I = {I:g}")
            ax.plot(rg, [x[2][i, j] for x in pick], "-", color=col, label=f"model, I = {I:g}")
        for c in result.cases:
            first = c is result.cases[0]
            ax.plot(c.r_g, c.T_fe[i, j], "x", color="k", ms=7, label="FE box" if first else None)
        title = f"{comp} against r_g (thesis Fig. 2.{fig_no})\n{tag}"
        ax.set(xlabel="r_g", ylabel=f"{comp} / |T22|", title=title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        paths.append(save_figure(fig, out_dir / f"fig2_{fig_no}_{comp}.png"))
    fig = _figure(figsize=(6.2, 4.4))
    ax = fig.subplots()
    ax.plot(r, [result.shapes[x].law.phi for x in r], "o-", label="φ (library, = φ_thesis/√2)")
    ax.plot(r, [result.shapes[x].law.eta for x in r], "s-", label="η")
    unconstrained = {
        x: u for x in r if result.shapes[x].identifiable and (u := result.shapes[x].unconstrained) is not None
    }
    free = list(unconstrained)
    if free and any(unconstrained[x] is not result.shapes[x].fit for x in free):
        ax.plot(free, [unconstrained[x].eta for x in free], "s--", mfc="none", label="η unconstrained")
    ax.axhline(ETA_MIN[3], color="k", lw=0.8, ls="--", label="η = -3/4 (exact dissipation bound)")
    ax.set(xlabel="r_g", ylabel="parameter", title=f"fitted φ and η (thesis Fig. 2.4)\n{tag}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    paths.append(save_figure(fig, out_dir / "fig2_4_phi_eta.png"))
    return paths


def fabric_figure(
    X: np.ndarray, A: np.ndarray, cfg: ObstacleChannel, path: str | pathlib.Path, title: str = ""
) -> pathlib.Path:
    """A map of the fabric round the towed cylinder: anisotropy λ₁ - λ₂ (colour), principal direction (bars).

    Args:
        X: sample points (n, 2) (:func:`granular_fem.scenes.obstacle_channel.fabric_samples`).
        A: fabric at the points (n, 2, 2).
        cfg: the :class:`~granular_fem.scenes.obstacle_channel.ObstacleChannel` (cylinder, extent).
        path: the PNG to write.
        title: figure title.
    """
    import matplotlib.tri as mtri
    from matplotlib.patches import Circle

    S = 2.0 * np.hypot(0.5 * (A[:, 0, 0] - A[:, 1, 1]), A[:, 0, 1])
    theta = 0.5 * np.arctan2(2.0 * A[:, 0, 1], A[:, 0, 0] - A[:, 1, 1])
    tri = mtri.Triangulation(X[:, 0], X[:, 1])
    xc, yc = cfg.centre
    mid = X[tri.triangles].mean(axis=1)
    tri.set_mask(np.hypot(mid[:, 0] - xc, mid[:, 1] - yc) < cfg.radius)
    fig = _figure(figsize=(min(16.0, 3.2 * cfg.length / cfg.height + 1.5), 3.6))
    ax = fig.subplots()
    im = ax.tripcolor(tri, S, shading="gouraud", cmap="viridis", vmin=0.0, vmax=max(S.max(), 1e-3))
    sel = np.argsort(X[:, 0] + 1e-3 * X[:, 1])[:: max(1, len(X) // 900)]
    u, v = S[sel] * np.cos(theta[sel]), S[sel] * np.sin(theta[sel])
    bars = {
        "headwidth": 0,
        "headlength": 0,
        "headaxislength": 0,
        "pivot": "mid",
        "scale": 40,
        "width": 0.0025,
    }
    ax.quiver(X[sel, 0], X[sel, 1], u, v, color="w", **bars)
    ax.add_patch(Circle((xc, yc), cfg.radius, color="0.5"))
    ax.set_aspect("equal")
    ax.set(xlim=(0.0, cfg.length), ylim=(0.0, cfg.height), xlabel="x [m] (flow →)", ylabel="y [m]")
    fig.colorbar(im, ax=ax, label="fabric anisotropy λ₁ - λ₂ [1]", shrink=0.9)
    ax.set_title(title or "fabric round the cylinder: anisotropy (colour), principal direction (bars)")
    return save_figure(fig, path, dpi=130)
