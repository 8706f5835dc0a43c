"""The gesture on the Schelleng plane (spec §15.1) and an attack on the Guettler plane in Rerun.

Two 2-D views in log coordinates, x = log10 β (or log10 a), y = −log10(F/N) (Rerun's y axis
points down, so more force is higher up), each over a background of discs, one per cell:
a Schelleng map of the run's features coloured by §14 label (``schelleng_plot.MARKERS``),
and a Guettler diagram coloured by transient length. Backgrounds are a given output
directory or the closest shipped one (the text below the plane says which). Each classifier
label is a point in its colour on the ``sample``/``sim_time`` timelines: on the Schelleng
plane at the gesture's (β, F_nom) at the end of its window (every point up to the cursor);
on the Guettler plane at the attack's measured (a, F)
(`bowsim_core.analysis.guettler.measure_attack`) for a run from rest. Used by
:class:`bowsim_core.views.viz.RunLogger` (the bridge node and ``bowsim rrd`` alike);
docs/schelleng.md and docs/guettler.md describe the views.
"""

from __future__ import annotations

import functools
import json
import math
import os
import re
import textwrap
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from matplotlib import colormaps
from matplotlib.colors import to_rgb

from bowsim_core.analysis import guettler_map
from bowsim_core.analysis.guettler import Attack, measure_attack
from bowsim_core.analysis.guettler_map import GuettlerDiagram, load_diagram
from bowsim_core.analysis.guettler_plot import T_MAX_MS
from bowsim_core.analysis.schelleng import PRESETS, SchellengMap, load_map, preset_params
from bowsim_core.analysis.schelleng_plot import MARKERS
from bowsim_core.errors import DataFileError
from bowsim_core.model.initial import REST
from bowsim_core.model.params import Features, ModelParams

PLANE = "/plane/schelleng"
MAP_ENTITY, AXES_ENTITY, GESTURE_ENTITY = f"{PLANE}/map", f"{PLANE}/axes", f"{PLANE}/gesture"
SHIPPED = Path(__file__).resolve().parents[2] / "docs" / "schelleng"
"""Shipped maps: ``SHIPPED/<preset>/`` (``metadata.json`` and ``map.csv``)."""
_UNKNOWN_RGB = (128, 128, 128)
MAP_ALPHA = 90
"""Opacity (of 255) of the map's cells: the gesture's points, opaque and drawn on top, stand out."""
_FEATURE_KEYS = ("body", "dual_polarization", "hair_longitudinal", "stick_modes", "torsion",
                 "bending_stiffness", "forward_slip")
BETA_TICKS, FORCE_TICKS = (0.02, 0.05, 0.1, 0.2), (0.1, 0.2, 0.5, 1.0, 2.0)
TEXT_WIDTH = 40
"""Characters per line of the text below a plane (it says what the background is)."""


def regime_rgb(regime: str) -> tuple[int, int, int]:
    """Return the classifier colour of ``regime`` (``MARKERS``) as 0-255 RGB; grey if none."""
    if regime not in MARKERS:
        return _UNKNOWN_RGB
    return tuple(int(round(255 * c)) for c in to_rgb(MARKERS[regime][1]))


def plane_xy(beta, force) -> np.ndarray:
    """(n, 2) view coordinates of β and F [N]: (log10 β, −log10 F)."""
    return np.column_stack([np.log10(beta), -np.log10(force)])


def view() -> rrb.Spatial2DView:
    """Return the plane's view: everything logged up to the time cursor on ``sim_time``."""
    return rrb.Spatial2DView(
        name="Schelleng plane: x = log10 beta, y = log10 F [N] upward", origin=PLANE,
        time_ranges=rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.infinite(),
                                         end=rrb.TimeRangeBoundary.cursor_relative()))


def log_axes(rec: rr.RecordingStream, entity: str, x_ticks, x_format: str, force_ticks,
             text: str) -> None:
    """Log static tick labels and a text for a plane with coordinates :func:`plane_xy`.

    The tick labels go below (``x_ticks``, ``x_format``) and left (``force_ticks`` [N]) of the
    plane, and ``text`` (wrapped) below them.
    """
    lo_x, lo_f = min(x_ticks) / 1.3, min(force_ticks) / 1.3
    lines = textwrap.wrap(text, TEXT_WIDTH)
    mid_x = math.sqrt(min(x_ticks) * max(x_ticks))
    ticks = [(x, lo_f, x_format.format(x)) for x in x_ticks] + [
        (lo_x, f, f"F={f:g} N") for f in force_ticks] + [
        (mid_x, lo_f / (1.5 * 1.2 ** len(lines)), "\n".join(lines))]
    rec.log(entity, rr.Points2D(plane_xy([t[0] for t in ticks], [t[1] for t in ticks]),
                                labels=[t[2] for t in ticks], radii=0.005,
                                colors=[(200, 200, 200)]), static=True)


def log_discs(rec: rr.RecordingStream, entity: str, x, force, colors, labels) -> None:
    """Log static background cells: a disc per grid point (x, F) of a log grid.

    Each disc touches its neighbours along the finer of the two steps, with hover ``labels``.
    """
    steps = [abs(np.diff(np.log10(np.unique(g)))[0]) for g in (x, force)
             if np.unique(g).size > 1]
    rec.log(entity, rr.Points2D(plane_xy(x, force), radii=0.5 * min(steps, default=0.1),
                                colors=colors, labels=labels, show_labels=False,
                                draw_order=10.0), static=True)


def _differences(a: Features, b: Features) -> list[str]:
    return [k for k in _FEATURE_KEYS if getattr(a, k) != getattr(b, k)]


def _match_text(diff: list[str]) -> str:
    """Say how a shipped background's features compare with the run's (``diff``: toggles)."""
    return ("matches the run's feature set" if not diff
            else "closest to the run, differs in " + ", ".join(diff))


def closest_shipped(features: Features, root: Path = SHIPPED) -> tuple[str, list[str]] | None:
    """Return the shipped preset closest to ``features`` and the toggles in which they differ.

    That is the preset whose features differ from ``features`` in the fewest toggles (the first
    of M1…M5 on a tie), and those differences; None if no map is shipped.
    """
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
        """Log the background map for a run with ``features``, and the axis ticks.

        The map is static: it replaces an earlier one.
        """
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
                text = f"map: shipped {name} ({PRESETS[name][0]}); " + _match_text(diff)
        if smap is not None:
            self._log_map(smap)
            text += f"; cells at v_b = {smap.metadata['config'].get('v_b', '?')} m/s"
        self.background = text
        log_axes(self.rec, AXES_ENTITY, BETA_TICKS, "β={:g}", FORCE_TICKS, text)

    def _log_map(self, smap: SchellengMap) -> None:
        """One disc per cell, centred on (β_i, F_j)."""
        rows = smap.rows
        log_discs(self.rec, MAP_ENTITY, [r["beta"] for r in rows], [r["F"] for r in rows],
                  [(*regime_rgb(r["regime"]), MAP_ALPHA) for r in rows],
                  [r["regime"] for r in rows])


    def add_controls(self, t: np.ndarray, beta: np.ndarray, force: np.ndarray) -> None:
        """Add gesture samples at times ``t`` [s] (increasing): β and F_nom [N].

        Times before the last ones (a restarted run counts from 0 again) drop the earlier
        samples.
        """
        if t.size and self._t.size and t[0] <= self._t[-1]:
            self._t, self._beta_force = self._t[:0], self._beta_force[:0]
        self._t = np.concatenate([self._t, t])
        self._beta_force = np.vstack([self._beta_force, np.column_stack([beta, force])])

    def log_labels(self, end_sample: np.ndarray, fs: float, names: list[str],
                   time_columns: Callable[[np.ndarray, float], list[rr.TimeColumn]]) -> None:
        """Log a point per label, at the gesture's last (β, F) before its window's end.

        The labels' windows end at samples ``end_sample`` (rate ``fs`` [Hz], stamped by
        ``time_columns``); each point is at the gesture's last (β, F) before the end (inside the
        window, so live and offline agree); labels before any gesture sample are skipped.
        """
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
        """Log the background for the default features if no run configuration was seen."""
        if self.background is None:
            self.set_features(ModelParams().features)


# --- the attack on the Guettler plane ---------------------------------------------------------
GUETTLER = "/plane/guettler"
G_MAP_ENTITY, G_AXES_ENTITY = f"{GUETTLER}/map", f"{GUETTLER}/axes"
ATTACK_ENTITY, ATTACK_CELL_ENTITY = f"{GUETTLER}/attack", f"{GUETTLER}/attack_cell"
SHIPPED_GUETTLER = SHIPPED.parent / "guettler"
"""Shipped diagrams: ``SHIPPED_GUETTLER/<preset>_b<β>.csv`` with ``.summary.json``."""
ACCEL_TICKS, G_FORCE_TICKS = (0.2, 0.5, 1.0, 2.0, 5.0), (0.05, 0.1, 0.2, 0.5, 1.0, 2.0)
_SHIPPED_NAME = re.compile(r"^(M\d)_b([0-9.]+)\.csv$")
_PERFECT_RGB = (255, 255, 255)
G_MAP_ALPHA = 170
"""Opacity (of 255) of the diagram's cells: higher than the Schelleng map's, since its
transient-length colours are dark, and the attack's single point is larger."""
ATTACK_RADIUS = 0.05
"""Radius of the attack's point [log10 units]: larger than a diagram cell."""
ATTACK_WAIT_S = 10.0
"""Gesture time after which a run from rest that has not played an attack is said not to
[s] [E]."""


def guettler_view() -> rrb.Spatial2DView:
    """Return the Guettler plane's view: latest at the time cursor.

    Showing the latest at the cursor gives the attack's point the colour of the label at the
    cursor.
    """
    return rrb.Spatial2DView(name="Guettler plane: x = log10 a [m/s^2], y = log10 F [N] upward",
                             origin=GUETTLER)


@functools.lru_cache(maxsize=8)
def load_shipped_diagram(path: str | os.PathLike) -> GuettlerDiagram:
    """Load a shipped diagram table (``docs/guettler/<preset>_b<β>.csv``) and its metadata.

    The metadata is the ``config`` of its ``.summary.json``. Each file is read once (cached:
    every view of a run, and every restart, asks again); the diagram returned is shared, so
    callers read it and never change it.

    :raises DataFileError: a missing or malformed file.
    """
    path = Path(path)
    rows = guettler_map.TABLE.parse(path)
    summary = path.with_suffix(".summary.json")
    try:
        meta = {"config": json.loads(summary.read_text())["config"]}
    except (OSError, ValueError, KeyError) as exc:
        raise DataFileError(str(summary), None, f"missing or malformed ({exc})") from None
    return GuettlerDiagram(np.unique([r["a"] for r in rows]), np.unique([r["F"] for r in rows]),
                           rows, meta)


def closest_diagram(features: Features, beta: float | None, root: Path = SHIPPED_GUETTLER
                    ) -> tuple[Path, str, list[str]] | None:
    """Return the shipped diagram closest to ``features`` and ``beta``.

    That is the diagram whose preset's features differ from ``features`` in the fewest toggles,
    then whose β is nearest ``beta`` (on a log scale; 0.1 if None): its path, preset and the
    differences; None if none is shipped.
    """
    found = []
    for path in sorted(root.glob("M*_b*.csv")) if root.is_dir() else ():
        m = _SHIPPED_NAME.match(path.name)
        if m and m.group(1) in PRESETS:
            diff = _differences(preset_params(m.group(1)).features, features)
            found.append((len(diff), abs(math.log(float(m.group(2)) / (beta or 0.1))),
                          path.name, path, m.group(1), diff))
    if not found:
        return None
    *_, path, name, diff = min(found)
    return path, name, diff


def transient_rgb(row: dict) -> tuple[int, int, int]:
    """Return the colour of a diagram cell.

    White for a perfect attack, grey where Helmholtz motion is not reached, else its transient
    length on ``viridis_r`` over [0, T_MAX_MS] ms (the figure's scale,
    `bowsim_core.analysis.guettler_plot`).
    """
    if row["perfect"]:
        return _PERFECT_RGB
    if not row["reached"]:
        return _UNKNOWN_RGB
    c = colormaps["viridis_r"](min(1e3 * row["time_s"] / T_MAX_MS, 1.0))
    return tuple(int(round(255 * x)) for x in c[:3])


def _cell_label(row: dict) -> str:
    if row["perfect"]:
        return "perfect"
    time = f"{1e3 * row['time_s']:.0f} ms" if row["reached"] else "not reached"
    return f"{time}, {row['kind']}"


class GuettlerPlaneLogger:
    """Log an attack's point on the (a, F) Guettler plane to ``rec`` (module docstring).

    A run is an attack when its ``/sim/config`` says it starts from rest and its gesture
    plays one (`bowsim_core.analysis.guettler.measure_attack`). Labels that arrive before that is
    known wait for it.

    :param rec: the recording stream.
    :param guettler_dir: a ``bowsim guettler`` output directory for the background (loaded
        now: a bad one raises ``DataFileError``); default: the closest shipped diagram.
    """

    def __init__(self, rec: rr.RecordingStream, guettler_dir: str | os.PathLike | None = None):
        self.rec = rec
        self.given = None if guettler_dir is None else (Path(guettler_dir),
                                                        load_diagram(guettler_dir))
        self.text: str | None = None
        self.points = 0
        self.features: Features | None = None
        self.initial: str | None = None
        self.attack: Attack | None = None
        self.why = ""
        self._t_last = -math.inf
        self._controls: list[np.ndarray] = []
        self._pending: list[tuple] = []

    def set_config(self, features: Features, initial: str) -> None:
        """Set a run's configuration (``initial``: its ``initial_condition``, "" if unrecorded)."""
        self.features, self.initial = features, initial
        self.attack, self.why = None, ""
        if initial != REST:
            start = f"the {initial}" if initial else "an unrecorded state"
            self._decide(None, f"the run starts from {start}, not from rest")
        else:
            self._log_background(None)
            self._measure()

    def add_controls(self, t, velocity, force, beta) -> None:
        """Add gesture samples at times ``t`` [s].

        Times before the last ones start a new run (whose configuration may come before or after
        them).
        """
        if t.size and t[0] <= self._t_last:
            self._controls, self._pending = [], []
            if self.initial == REST:
                self.attack, self.why = None, ""
                self._log_background(None)
        self._t_last = t[-1] if t.size else self._t_last
        if self.attack is None and not self.why:
            self._controls.append(np.vstack([t, velocity, force, beta]))
            self._measure()

    def _measure(self) -> None:
        if not self._controls:
            return
        t = self._controls[-1][0, -1] - self._controls[0][0, 0]
        if self.initial != REST:
            if t > ATTACK_WAIT_S:  # no configuration: keep only the last ATTACK_WAIT_S
                self._controls = self._controls[1:]
            return
        attack, why = measure_attack(*np.hstack(self._controls))
        if attack is None and not why and t > ATTACK_WAIT_S:
            why = f"the gesture has not played an attack within {ATTACK_WAIT_S:g} s"
        if attack is not None or why:
            self._decide(attack, why)

    def _decide(self, attack: Attack | None, why: str) -> None:
        self.attack, self.why = attack, why
        self._controls = []
        self._log_background(attack)
        if attack is not None:  # a white ring under the labels' points marks the attack
            self.rec.log(ATTACK_CELL_ENTITY, rr.Points2D(
                plane_xy([attack.a], [attack.F]), radii=ATTACK_RADIUS * 1.4,
                colors=[_PERFECT_RGB], draw_order=19.0), static=True)
        for pending in self._pending if attack is not None else ():
            self._log_points(*pending)
        self._pending = []

    def _log_background(self, attack: Attack | None) -> None:
        if attack is None:
            self.rec.log(ATTACK_CELL_ENTITY, rr.Clear(recursive=False), static=True)
        features = self.features or ModelParams().features
        if self.given is not None:
            path, diagram = self.given
            text = f"diagram: {path} (given)"
        else:
            pick = closest_diagram(features, attack.beta if attack else None)
            diagram = None if pick is None else load_shipped_diagram(pick[0])
            text = (f"no shipped Guettler diagram under {SHIPPED_GUETTLER}" if pick is None
                    else f"diagram: shipped {pick[0].stem} ({PRESETS[pick[1]][0]}); "
                    + _match_text(pick[2]))
        if diagram is not None:
            cfg = diagram.metadata.get("config", {})
            text += (f"; cells at beta = {cfg.get('beta', '?')}, v_final = "
                     f"{cfg.get('v_final', '?')} m/s")
            rows = diagram.rows
            log_discs(self.rec, G_MAP_ENTITY, [r["a"] for r in rows], [r["F"] for r in rows],
                      [(*transient_rgb(r), G_MAP_ALPHA) for r in rows],
                      [_cell_label(r) for r in rows])
        if attack is not None:
            text = (f"attack: a = {attack.a:.3g} m/s^2, F = {attack.F:.3g} N, beta = "
                    f"{attack.beta:.3g}, v_final = {attack.v_final:.3g} m/s; " + text)
        else:
            text = (f"not an attack: {self.why}; " if self.why
                    else "attack from rest: measuring a and F from the gesture; ") + text
        self.text = text
        log_axes(self.rec, G_AXES_ENTITY, ACCEL_TICKS, "a={:g}", G_FORCE_TICKS, text)

    def log_labels(self, end_sample: np.ndarray, fs: float, names: list[str],
                   time_columns: Callable[[np.ndarray, float], list[rr.TimeColumn]]) -> None:
        """Labels (as :meth:`PlaneLogger.log_labels`): a point each at the attack's (a, F)."""
        if self.attack is not None:
            self._log_points(end_sample, fs, names, time_columns)
        elif not self.why:
            self._pending.append((np.asarray(end_sample), fs, names, time_columns))

    def _log_points(self, end_sample, fs: float, names: list[str], time_columns) -> None:
        n = len(names)
        xy = plane_xy(np.full(n, self.attack.a), np.full(n, self.attack.F))
        self.rec.send_columns(
            ATTACK_ENTITY, indexes=time_columns(np.asarray(end_sample), fs),
            columns=rr.Points2D.columns(positions=xy, colors=[regime_rgb(m) for m in names],
                                        radii=np.full(n, ATTACK_RADIUS), labels=list(names),
                                        draw_order=np.full(n, 20.0)))
        self.points += n

    def finish(self) -> None:
        """Say what the run was if that is still open.

        That is a run with no configuration, or with an unfinished or motionless gesture.
        """
        if self.initial is None:
            self.why = "no run configuration (/sim/config) was seen"
            self._log_background(None)
        elif self.attack is None and not self.why:
            self.why = ("the gesture ends before its ramp does" if self._controls
                        else "no gesture samples were seen")
            self._log_background(None)
