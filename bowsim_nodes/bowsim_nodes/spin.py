"""The Jazzy main idiom, once, for every bowsim entry point (ros-integration.md §2.7).

``rclpy.init`` → create the nodes → spin one SingleThreadedExecutor → on Ctrl-C or SIGTERM
(both arrive as ``ExternalShutdownException`` with rclpy's default signal handlers) shut the
executor down, destroy the nodes in reverse order (files are flushed in ``destroy_node``) and
``rclpy.try_shutdown()``. The process then exits 0 without a traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


def run(factories: Sequence[Callable[[], Node]], args: list[str] | None = None,
        until: Callable[[], bool] | None = None) -> int:
    """Create the nodes from ``factories`` and spin them together until shutdown.

    :param factories: callables returning a Node each (a class, or a ``functools.partial``).
    :param args: command-line arguments for ``rclpy.init`` (``--ros-args ...``).
    :param until: optional predicate checked between callbacks; spinning stops when it is true.
    :returns: the process exit code: 0, or 1 when a node refused its configuration.
    """
    rclpy.init(args=args)
    nodes: list[Node] = []
    executor = SingleThreadedExecutor()
    try:
        for factory in factories:
            try:
                nodes.append(factory())
            except (ParameterException, ValueError) as exc:  # bad config: one clear line
                print(f"bowsim: {exc}", file=sys.stderr)
                return 1
            executor.add_node(nodes[-1])
        if until is None:
            executor.spin()
        else:
            while rclpy.ok() and not until():
                executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # a signal can shut the context down while a message is being taken
        if rclpy.ok():
            raise
    finally:
        executor.shutdown()
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
