"""``bowsim compare``: a run against a high-speed-video trace, a second run, or a video.

The comparison itself is `bowsim_core.analysis.compare`; its Rerun views are written by
`bowsim_core.views.video_viz.log_comparison` (docs/video.md).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from bowsim_core.analysis.compare import (
    PERIOD_FMIN,
    compare,
    compare_trace,
    format_metrics,
    motion_from_run,
    trim,
)
from bowsim_core.analysis.trace import load_trace
from bowsim_core.errors import ParameterError
from bowsim_core.io.mcap_io import RunReader
from bowsim_core.io.outputs import InputPath, OutputPath
from bowsim_core.views import viz
from bowsim_core.views.video_viz import log_comparison


def build_parser(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``bowsim compare``."""
    parser.add_argument("run", type=InputPath, help="simulated run (.mcap): the reference")
    parser.add_argument("other", type=InputPath,
                        help="video trace (.csv, see bowsim_core.analysis.trace), a second "
                             "run (.mcap), or with --track a video")
    parser.add_argument("--component", choices=("x", "y"), default="x",
                        help="component used for the alignment (default x)")
    parser.add_argument("--quantity", choices=("displacement", "velocity"), default=None,
                        help="compare displacement or velocity (default: the trace's quantity; "
                             "displacement for two runs)")
    parser.add_argument("--start", type=float, default=None,
                        help="run time [s] where the other's first frame goes before the lag "
                             "search (default for a trace: centred in the run's longest "
                             "Helmholtz span at the trace's beta, else in the run)")
    parser.add_argument("--max-lag", type=float, default=0.01,
                        help="lag window +- [s] with --no-period-lock")
    parser.add_argument("--period-lock", action=argparse.BooleanOptionalAction, default=True,
                        help="search the lag within +-P/2 only (P from the run; default), "
                             "or within +-max-lag")
    parser.add_argument("--track", type=InputPath, default=None, metavar="GEOMETRY.yaml",
                        help="the second argument is a video: track it with this geometry "
                             "sidecar (bowsim track) to <video>.trace.csv, then compare and "
                             "write the Rerun view with the video (default <video>.trace.rrd)")
    parser.add_argument("--rrd", type=OutputPath, default=None,
                        help="also write the Rerun comparison view")
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")


def _track(args: argparse.Namespace):
    """``--track``: the video tracked to ``<video>.trace.csv`` (and its confidence CSV)."""
    from bowsim_core.analysis import video

    out = video.default_paths(args.other)[1]
    tr, tracks = video.track_file(args.other, args.track, out)
    print(video.summary(tr, tracks) + f"\ntrace: {out}")
    return tr, tracks


def run(args: argparse.Namespace) -> int:
    """``bowsim compare RUN.mcap TRACE.csv|OTHER.mcap|VIDEO --track GEOMETRY.yaml``."""
    overlay = None
    if Path(args.other).suffix.lower() == ".mcap":
        if args.track is not None:
            raise ParameterError("track", args.track, "a video as the second argument",
                                 message=f"--track {args.track!r} needs a video as the second "
                                         f"argument, not the run {args.other!r}")
        q = args.quantity or "displacement"
        other = motion_from_run(args.other, q, label=Path(args.other).stem)
        ref = motion_from_run(args.run, q, label=Path(args.run).stem)
        margin = max(args.max_lag, 0.5 / PERIOD_FMIN) + 1.0 / other.fs
        other = trim(other, other.t0 + margin, other.t0 + other.duration - margin)
        placement, start = "--start", args.start
        if start is None:  # same sim-time placement: a lag is a real time shift
            placement, start = "the same sim time", other.t0
        res = compare(ref, other, component=args.component, start=start,
                      max_lag=args.max_lag, period_lock=args.period_lock)
        res.metrics["placement"] = placement
    else:
        if args.track is None:
            tr = load_trace(args.other)
        else:
            tr, tracks = _track(args)
            overlay = (args.other, args.track, tr.frame_rate, tracks)
        res = compare_trace(args.run, tr, quantity=args.quantity, component=args.component,
                            start=args.start, max_lag=args.max_lag,
                            period_lock=args.period_lock)
    rrd = args.rrd
    if rrd is None and overlay is not None:
        from bowsim_core.analysis.video import default_paths

        rrd = default_paths(args.other)[1].with_suffix(".rrd")
    if rrd:
        viz.ensure_analytics_disabled()
        with RunReader(args.run) as r:
            rid = r.metadata().get("bowsim", {}).get("run_id") or Path(args.run).stem
        log_comparison(res, rrd, rid, overlay)
    if args.json:
        print(json.dumps(res.metrics, indent=1, sort_keys=True))
    else:
        print(f"{res.labels[1]} vs {res.labels[0]}: {res.quantity} {res.component}, "
              f"{res.metrics['frames']} frames at {res.fs:g} Hz")
        print(format_metrics(res.metrics, res.labels))
        if rrd:
            viz.print_open_command(rrd)
    return 0
