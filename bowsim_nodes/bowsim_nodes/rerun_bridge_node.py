"""The ``rerun_bridge`` node: live bowsim topics into a Rerun recording.

Raw subscriptions (ros-integration.md §1.10) are decoded with
:class:`bowsim_core.mcap_io.CdrDecoder` and logged by :class:`bowsim_core.viz.RunLogger`, the
same logger and blueprint as the offline converter ``bowsim rrd`` (§3): sample blocks go
through ``send_columns`` on the ``sample`` / ``sim_time`` timelines, timestamps come from the
messages, never from arrival (style lesson 9). The sink is chosen with Rerun's usual flags
(``rr.script_add_args``: ``--spawn`` is the default without a flag, ``--serve``, ``--connect
[--url]``, ``--save FILE.rrd``, ``--headless``, ``--stdout``)::

    ros2 run bowsim_nodes rerun_bridge --save run.rrd
    python -m bowsim_nodes.rerun_bridge_node --serve --decimate 4 --ros-args -p use_sim_time:=true

Rerun analytics are switched off before a viewer is started (§3.8).
"""

from __future__ import annotations

import sys

import rerun as rr
from rclpy.node import Node

from bowsim_core import viz
from bowsim_core.cli import ArgumentParser
from bowsim_core.mcap_io import CdrDecoder
from bowsim_nodes import spin
from bowsim_nodes.qos import TOPICS
from bowsim_nodes.recorder_node import message_class

#: Topics shown live (the MCAP keeps everything).
BRIDGED = (viz.STRING, viz.BRIDGE, viz.CONTACT, viz.CONTROLS, viz.REGIME, viz.REGIME_CHANGE,
           viz.CONFIG)


class RerunBridgeNode(Node):
    """Log the bowsim topics to ``rec`` (see the module docstring).

    :param rec: the Rerun recording stream (its sink is set up by the caller).
    :param decimate: keep every ``decimate``-th sample of the audio-rate series.
    """

    def __init__(self, rec: rr.RecordingStream, decimate: int = 1, **kwargs):
        super().__init__("rerun_bridge", **kwargs)
        self.logger = viz.RunLogger(rec, decimate=decimate)
        self.received = {t: 0 for t in BRIDGED}
        self._decoders = {t: CdrDecoder(TOPICS[t][0]) for t in BRIDGED}
        for topic in BRIDGED:
            type_name, qos = TOPICS[topic]
            self.create_subscription(message_class(type_name), topic,
                                     lambda data, t=topic: self._on_message(t, data), qos,
                                     raw=True)

    def _on_message(self, topic: str, data: bytes) -> None:
        self.logger.log_message(topic, self._decoders[topic].decode(data))
        self.received[topic] += 1


def main(args=None) -> int:
    """Entry point: Rerun flags first, ROS arguments after ``--ros-args``."""
    argv = list(sys.argv[1:] if args is None else args)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    parser = ArgumentParser(prog="rerun_bridge", description=__doc__.split("\n")[0])
    parser.add_argument("--decimate", type=int, default=1,
                        help="keep every N-th sample of the audio-rate series (default 1)")
    rr.script_add_args(parser)
    opts = parser.parse_args(argv)
    viz.ensure_analytics_disabled()
    rec = rr.script_setup(opts, viz.APPLICATION_ID, default_blueprint=viz.blueprint())
    try:
        return spin.run([lambda: RerunBridgeNode(rec, decimate=opts.decimate)],
                        [sys.argv[0], *ros_args])
    finally:
        rr.script_teardown(opts)


if __name__ == "__main__":
    raise SystemExit(main())
