"""The one line a run prints at exit, and when it counts as a loss (``--strict``).

The bringup prints it from its nodes; under the launch file the recorder prints it (the
simulator's counts from its final ``/diagnostics``), or the simulator when nothing records.
Blocks are those of the signal topics (``qos.SIGNAL_TOPICS``): *recorded* is the fewest any of
them has in the recording, *lost* the most any of them misses (gaps, a missing start or end);
a loss is a lost block or a lost control message.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from rclpy.node import Node

from bowsim_core.io.mcap_io import TopicStats
from bowsim_nodes import descriptors, qos

SIMULATOR_STATUS = "bowsim/simulator"
"""The name of the simulator's status in ``/diagnostics``."""


@dataclass(frozen=True)
class RunSummary:
    """Counts of one run (see the module docstring); ``recorded``/``lost`` None: no recording."""

    simulated: int
    published: int
    recorded: int | None
    lost: int | None
    overruns: int
    controls_lost: int
    final: bool  # the simulator's counts are those of its run's end (duration_s)

    @property
    def losses(self) -> int:
        """Lost blocks and lost control messages."""
        return (self.lost or 0) + self.controls_lost

    def line(self) -> str:
        """``bowsim run: blocks simulated 63, published 63, recorded 63, lost 0; ...``."""
        kept = ("not recorded" if self.recorded is None
                else f"recorded {self.recorded}, lost {self.lost}")
        return (f"bowsim run: blocks simulated {self.simulated}, published {self.published}, "
                f"{kept}; overruns {self.overruns}; controls lost {self.controls_lost}"
                + ("" if self.final else " (simulator counts from before the end of its run)"))

    def exit_code(self, strict: bool) -> int:
        """1 if ``strict`` and anything was lost, else 0."""
        return 1 if strict and self.losses else 0


def from_status(status: Mapping[str, object],
                recording: Mapping[str, TopicStats] | None) -> RunSummary:
    """Build the summary from the simulator's diagnostics values and the recorder's topic stats.

    The diagnostics values are ``SimulatorNode.status_values``, or the strings of a received
    ``/diagnostics`` status.
    """
    def count(key: str) -> int:
        return int(status.get(key, 0))

    recorded = lost = None
    if recording is not None:
        stats = [recording.get(t) for t in qos.SIGNAL_TOPICS]
        recorded = min(s.messages if s else 0 for s in stats)
        lost = max(s.dropped_blocks if s else count("blocks_published") for s in stats)
    return RunSummary(count("blocks_simulated"), count("blocks_published"), recorded, lost,
                      count("overruns"), count("controls_lost"),
                      str(status.get("run_finished", False)) == "True")


def declare(node: Node) -> tuple[bool, bool]:
    """Declare ``summary`` and ``strict`` on ``node``; return their values.

    The launch file sets them on the node that reports.
    """
    return (descriptors.declare(node, "summary", False, "print the run's summary line at exit",
                                read_only=True),
            descriptors.declare(node, "strict", False, "with summary: exit 1 if any block or "
                                "control message was lost", read_only=True))
