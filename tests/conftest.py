"""Shared fixtures. No ROS import at module level: pure-numerics tests must run without rclpy.

* The bowsim_nodes source tree goes first on ``sys.path``, so in-process graph tests exercise
  the checkout (the colcon install tree is what the multi-process tests start).
* In-process graph tests use a fresh ``rclpy.Context`` per test with
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`` (ros-integration.md §2.9-2.10).
* SIGINT is at its default for the processes the tests start, as in a terminal: a background
  job of a non-interactive shell inherits SIGINT ignored, Python then installs no
  KeyboardInterrupt handler, and the Ctrl-C tests would time out (seen in
  tools/stress_graph_tests.sh run from such a shell).
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bowsim_nodes"))
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # a Python handler is SIG_DFL after exec
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def ros_context(monkeypatch):
    """A fresh, initialised rclpy Context with discovery off; shut down afterwards."""
    import rclpy

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def executor(ros_context):
    """A SingleThreadedExecutor on ``ros_context``; its nodes are destroyed afterwards."""
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ros_context)
    try:
        yield ex
    finally:
        for node in list(ex.get_nodes()):
            ex.remove_node(node)
            node.destroy_node()
        ex.shutdown()


def fresh_python(code: str, *args: str) -> str:
    """Run ``code`` in a fresh interpreter (``python -c code args``); return its stdout."""
    import subprocess

    return subprocess.run([sys.executable, "-c", code, *args], check=True, capture_output=True,
                          text=True).stdout


def spin_until(ex, predicate, timeout: float = 5.0) -> bool:
    """Spin ``ex`` until ``predicate()`` holds or ``timeout`` wall seconds pass."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and not predicate():
        ex.spin_once(timeout_sec=0.01)
    return bool(predicate())


@pytest.fixture
def spin():
    """The :func:`spin_until` helper, as a fixture."""
    return spin_until


def bank_step_start(bank, n: int) -> None:
    """What the step loop runs at the top of step n on a `fftconv.ConvBank` before any
    arrival: the block updates at block starts and the head blocks every `LANES` steps."""
    from bowsim_core.model.fftconv import _block_updates, _head_blocks, _min_block
    from bowsim_core.model.headpass import LANES

    b_min = _min_block(bank.ci)
    if b_min and n % b_min == 0:
        _block_updates(bank.ci, bank.parts, bank.fdl, bank.outbuf, bank.hist, bank.nh, n)
    if n % LANES == 0:
        _head_blocks((bank.ci, bank.head, bank.hsum, bank.hist, bank.nh), n)
