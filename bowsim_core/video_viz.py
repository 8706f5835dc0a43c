"""The high-speed video beside the simulation in Rerun (``bowsim rrd --video``, ``bowsim
compare VIDEO --track``; layout in :mod:`bowsim_core.viz`).

Frame i goes on the run's ``sim_time`` at start - lag + i / frame rate, the alignment that
:func:`bowsim_core.compare.compare` finds. An MP4 is logged as a Rerun video asset
(``AssetVideo``, a ``VideoFrameReference`` per frame), other videos as one image per frame.
Over the video: the tracking line, the tracked point (red) and the simulated point (blue: the
run's displacement at the probe, spec §12, in px along the line about the tracked mean);
beside it both displacements [mm] as time series under ``/video/<component>``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import rerun as rr

from bowsim_core.compare import Comparison
from bowsim_core.video import LineTrack, load_geometry, open_video
from bowsim_core.viz import SIM_TIME, VIDEO

TRACKED, SIMULATED = [214, 39, 40], [31, 119, 180]


def frame_times(result: Comparison, n_frames: int, frame_rate: float) -> np.ndarray:
    """Sim time [s] of each frame: ``start - lag + i / frame_rate``."""
    return (result.metrics["start_s"] - result.metrics["lag_s"]
            + np.arange(n_frames) / frame_rate)


def log_video(rec: rr.RecordingStream, video_path: str | os.PathLike,
              geometry_path: str | os.PathLike, frame_rate: float,
              tracks: dict[str, LineTrack], result: Comparison) -> None:
    """Log the video (tracked at ``frame_rate`` [Hz] into ``tracks``), the lines and the
    tracked and simulated points (see the module)."""
    geom = load_geometry(geometry_path)
    vid = open_video(video_path)
    t = frame_times(result, vid.n_frames, frame_rate)
    time_col = [rr.TimeColumn(SIM_TIME, duration=t)]
    if Path(video_path).suffix.lower() == ".mp4":
        asset = rr.AssetVideo(path=video_path)
        rec.log(VIDEO, asset, static=True)
        ts = asset.read_frame_timestamps_nanos()[:vid.n_frames]
        rec.send_columns(VIDEO, indexes=[rr.TimeColumn(SIM_TIME, duration=t[:len(ts)])],
                         columns=rr.VideoFrameReference.columns_nanos(ts))
    else:
        for ti, img in zip(t, vid.frames(), strict=True):
            rec.set_time(SIM_TIME, duration=float(ti))
            rec.log(VIDEO, rr.Image(np.clip(np.rint(img), 0, 65535).astype(np.uint16)))
    for c, (p0, p1) in geom.lines.items():
        a, b = np.asarray(p0) + 0.5, np.asarray(p1) + 0.5  # Rerun: pixel centres at +0.5
        u = (b - a) / np.hypot(*(b - a))
        rec.log(f"{VIDEO}/line_{c}", rr.LineStrips2D([[a, b]], colors=[[255, 200, 0]],
                                                    radii=[0.3]), static=True)
        s = tracks[c].position
        sim = np.interp(t, result.t, result.reference[c]) if c in result.reference else None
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
