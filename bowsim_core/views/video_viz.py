"""The high-speed video beside the simulation in Rerun, and the comparison views.

The video: ``bowsim rrd --video``, ``bowsim compare VIDEO --track``, the live bridge's
``--video`` (:class:`LiveVideo`); layout in :mod:`bowsim_core.views.viz`. The comparison of a
run with a trace or a second run: :func:`log_comparison` (``bowsim compare --rrd``).

Frame i goes on the run's ``sim_time`` at start - lag + i / frame rate, the alignment that
:func:`bowsim_core.analysis.compare.compare` finds. An MP4 is logged as a Rerun video asset
(``AssetVideo``, a ``VideoFrameReference`` per frame), other videos as one image per frame.
Over the video: the tracking line, the tracked point (red) and the simulated point (blue: the
run's displacement at the probe, spec §12, in px along the line about the tracked mean);
beside it both displacements [mm] as time series under ``/video/<component>``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import rerun as rr

from bowsim_core.analysis import compare
from bowsim_core.analysis.compare import Comparison
from bowsim_core.analysis.video import LineTrack, load_geometry, open_video, track_video
from bowsim_core.errors import DataFileError, ParameterError
from bowsim_core.io.mcap_io import MessageLog
from bowsim_core.io.outputs import atomic_output
from bowsim_core.views.viz import (
    APPLICATION_ID,
    CONTACT,
    REGIME,
    SIM_TIME,
    STRING,
    VIDEO,
    comparison_blueprint,
)

TRACKED, SIMULATED = [214, 39, 40], [31, 119, 180]
STATUS = f"{VIDEO}/status"


def frame_times(result: Comparison, n_frames: int, frame_rate: float) -> np.ndarray:
    """Sim time [s] of each frame: ``start - lag + i / frame_rate``."""
    return (result.metrics["start_s"] - result.metrics["lag_s"]
            + np.arange(n_frames) / frame_rate)


def placement_line(video_path: str | os.PathLike, result: Comparison) -> str:
    """Return a line saying where the video goes.

    It gives its first frame's sim time, the placement note (``metrics["placement"]``), the lag
    and the correlation.
    """
    m = result.metrics
    return (f"{video_path} at sim time {frame_times(result, 1, 1.0)[0]:.6f} s "
            f"({m['placement']}; lag {m['lag_s'] * 1e3:+.4f} ms, correlation "
            f"{m['correlation']:.4f})")


def _along(angle_deg: float, xy: dict[str, np.ndarray]) -> np.ndarray | None:
    """Return the displacement a line measuring ``angle_deg`` sees, X cos + Y sin.

    None if a component it needs is missing.
    """
    w = {"x": math.cos(math.radians(angle_deg)), "y": math.sin(math.radians(angle_deg))}
    w = {k: v for k, v in w.items() if abs(v) > 1e-12}
    if not set(w) <= set(xy):
        return None
    return sum(v * xy[k] for k, v in w.items())


def log_video(rec: rr.RecordingStream, video_path: str | os.PathLike,
              geometry_path: str | os.PathLike, frame_rate: float,
              tracks: dict[str, LineTrack], result: Comparison) -> None:
    """Log the video, its tracking lines and points, and where it was placed.

    The video was tracked at ``frame_rate`` [Hz] into ``tracks``. Logged with it: the lines, the
    tracked and simulated points (see the module) and, at ``/video/status``,
    :func:`placement_line`.
    """
    rec.log(STATUS, rr.TextDocument(f"video {placement_line(video_path, result)}"), static=True)
    geom = load_geometry(geometry_path)
    n_frames = next(iter(tracks.values())).position.size  # one per frame tracked
    t = frame_times(result, n_frames, frame_rate)
    time_col = [rr.TimeColumn(SIM_TIME, duration=t)]
    if Path(video_path).suffix.lower() == ".mp4":
        asset = rr.AssetVideo(path=video_path)
        rec.log(VIDEO, asset, static=True)
        ts = asset.read_frame_timestamps_nanos()[:n_frames]
        rec.send_columns(VIDEO, indexes=[rr.TimeColumn(SIM_TIME, duration=t[:len(ts)])],
                         columns=rr.VideoFrameReference.columns_nanos(ts))
    else:
        for ti, img in zip(t, open_video(video_path).frames(), strict=True):
            rec.set_time(SIM_TIME, duration=float(ti))
            rec.log(VIDEO, rr.Image(np.clip(np.rint(img), 0, 65535).astype(np.uint16)))
    for c, (p0, p1) in geom.lines.items():
        a, b = np.asarray(p0) + 0.5, np.asarray(p1) + 0.5  # Rerun: pixel centres at +0.5
        u = (b - a) / np.hypot(*(b - a))
        rec.log(f"{VIDEO}/line_{c}", rr.LineStrips2D([[a, b]], colors=[[255, 200, 0]],
                                                    radii=[0.3]), static=True)
        s = tracks[c].position
        sim = _along(geom.angle(c), {k: np.interp(t, result.t, v)
                                     for k, v in result.reference.items()})
        pts = {"tracked": (s, TRACKED)}
        if sim is not None:
            pts["simulated"] = (s.mean() + (sim - sim.mean()) * 1e3 / geom.mm_per_px,
                                SIMULATED)
        for name, (pos, color) in pts.items():
            rec.log(f"{VIDEO}/{name}_{c}", rr.Points2D.from_fields(colors=[color], radii=[2.0]),
                    static=True)
            rec.send_columns(f"{VIDEO}/{name}_{c}", indexes=time_col,
                             columns=rr.Points2D.columns(positions=a + pos[:, None] * u))
            ent = f"{VIDEO}/{c}/{name}"
            rec.log(ent, rr.SeriesLines(names=[f"{name} {c} [mm]"], colors=[color]),
                    static=True)
            rec.send_columns(ent, indexes=time_col, columns=rr.Scalars.columns(
                scalars=(pos - s.mean()) * geom.mm_per_px))


class LiveVideo:
    """The video on the live Rerun bridge (``rerun_bridge --video VIDEO``).

    The video is tracked when the bridge starts. The run's probe motion, bow position and
    regime labels are kept (:class:`~bowsim_core.io.mcap_io.MessageLog`) until the video can be
    placed as ``bowsim compare`` places it: in a Helmholtz span at the trace's beta long enough
    for the video and the lag window (:func:`~bowsim_core.analysis.compare.helmholtz_start` on the
    labels so far: the first such span, centred in it as far as it has come), aligned by the
    compare lag. :meth:`add` then logs it (:func:`log_video`) and drops the kept messages. At
    the end of a run without such a span, :meth:`finish` places it over the whole run, or logs
    at ``/video/status`` why the video is not shown.

    :param types: topic -> message type of :data:`TOPICS`.
    :param max_lag: the lag window [s], as ``bowsim compare --max-lag``.
    """

    TOPICS = (STRING, CONTACT, REGIME)
    """What the placement reads."""
    CHECK_EVERY_S = 0.05
    """Sim time [s] between two placement attempts (each reads every label kept)."""

    def __init__(self, video_path: str | os.PathLike, geometry_path: str | os.PathLike | None,
                 types: dict[str, str], max_lag: float = 0.01):
        self.video_path, self.max_lag = str(video_path), max_lag
        self.geometry_path, self.trace, self.tracks = track_video(self.video_path, geometry_path)
        q = self.trace.quantity
        self._log: MessageLog | None = MessageLog(
            {t: types[t] for t in self.TOPICS},
            fields={STRING: (f"probe_{q}_x", f"probe_{q}_y"), CONTACT: ("beta",)})
        self._next_check = 0  # sample
        self._streak_from: int | None = None  # end sample: first label of this Helmholtz run
        self._long_streak = False  # a run of Helmholtz labels long enough since the last check
        self.status: str | None = None
        """What became of the video: where it went, or why it is not shown; None until then."""

    @property
    def components(self) -> tuple[str, ...]:
        """The tracked components (the layout's video views)."""
        return tuple(sorted(self.tracks))

    def add(self, rec: rr.RecordingStream, topic: str, msg: dict) -> str | None:
        """Take one decoded message; return :attr:`status` when it placed the video in ``rec``."""
        if self._log is None:
            return None
        self._log.add(topic, msg)
        if topic != REGIME:
            return None
        end, fs = int(msg["window_end_sample"]), float(msg["sample_rate"])
        duration = self.trace.time.size / self.trace.frame_rate
        if msg["regime_name"] != "helmholtz":
            self._streak_from = None
        elif self._streak_from is None:
            self._streak_from = end
        # what helmholtz_start needs at least (a long enough run of Helmholtz labels, at any
        # beta), so it reads the kept messages only when it can find something
        long_now = (self._streak_from is not None
                    and end / fs - self._streak_from / fs >= duration + 2 * self.max_lag)
        self._long_streak |= long_now
        if end < self._next_check:
            return None
        self._next_check = end + round(self.CHECK_EVERY_S * fs)
        if not self._long_streak:
            return None
        self._long_streak = long_now
        start = compare.helmholtz_start(self._log, duration, self.max_lag, self.trace.beta)
        if start is None:
            return None
        where = "the first Helmholtz span long enough" + (
            "" if self.trace.beta is None else f" at the trace's beta = {self.trace.beta:g}")
        try:
            return self._place(rec, start, where)
        except (ParameterError, DataFileError):  # the probe motion is not all here yet
            return None

    def finish(self, rec: rr.RecordingStream) -> tuple[bool, str]:
        """Place the video over the whole run at its end, if :meth:`add` did not.

        At the end of the run the video is placed as ``bowsim compare`` places it, or the log
        says why it is not shown. Returns whether it is shown, and :attr:`status`.
        """
        if self._log is not None:
            try:
                self._place(rec, None, None)
            except (ParameterError, DataFileError) as exc:
                self._log = None
                self.status = f"video {self.video_path} not shown: {exc}"
                rec.log(STATUS, rr.TextDocument(self.status), static=True)
                return False, self.status
        return True, self.status

    def _place(self, rec: rr.RecordingStream, start: float | None, where: str | None) -> str:
        res = compare.compare_trace(self._log, self.trace, start=start, max_lag=self.max_lag)
        if where is not None:
            res.metrics["placement"] = where
        self._log = None
        log_video(rec, self.video_path, self.geometry_path, self.trace.frame_rate, self.tracks,
                  res)
        self.status = f"video {placement_line(self.video_path, res)}"
        return self.status


def log_comparison(result: Comparison, rrd_path: str | os.PathLike, recording_id: str,
                   overlay: tuple | None = None) -> None:
    """Write the overlaid and side-by-side Rerun views of ``result`` to ``rrd_path``.

    The file appears only once complete. With ``overlay`` = (video path, geometry path, frame
    rate [Hz], line tracks) the video goes beside them (:func:`log_video`).
    """
    with atomic_output(rrd_path) as tmp:
        _log_comparison(result, tmp, recording_id, overlay)


def _log_comparison(result: Comparison, rrd_path: Path, recording_id: str,
                    overlay: tuple | None) -> None:
    comps = sorted(result.reference)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    rec.save(rrd_path, default_blueprint=comparison_blueprint(
        comps, result.labels, video=overlay is not None))
    if overlay is not None:
        log_video(rec, *overlay, result)
    frames = np.arange(result.t.size)
    idx = [rr.TimeColumn("frame", sequence=frames),
           rr.TimeColumn(SIM_TIME, duration=result.t)]
    # displacements about their means, as the metrics compare them (a tracking origin is
    # arbitrary, so the raw video trace would sit apart from the simulated one)
    centred = result.quantity == "displacement"
    unit = "m, about its mean" if centred else "m/s"
    for side, data, color in (("sim", result.reference, [31, 119, 180]),
                              ("video", result.other, [214, 39, 40])):
        label = result.labels[0] if side == "sim" else result.labels[1]
        shown = {c: np.asarray(data[c]) - (np.mean(data[c]) if centred else 0.0) for c in comps}
        for c in comps:
            ent = f"/compare/{side}/{c}"
            rec.log(ent, rr.SeriesLines(names=[f"{label} {c} [{unit}]"], colors=[color]),
                    static=True)
            rec.send_columns(ent, indexes=idx, columns=rr.Scalars.columns(scalars=shown[c]))
        if len(comps) == 2:
            rec.log(f"/compare/orbit/{side}", rr.LineStrips2D(
                [np.column_stack([shown["x"], shown["y"]]) * 1e3], colors=[color]), static=True)
    rec.log("/compare/metrics", rr.TextDocument(
        "```\n" + compare.format_metrics(result.metrics, result.labels) + "\n```",
        media_type="text/markdown"), static=True)
    rec.flush()
    rec.disconnect()
