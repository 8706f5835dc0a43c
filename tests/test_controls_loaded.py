"""Multi-process realtime run beside a busy loop on every core: every control message accounted.

The installed gesture (a looped crescendo and diminuendo) and simulator (realtime, waiting for
the gesture) run for ``RUN_S`` of wall time beside one busy-loop process per core. Then the
test stops the gesture, whose final ``/diagnostics`` say how many messages it published, waits
until the simulator has received or counted as lost that many, and stops the simulator. Either
nothing was lost, or ``controls_lost`` is exactly published - received (issue 14 item 2).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytestmark = [pytest.mark.ros, pytest.mark.slow]

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from domain_coordinator import domain_id  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402

from bowsim_nodes import qos  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BIN = ROOT / "ros_ws" / "install" / "bowsim_nodes" / "lib" / "bowsim_nodes"
RUN_S = 30.0
SCRIPT = ("start: {force: 0.2, velocity: 0.05, beta: 0.1}\nsegments:\n"
          "  - crescendo: {duration: 2.0, force: 0.8}\n"
          "  - diminuendo: {duration: 2.0, force: 0.2}\nloop: true\n")


def test_loaded_realtime_run_accounts_for_every_control_message(tmp_path, monkeypatch):
    script = tmp_path / "swell.yaml"
    script.write_text(SCRIPT)
    commands = {
        "simulator": ["--ros-args", "-p", "mode:=realtime", "-p", "features.body:=rigid",
                      "-p", "wait_for:=gesture"],
        "gesture": ["--ros-args", "-p", f"script:={script}", "-p", "wait_for:=simulator"],
    }
    latest: dict[str, dict[str, str]] = {}
    with domain_id() as did:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(did))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=did)
        observer = Node("observer", context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(observer)
        observer.create_subscription(
            DiagnosticArray, qos.DIAGNOSTICS_TOPIC,
            lambda m: latest.update({s.name: {kv.key: kv.value for kv in s.values}
                                     for s in m.status}), qos.DIAGNOSTICS_QOS)
        load = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
                for _ in range(os.cpu_count() or 2)]
        procs = {name: subprocess.Popen([str(BIN / name), *extra], env=env,
                                        stdout=open(tmp_path / f"{name}.log", "w"),  # noqa: SIM115
                                        stderr=subprocess.STDOUT)
                 for name, extra in commands.items()}

        def spin_until(predicate, timeout: float) -> bool:
            end = time.monotonic() + timeout
            while time.monotonic() < end and not predicate():
                executor.spin_once(timeout_sec=0.05)
            return predicate()

        def sim(key: str) -> int:
            return int(latest.get("bowsim/simulator", {}).get(key, 0))

        try:
            def exited() -> bool:
                return any(p.poll() is not None for p in procs.values())

            # a cold numba cache compiles first; then RUN_S of wall time of the run
            assert spin_until(lambda: exited() or sim("blocks_published") > 0, 120.0)
            spin_until(exited, RUN_S)
            assert not exited() and sim("blocks_published") > 0, _logs(tmp_path)
            procs["gesture"].send_signal(signal.SIGINT)
            assert procs["gesture"].wait(timeout=15) == 0
            assert spin_until(lambda: latest.get("bowsim/gesture", {}).get("final") == "True",
                              5.0)
            published = int(latest["bowsim/gesture"]["messages_published"])
            accounted = spin_until(lambda: sim("controls_received") + sim("controls_lost")
                                   >= published, 10.0)
        finally:
            for proc in (*procs.values(), *load):
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)
            for proc in (*procs.values(), *load):
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    proc.kill()
            executor.shutdown()
            observer.destroy_node()
            rclpy.try_shutdown(context=ctx)
    received, lost = sim("controls_received"), sim("controls_lost")
    print(f"controls: published {published}, received {received}, lost {lost}, "
          f"late {sim('controls_late')}; blocks {sim('blocks_published')}, "
          f"overruns {sim('overruns')}")
    assert accounted, (published, received, lost)
    assert published > RUN_S * 50  # 100 messages per second of sim time
    assert lost == published - received, (published, received, lost)
    assert sim("control_streams") == 0


def _logs(folder: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in folder.glob("*.log"))
