"""Rerun views of bowsim runs: the one blueprint module (ros-integration.md §3).

The live bridge (``bowsim_nodes.rerun_bridge_node``) and ``bowsim rrd RUN.mcap -o RUN.rrd``
both log through :class:`RunLogger`, so a live session and a converted file look the same:
string, bridge and contact series, F_eff against F_nom and V_bEff against v_b, the gesture's
F, v_b and beta (an axis each, and on the Schelleng plane, :mod:`.plane`), the regime track and
the X-Y orbit (only with a Y signal). Blocks go through ``send_columns`` on the ``sample``
(exact output-rate index) and ``sim_time`` (ns) timelines (§3.2). The audio-rate series are
min/max envelopes per :data:`ENVELOPE_S` (two rows per bin, at its first sample); every sample
goes to a second recording ``<run id>-full`` (or the bridge's ``--full-rate``), the gesture is
logged in full, and the MCAP stays the complete archive (§3.4). :func:`read_rrd` reads an
``.rrd`` back (``rerun.chunk.RrdReader``, §3.6); analytics stay off (§3.8).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable, Iterable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from bowsim_core.errors import DataFileError, plural
from bowsim_core.io.mcap_io import BlockSeries, RunReader
from bowsim_core.io.outputs import atomic_output
from bowsim_core.io.topics import BRIDGE_TOPIC as BRIDGE
from bowsim_core.io.topics import CONFIG_TOPIC as CONFIG
from bowsim_core.io.topics import CONTACT_TOPIC as CONTACT
from bowsim_core.io.topics import CONTROLS_TOPIC as CONTROLS
from bowsim_core.io.topics import REGIME_CHANGE_TOPIC as REGIME_CHANGE
from bowsim_core.io.topics import REGIME_TOPIC as REGIME
from bowsim_core.io.topics import STRING_TOPIC as STRING
from bowsim_core.model.params import ModelParams
from bowsim_core.views import plane

APPLICATION_ID = "bowsim"
SAMPLE, SIM_TIME = "sample", "sim_time"
ORBIT = "/string/orbit"
VIDEO = "/video"
REGIME_ENTITY = "/classifier/regime"
CHANGES_ENTITY = "/classifier/changes"
#: Sample rate assumed for the ``sample`` timeline of the gesture until a signal block is seen.
DEFAULT_OUTPUT_RATE = 44100.0
#: Envelope bin of the display-rate series [s] (a 1600 px plot of the 6.3 s demo has 4 ms
#: per pixel): ``round(fs * ENVELOPE_S)`` samples, aligned to multiples of it.
ENVELOPE_S = 1e-3
#: Suffix of the full-rate recording's id.
FULL_RATE_SUFFIX = "-full"


@dataclass(frozen=True)
class Series:
    """One Rerun entity: ``fields`` of ``topic`` as ``len(fields)`` scalar series."""

    entity: str
    topic: str
    fields: tuple[str, ...]
    names: tuple[str, ...]
    unit: str


SERIES: tuple[Series, ...] = (
    Series("/string/bow_point_velocity", STRING, ("bow_point_velocity", "torsion_velocity"),
           ("v_tr", "w"), "m/s"),
    Series("/string/probe_velocity", STRING, ("probe_velocity_x", "probe_velocity_y"),
           ("v_x", "v_y"), "m/s"),
    Series("/string/probe_displacement", STRING,
           ("probe_displacement_x", "probe_displacement_y"), ("x", "y"), "m"),
    Series("/bridge/force", BRIDGE, ("force_x", "force_y"), ("F_br,X", "F_br,Y"), "N"),
    Series("/bridge/velocity", BRIDGE, ("velocity_x", "velocity_y"), ("V_XB", "V_YB"), "m/s"),
    Series("/contact/velocity", CONTACT, ("sliding_velocity", "contact_velocity"), ("s", "v_c"),
           "m/s"),
    Series("/contact/friction_force", CONTACT, ("friction_force",), ("f",), "N"),
    Series("/contact/state", CONTACT, ("state",), ("state (0 stick, 1 slip-, 2 slip+, 3 free)",),
           "1"),
    Series("/contact/force", CONTACT, ("effective_force", "nominal_force"), ("F_eff", "F_nom"),
           "N"),
    Series("/contact/bow_velocity", CONTACT, ("effective_bow_velocity", "nominal_bow_velocity"),
           ("V_bEff", "v_b"), "m/s"),
    Series("/gesture/force", CONTROLS, ("force",), ("F_nom",), "N"),
    Series("/gesture/velocity", CONTROLS, ("velocity",), ("v_b",), "m/s"),
    Series("/gesture/beta", CONTROLS, ("beta",), ("beta",), "1"),
)
_COLORS = ([31, 119, 180], [255, 127, 14])


def blueprint(orbit: bool = False, video: tuple[str, ...] = ()) -> rrb.Blueprint:
    """Return the run layout: the signals on the left, the other views on the right.

    Signals on the left; the X-Y orbit (with ``orbit``: the run has a Y signal), the gesture on
    the Schelleng plane (:mod:`.plane`), regime track, gesture F, v_b and beta (an axis each)
    and the regime changes on the right; with ``video`` (its tracked components) the video first
    (:func:`video_views`). The time cursor opens paused at the start of ``sim_time``.
    """
    def ts(name: str, entities: Iterable[str]) -> rrb.TimeSeriesView:
        ents = list(entities)
        return rrb.TimeSeriesView(name=name, origin="/", contents=[f"+ {e}" for e in ents],
                                  plot_legend=rrb.PlotLegend(visible=True))

    right = [rrb.StateTimelineView(name="Regime", origin=REGIME_ENTITY),
             ts("Gesture: bow force F_nom [N]", ["/gesture/force"]),
             ts("Gesture: bow speed v_b [m/s]", ["/gesture/velocity"]),
             ts("Gesture: bow position beta", ["/gesture/beta"]),
             rrb.TextLogView(name="Regime changes", origin=CHANGES_ENTITY,
                             columns=rrb.TextLogColumns(timeline_columns=[SIM_TIME],
                                                        text_log_columns=["body"]))]
    shares = [1, 1, 1, 1, 2]
    right.insert(0, rrb.Horizontal(plane.view(), plane.guettler_view(), column_shares=[3, 2]))
    shares.insert(0, 4)
    if orbit:
        right.insert(0, rrb.Spatial2DView(name="X-Y orbit at the probe [mm]", origin=ORBIT))
        shares.insert(0, 3)
    if video:
        right[:0] = video_views(list(video))
        shares[:0] = [3] + [2] * len(video)

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                ts("String at the bow and probe", ["/string/bow_point_velocity",
                                                   "/string/probe_velocity"]),
                ts("Bridge force", ["/bridge/force"]),
                ts("Contact: sliding and contact velocity", ["/contact/velocity"]),
                ts("Contact state and friction", ["/contact/state",
                                                  "/contact/friction_force"]),
                ts("F_eff vs F_nom", ["/contact/force"]),
                ts("V_bEff vs v_b", ["/contact/bow_velocity"]),
            ),
            rrb.Vertical(*right, row_shares=shares),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=SIM_TIME, play_state="paused"),
    )


def video_views(components: list[str]) -> list:
    """Return the video views: the video and, per component, its displacements.

    The high-speed video with its tracking lines and points, and per component the tracked and
    simulated displacement (:mod:`bowsim_core.views.video_viz`).
    """
    return [rrb.Spatial2DView(name="High-speed video: tracked (red), simulated (blue)",
                              origin=VIDEO),
            *(rrb.TimeSeriesView(name=f"{c} at the tracked point [mm]", origin=f"{VIDEO}/{c}",
                                 plot_legend=rrb.PlotLegend(visible=True))
              for c in components)]


def comparison_blueprint(components: list[str], labels: tuple[str, str],
                         video: bool = False) -> rrb.Blueprint:
    """Return the comparison layout of simulation and video (or a second run).

    They are overlaid per component, and side by side; with ``video`` the video itself
    (:func:`video_views`).
    """
    ref, other = labels
    overlay = [rrb.TimeSeriesView(name=f"{c}: {ref} and {other} overlaid", origin="/compare",
                                  contents=[f"+ /compare/sim/{c}", f"+ /compare/video/{c}"],
                                  plot_legend=rrb.PlotLegend(visible=True)) for c in components]
    side = rrb.Horizontal(
        rrb.TimeSeriesView(name=ref, origin="/compare/sim"),
        rrb.TimeSeriesView(name=other, origin="/compare/video"), column_shares=[1, 1])
    right = [rrb.TextDocumentView(name="Metrics", origin="/compare/metrics")]
    if len(components) == 2:
        right.insert(0, rrb.Spatial2DView(name="X-Y orbits [mm]", origin="/compare/orbit"))
    if video:
        right[:0] = video_views(components)
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*overlay, side), rrb.Vertical(*right),
                       column_shares=[3, 1]),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"))


def _time_columns(sample: np.ndarray, fs: float) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(SAMPLE, sequence=sample),
            rr.TimeColumn(SIM_TIME, duration=sample / fs)]


def envelope_bin(fs: float) -> int:
    """Return the samples per envelope bin at ``fs`` [Hz] (:data:`ENVELOPE_S`).

    1 or 2 mean no gain.
    """
    return max(1, int(round(fs * ENVELOPE_S)))


def envelope(sample: np.ndarray, values: np.ndarray, bin_len: int
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compute the min/max of ``values`` per bin of ``bin_len`` samples.

    ``values`` has rows of samples ``sample`` (increasing). Gives the bin indices
    ``sample // bin_len`` present, and the minima and maxima (one row per bin, a column per
    series).
    """
    bins = np.asarray(sample, dtype=np.int64) // bin_len
    starts = np.flatnonzero(np.r_[True, bins[1:] != bins[:-1]])
    return (bins[starts], np.minimum.reduceat(values, starts, axis=0),
            np.maximum.reduceat(values, starts, axis=0))


@dataclass
class _Bin:
    """The last envelope bin of a topic, kept open until a later sample arrives."""

    index: int
    fs: float
    lo: np.ndarray
    hi: np.ndarray


class RunLogger:
    """Log bowsim messages or whole block series to a Rerun recording.

    The messages are decoded to dicts by :class:`~bowsim_core.io.mcap_io.CdrDecoder`; the block
    series are whole :class:`~bowsim_core.io.mcap_io.BlockSeries`.

    :param rec: the recording stream.
    :param full_rate: log every sample of the audio-rate series; default: their min/max
        envelopes per :data:`ENVELOPE_S` (call :meth:`finish` at the end for the last bin).
    :param announce_orbit: send the blueprint with the orbit panel when the first block with
        a Y signal arrives (live: the layout is sent before any data).
    :param schelleng: background of the Schelleng plane
        (:class:`~bowsim_core.views.plane.PlaneLogger`).
    :param guettler: background of the Guettler plane
        (:class:`~bowsim_core.views.plane.GuettlerPlaneLogger`).
    :param video: the tracked components of a video in the layout (:func:`blueprint`).
    """

    def __init__(self, rec: rr.RecordingStream, full_rate: bool = False,
                 announce_orbit: bool = False, schelleng: str | os.PathLike | None = None,
                 video: tuple[str, ...] = (), guettler: str | os.PathLike | None = None):
        self.rec = rec
        self.video = video
        self.plane = plane.PlaneLogger(rec, schelleng)
        self.guettler = plane.GuettlerPlaneLogger(rec, guettler)
        self.full_rate = bool(full_rate)
        self.announce_orbit = announce_orbit
        self.output_rate = DEFAULT_OUTPUT_RATE
        self.samples_logged = 0
        self.orbits = 0
        self._by_topic: dict[str, list[Series]] = {}
        self._open: dict[str, _Bin] = {}
        for s in SERIES:
            self._by_topic.setdefault(s.topic, []).append(s)
        for s in SERIES:
            colors = _COLORS[:len(s.fields)]
            rec.log(s.entity, rr.SeriesLines(names=[f"{n} [{s.unit}]" for n in s.names],
                                             colors=colors, widths=[1.0] * len(s.fields)),
                    static=True)

    def _send(self, topic: str, cols: list[rr.TimeColumn], block: np.ndarray) -> None:
        """Columns ``block`` (rows x every field of ``topic``) to the topic's entities."""
        j = 0
        for s in self._by_topic.get(topic, ()):
            k = len(s.fields)
            self.rec.send_columns(s.entity, indexes=cols,
                                  columns=rr.Scalars.columns(scalars=block[:, j:j + k]))
            self.samples_logged += block.shape[0] * k
            j += k

    def log_signals(self, topic: str, sample: np.ndarray, fs: float,
                    arrays: dict[str, np.ndarray]) -> None:
        """Send the series of ``topic`` for samples ``sample`` at rate ``fs`` [Hz].

        The samples are int64 and increasing. Sent are every sample, or the envelope bins
        completed by them (see the class).
        """
        sample = np.asarray(sample, dtype=np.int64)
        if topic not in self._by_topic or sample.size == 0:
            return
        block = np.column_stack([np.asarray(arrays[f], dtype=np.float64)
                                 for s in self._by_topic[topic] for f in s.fields])
        if topic == CONTROLS:  # control-rate samples on the output-rate sample timeline
            t = sample / fs
            beta, force, velocity = (np.asarray(arrays[k], dtype=np.float64)
                                     for k in ("beta", "force", "velocity"))
            self.plane.add_controls(t, beta, force)
            self.guettler.add_controls(t, velocity, force, beta)
            index = np.rint(t * self.output_rate).astype(np.int64)
            self._send(topic, [rr.TimeColumn(SAMPLE, sequence=index),
                               rr.TimeColumn(SIM_TIME, duration=t)], block)
            return
        self.output_rate = fs
        bin_len = envelope_bin(fs)
        if self.full_rate or bin_len <= 2:
            self._send(topic, _time_columns(sample, fs), block)
            return
        idx, lo, hi = envelope(sample, block, bin_len)
        last = self._open.pop(topic, None)
        if last is not None and last.index == idx[0] and last.fs == fs:
            lo[0], hi[0] = np.minimum(lo[0], last.lo), np.maximum(hi[0], last.hi)
        elif last is not None:
            self._send_bins(topic, np.array([last.index]), last.fs, last.lo[None],
                            last.hi[None])
        self._open[topic] = _Bin(int(idx[-1]), fs, lo[-1], hi[-1])
        self._send_bins(topic, idx[:-1], fs, lo[:-1], hi[:-1])

    def _send_bins(self, topic: str, idx: np.ndarray, fs: float, lo: np.ndarray,
                   hi: np.ndarray) -> None:
        """Two rows per bin, min then max, both at the bin's first sample."""
        if idx.size == 0:
            return
        first = np.repeat(idx * envelope_bin(fs), 2)
        rows = np.empty((2 * lo.shape[0], lo.shape[1]))
        rows[0::2], rows[1::2] = lo, hi
        self._send(topic, _time_columns(first, fs), rows)

    def finish(self) -> None:
        """Send the envelope bins still open (the end of the run), and finish both planes.

        The Schelleng plane gets its map if no run configuration came; the Guettler plane says
        what it shows if that is still open.
        """
        self.plane.finish()
        self.guettler.finish()
        for topic, b in list(self._open.items()):
            self._send_bins(topic, np.array([b.index]), b.fs, b.lo[None], b.hi[None])
        self._open.clear()

    def _orbit(self, sample: np.ndarray, fs: float, arrays: dict[str, np.ndarray]) -> None:
        """Log one X-Y strip [mm] per block of ``/sim/string`` (at its first sample).

        Only for blocks with a Y signal (without dual polarisation Y is zero).
        """
        x = np.asarray(arrays["probe_displacement_x"]) * 1e3
        y = np.asarray(arrays["probe_displacement_y"]) * 1e3
        ok = np.isfinite(x) & np.isfinite(y)
        if not (y[ok] != 0).any():
            return
        if self.orbits == 0 and self.announce_orbit:
            self.rec.send_blueprint(blueprint(orbit=True, video=self.video))
        self.orbits += 1
        self.rec.set_time(SAMPLE, sequence=int(sample[0]))
        self.rec.set_time(SIM_TIME, duration=float(sample[0] / fs))
        self.rec.log(ORBIT, rr.LineStrips2D([np.column_stack([x[ok], y[ok]])],
                                            colors=[_COLORS[0]], radii=[0.002]))

    def log_message(self, topic: str, msg: dict[str, Any]) -> None:
        """Log one decoded message of any bowsim topic (unknown topics are ignored)."""
        if topic in (STRING, BRIDGE, CONTACT, CONTROLS):
            rate = msg.get("sample_rate", msg.get("control_rate"))
            n = len(msg[self._by_topic[topic][0].fields[0]])
            sample = int(msg["first_sample"]) + np.arange(n)
            self.log_signals(topic, sample, float(rate), msg)
            if topic == STRING:
                self._orbit(sample, float(rate), msg)
                self.rec.log("/string/probe_position",
                             rr.TextDocument(f"probe at {msg['probe_position']:.4f} m from the "
                                             "bridge"), static=True)
        elif topic == REGIME:
            self.log_regimes(np.array([msg["window_end_sample"]]), float(msg["sample_rate"]),
                             [msg["regime_name"]])
        elif topic == REGIME_CHANGE:
            end = int(msg["window_end_sample"])
            self.rec.set_time(SAMPLE, sequence=end)
            self.rec.set_time(SIM_TIME, duration=end / float(msg["sample_rate"]))
            self.rec.log(CHANGES_ENTITY, rr.TextLog(
                f"{msg['regime_name']} (q={msg['period_ratio']:.3f}, "
                f"k={msg['slips_per_period']:.2f}, d={msg['slip_duty']:.3f}, "
                f"confidence={msg['confidence']:.2f})"))
        elif topic == CONFIG:
            features = ModelParams.from_yaml(msg.get("parameters_yaml") or "{}").features
            self.plane.set_features(features)
            self.guettler.set_config(features, msg.get("initial_condition", ""))
            self.rec.log("/config", rr.TextDocument(_config_text(msg), media_type="text/markdown"),
                         static=True)

    def log_regimes(self, end_sample: np.ndarray, fs: float, names: list[str]) -> None:
        """Log regime labels as a state track and as points on the Schelleng and Guettler planes.

        They are stamped at each window's end sample.
        """
        end_sample = np.asarray(end_sample, dtype=np.int64)
        self.rec.send_columns(REGIME_ENTITY, indexes=_time_columns(end_sample, fs),
                              columns=rr.StateChange.columns(state=list(names)))
        self.plane.log_labels(end_sample, fs, list(names), _time_columns)
        self.guettler.log_labels(end_sample, fs, list(names), _time_columns)

    def log_series(self, series: BlockSeries) -> None:
        """Log a whole block topic (concatenated by the reader); gap samples are left out."""
        idx = np.flatnonzero(series.valid)
        arrays = {k: v[idx] for k, v in series.signals.items()}
        sample = series.first_sample + idx
        self.log_signals(series.topic, sample, series.sample_rate, arrays)
        if series.topic == STRING:
            self._orbits(series)

    def _orbits(self, series: BlockSeries) -> None:
        bounds = series.block_first_samples - series.first_sample
        ends = np.append(bounds[1:], series.n_samples)
        for b, e in zip(bounds, ends, strict=True):
            if series.valid[b]:
                self._orbit(series.sample_index[b:e], series.sample_rate,
                            {k: series.signals[k][b:e] for k in
                             ("probe_displacement_x", "probe_displacement_y")})


def _config_text(cfg: dict[str, Any]) -> str:
    keys = ("run_id", "software_version", "git_revision", "body", "dual_polarization",
            "sample_rate", "output_sample_rate", "gesture_source", "initial_condition")
    lines = [f"* **{k}**: {cfg[k]}" for k in keys if k in cfg]
    return "# Run configuration\n\n" + "\n".join(lines) + (
        "\n\n```yaml\n" + cfg.get("parameters_yaml", "") + "\n```\n")


# ---------------------------------------------------------------------------------------------
# Offline conversion MCAP -> RRD


@dataclass(frozen=True)
class RegimeSpan:
    """A run of equal regime labels: windows ending in ``[start_s, end_s]`` [s]."""

    regime: str
    start_s: float
    end_s: float
    windows: int


def regime_timeline(reader: RunReader, topic: str = REGIME) -> list[RegimeSpan]:
    """Consecutive equal labels of ``topic`` merged into spans (empty if no labels)."""
    if topic not in reader.topics:
        return []
    tab = reader.table(topic)
    if not tab:
        return []
    t = tab["window_end_sample"] / tab["sample_rate"]
    names = [str(n) for n in tab["regime_name"]]
    spans: list[RegimeSpan] = []
    for i, name in enumerate(names):
        if spans and spans[-1].regime == name:
            s = spans[-1]
            spans[-1] = RegimeSpan(name, s.start_s, float(t[i]), s.windows + 1)
        else:
            spans.append(RegimeSpan(name, float(t[i]), float(t[i]), 1))
    return spans


def format_regime_timeline(spans: list[RegimeSpan]) -> str:
    """Human-readable table of regime spans."""
    if not spans:
        return "regime timeline: no /classifier/regime labels in the run"
    rows = [f"  {s.start_s:8.3f} s - {s.end_s:8.3f} s  {s.regime:<16s} "
            f"({plural(s.windows, 'window')})"
            for s in spans]
    return "regime timeline (window end times):\n" + "\n".join(rows)


@dataclass(frozen=True)
class ConversionReport:
    """What :func:`mcap_to_rrd` wrote."""

    rrd_path: Path
    recording_id: str
    samples: int           # scalar values logged at display rate (rows x series)
    labels: int
    orbits: int
    full_rate_path: Path | None = None
    plane_points: int = 0               # labels drawn on the Schelleng plane
    background: str = ""                # which Schelleng map is behind them
    attack_points: int = 0              # labels drawn on the Guettler plane
    attack: str = ""                    # the attack and the Guettler diagram behind it


def _run_id(reader: RunReader) -> str:
    prov = reader.metadata().get("bowsim", {})
    if prov.get("run_id"):
        return prov["run_id"]
    if CONFIG in reader.topics:
        msgs = reader.messages(CONFIG)
        if msgs:
            return str(msgs[-1]["run_id"])
    return Path(str(reader.path)).stem


def mcap_to_rrd(mcap_path: str | os.PathLike, rrd_path: str | os.PathLike, *,
                full_rate_path: str | os.PathLike | None = None,
                video: tuple[tuple[str, ...], Callable[[rr.RecordingStream], None]] | None = None,
                schelleng: str | os.PathLike | None = None,
                guettler: str | os.PathLike | None = None) -> ConversionReport:
    """Convert a recorded run to an ``.rrd`` at display rate with the bowsim blueprint.

    The blueprint has the orbit panel only if the run has a Y signal; optionally the full-rate
    recording is written too. The recording id is the run id, so a video trace logged by
    ``bowsim compare`` with the same id merges with it in the viewer (§3.1); the full-rate one
    is ``<run id>-full``, same application and blueprint, one click away in the viewer's
    recording list when both files are open. Each file appears only once complete
    (:func:`~bowsim_core.io.outputs.atomic_output`). ``video`` = (components, log function):
    the function logs a video into the display-rate recording, the layout shows it.
    ``schelleng``: a ``bowsim schelleng`` output directory behind the Schelleng plane, and
    ``guettler`` a ``bowsim guettler`` one behind the Guettler plane (default: the closest
    shipped ones, :mod:`.plane`).
    """
    rrd_path = Path(rrd_path)
    with RunReader(mcap_path) as reader, ExitStack() as stack:
        run_id = _run_id(reader)
        series = {t: reader.segments(t) for t in (STRING, BRIDGE, CONTACT, CONTROLS)
                  if t in reader.topics and reader.message_count(t)}  # signals first: rate
        has_y = any((seg.signals["probe_displacement_y"][seg.valid] != 0).any()
                    for seg in series.get(STRING, ()))
        loggers = []
        for path, full in ((rrd_path, False), (full_rate_path, True)):
            if path is not None:
                rec = rr.RecordingStream(APPLICATION_ID, recording_id=run_id + (
                    FULL_RATE_SUFFIX if full else ""))
                rec.save(stack.enter_context(atomic_output(path)), default_blueprint=blueprint(
                    orbit=has_y, video=video[0] if video and not full else ()))
                loggers.append(RunLogger(rec, full_rate=full, schelleng=schelleng,
                                         guettler=guettler))
        for m in reader.messages(CONFIG) if CONFIG in reader.topics else ():
            for log in loggers:  # first: the Guettler plane needs the initial condition
                log.log_message(CONFIG, m)
        for segs in series.values():
            for seg in segs:
                for log in loggers:
                    log.log_series(seg)
        labels = 0
        if REGIME in reader.topics and reader.message_count(REGIME):
            tab = reader.table(REGIME)
            labels = len(tab["regime_name"])
            for log in loggers:
                log.log_regimes(tab["window_end_sample"], float(tab["sample_rate"][0]),
                                [str(n) for n in tab["regime_name"]])
        if REGIME_CHANGE in reader.topics:
            for m in reader.messages(REGIME_CHANGE):
                for log in loggers:
                    log.log_message(REGIME_CHANGE, m)
        if video is not None:
            video[1](loggers[0].rec)
        for log in loggers:
            log.finish()
            log.rec.flush()
            log.rec.disconnect()
    return ConversionReport(rrd_path, run_id, loggers[0].samples_logged, labels,
                            loggers[0].orbits,
                            None if full_rate_path is None else Path(full_rate_path),
                            loggers[0].plane.points, loggers[0].plane.background or "",
                            loggers[0].guettler.points, loggers[0].guettler.text or "")


# ---------------------------------------------------------------------------------------------
# Reading .rrd files back (the API moved three times; keep it in this one helper, §3.6)


@dataclass
class RrdEntity:
    """Rows logged to one entity of an ``.rrd`` (non-static chunks)."""

    rows: int
    timelines: dict[str, np.ndarray]
    components: set[str]
    scalars: np.ndarray | None = None   # (rows, k) for Scalars entities
    positions: np.ndarray | None = None  # (points, 2) for Points2D entities
    colors: np.ndarray | None = None     # (points,) packed 0xRRGGBBAA for Points2D entities


def read_rrd(path: str | os.PathLike) -> tuple[list[str], dict[str, RrdEntity]]:
    """Return the recording ids and, per entity path, the rows, timelines [int64] and scalars.

    The scalars are the entity's scalar values.
    """
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.is_file():
        raise DataFileError(path, None, "no such .rrd file")
    try:
        rd = RrdReader(str(path))
        rec_ids = [str(getattr(r, "recording_id", r)) for r in rd.recordings()]
        chunks = list(rd.stream().to_chunks())
    except Exception as exc:  # noqa: BLE001 (rerun raises assorted types for bad files)
        raise DataFileError(path, None, f"not a readable .rrd file ({exc})") from exc
    out: dict[str, RrdEntity] = {}
    for c in chunks:
        if c.is_static:
            continue
        rb = c.to_record_batch()
        ent = out.setdefault(str(c.entity_path), RrdEntity(0, {}, set()))
        ent.rows += c.num_rows
        for name in c.timeline_names:
            col = rb.column(name).cast("int64").to_numpy()
            ent.timelines[name] = np.concatenate([ent.timelines.get(name, np.zeros(0, np.int64)),
                                                  col])
        for field in rb.schema.names:
            if ":" in field:
                ent.components.add(field)
            if field.endswith("Scalars:scalars"):
                vals = np.array(rb.column(field).to_pylist(), dtype=np.float64)
                vals = vals.reshape(len(vals), -1)
                ent.scalars = vals if ent.scalars is None else np.vstack([ent.scalars, vals])
            for name, attr, shape in (("Points2D:positions", "positions", (-1, 2)),
                                      ("Points2D:colors", "colors", (-1,))):
                if field == name:
                    vals = np.array([v for row in rb.column(field).to_pylist() for v in row],
                                    dtype=np.float64).reshape(shape)
                    old = getattr(ent, attr)
                    setattr(ent, attr, vals if old is None else np.concatenate([old, vals]))
    return rec_ids, out


def _components(chunks) -> dict[str, dict[str, list]]:
    """Per entity of ``chunks`` its components and their values (a list per row)."""
    ents: dict[str, dict[str, list]] = {}
    for c in chunks:
        rb = c.to_record_batch()
        comps = ents.setdefault(str(c.entity_path), {})
        for name in rb.schema.names:
            if ":" in name:
                comps.setdefault(name, []).extend(rb.column(name).to_pylist())
    return ents


def read_rrd_static(path: str | os.PathLike) -> dict[str, dict[str, list]]:
    """Return the static data of an ``.rrd`` (the recording's).

    Per entity: its components and values.
    """
    from rerun.chunk import RrdReader

    rd = RrdReader(str(path))
    return _components([c for c in rd.stream().to_chunks() if c.is_static])


def read_rrd_blueprint(path: str | os.PathLike) -> list[dict[str, dict[str, list]]]:
    """Return the blueprints stored in an ``.rrd`` (one per blueprint store, in no fixed order).

    Each gives, per blueprint entity (``/view/<id>``, ``/container/<id>``, ``/time_panel``,
    ...), its components (e.g. ``ViewBlueprint:display_name``) and their values.
    """
    from rerun.chunk import RrdReader

    rd = RrdReader(str(path))
    return [_components(rd.stream(store=store).to_chunks()) for store in rd.blueprints()]


# ---------------------------------------------------------------------------------------------
# Analytics, open command


def ensure_analytics_disabled() -> None:
    """Turn Rerun analytics off (``rerun analytics disable``) unless already off (§3.8)."""
    cfg_dir = Path(os.environ.get("XDG_CONFIG_HOME", Path.home() / ".config")) / "rerun"
    try:
        if json.loads((cfg_dir / "analytics.json").read_text()).get("analytics_enabled") is False:
            return
    except (OSError, ValueError):
        pass
    exe = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if exe:
        subprocess.run([exe, "analytics", "disable"], capture_output=True, timeout=30,
                       check=False)


def open_command(rrd_path: str | os.PathLike) -> str:
    """Return the shell command that opens ``rrd_path`` in the Rerun viewer of this environment."""
    venv_rerun = Path(sys.executable).parent / "rerun"
    exe = str(venv_rerun) if venv_rerun.is_file() else "rerun"
    return f"{exe} {Path(rrd_path).resolve()}"


def print_open_command(rrd_path: str | os.PathLike) -> str:
    """Print (and return) the command that opens the ``.rrd`` in Rerun."""
    cmd = open_command(rrd_path)
    print(f"open in Rerun:  {cmd}")
    print("                (no display here? add --web-viewer and open the printed URL)")
    return cmd
