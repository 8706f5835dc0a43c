"""Multi-process test: the installed executables start, find each other and shut down cleanly.

The executables come from the colcon install tree (``make setup``). They run under a reserved
ROS domain id with localhost-only discovery (ros-integration.md §2.9); a test node in this
process observes them on the graph, then each gets SIGINT or SIGTERM and must exit 0 without a
traceback (§2.7).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytestmark = pytest.mark.ros

import rclpy  # noqa: E402
from bowsim_msgs.msg import RegimeLabel  # noqa: E402
from domain_coordinator import domain_id  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BIN = ROOT / "ros_ws" / "install" / "bowsim_nodes" / "lib" / "bowsim_nodes"
COMMANDS = {
    "simulator": ["--ros-args", "-p", "features.body:=rigid", "-p", "mode:=realtime"],
    "gesture": ["--ros-args", "-p", "force:=0.4", "-p", "beta:=0.1"],
    "classifier": [],
}
TOPICS = {"/gesture/controls", "/sim/string", "/sim/bridge", "/sim/contact", "/sim/config",
          "/classifier/regime", "/classifier/regime_change", "/clock", "/diagnostics"}


@pytest.fixture
def domain(monkeypatch):
    with domain_id() as did:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(did))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        yield did


def test_installed_executables_find_each_other_and_exit_cleanly(domain, tmp_path):
    missing = [name for name in COMMANDS if not (BIN / name).exists()]
    assert not missing, f"not installed: {missing}; run make setup"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs = {}
    logs = {}
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = Node("observer", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    labels: list[RegimeLabel] = []
    node.create_subscription(RegimeLabel, "/classifier/regime", labels.append, 50)
    try:
        for name, extra in COMMANDS.items():
            logs[name] = open(tmp_path / f"{name}.log", "w")  # noqa: SIM115
            procs[name] = subprocess.Popen([str(BIN / name), *extra], env=env,
                                           stdout=logs[name], stderr=subprocess.STDOUT)

        def seen() -> bool:
            names = set(node.get_node_names())
            topics = {t for t, _ in node.get_topic_names_and_types()}
            return set(COMMANDS) <= names and TOPICS <= topics and len(labels) >= 3

        end = time.monotonic() + 90.0  # a cold numba cache compiles the kernel first
        while time.monotonic() < end and not seen():
            executor.spin_once(timeout_sec=0.05)
            dead = {n: p.returncode for n, p in procs.items() if p.poll() is not None}
            assert not dead, f"exited early: {dead}: " + _tail(logs)
        assert seen(), (f"nodes {node.get_node_names()}, labels {len(labels)}: " + _tail(logs))
        services = {s for s, _ in node.get_service_names_and_types()}
        assert "/simulator/reset" in services
        # the classifier labels what the simulator computed from the gesture's controls
        assert {m.window_end_sample - m.window_start_sample for m in labels} == {4410}
    finally:
        for sig, name in ((signal.SIGINT, "simulator"), (signal.SIGTERM, "gesture"),
                          (signal.SIGINT, "classifier")):
            if name in procs and procs[name].poll() is None:
                procs[name].send_signal(sig)
        codes = {}
        for name, proc in procs.items():
            try:
                codes[name] = proc.wait(timeout=15)
            except subprocess.TimeoutExpired:  # where it is goes into its log (spin.run)
                proc.send_signal(signal.SIGUSR1)
                time.sleep(1.0)
                proc.kill()
                codes[name] = "hung"
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        for f in logs.values():
            f.close()
    assert codes == dict.fromkeys(COMMANDS, 0), f"exit codes {codes}: " + _tail(logs)
    for name, f in logs.items():
        text = Path(f.name).read_text()
        assert "Traceback" not in text, f"{name}:\n{text[-2000:]}"


def _tail(logs) -> str:
    """The end of every process's log (read by path: the processes still write to it)."""
    return "\n".join(f"--- {name}\n{Path(f.name).read_text()[-4000:]}"
                     for name, f in logs.items())


@pytest.mark.parametrize("command", [[str(BIN / "simulator")],
                                     [sys.executable, "-m", "bowsim_nodes.bringup"]],
                         ids=["simulator", "python -m bowsim_nodes.bringup"])
def test_ctrl_c_while_starting_ends_with_one_line(command, domain):
    # the imports take seconds; Python's import profile on stderr shows when numpy is loaded
    # (under the entry point's guard), and the SIGINT goes to the whole process group as
    # Ctrl-C does
    proc = subprocess.Popen(command, env={**os.environ, "PYTHONPROFILEIMPORTTIME": "1"},
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    err: list[str] = []
    reader = threading.Thread(target=lambda: err.extend(proc.stderr), daemon=True)
    reader.start()

    def numpy_loaded() -> bool:
        return any(line.split("|")[-1].strip() == "numpy" for line in list(err))

    try:
        end = time.monotonic() + 60.0
        while proc.poll() is None and time.monotonic() < end and not numpy_loaded():
            time.sleep(0.01)
        assert numpy_loaded() and proc.poll() is None, "".join(err)
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    reader.join(timeout=10)
    lines = [line for line in err if not line.startswith("import time:")]
    name = Path(command[-1]).name.removeprefix("bowsim_nodes.")
    assert lines == [f"{name}: interrupted (Ctrl-C) while starting\n"], "".join(err)
