"""Benchmark of the ROS graph: real-time losses, overruns and latency; fast-mode throughput.

* Real time (60 s, ``--soak`` for 10 min): the installed ``simulator`` (realtime mode),
  ``gesture`` (live knobs) and ``classifier`` executables run as three processes under a
  reserved ROS domain (localhost discovery). A probe node in this process flips the gesture's
  ``force`` knob between two values every 0.5 s through the parameter service and times each
  flip to the first ``/sim/contact`` block whose ``nominal_force`` shows it. At the end the
  simulator is stopped (``duration_s``) and the block counts are read from ``/diagnostics``.
* Fast mode: simulator, gesture and classifier composed in this process on one executor
  (as the bringup does); the graph's sim-time rate is compared with the bare kernel's
  (``Simulator.step`` in a loop, same model, same block size) measured just before.

The last stdout line is one flat JSON object (keys in benchmarks/README.md).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bowsim_nodes"))
BIN = ROOT / "ros_ws" / "install" / "bowsim_nodes" / "lib" / "bowsim_nodes"
FORCES = (0.35, 0.45)  # N, both inside the wedge at beta = 0.1
BETA = 0.1
FLIP_S = 0.5


def kernel_rate(seconds: float) -> tuple[float, float]:
    """Sim seconds per wall second and per CPU second of the bare streaming kernel."""
    from bowsim_core.params import ModelParams
    from bowsim_core.simulator import Decimator, Simulator

    params = ModelParams()
    sim = Simulator(params, beta=BETA)
    dec = Decimator(params.numerics.fs, params.numerics.output_rate)
    n = 441 * params.numerics.decimation
    dec(sim.step(n, v_b=0.05, F=FORCES[0]))  # compile
    blocks = int(seconds * params.numerics.fs / n)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(blocks):
        dec(sim.step(n, v_b=0.05, F=FORCES[0]))
    sim_s = blocks * n / params.numerics.fs
    return sim_s / (time.perf_counter() - t0), sim_s / (time.process_time() - c0)


def classifier_ms_per_block(seconds: float) -> float:
    """CPU ms of ``StreamingClassifier.push`` per 441-sample block (one window per block)."""
    from bowsim_core.classifier import StreamingClassifier
    from bowsim_core.params import ModelParams
    from bowsim_core.simulator import simulate

    params = ModelParams()
    out = simulate(params, seconds, 0.05, FORCES[0], BETA).output
    sc = StreamingClassifier(out.sample_rate, params.string.f0, params.numerics.f_c)
    blocks = len(out) // 441
    c0 = time.process_time()
    for k in range(blocks):
        sl = slice(441 * k, 441 * (k + 1))
        sc.push(441 * k, out.bridge_force_x[sl], out.state[sl], BETA, 0.05)
    return (time.process_time() - c0) / blocks * 1e3


def fast_graph_rate(seconds: float, whole_graph: bool = True) -> tuple[float, float]:
    """Sim seconds per wall and per CPU second of simulator + gesture + classifier on one
    executor (``whole_graph=False``: the simulator node alone, on its default controls)."""
    import rclpy
    from bowsim_nodes.classifier_node import ClassifierNode
    from bowsim_nodes.gesture_node import GestureNode
    from bowsim_nodes.simulator_node import SimulatorNode
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    sim = SimulatorNode(context=ctx, parameter_overrides=[
        Parameter("mode", value="fast"), Parameter("duration_s", value=seconds),
        Parameter("default_force", value=FORCES[0]), Parameter("default_beta", value=BETA),
        Parameter("gesture_timeout_s", value=0.0)])
    nodes = [sim]
    if whole_graph:
        nodes = [ClassifierNode(context=ctx), sim, GestureNode(context=ctx, parameter_overrides=[
            Parameter("force", value=FORCES[0]), Parameter("beta", value=BETA),
            Parameter("use_sim_time", value=True)])]
    for node in nodes:
        ex.add_node(node)
    try:
        while sim.counters["blocks"] < 2:  # past start-up and the first re-placement
            ex.spin_once(timeout_sec=0.01)
        t0, c0, s0 = time.perf_counter(), time.process_time(), sim.sim_time_s
        while sim.sim_time_s < seconds:
            ex.spin_once(timeout_sec=0.01)
        sim_s = sim.sim_time_s - s0
        return sim_s / (time.perf_counter() - t0), sim_s / (time.process_time() - c0)
    finally:
        ex.shutdown()
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


class ProcessGraph:
    """The installed simulator, gesture and classifier as three processes under a reserved
    domain (localhost discovery), with a probe node in this process that collects
    ``/diagnostics`` and sets parameters."""

    def __init__(self, simulator_args: list[str]) -> None:
        self.commands = {"simulator": simulator_args,
                         "gesture": ["-p", f"force:={FORCES[0]}", "-p", f"beta:={BETA}"],
                         "classifier": []}

    def __enter__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from domain_coordinator import domain_id
        from rcl_interfaces.srv import SetParameters
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from bowsim_nodes import qos

        self._domain = domain_id()
        did = self._domain.__enter__()
        self._logdir = tempfile.TemporaryDirectory()
        env = {**os.environ, "ROS_DOMAIN_ID": str(did),
               "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"}
        os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
        self.procs = {name: subprocess.Popen(
            [str(BIN / name), "--ros-args", *args], env=env,
            stdout=open(Path(self._logdir.name) / f"{name}.log", "w"),  # noqa: SIM115
            stderr=subprocess.STDOUT) for name, args in self.commands.items()}
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=did)
        self.node = Node("bench_probe", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.diag: dict[str, dict[str, str]] = {}
        self.node.create_subscription(DiagnosticArray, qos.DIAGNOSTICS_TOPIC, self._on_diag,
                                      qos.DIAGNOSTICS_QOS)
        self.clients = {name: self.node.create_client(SetParameters, f"/{name}/set_parameters")
                        for name in ("gesture", "simulator")}
        return self

    def _on_diag(self, msg) -> None:
        for status in msg.status:
            self.diag[status.name] = {kv.key: kv.value for kv in status.values}

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.005)

    def wait_up(self, blocks: int = 10, timeout: float = 60.0) -> None:
        """Until both parameter services exist and the classifier has seen ``blocks``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            cls = self.diag.get("bowsim/classifier", {})
            if all(c.service_is_ready() for c in self.clients.values()) \
                    and int(cls.get("blocks", 0)) > blocks:
                return
            self.spin_for(0.05)
        raise RuntimeError("the graph did not come up")

    def set_param(self, node: str, name: str, value) -> None:
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        msg = Parameter(name, value=value).to_parameter_msg()
        self.clients[node].call_async(SetParameters.Request(parameters=[msg]))

    def lost_blocks(self) -> int:
        """Blocks published from the classifier's first block on, minus those it classified
        (blocks published before it had discovered the simulator are start-up, not loss)."""
        sim, cls = self.diag["bowsim/simulator"], self.diag["bowsim/classifier"]
        return int(sim["blocks"]) - int(cls["first_block_sample"]) // 441 - int(cls["blocks"])

    def stop_simulator(self) -> None:
        """Stop stepping, then wait for two diagnostics periods so the counts are final."""
        self.set_param("simulator", "duration_s",
                       float(self.diag["bowsim/simulator"]["sim_time_s"]) + 0.05)
        self.spin_for(3.0)

    def __exit__(self, *exc) -> None:
        import rclpy

        for proc in self.procs.values():
            proc.send_signal(signal.SIGINT)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self._logdir.cleanup()
        self._domain.__exit__(*exc)


def realtime_run(seconds: float) -> dict:
    """Three processes in real time, knob flips timed; returns the graph_rt_* figures."""
    from bowsim_msgs.msg import ContactBlock

    from bowsim_nodes import messages, qos

    with ProcessGraph(["-p", "mode:=realtime"]) as g:
        state = {"target": None, "old": FORCES[0], "t0": 0.0}
        latencies: list[float] = []

        def on_contact(msg: ContactBlock) -> None:
            if state["target"] is None:
                return
            f = messages.view(msg.nominal_force)
            if np.any(np.abs(f - state["old"]) > 0.01 * abs(state["target"] - state["old"])):
                latencies.append((time.monotonic() - state["t0"]) * 1e3)
                state["old"], state["target"] = state["target"], None

        g.node.create_subscription(ContactBlock, qos.CONTACT_TOPIC, on_contact, qos.SIGNAL_QOS)
        g.wait_up()
        g.set_param("gesture", "force", FORCES[0])  # warm-up flip (no-op), not timed
        g.spin_for(FLIP_S)
        t_end = time.monotonic() + seconds
        k = 0
        while time.monotonic() < t_end:
            k += 1
            state["old"], state["target"] = FORCES[(k - 1) % 2], FORCES[k % 2]
            state["t0"] = time.monotonic()
            g.set_param("gesture", "force", FORCES[k % 2])
            g.spin_for(FLIP_S)
        g.stop_simulator()
        sim = g.diag["bowsim/simulator"]
        return {
            "graph_rt_duration_s": round(seconds, 1),
            "graph_rt_blocks": int(sim["blocks"]),
            "graph_rt_lost_blocks": g.lost_blocks(),
            "graph_rt_overruns": int(sim["overruns"]),
            "graph_rt_late_blocks": int(sim["late_blocks"]),
            "graph_rt_latency_p50_ms": round(float(np.percentile(latencies, 50)), 2),
            "graph_rt_latency_p99_ms": round(float(np.percentile(latencies, 99)), 2),
            "graph_rt_latency_samples": len(latencies),
        }


def fast_multiprocess_rate(seconds: float) -> dict:
    """Three processes, the simulator in fast mode: its sim-time rate and the blocks the
    classifier (another process, no back-pressure) lost."""
    from rosgraph_msgs.msg import Clock

    from bowsim_nodes import messages, qos

    with ProcessGraph(["-p", "mode:=fast", "-p", f"duration_s:={seconds + 1.0}"]) as g:
        ticks: list[tuple[float, int]] = []
        g.node.create_subscription(
            Clock, qos.CLOCK_TOPIC,
            lambda m: ticks.append((time.perf_counter(), messages.time_ns(m.clock))),
            qos.CLOCK_QOS)
        g.wait_up(blocks=2)
        while not ticks or ticks[-1][1] < (seconds + 1.0) * 1e9:
            g.spin_for(0.1)
            if g.procs["simulator"].poll() is not None:
                raise RuntimeError("the simulator exited")
        g.stop_simulator()
        # the rate over the middle of the run (past start-up, before the end)
        t = np.array(ticks, dtype=float)
        mid = t[(t[:, 1] >= 0.5e9) & (t[:, 1] <= (seconds + 0.5) * 1e9)]
        rate = (mid[-1, 1] - mid[0, 1]) / 1e9 / (mid[-1, 0] - mid[0, 0])
        return {"graph_fast_mp_rt_factor": round(float(rate), 2),
                "graph_fast_mp_lost_blocks": g.lost_blocks()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="real-time run length [s]")
    parser.add_argument("--soak", action="store_true", help="10-minute real-time run instead")
    parser.add_argument("--fast-seconds", type=float, default=5.0,
                        help="sim time of the fast-mode graph run [s]")
    args = parser.parse_args()
    figures = {}
    figures["graph_load_average_1min"] = round(os.getloadavg()[0], 2)
    bare, bare_cpu = kernel_rate(args.fast_seconds)
    graph, graph_cpu = fast_graph_rate(args.fast_seconds)
    alone, alone_cpu = fast_graph_rate(args.fast_seconds, whole_graph=False)
    figures["graph_kernel_rt_factor"] = round(bare, 2)
    figures["graph_kernel_ms_per_block"] = round(10.0 / bare_cpu, 3)
    figures["graph_classifier_ms_per_block"] = round(classifier_ms_per_block(2.0), 3)
    figures["graph_fast_rt_factor"] = round(graph, 2)
    figures["graph_fast_fraction"] = round(graph / bare, 3)
    figures["graph_fast_fraction_cpu"] = round(graph_cpu / bare_cpu, 3)
    figures["graph_fast_simulator_only_fraction"] = round(alone / bare, 3)
    figures["graph_fast_simulator_only_fraction_cpu"] = round(alone_cpu / bare_cpu, 3)
    multi = fast_multiprocess_rate(args.fast_seconds)
    figures.update(multi)
    figures["graph_fast_mp_fraction"] = round(multi["graph_fast_mp_rt_factor"] / bare, 3)
    figures.update(realtime_run(600.0 if args.soak else args.seconds))
    if args.soak:
        figures = {k.replace("graph_rt_", "graph_soak_"): v for k, v in figures.items()}
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
