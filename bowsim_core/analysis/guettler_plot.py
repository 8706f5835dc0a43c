"""Guettler diagrams (PNG and SVG): one diagram, or two side by side.

Acceleration a horizontal and force F vertical, both logarithmic. Colour: the transient's
length from the bow start to Helmholtz motion [ms] (grey: not reached in the run); white
squares: perfect attacks; contours at the 50 ms and 90 ms acceptance limits (Guettler &
Askenfelt 1997); lines: the wedge edges' fits through the origin, F = k·a (slope 1 on log
axes). A second panel shows the kind of pre-Helmholtz transient.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import BoundaryNorm, ListedColormap  # noqa: E402

from bowsim_core.analysis.guettler import KINDS  # noqa: E402
from bowsim_core.analysis.guettler_map import ACCEPT_S, GuettlerDiagram  # noqa: E402
from bowsim_core.analysis.schelleng_plot import save_figure  # noqa: E402

__all__ = ["plot_compare", "plot_diagram"]

KIND_COLOURS = ("white", "tab:red", "tab:blue", "tab:purple", "tab:green", "black")
"""Colour per `bowsim_core.analysis.guettler.KINDS` entry (none = perfect, prolonged, multiple slip,
both, aperiodic, no slip)."""
T_MAX_MS = 200.0
"""Top of the colour scale [ms]."""


def _edges(x: np.ndarray) -> np.ndarray:
    """Cell edges of a log-spaced grid (geometric midpoints)."""
    if x.size == 1:
        return np.array([x[0] / 1.2, x[0] * 1.2])
    m = np.sqrt(x[1:] * x[:-1])
    return np.concatenate(([x[0] ** 2 / m[0]], m, [x[-1] ** 2 / m[-1]]))


def _log_axes(ax, d: GuettlerDiagram) -> None:
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(_edges(d.accels)[[0, -1]])
    ax.set_ylim(_edges(d.forces)[[0, -1]])
    for axis, lim, ticks in ((ax.xaxis, d.accels, (0.2, 0.5, 1, 2, 5, 10)),
                             (ax.yaxis, d.forces, (0.05, 0.1, 0.2, 0.5, 1, 2))):
        axis.set_ticks([v for v in ticks if lim[0] <= v <= lim[-1]],
                       [f"{v:g}" for v in ticks if lim[0] <= v <= lim[-1]])
        axis.set_minor_locator(matplotlib.ticker.NullLocator())
    ax.set_xlabel("bow acceleration a [m/s²]")


def _title(d: GuettlerDiagram, name: str | None) -> str:
    cfg = d.metadata.get("config", {})
    n = int(d.perfect.sum())
    return (f"{name or cfg.get('preset') or 'diagram'}: β = {cfg.get('beta', math.nan):g}, "
            f"v_final = {cfg.get('v_final', math.nan):g} m/s; {n} perfect")


def _time_panel(ax, d: GuettlerDiagram, title: str):
    t_ms = d.grid("time_s") * 1e3
    reached = d.grid("reached") == 1
    ax.set_facecolor("0.75")  # not reached
    mesh = ax.pcolormesh(_edges(d.accels), _edges(d.forces),
                         np.ma.masked_invalid(np.where(reached, t_ms, np.nan)).T,
                         cmap="viridis_r", vmin=0.0, vmax=T_MAX_MS, shading="flat")
    if d.accels.size > 1 and d.forces.size > 1:
        filled = np.where(reached, t_ms, 10 * T_MAX_MS).T
        cs = ax.contour(d.accels, d.forces, filled, levels=[1e3 * s for s in ACCEPT_S],
                        colors=["white", "orange"], linewidths=1.2)
        ax.clabel(cs, fmt=lambda v: f"{v:.0f} ms", fontsize=7)
    p = d.perfect
    ii, jj = np.nonzero(p)
    ax.scatter(d.accels[ii], d.forces[jj], marker="s", s=22, facecolors="none",
               edgecolors="white", linewidths=1.2, label="perfect")
    a_line = np.geomspace(d.accels[0], d.accels[-1], 50)
    for (name, fit), style in zip(d.wedge().items(), ("--", "-"), strict=True):
        if fit.n >= 1 and math.isfinite(fit.k):
            ax.plot(a_line, fit.k * a_line, "w" if name == "upper" else "k", ls=style, lw=1,
                    label=f"{name} edge F = {fit.k:.3g}·a (n = {fit.n})")
    _log_axes(ax, d)
    ax.set_ylabel("bow force F [N]")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="lower right", framealpha=0.6)
    return mesh


def _kind_panel(ax, d: GuettlerDiagram) -> None:
    codes = d.grid("kind_code")
    cmap = ListedColormap(KIND_COLOURS)
    norm = BoundaryNorm(np.arange(len(KINDS) + 1) - 0.5, len(KINDS))
    ax.pcolormesh(_edges(d.accels), _edges(d.forces), np.ma.masked_invalid(codes).T,
                  cmap=cmap, norm=norm, shading="flat", edgecolors="0.85", linewidth=0.3)
    for k, (kind, c) in enumerate(zip(KINDS, KIND_COLOURS, strict=True)):
        n = int(np.sum(codes == k))
        ax.scatter([], [], marker="s", c=c, edgecolors="k", label=f"{kind} ({n})")
    _log_axes(ax, d)
    ax.set_title("kind of pre-Helmholtz transient", fontsize=9)
    ax.legend(fontsize=7, loc="lower right", framealpha=0.8)


def plot_diagram(d: GuettlerDiagram, stem: str | os.PathLike, *, name: str | None = None
                 ) -> list[Path]:
    """One diagram: transient length and kind side by side; returns the PNG and SVG paths."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 5), sharey=True)
    mesh = _time_panel(ax, d, _title(d, name))
    fig.colorbar(mesh, ax=ax, label="time to Helmholtz motion [ms]")
    _kind_panel(bx, d)
    return save_figure(fig, stem)


def plot_compare(a: GuettlerDiagram, b: GuettlerDiagram, stem: str | os.PathLike, *,
                 names: tuple[str, str] = ("A", "B")) -> list[Path]:
    """Two diagrams side by side (transient length), their kinds below."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 10), sharey=True)
    for col, (d, name) in enumerate(zip((a, b), names, strict=True)):
        mesh = _time_panel(axes[0, col], d, _title(d, name))
        _kind_panel(axes[1, col], d)
    fig.colorbar(mesh, ax=axes[0, :], label="time to Helmholtz motion [ms]")
    return save_figure(fig, stem)
