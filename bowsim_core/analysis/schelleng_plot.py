"""Schelleng diagrams (PNG and SVG): one map, two maps side by side, and their difference.

β is horizontal and the bow force vertical, both logarithmic; markers follow the seed's
Fig. 2 (spec §14 step 5): Helmholtz square, multiple slip ×, aperiodic +, ALF triangle,
Raman higher star, non-periodic/decaying (decayed, stuck, continuous slip, free) dot. Overlays
are the analytic bounds of spec §15.2 and the F_min/F_max extracted from the grid. Uses
matplotlib's Agg backend (no display needed).
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from bowsim_core.analysis.schelleng import SchellengMap  # noqa: E402
from bowsim_core.analysis.schelleng_bounds import analytic_bounds  # noqa: E402
from bowsim_core.io.outputs import atomic_output  # noqa: E402
from bowsim_core.model.params import ModelParams  # noqa: E402

__all__ = ["MARKERS", "plot_compare", "plot_map"]

MARKERS: dict[str, tuple[str, str, float, str]] = {
    "helmholtz": ("s", "tab:blue", 30.0, "Helmholtz"),
    "multiple_slip": ("x", "tab:red", 30.0, "multiple slip"),
    "aperiodic": ("+", "tab:green", 45.0, "aperiodic"),
    "alf": ("^", "tab:purple", 30.0, "ALF"),
    "raman_higher": ("*", "tab:orange", 55.0, "Raman higher"),
    "decayed": (".", "black", 20.0, "non-periodic/decaying"),
    "stuck": (".", "black", 20.0, "non-periodic/decaying"),
    "continuous_slip": (".", "black", 20.0, "non-periodic/decaying"),
    "free": (".", "black", 20.0, "non-periodic/decaying"),  # only at |v_b| < 1 mm/s
}
"""regime -> (matplotlib marker, colour, size, legend text), after the seed's Fig. 2."""

_CURVES = {
    "F_max_schelleng": ("F_max Schelleng (Z0)", "k", "--"),
    "F_max_hyperbolic": ("F_max hyperbolic (Z_c)", "k", "-"),
    "F_min_schelleng": ("F_min Schelleng (R = 1/Re Y_xx(f0))", "tab:gray", "--"),
    "F_min_woodhouse": ("F_min Woodhouse (Y_xx)", "tab:gray", "-"),
}


def _scatter(ax, smap: SchellengMap, cells=None, *, alpha=1.0, colour=None,
             legend=True) -> None:
    """One scatter call per regime, in the order of MARKERS (so legends are ordered alike)."""
    seen = set() if legend else {m[3] for m in MARKERS.values()}
    for regime, (marker, c, size, text) in MARKERS.items():
        pts = [(r["beta"], r["F"]) for r in smap.rows if r["regime"] == regime
               and (cells is None or (r["i"], r["j"]) in cells)]
        if not pts:
            continue
        kw = {"edgecolors": "none"} if marker not in "x+" else {}
        ax.scatter(*zip(*pts, strict=True), marker=marker, s=size, c=colour or c, alpha=alpha,
                   label=text if text not in seen else None, **kw)
        seen.add(text)


def _axes(ax, smap: SchellengMap, title: str) -> None:
    ax.set_xscale("log")
    ax.set_yscale("log")
    b, f = smap.betas, smap.forces
    ax.set_xlim(b[0] / 1.08, b[-1] * 1.08)
    ax.set_ylim(f[0] / 1.15, f[-1] * 1.15)
    xt = [v for v in (0.02, 0.03, 0.05, 0.07, 0.1, 0.15, 0.2, 0.3) if b[0] <= v <= b[-1]]
    yt = [v for v in (0.1, 0.2, 0.5, 1.0, 2.0, 5.0) if f[0] <= v <= f[-1]]
    ax.set_xticks(xt, [f"{v:g}" for v in xt])
    ax.set_yticks(yt, [f"{v:g}" for v in yt])
    ax.minorticks_off()
    ax.set_xlabel("β (relative bow position)")
    ax.set_ylabel("bow force F [N]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.2)


def _overlays(ax, smap: SchellengMap) -> None:
    cfg = smap.metadata.get("config", {})
    params = ModelParams.from_dict(cfg["params"]) if "params" in cfg else ModelParams()
    betas = np.geomspace(smap.betas[0], smap.betas[-1], 100)
    for name, values in analytic_bounds(params, betas, cfg.get("v_b", 0.05)).items():
        text, colour, style = _CURVES[name]
        ax.plot(betas, values, color=colour, ls=style, lw=1.0, label=text)
    bounds = smap.bounds()
    for values, slope, marker, colour, name in (
            (bounds.F_max, bounds.f_max_slope, "v-", "tab:cyan", "F_max"),
            (bounds.F_min, bounds.f_min_slope, "^-", "tab:olive", "F_min")):
        fit = f"slope {slope.slope:.2f}, {slope.n} columns" if slope.n >= 2 else "unresolved"
        ax.plot(smap.betas, values, marker, color=colour, ms=3, lw=0.8,
                label=f"grid {name} ({fit})")


def save_figure(fig, stem: str | os.PathLike) -> list[Path]:
    """Write ``fig`` as ``stem``.png and ``stem``.svg, close it and return the paths.

    Both are written atomically; the SVG without a date.
    """
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_name(stem.name + ".png"), stem.with_name(stem.name + ".svg")]
    for p in paths:
        with atomic_output(p) as tmp:
            fig.savefig(tmp, dpi=150, bbox_inches="tight", metadata={"Date": None}
                        if p.suffix == ".svg" else None)
    plt.close(fig)
    return paths


def _title(smap: SchellengMap, name: str | None) -> str:
    cfg = smap.metadata.get("config", {})
    feats = cfg.get("params", {}).get("features", {})
    fs = "on" if feats.get("forward_slip", True) else "off"
    head = name or cfg.get("preset") or "map"
    return (f"{head}: body {feats.get('body', '?')}, forward slip {fs}, "
            f"{smap.count('helmholtz')} Helmholtz, {smap.count('alf')} ALF")


def plot_map(smap: SchellengMap, stem: str | os.PathLike, *, name: str | None = None,
             overlays: bool = True) -> list[Path]:
    """Write the Schelleng diagram of one map to ``stem.png`` and ``stem.svg``.

    :param smap: the map.
    :param stem: output path without suffix.
    :param name: title prefix (default: the preset name).
    :param overlays: draw the §15.2 analytic bounds and the grid F_min/F_max.
    :returns: the written paths.
    """
    fig, ax = plt.subplots(figsize=(6.0, 5.2))
    _scatter(ax, smap)
    if overlays:
        _overlays(ax, smap)
    _axes(ax, smap, _title(smap, name))
    _legend(ax)
    return save_figure(fig, stem)


def _legend(ax) -> None:
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.8)


def plot_compare(a: SchellengMap, b: SchellengMap, stem: str | os.PathLike, *,
                 names: tuple[str, str] = ("A", "B")) -> list[Path]:
    """Side-by-side diagrams of two maps plus their difference, to ``stem.png``/``.svg``.

    The third panel shows map B's label at every cell whose label differs from map A's
    (A's label faint underneath) and a grey dot where they agree.

    :raises ValueError: if the two maps are on different grids.
    """
    if a.betas.shape != b.betas.shape or not (np.allclose(a.betas, b.betas)
                                              and np.allclose(a.forces, b.forces)):
        raise ValueError("plot_compare: the two maps are on different β × F grids")
    fig, axes = plt.subplots(1, 3, figsize=(17, 5.2), sharex=True, sharey=True)
    for ax, smap, name in zip(axes[:2], (a, b), names, strict=True):
        _scatter(ax, smap)
        _overlays(ax, smap)
        _axes(ax, smap, _title(smap, name))
    axes[1].legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3)
    la, lb = a.grid("regime", ""), b.grid("regime", "")
    differ = {(i, j) for i in range(la.shape[0]) for j in range(la.shape[1])
              if la[i, j] != lb[i, j]}
    same = [(a.betas[i], a.forces[j]) for i in range(la.shape[0]) for j in range(la.shape[1])
            if (i, j) not in differ]
    ax = axes[2]
    if same:
        ax.scatter(*zip(*same, strict=True), marker=".", s=8, c="lightgray", label="same label")
    _scatter(ax, a, differ, alpha=0.25, colour="gray", legend=False)
    _scatter(ax, b, differ)
    _axes(ax, b, f"{names[1]} where it differs from {names[0]}: {len(differ)} of "
              f"{la.size} cells")
    _legend(ax)
    return save_figure(fig, stem)
