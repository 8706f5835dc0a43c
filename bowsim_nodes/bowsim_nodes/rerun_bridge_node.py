"""The ``rerun_bridge`` node: live bowsim topics into a Rerun recording.

Raw subscriptions (ros-integration.md §1.10), decoded by ``mcap_io.CdrDecoder``, are logged by
``viz.RunLogger`` as ``bowsim rrd`` logs a file (§3), stamped from the messages, never from
arrival (style lesson 9). The sink is Rerun's usual flags (``rr.script_add_args``: ``--spawn``
by default, ``--serve``, ``--connect [--url]``, ``--save FILE.rrd``, ``--headless``)::

    ros2 run bowsim_nodes rerun_bridge --save run.rrd
    python -m bowsim_nodes.rerun_bridge_node --serve --full-rate --ros-args -p use_sim_time:=true
    ros2 run bowsim_nodes rerun_bridge --video clip.mp4 [--track clip.track.yaml]

Design notes: docs/modules.md (`bowsim_nodes/bowsim_nodes/rerun_bridge_node.py`).
"""

from __future__ import annotations

import sys

import rerun as rr
from rclpy.node import Node

from bowsim_core.cli import ArgumentParser, one_line, rrd
from bowsim_core.errors import DataFileError, ParameterError
from bowsim_core.io.mcap_io import CdrDecoder
from bowsim_core.views import viz
from bowsim_core.views.video_viz import LiveVideo
from bowsim_nodes import spin
from bowsim_nodes.messages import message_class
from bowsim_nodes.qos import TOPICS

#: Topics shown live (the MCAP keeps everything).
BRIDGED = (viz.STRING, viz.BRIDGE, viz.CONTACT, viz.CONTROLS, viz.REGIME, viz.REGIME_CHANGE,
           viz.CONFIG)


class RerunBridgeNode(Node):
    """Log the bowsim topics to ``rec`` (see the module docstring).

    :param rec: the Rerun recording stream (its sink is set up by the caller).
    :param full_rate: log every sample of the audio-rate series (default: envelopes).
    :param schelleng: a ``bowsim schelleng`` directory behind the Schelleng plane (default:
        the closest shipped map).
    :param guettler: a ``bowsim guettler`` directory behind the Guettler plane (default: the
        closest shipped diagram).
    :param video: a tracked video to place beside the run (its components must be in the
        layout sent to ``rec``: ``viz.blueprint(video=video.components)``).
    """

    def __init__(self, rec: rr.RecordingStream, full_rate: bool = False,
                 schelleng: str | None = None, video: LiveVideo | None = None,
                 guettler: str | None = None, **kwargs):
        super().__init__("rerun_bridge", **kwargs)
        self.rec, self.video = rec, video
        self.logger = viz.RunLogger(rec, full_rate=full_rate, announce_orbit=True,
                                    schelleng=schelleng, guettler=guettler,
                                    video=() if video is None else video.components)
        self.received = {t: 0 for t in BRIDGED}
        self._decoders = {t: CdrDecoder(TOPICS[t][0]) for t in BRIDGED}
        for topic in BRIDGED:
            type_name, qos = TOPICS[topic]
            self.create_subscription(message_class(type_name), topic,
                                     lambda data, t=topic: self._on_message(t, data), qos,
                                     raw=True)

    def _on_message(self, topic: str, data: bytes) -> None:
        msg = self._decoders[topic].decode(data)
        self.logger.log_message(topic, msg)
        self.received[topic] += 1
        if self.video is not None and (placed := self.video.add(self.rec, topic, msg)):
            self.get_logger().info(placed)

    def destroy_node(self) -> None:
        """Send the last envelope bins (and the video, if not placed yet), then destroy the node.

        The video is sent only if the run did not place it yet.
        """
        self.logger.finish()
        if self.video is not None and self.video.status is None:
            shown, status = self.video.finish(self.rec)
            (self.get_logger().info if shown else self.get_logger().warning)(status)
        super().destroy_node()


def main(args=None) -> int:
    """Entry point: Rerun flags first, ROS arguments after ``--ros-args``."""
    argv = list(sys.argv[1:] if args is None else args)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    parser = ArgumentParser(prog="rerun_bridge", description=__doc__.split("\n")[0])
    parser.add_argument("--full-rate", action="store_true",
                        help="log every sample of the audio-rate series (default: min/max "
                             f"envelopes per {viz.ENVELOPE_S * 1e3:g} ms)")
    rrd.add_plane_arguments(parser)
    rrd.add_video_arguments(parser, "beside the run once it has a Helmholtz span for it")
    rr.script_add_args(parser)
    opts = parser.parse_args(argv)
    if opts.track is not None and opts.video is None:
        parser.error(f"--track {opts.track!r} needs --video")
    viz.ensure_analytics_disabled()
    video = None
    if opts.video is not None:  # tracked before a viewer starts
        try:
            video = LiveVideo(opts.video, opts.track, {t: TOPICS[t][0] for t in LiveVideo.TOPICS})
        except (ParameterError, DataFileError, OSError) as exc:
            print(f"rerun_bridge: error: {one_line(str(exc), {})}", file=sys.stderr)
            return 1
    rec = rr.script_setup(opts, viz.APPLICATION_ID, default_blueprint=viz.blueprint(
        video=() if video is None else video.components))
    try:
        return spin.run([lambda: RerunBridgeNode(rec, full_rate=opts.full_rate,
                                                 schelleng=opts.schelleng, video=video,
                                                 guettler=opts.guettler)],
                        [sys.argv[0], *ros_args])
    finally:
        rr.script_teardown(opts)


if __name__ == "__main__":
    raise SystemExit(main())
