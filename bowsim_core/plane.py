"""The gesture on the Schelleng plane (spec §15.1) in Rerun, live and offline.

A 2-D view of the (β, F) plane in log-transformed coordinates: x = log10 β, y = −log10(F/N)
(Rerun's 2-D y axis points down, so more force is higher up). The background is a Schelleng
map of the run's feature set as coloured discs, one per cell (β_i, F_j), by §14 label with the
colours of ``schelleng_plot.MARKERS``: a ``bowsim schelleng`` output directory, or the
shipped map under ``docs/schelleng/<preset>/`` closest to the run's features (which one is
written in the view). Over it, each classifier label is a point at the gesture's (β, F_nom)
at the end of the label's window, in its colour, on the ``sample``/``sim_time`` timelines;
the view shows every point up to the time cursor. Used by :class:`bowsim_core.viz.RunLogger`
(the bridge node and ``bowsim rrd`` alike).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from matplotlib.colors import to_rgb

from bowsim_core.params import Features, ModelParams
from bowsim_core.schelleng import PRESETS, SchellengMap, load_map, preset_params
from bowsim_core.schelleng_plot import MARKERS

PLANE = "/plane/schelleng"
MAP_ENTITY, AXES_ENTITY, GESTURE_ENTITY = f"{PLANE}/map", f"{PLANE}/axes", f"{PLANE}/gesture"
SHIPPED = Path(__file__).resolve().parents[1] / "docs" / "schelleng"
"""Shipped maps: ``SHIPPED/<preset>/`` (``metadata.json`` and ``map.csv``)."""
_UNKNOWN_RGB = (128, 128, 128)
MAP_ALPHA = 90
"""Opacity (of 255) of the map's cells: the gesture's points, opaque and drawn on top, stand out."""
_FEATURE_KEYS = ("body", "dual_polarization", "hair_longitudinal", "stick_modes", "torsion",
                 "bending_stiffness", "forward_slip")
BETA_TICKS, FORCE_TICKS = (0.02, 0.05, 0.1, 0.2), (0.1, 0.2, 0.5, 1.0, 2.0)


def regime_rgb(regime: str) -> tuple[int, int, int]:
    """The classifier colour of ``regime`` (``MARKERS``) as 0-255 RGB; grey if none."""
    if regime not in MARKERS:
        return _UNKNOWN_RGB
    return tuple(int(round(255 * c)) for c in to_rgb(MARKERS[regime][1]))


def plane_xy(beta, force) -> np.ndarray:
    """(n, 2) view coordinates of β and F [N]: (log10 β, −log10 F)."""
    return np.column_stack([np.log10(beta), -np.log10(force)])


def view() -> rrb.Spatial2DView:
    """The plane's view: everything logged up to the time cursor on ``sim_time``."""
    return rrb.Spatial2DView(
        name="Schelleng plane: x = log10 beta, y = log10 F [N] upward", origin=PLANE,
        time_ranges=rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.infinite(),
                                         end=rrb.TimeRangeBoundary.cursor_relative()))


def _differences(a: Features, b: Features) -> list[str]:
    return [k for k in _FEATURE_KEYS if getattr(a, k) != getattr(b, k)]


def closest_shipped(features: Features, root: Path = SHIPPED) -> tuple[str, list[str]] | None:
    """The shipped preset whose features differ from ``features`` in the fewest toggles (the
    first of M1…M5 on a tie) and those differences; None if no map is shipped."""
    found = [(len(d), name, d) for name in PRESETS if (root / name / "map.csv").is_file()
             for d in [_differences(preset_params(name).features, features)]]
    if not found:
        return None
    _, name, diff = min(found, key=lambda f: f[0])
    return name, diff


class PlaneLogger:
    """Log the Schelleng plane to ``rec`` (see the module docstring).

    :param rec: the recording stream.
    :param schelleng_dir: a ``bowsim schelleng`` output directory for the background (loaded
        now: a bad one raises ``DataFileError``); default: the closest shipped map, chosen
        from the run's features when :meth:`set_features` is called (or by :meth:`finish`).
    """

    def __init__(self, rec: rr.RecordingStream, schelleng_dir: str | os.PathLike | None = None):
        self.rec = rec
        self.given = None if schelleng_dir is None else (Path(schelleng_dir),
                                                         load_map(schelleng_dir))
        self.background: str | None = None
        self.points = 0
        self._t = np.zeros(0)
        self._beta_force = np.zeros((0, 2))

    def set_features(self, features: Features) -> None:
        """Log the background map for a run with ``features`` (static: replaces an earlier
        one) and the axis ticks."""
        if self.given is not None:
            path, smap = self.given
            text = f"map: {path} (given)"
        else:
            pick = closest_shipped(features)
            if pick is None:
                smap, text = None, f"no shipped Schelleng map under {SHIPPED}"
            else:
                name, diff = pick
                smap = load_map(SHIPPED / name)
                text = f"map: shipped {name} ({PRESETS[name][0]}); " + (
                    "matches the run's feature set" if not diff
                    else "closest to the run, differs in " + ", ".join(diff))
        if smap is not None:
            self._log_map(smap)
            text += f"; cells at v_b = {smap.metadata['config'].get('v_b', '?')} m/s"
        self.background = text
        self._log_axes(text)

    def _log_map(self, smap: SchellengMap) -> None:
        """One disc per cell, centred on (β_i, F_j), touching its neighbours on the log grid."""
        rows = smap.rows
        steps = [abs(np.diff(np.log10(g))[0]) for g in (smap.betas, smap.forces) if g.size > 1]
        self.rec.log(MAP_ENTITY, rr.Points2D(
            plane_xy([r["beta"] for r in rows], [r["F"] for r in rows]),
            radii=0.5 * min(steps, default=0.1),
            colors=[(*regime_rgb(r["regime"]), MAP_ALPHA) for r in rows],
            labels=[r["regime"] for r in rows], show_labels=False, draw_order=10.0), static=True)

    def _log_axes(self, text: str) -> None:
        """Tick labels below and left of the plane, and ``text`` above it."""
        lo_b, lo_f = min(BETA_TICKS) / 1.3, min(FORCE_TICKS) / 1.3
        ticks = [(b, lo_f, f"β={b:g}") for b in BETA_TICKS] + [
            (lo_b, f, f"F={f:g} N") for f in FORCE_TICKS] + [(min(BETA_TICKS),
                                                              max(FORCE_TICKS) * 1.6, text)]
        self.rec.log(AXES_ENTITY, rr.Points2D(
            plane_xy([t[0] for t in ticks], [t[1] for t in ticks]),
            labels=[t[2] for t in ticks], radii=0.005, colors=[(200, 200, 200)]), static=True)

    def add_controls(self, t: np.ndarray, beta: np.ndarray, force: np.ndarray) -> None:
        """Gesture samples at times ``t`` [s] (increasing): β and F_nom [N]. Times before the
        last ones (a restarted run counts from 0 again) drop the earlier samples."""
        if t.size and self._t.size and t[0] <= self._t[-1]:
            self._t, self._beta_force = self._t[:0], self._beta_force[:0]
        self._t = np.concatenate([self._t, t])
        self._beta_force = np.vstack([self._beta_force, np.column_stack([beta, force])])

    def log_labels(self, end_sample: np.ndarray, fs: float, names: list[str],
                   time_columns: Callable[[np.ndarray, float], list[rr.TimeColumn]]) -> None:
        """Points for labels whose windows end at samples ``end_sample`` (rate ``fs`` [Hz],
        stamped by ``time_columns``), at the gesture's last (β, F) before each (inside the
        window, so live and offline agree); labels before any gesture sample are skipped."""
        k = np.searchsorted(self._t, np.asarray(end_sample) / fs, side="left") - 1
        ok = np.flatnonzero(k >= 0)
        if ok.size == 0:
            return
        bf = self._beta_force[k[ok]]
        self.rec.send_columns(
            GESTURE_ENTITY, indexes=time_columns(np.asarray(end_sample)[ok], fs),
            columns=rr.Points2D.columns(positions=plane_xy(bf[:, 0], bf[:, 1]),
                                        colors=[regime_rgb(names[i]) for i in ok],
                                        radii=np.full(ok.size, 0.015),
                                        draw_order=np.full(ok.size, 20.0)))
        self.points += ok.size
        keep = int(k.max())  # later labels end later: they never look further back
        self._t, self._beta_force = self._t[keep:], self._beta_force[keep:]

    def finish(self) -> None:
        """The background for the default features if no run configuration was seen."""
        if self.background is None:
            self.set_features(ModelParams().features)
