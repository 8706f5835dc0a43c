"""``bowsim rrd``: a recorded run to Rerun, with the regime timeline and the open command.

The conversion is `bowsim_core.views.viz.mcap_to_rrd`; with ``--video`` the video is tracked
and aligned (`bowsim_core.analysis.compare`) and shown beside the run
(`bowsim_core.views.video_viz`). The bridge node shares the plane and video options.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from bowsim_core.errors import ParameterError, plural
from bowsim_core.io.mcap_io import RunReader
from bowsim_core.io.outputs import InputPath, OutputError, OutputPath, same_file
from bowsim_core.views import plane
from bowsim_core.views.viz import (
    ENVELOPE_S,
    FULL_RATE_SUFFIX,
    ConversionReport,
    ensure_analytics_disabled,
    format_regime_timeline,
    mcap_to_rrd,
    print_open_command,
    regime_timeline,
)


def build_parser(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``bowsim rrd``."""
    parser.add_argument("run", type=InputPath, help="recorded run (.mcap)")
    parser.add_argument("-o", "--output", type=OutputPath, required=True,
                        help=".rrd file to write")
    parser.add_argument("--full-rate", type=OutputPath, default=None, metavar="FULL.rrd",
                        help="also write every sample of the audio-rate series to this file "
                             f"(recording '<run id>{FULL_RATE_SUFFIX}'); the -o file has "
                             f"min/max envelopes per {ENVELOPE_S * 1e3:g} ms")
    add_video_arguments(parser, "beside the run")
    add_plane_arguments(parser)


def add_video_arguments(parser: argparse.ArgumentParser, where: str) -> None:
    """Add ``--video VIDEO [--track GEOMETRY.yaml]`` of ``bowsim rrd`` and the bridge node.

    The video is shown ``where``.
    """
    parser.add_argument("--video", type=InputPath, default=None,
                        help="a high-speed video (MP4, AVI, folder or glob of frames) to show "
                             f"{where}, tracked and aligned as bowsim compare --track")
    parser.add_argument("--track", type=InputPath, default=None, metavar="GEOMETRY.yaml",
                        help="geometry sidecar of --video (default <video>.track.yaml)")


def add_plane_arguments(parser: argparse.ArgumentParser) -> None:
    """``--schelleng DIR`` and ``--guettler DIR`` of ``bowsim rrd`` and the bridge node."""
    parser.add_argument("--schelleng", type=InputPath, default=None, metavar="DIR",
                        help="bowsim schelleng output behind the Schelleng-plane view "
                             f"(default: the closest shipped map under {plane.SHIPPED})")
    parser.add_argument("--guettler", type=InputPath, default=None, metavar="DIR",
                        help="bowsim guettler output behind the Guettler-plane view of an "
                             "attack from rest (default: the closest shipped diagram under "
                             f"{plane.SHIPPED_GUETTLER})")


def report_run(mcap_path: str | os.PathLike, rrd_path: str | os.PathLike, *,
               full_rate_path: str | os.PathLike | None = None,
               video: str | None = None, geometry: str | os.PathLike | None = None,
               schelleng: str | os.PathLike | None = None,
               guettler: str | os.PathLike | None = None) -> ConversionReport:
    """Convert a run to ``.rrd`` (and the full-rate ``.rrd``) and print what to open.

    Prints its regime timeline, the file paths and the command that opens it in Rerun (what
    ``bowsim rrd`` and ``make demo`` show); with ``video`` (tracked with ``geometry``, default
    ``<video>.track.yaml``) the video beside the run, aligned by the compare lag; ``schelleng``
    and ``guettler`` as `mcap_to_rrd`.
    """
    shown = None
    if video is not None:
        from bowsim_core.analysis import compare
        from bowsim_core.analysis.video import track_video
        from bowsim_core.views import video_viz

        gpath, tr, tracks = track_video(video, geometry)
        res = compare.compare_trace(mcap_path, tr)
        print(f"video:  {video_viz.placement_line(video, res)}")
        shown = (tuple(sorted(tracks)), lambda rec: video_viz.log_video(
            rec, video, gpath, tr.frame_rate, tracks, res))
    rep = mcap_to_rrd(mcap_path, rrd_path, full_rate_path=full_rate_path, video=shown,
                      schelleng=schelleng, guettler=guettler)
    with RunReader(mcap_path) as reader:
        print(format_regime_timeline(regime_timeline(reader)))
    print(f"run:    {Path(mcap_path).resolve()}")
    print(f"rerun:  {rep.rrd_path.resolve()} (recording {rep.recording_id}, {rep.samples} "
          f"scalar samples at display rate, {rep.labels} regime labels, {rep.orbits} orbit "
          "strips)")
    print(f"        Schelleng plane: {plural(rep.plane_points, 'label')} on the gesture's path; "
          f"{rep.background}")
    print(f"        Guettler plane: {plural(rep.attack_points, 'label')} at the attack's point; "
          f"{rep.attack}")
    if rep.full_rate_path is not None:
        print(f"        {rep.full_rate_path.resolve()} (recording "
              f"{rep.recording_id}{FULL_RATE_SUFFIX}: every sample; open both files and pick "
              "it in the recordings list)")
    print_open_command(rep.rrd_path)
    return rep


def run(args: argparse.Namespace) -> int:
    """``bowsim rrd RUN.mcap -o RUN.rrd [--full-rate FULL.rrd] [--video VIDEO]``."""
    if args.full_rate is not None and same_file(args.full_rate, args.output):
        raise OutputError(f"--full-rate {args.full_rate!r} is the -o file; choose another path")
    if args.track is not None and args.video is None:
        raise ParameterError("track", args.track, "with --video", message=f"--track "
                             f"{args.track!r} needs --video (allowed: only with --video)")
    ensure_analytics_disabled()
    report_run(args.run, args.output, full_rate_path=args.full_rate, video=args.video,
               geometry=args.track, schelleng=args.schelleng, guettler=args.guettler)
    return 0
