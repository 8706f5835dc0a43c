"""Start-up handshake: a node's first data waits until the nodes it must reach are matched.

A node's ``wait_for`` parameter names them (comma-separated node names, empty = nobody; the
bringup and the launch file set it to the nodes they start). A named node is matched on a topic
once discovery shows its subscription there and the publisher's matched-subscription count
covers every subscription discovery shows on that topic (rclpy gives no per-endpoint match
state). The topics are those of ``qos.SUBSCRIBES`` for the node, among the ones the waiting
node publishes; any other name is waited for on the data topics among them
(``qos.DATA_TOPICS``), or on all of them if there is none (the classifier's labels). After
``wait_for_timeout_s`` the node starts anyway and says who is missing (an error, counted).
"""

from __future__ import annotations

import time

from rclpy.node import Node
from rclpy.publisher import Publisher

from bowsim_nodes import descriptors, qos

WAIT_FOR_TIMEOUT_S = 60.0
"""Default ``wait_for_timeout_s``: a node started with a cold numba cache compiles first."""


def parse_wait_for(text: str) -> tuple[str, ...]:
    """``"classifier, recorder"`` -> ``("classifier", "recorder")``."""
    return tuple(filter(None, (name.strip() for name in text.split(","))))


class Handshake:
    """Whether the nodes in ``wait_for`` are matched on ``publishers`` (see the module doc).

    Declares the parameters ``wait_for`` and ``wait_for_timeout_s`` on ``node``.

    :param publishers: topic -> the node's publisher on it.
    """

    def __init__(self, node: Node, publishers: dict[str, Publisher]):
        self.node = node
        self.publishers = publishers
        self.wait_for = parse_wait_for(descriptors.declare(
            node, "wait_for", "", "nodes whose subscriptions must be matched before the first "
            "data goes out (comma-separated names; empty = nobody)", read_only=True))
        self.timeout_s = descriptors.declare(
            node, "wait_for_timeout_s", WAIT_FOR_TIMEOUT_S, "longest wait for the wait_for "
            "nodes; then the node starts without them and names them", "s", 0.0, 3600.0,
            read_only=True)
        self.missing_at_start: list[str] = []
        self._since: float | None = None
        self.done = not self.wait_for

    def _topics(self, name: str) -> list[str]:
        if name in qos.SUBSCRIBES:
            return [t for t in self.publishers if t in qos.SUBSCRIBES[name]]
        return [t for t in self.publishers if t in qos.DATA_TOPICS] or list(self.publishers)

    def missing(self) -> list[str]:
        """Return what is not matched yet, one phrase per node and topic."""
        out = []
        for name in self.wait_for:
            for topic in self._topics(name):
                infos = self.node.get_subscriptions_info_by_topic(topic)
                names = {i.node_name for i in infos} | {
                    f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos}
                matched = self.publishers[topic].get_subscription_count()
                if name not in names:
                    out.append(f"{name} on {topic}")
                elif matched < len(infos):
                    out.append(f"{name} on {topic} ({matched} of {len(infos)} subscriptions "
                               "matched)")
        return out

    def ready(self) -> bool:
        """Return True once every ``wait_for`` node is matched, or the wait has timed out.

        The wait times out when ``wait_for_timeout_s`` has passed since the first call (then the
        missing ones are logged as an error and kept in ``missing_at_start``).
        """
        if self.done:
            return True
        now = time.monotonic()
        self._since = now if self._since is None else self._since
        missing = self.missing()
        if missing and now - self._since <= self.timeout_s:
            return False
        self.done = True
        if missing:
            self.missing_at_start = missing
            self.node.get_logger().error(
                f"wait_for: not matched after {self.timeout_s:g} s: {', '.join(missing)}; "
                "starting without them")
        else:
            self.node.get_logger().info(
                f"wait_for: {', '.join(self.wait_for)} matched after {now - self._since:.2f} s")
        return True
