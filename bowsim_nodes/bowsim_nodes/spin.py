"""The Jazzy main idiom, once, for every bowsim entry point (ros-integration.md §2.7).

``rclpy.init`` → create the nodes → spin one executor → on Ctrl-C or SIGTERM shut the
executor down, destroy the nodes in reverse order (files are flushed in ``destroy_node``) and
``rclpy.try_shutdown()``. The process then exits 0 without a traceback.

rclpy's own signal handler shuts the context down from its signal thread while
``destroy_node`` runs in the main thread; tearing down publishers in that race segfaulted about
1 in 12 times here (rclpy 7.1.6). So rclpy is initialised without signal handlers
(``SignalHandlerOptions.NO``) and a Python handler only sets a flag that the spin loop checks
every 0.1 s; the context stays valid until the nodes are destroyed.

Design notes: docs/modules.md (`bowsim_nodes/bowsim_nodes/spin.py`).
"""

from __future__ import annotations

import faulthandler
import signal
import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


def run(factories: Sequence[Callable[[], Node]], args: list[str] | None = None,
        until: Callable[[], bool] | None = None,
        executor_for: Callable[[list[Node]], Executor] | None = None) -> int:
    """Create the nodes from ``factories`` and spin them together until shutdown.

    :param factories: callables returning a Node each (a class, or a ``functools.partial``).
    :param args: command-line arguments for ``rclpy.init`` (``--ros-args ...``).
    :param until: optional predicate checked between callbacks; spinning stops when it is true.
    :param executor_for: builds the executor from the created nodes (default: a
        SingleThreadedExecutor, §2.1).
    :returns: the process exit code: 0; 1 when a node refused its configuration; 2 for
        ``--ros-args`` that rcl cannot parse or a ``-p`` parameter that no node has
        (`unknown_parameter`); else the largest
        ``exit_code`` a node set by the end of its ``destroy_node`` (``--strict``).
    """
    stop: list[int] = []
    if sys.__stderr__ is not None:  # the process's own stderr (a test's capture has no fd)
        faulthandler.register(signal.SIGUSR1, file=sys.__stderr__, all_threads=True)
    previous = {s: signal.signal(s, lambda signum, _frame: stop.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    nodes: list[Node] = []
    executor: Executor | None = None
    try:
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        except RuntimeError as exc:  # rcl's RCLError: a malformed --ros-args rule
            reason = str(exc).split(", at /")[0]  # without rcl's source locations
            print(f"bowsim: --ros-args: {reason} (the form is -p [NODE:]NAME:=VALUE)",
                  file=sys.stderr)
            return 2
        for factory in factories:
            try:
                nodes.append(factory())
            except (ParameterException, ValueError) as exc:  # bad config: one clear line
                print(f"bowsim: {exc}", file=sys.stderr)
                return 1
        unknown = unknown_parameter(sys.argv if args is None else args, nodes)
        if unknown:
            print(f"bowsim: {unknown}", file=sys.stderr)
            return 2
        executor = executor_for(nodes) if executor_for else SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        while not stop and rclpy.ok() and not (until and until()):
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return max((getattr(node, "exit_code", 0) for node in nodes), default=0)


def parameter_rules(args: Sequence[str]) -> list[str]:
    """Return the ``-p``/``--param`` rules (``[NODE:]NAME:=VALUE``) among the ROS arguments."""
    rules, ros = [], False
    for i, arg in enumerate(args):
        if arg == "--ros-args":
            ros = True
        elif arg == "--":
            ros = False
        elif ros and arg in ("-p", "--param") and i + 1 < len(args):
            rules.append(args[i + 1])
    return rules


def unknown_parameter(args: Sequence[str], nodes: Sequence[Node]) -> str:
    """Return the first ``-p`` rule in ``args`` that sets no parameter of ``nodes``.

    It is returned as one line naming it and what is known; "" if every rule sets one.

    ``NODE:NAME`` must name a node and one of its parameters; a plain ``NAME`` (rclpy gives it
    to every node) one parameter of some node. ``recorder.output`` is a plain name (dots nest
    parameter names), so it is refused with the ``recorder:output`` it probably means.
    """
    known = {node.get_name(): sorted(node.get_parameters_by_prefix("")) for node in nodes}
    for rule in parameter_rules(args):
        key = rule.split(":=", 1)[0]
        node, sep, name = key.rpartition(":")
        if sep and node not in known:
            return (f"-p {rule}: no node {node!r} here; nodes: " + ", ".join(sorted(known)))
        if sep and name not in known[node]:
            return (f"-p {rule}: node {node!r} has no parameter {name!r}; its parameters: "
                    + ", ".join(known[node]))
        if not sep and not any(name in names for names in known.values()):
            head, dot, tail = name.partition(".")
            if dot and tail in known.get(head, ()):
                return (f"-p {rule}: no node has a parameter {name!r}; for node {head!r} "
                        f"write -p {head}:{tail}:={rule.split(':=', 1)[1]}")
            return (f"-p {rule}: no node has a parameter {name!r}; parameters: "
                    + ", ".join(sorted(set().union(*known.values()))))
    return ""


def events_executor():
    """Return rclpy's ``EventsExecutor`` class (Jazzy rclpy >= 7.1.4), or None."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        return None
    return EventsExecutor


def make_executor(mode: str, context=None) -> Executor:
    """Make the bringup's executor for ``mode``.

    In fast mode an ``EventsExecutor`` where rclpy has one, else (and in realtime mode) a
    ``SingleThreadedExecutor``.
    """
    events = events_executor() if mode == "fast" else None
    return events(context=context) if events else SingleThreadedExecutor(context=context)
