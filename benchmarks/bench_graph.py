"""Benchmark of the ROS graph: real-time losses, overruns and latency; fast-mode throughput.

* Real time (60 s, ``--soak`` for 10 min): the installed ``simulator`` (realtime mode),
  ``gesture`` (live knobs) and ``classifier`` executables run as three processes under a
  reserved ROS domain (localhost discovery). A probe node in this process flips the gesture's
  ``force`` knob between two values every 0.5 s through the parameter service and times each
  flip to the first ``/sim/contact`` block whose ``nominal_force`` shows it. At the end the
  simulator is stopped (``duration_s``) and the block counts are read from ``/diagnostics``.
* Fast mode: simulator, gesture and classifier composed in this process on one executor,
  with the bringup's fast-mode parameters (``bringup.node_parameters``: 100 ms blocks, 100
  control samples per message); the graph's sim-time rate is compared with the bare kernel's
  (``Simulator.step`` + ``Decimator`` in a loop, same model, same block size) measured just
  before.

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
PYTHON_SWITCH_INTERVAL_S = 0.005
"""Python's default thread switch interval: the bare-kernel segments run with it, the graph
segments with the simulator node's ``gil_switch_interval_s``."""
SEGMENT_S = 2.0
"""Fast mode: sim seconds per graph segment and per bare-kernel segment (20 blocks of 100 ms:
the block still in flight on the simulator's worker when a graph segment ends is counted in
neither, a pessimistic bias of at most one block in 20)."""


class BareKernel:
    """The streaming kernel alone (``Simulator.step`` + ``Decimator``, default model) in blocks
    of ``block_size`` output samples, compiled on construction."""

    def __init__(self, block_size: int) -> None:
        from bowsim_core.model.decimate import Decimator
        from bowsim_core.model.params import ModelParams
        from bowsim_core.model.simulator import Simulator

        params = ModelParams()
        self.fs = params.numerics.fs
        self.sim = Simulator(params, beta=BETA)
        self.dec = Decimator(self.fs, params.numerics.output_rate)
        self.n = block_size * params.numerics.decimation
        self.dec(self.sim.step(self.n, v_b=0.05, F=FORCES[0]))  # compile

    def run(self, seconds: float) -> tuple[float, float, float]:
        """Step about ``seconds`` of sim time: (sim s, wall s, CPU s)."""
        blocks = max(1, round(seconds * self.fs / self.n))
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(blocks):
            self.dec(self.sim.step(self.n, v_b=0.05, F=FORCES[0]))
        return blocks * self.n / self.fs, time.perf_counter() - t0, time.process_time() - c0


def classifier_ms_per_block(seconds: float) -> float:
    """CPU ms of ``StreamingClassifier.push`` per 441-sample block (one window per block)."""
    from bowsim_core.analysis.classifier import StreamingClassifier
    from bowsim_core.model.params import ModelParams
    from bowsim_core.model.simulator import simulate

    params = ModelParams()
    out = simulate(params, seconds, v_b=0.05, F=FORCES[0], beta=BETA).output
    sc = StreamingClassifier(out.sample_rate, params.string.f0, params.numerics.f_c)
    blocks = len(out) // 441
    c0 = time.process_time()
    for k in range(blocks):
        sl = slice(441 * k, 441 * (k + 1))
        sc.push(441 * k, out.bridge_force_x[sl], out.state[sl], BETA, 0.05)
    return (time.process_time() - c0) / blocks * 1e3


def settle(sim) -> None:
    """Let the fast-mode simulator's worker finish the block in flight (published at the next
    executor turn), so that the bare-kernel segment runs alone."""
    while sim.computing:
        time.sleep(0.0005)


def fast_graph_rate(seconds: float, whole_graph: bool = True) -> dict[str, float]:
    """The bringup's fast-mode graph (simulator, gesture on live knobs, classifier, on the
    bringup's executor) against the bare kernel (``whole_graph=False``: the simulator node
    alone, on its default controls).

    ``seconds`` of sim time are run in segments of ``SEGMENT_S``, each graph segment right
    after a bare-kernel segment of the same length: the fractions are medians of the segment
    ratios, so a neighbour's load that changes during the run (on a 2-vCPU machine it slows
    even the CPU-time rate) cancels out. The simulator's worker thread finishes its block in
    flight before each bare-kernel segment (`settle`). Returns the graph's and the kernel's
    sim seconds per wall second over all segments, the kernel's CPU ms per 10 ms of sim
    time, the median wall and CPU-time fractions with the wall fraction's quartiles, and the
    block size.
    """
    import rclpy

    from bowsim_nodes import bringup, spin

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "OFF"
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = spin.make_executor("fast", context=ctx)
    args = bringup.build_parser().parse_args(["--gesture", "", "--mode", "fast"])
    sim_params = {"default_force": FORCES[0], "default_beta": BETA, "gesture_timeout_s": 0.0}
    if not whole_graph:  # alone: no classifier or gesture to wait for (else 60 s and an error)
        sim_params["wait_for"] = ""
    made = bringup.factories(args, {"simulator": sim_params,
                                    "gesture": {"force": FORCES[0], "beta": BETA}})
    nodes = [make(context=ctx) for make in made
             if whole_graph or make.func.__name__ == "SimulatorNode"]
    sim = next(node for node in nodes if node.get_name() == "simulator")
    sim.apply_process_settings()
    for node in nodes:
        ex.add_node(node)
    bare = BareKernel(sim.block_size)
    totals = np.zeros(5)  # graph sim s, graph wall s, kernel sim s, kernel wall s, CPU s
    ratios, ratios_cpu = [], []
    try:
        while sim.counters["blocks"] < 2:  # past start-up and the first re-placement
            ex.spin_once(timeout_sec=0.01)
        graph_switch = sys.getswitchinterval()  # the fast-mode simulator node sets it
        for _ in range(max(1, round(seconds / SEGMENT_S))):
            settle(sim)
            sys.setswitchinterval(PYTHON_SWITCH_INTERVAL_S)  # the kernel as a script runs it
            b_sim, b_wall, b_cpu = bare.run(SEGMENT_S)
            sys.setswitchinterval(graph_switch)
            # a block computed while the graph was not spun counts as done before t0
            t0, c0, s0 = (time.perf_counter(), time.process_time(),
                          sim.sim_time_s + sim.unpublished_s)
            while sim.sim_time_s < s0 + SEGMENT_S:
                ex.spin_once(timeout_sec=0.01)
            g_sim, g_wall, g_cpu = (sim.sim_time_s - s0, time.perf_counter() - t0,
                                    time.process_time() - c0)
            totals += (g_sim, g_wall, b_sim, b_wall, b_cpu)
            ratios.append(g_sim / g_wall / (b_sim / b_wall))
            ratios_cpu.append(g_sim / g_cpu / (b_sim / b_cpu))
        return {"rate": totals[0] / totals[1], "kernel_rate": totals[2] / totals[3],
                "kernel_ms_per_10ms": totals[4] / totals[2] * 10.0,
                "fraction": float(np.median(ratios)), "fraction_cpu": float(np.median(ratios_cpu)),
                "fraction_q1": float(np.percentile(ratios, 25)),
                "fraction_q3": float(np.percentile(ratios, 75)),
                "block_size": sim.block_size}
    finally:
        ex.shutdown()
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


class ProcessGraph:
    """The installed simulator, gesture and classifier as three processes under a reserved
    domain (localhost discovery), with a probe node in this process that collects
    ``/diagnostics`` and sets parameters."""

    def __init__(self, simulator_args: list[str], gesture_args: tuple[str, ...] = ()) -> None:
        self.commands = {"simulator": simulator_args,
                         "gesture": ["-p", f"force:={FORCES[0]}", "-p", f"beta:={BETA}",
                                     *gesture_args],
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

        def start(name):
            return subprocess.Popen(
                [str(BIN / name), "--ros-args", *self.commands[name]], env=env,
                stdout=open(Path(self._logdir.name) / f"{name}.log", "w"),  # noqa: SIM115
                stderr=subprocess.STDOUT)

        # the classifier, then the simulator, each up (its 1 Hz diagnostics seen here), then
        # the gesture: a fast-mode simulator waits for the gesture's controls, so it cannot
        # run (and finish) before the classifier has matched its publishers
        self.procs = {}
        for name in ("classifier", "simulator"):
            self.procs[name] = start(name)
            end = time.monotonic() + 60.0
            while f"bowsim/{name}" not in self.diag and time.monotonic() < end:
                self.spin_for(0.05)
        self.procs["gesture"] = start("gesture")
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
        return int(sim["blocks"]) - int(cls["first_block_sample"]) // int(sim["block_size"]) \
            - int(cls["blocks"])

    def stop_simulator(self) -> None:
        """Stop stepping, then wait for two diagnostics periods so the counts are final."""
        end = time.monotonic() + 5.0  # a fast run can be over before its first diagnostics
        while "bowsim/simulator" not in self.diag and time.monotonic() < end:
            self.spin_for(0.05)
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
        g.spin_for(max(FLIP_S, 1.1))  # past one 1 Hz diagnostics message
        start = dict(g.diag["bowsim/simulator"])  # counters of the start-up, not timed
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
            "graph_rt_overruns": int(sim["overruns"]) - int(start["overruns"]),
            "graph_rt_late_blocks": int(sim["late_blocks"]) - int(start["late_blocks"]),
            "graph_rt_startup_overruns": int(start["overruns"]),
            "graph_rt_latency_p50_ms": round(float(np.percentile(latencies, 50)), 2),
            "graph_rt_latency_p99_ms": round(float(np.percentile(latencies, 99)), 2),
            "graph_rt_latency_samples": len(latencies),
        }


def fast_multiprocess_rate(seconds: float) -> dict:
    """Three processes with the launch file's fast-mode parameters (the simulator's 100 ms
    blocks, 100 control samples per message): the simulator's sim-time rate and the blocks the
    classifier (another process, no back-pressure) lost."""
    from rosgraph_msgs.msg import Clock

    from bowsim_nodes import bringup, messages, qos

    with ProcessGraph(["-p", "mode:=fast", "-p", f"duration_s:={seconds + 1.0}",
                       "-p", "gesture_timeout_s:=60.0"],  # the gesture starts last
                      ("-p", f"samples_per_message:={bringup.FAST_CONTROL_SAMPLES}")) as g:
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
    parser.add_argument("--fast-seconds", type=float, default=10.0,
                        help="sim time of the fast multi-process run [s]")
    parser.add_argument("--fraction-seconds", type=float, default=40.0,
                        help=f"sim time of the fast in-process runs, in {SEGMENT_S:g} s graph "
                             "and bare-kernel segments [s]")
    args = parser.parse_args()
    figures = {}
    figures["graph_load_average_1min"] = round(os.getloadavg()[0], 2)
    graph = fast_graph_rate(args.fraction_seconds)
    alone = fast_graph_rate(args.fraction_seconds, whole_graph=False)
    figures["graph_fast_block_size"] = graph["block_size"]
    figures["graph_kernel_rt_factor"] = round(graph["kernel_rate"], 2)
    figures["graph_kernel_ms_per_block"] = round(graph["kernel_ms_per_10ms"], 3)
    figures["graph_classifier_ms_per_block"] = round(classifier_ms_per_block(2.0), 3)
    figures["graph_fast_rt_factor"] = round(graph["rate"], 2)
    figures["graph_fast_fraction"] = round(graph["fraction"], 3)
    figures["graph_fast_fraction_q1"] = round(graph["fraction_q1"], 3)
    figures["graph_fast_fraction_q3"] = round(graph["fraction_q3"], 3)
    figures["graph_fast_fraction_cpu"] = round(graph["fraction_cpu"], 3)
    figures["graph_fast_simulator_only_fraction"] = round(alone["fraction"], 3)
    figures["graph_fast_simulator_only_fraction_cpu"] = round(alone["fraction_cpu"], 3)
    multi = fast_multiprocess_rate(args.fast_seconds)
    figures.update(multi)
    figures["graph_fast_mp_fraction"] = round(
        multi["graph_fast_mp_rt_factor"] / graph["kernel_rate"], 3)
    figures.update(realtime_run(600.0 if args.soak else args.seconds))
    if args.soak:
        figures = {k.replace("graph_rt_", "graph_soak_"): v for k, v in figures.items()}
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
