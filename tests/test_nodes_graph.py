"""In-process tests of the node graph: simulator, gesture and classifier on one executor.

Each test gets a fresh rclpy Context with discovery off (conftest ``executor``). Runs are
short fast-mode runs (the simulator waits for the gesture, so they are deterministic).
"""

from __future__ import annotations

import ast
import collections
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytestmark = pytest.mark.ros

from bowsim_msgs.msg import (  # noqa: E402
    BowControl,
    BridgeBlock,
    ContactBlock,
    RegimeLabel,
    RunConfig,
    StringBlock,
)
from bowsim_nodes.classifier_node import ClassifierNode  # noqa: E402
from bowsim_nodes.gesture_node import GestureNode  # noqa: E402
from bowsim_nodes.simulator_node import (  # noqa: E402
    FAST_SWITCH_INTERVAL_S,
    MODEL_PARAMS,
    SimulatorNode,
)
from rclpy.exceptions import InvalidParameterValueException  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock as ClockMsg  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from bowsim_nodes import bringup, messages, qos  # noqa: E402
from bowsim_nodes import spin as spin_module  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FS_OUT = 44100.0


class Probe(Node):
    """Test node recording what the graph publishes."""

    def __init__(self, **kwargs):
        super().__init__("probe", **kwargs)
        self.contact: list[ContactBlock] = []
        self.bridge: list[BridgeBlock] = []
        self.string: list[StringBlock] = []
        self.labels: list[RegimeLabel] = []
        self.changes: list[RegimeLabel] = []
        self.configs: list[RunConfig] = []
        self.clock: list[int] = []
        # deep: the executor gives this node one message per topic per turn, and a loaded
        # realtime simulator catching up publishes several blocks in one turn (the classifier
        # ten labels per fast-mode block)
        deep = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(ContactBlock, qos.CONTACT_TOPIC, self.contact.append, deep)
        self.create_subscription(BridgeBlock, qos.BRIDGE_TOPIC, self.bridge.append, deep)
        self.create_subscription(StringBlock, qos.STRING_TOPIC, self.string.append, deep)
        self.create_subscription(RegimeLabel, qos.REGIME_TOPIC, self.labels.append, deep)
        self.create_subscription(RegimeLabel, qos.REGIME_CHANGE_TOPIC, self.changes.append,
                                 qos.REGIME_CHANGE_QOS)
        self.create_subscription(RunConfig, qos.CONFIG_TOPIC, self.configs.append,
                                 qos.CONFIG_QOS)
        self.create_subscription(ClockMsg, qos.CLOCK_TOPIC,
                                 lambda m: self.clock.append(messages.time_ns(m.clock)),
                                 qos.CLOCK_QOS)
        self.controls = self.create_publisher(BowControl, qos.CONTROLS_TOPIC, qos.CONTROLS_QOS)


def p(**values):
    return [Parameter(k, value=v) for k, v in values.items()]


def graph(executor, ctx, sim=None, gesture=None, classifier=True):
    """Simulator (fast mode), gesture node and classifier, plus a Probe; returns them."""
    nodes = {"probe": Probe(context=ctx)}
    if classifier:
        nodes["classifier"] = ClassifierNode(context=ctx)
    nodes["simulator"] = SimulatorNode(context=ctx, parameter_overrides=p(
        **{"mode": "fast", "features.body": "rigid", **(sim or {})}))
    if gesture is not None:
        nodes["gesture"] = GestureNode(context=ctx, parameter_overrides=p(**gesture))
    for node in nodes.values():
        executor.add_node(node)
    return nodes


def run_until(executor, spin, sim, seconds, timeout=30.0):
    assert spin(executor, lambda: sim.sim_time_s >= seconds, timeout), \
        f"simulator reached only {sim.sim_time_s:.3f} s"


def steady_labels(labels, after_s=0.2):
    return collections.Counter(m.regime_name for m in labels
                               if m.window_start_sample >= after_s * FS_OUT)


def test_mid_wedge_constant_gesture_is_helmholtz(executor, ros_context, spin):
    n = graph(executor, ros_context, sim={"duration_s": 0.6},
              gesture={"force": 0.4, "velocity": 0.05, "beta": 0.1})
    run_until(executor, spin, n["simulator"], 0.6)
    spin(executor, lambda: len(n["probe"].labels) >= 50, 5.0)
    counts = steady_labels(n["probe"].labels)
    assert sum(counts.values()) >= 30, counts
    assert counts["helmholtz"] >= 0.9 * sum(counts.values()), counts
    # the stream: contiguous, stamped with the sim time of its first sample, controls in effect
    contact = n["probe"].contact
    block = n["simulator"].block_size
    assert block == 4410  # fast mode's default: 100 ms blocks
    assert {len(m.nominal_force) for m in contact} == {block}
    firsts = [m.first_sample for m in contact]
    assert firsts == list(range(0, block * len(contact), block))
    for m in contact:
        assert messages.time_ns(m.header.stamp) == messages.sample_time_ns(m.first_sample, FS_OUT)
    force = np.concatenate([messages.view(m.nominal_force) for m in contact])
    beta = np.concatenate([messages.view(m.beta) for m in contact])
    np.testing.assert_allclose(force, 0.4)
    np.testing.assert_allclose(beta, 0.1)
    assert n["probe"].changes and n["probe"].changes[-1].regime_name == "helmholtz"
    assert n["classifier"].counters["gaps"] == 0  # nothing lost in fast mode
    assert n["probe"].configs and n["probe"].configs[-1].body == "rigid"


def test_published_blocks_equal_the_streaming_core_and_the_naive_reference(
        executor, ros_context, spin):
    """What the node publishes (default controls, 96-sample blocks) is, bit for bit, a
    streaming `Simulator` + `Decimator` of the same controls, and to 1e-12 the per-sample
    naive reference (tests/naive.py: direct sums, the probe filter inside the step) decimated:
    the probe filter after the step loop (`bowsim_core.model.probe`) changes nothing published."""
    from bowsim_core.model.base import CONTROL_SMOOTHING_S, OUT_FIELDS, SignalBlock
    from bowsim_core.model.decimate import Decimator
    from bowsim_core.model.simulator import Simulator as CoreSimulator
    from tests.naive import kernel_naive

    n = graph(executor, ros_context, sim={"block_size": 96, "duration_s": 2 * 96 / FS_OUT},
              classifier=False)
    sim, probe = n["simulator"], n["probe"]
    assert spin(executor, lambda: len(probe.string) >= 2 and len(probe.bridge) >= 2, 20.0)
    got = {name: np.concatenate([messages.view(getattr(m, name)) for m in probe.string[:2]])
           for name in ("bow_point_velocity", "torsion_velocity", "probe_velocity_x",
                        "probe_displacement_x")}
    for src, dst in (("bridge_force_x", "force_x"), ("bridge_velocity_x", "velocity_x")):
        got[src] = np.concatenate([messages.view(getattr(m, dst)) for m in probe.bridge[:2]])
    steps = 2 * sim.n_step
    core, dec = CoreSimulator(sim.params, 0.1), Decimator(sim.fs)
    stream = SignalBlock.concatenate([dec(core.step(sim.n_step, v_b=0.05, F=0.5))
                                      for _ in range(2)])
    ref = kernel_naive(sim.params, 0.1, np.full(steps, 0.05), np.full(steps, 0.5),
                       smoothing_s=CONTROL_SMOOTHING_S)
    zeros = {name: np.zeros(steps) for name in OUT_FIELDS}
    naive = Decimator(sim.fs, fields=tuple(got)).decimate(SignalBlock(
        first_sample=0, sample_rate=sim.fs, state=ref["state"],
        **{**zeros, **{name: ref[name] for name in got}}))[2]
    for r, (name, x) in enumerate(got.items()):
        np.testing.assert_array_equal(x, getattr(stream, name), err_msg=name)
        scale = max(1.0, float(np.max(np.abs(naive[r]))))
        np.testing.assert_allclose(x, naive[r], rtol=0, atol=1e-12 * scale, err_msg=name)
    assert np.ptp(got["probe_velocity_x"]) > 0.01  # the probe moves: a live comparison


def test_far_above_fmax_is_not_helmholtz(executor, ros_context, spin):
    # F_max,hyp(Z_eff) = 1.0 N at beta = 0.1 (spec §15.2); 2.5 N is far above it
    n = graph(executor, ros_context, sim={"duration_s": 0.5},
              gesture={"force": 2.5, "velocity": 0.05, "beta": 0.1})
    run_until(executor, spin, n["simulator"], 0.5)
    spin(executor, lambda: len(n["probe"].labels) >= 40, 5.0)
    counts = steady_labels(n["probe"].labels)
    assert sum(counts.values()) >= 20 and counts["helmholtz"] == 0, counts


@pytest.mark.parametrize(("body", "after_s", "regime"), [("rigid", 0.2, "helmholtz"),
                                                      ("modal_1d", 0.4, "multiple_slip")])
def test_seed_case_script_is_labelled_as_its_file_says(executor, ros_context, spin, body,
                                                       after_s, regime):
    # seed Fig. 3 point (beta 0.037, F 0.544 N): Helmholtz with a rigid body; just below
    # F_min with the synthetic 51-mode body (comment in seed_beta0037_F0544.yaml)
    n = graph(executor, ros_context, sim={"duration_s": 1.0, "features.body": body},
              gesture={"script": "seed_beta0037_F0544.yaml", "use_sim_time": True})
    run_until(executor, spin, n["simulator"], 1.0)
    spin(executor, lambda: len(n["probe"].labels) >= 91, 5.0)
    counts = steady_labels(n["probe"].labels, after_s)
    assert sum(counts.values()) >= 50 and counts[regime] >= 0.9 * sum(counts.values()), counts


@pytest.mark.parametrize("release", ["force: 0.0, velocity: 0.0", "force: 0.0"],
                         ids=["released", "lifted"])
def test_note_ending_in_a_release_is_labelled_free(executor, ros_context, spin, tmp_path,
                                                   release):
    """A Helmholtz note whose F_nom (and v_b) ramp to 0 at 0.40-0.42 s: the node labels every
    window after the release ``free`` (§14 step 0), and the note Helmholtz. The lifted bow
    keeps moving, so its windows are ``free`` by the F_nom the node passes on."""
    script = tmp_path / "release.yaml"
    script.write_text("start: {force: 0.4, velocity: 0.05, beta: 0.1}\nsegments:\n"
                      "  - hold: {duration: 0.4}\n"
                      f"  - ramp: {{duration: 0.02, {release}, shape: linear}}\n"
                      "  - hold: {duration: 0.5}\n")
    n = graph(executor, ros_context, sim={"duration_s": 0.9},
              gesture={"script": str(script), "use_sim_time": True})
    run_until(executor, spin, n["simulator"], 0.9)
    assert spin(executor, lambda: len(n["probe"].labels) >= 81, 5.0)  # (0.9 - 0.1) / 0.01 + 1
    labels = n["probe"].labels
    note = [m for m in labels
            if m.window_start_sample >= 0.2 * FS_OUT and m.window_end_sample <= 0.4 * FS_OUT]
    after = [m for m in labels if m.window_start_sample >= 0.47 * FS_OUT]  # 25 x 2 ms smoothing
    assert note and {m.regime_name for m in note} == {"helmholtz"}
    assert after and {(m.regime, m.regime_name) for m in after} == {(RegimeLabel.FREE, "free")}
    assert n["probe"].changes[-1].regime_name == "free"


def test_simulator_parameters_validated_with_reasons(executor, ros_context, spin):
    n = graph(executor, ros_context, classifier=False, sim={"gesture_timeout_s": 0.2})
    sim = n["simulator"]
    reasons = {}
    for name, value in [("friction.mu_d", 0.9), ("features.body", "modal_3d"),
                        ("numerics.fs", 176400.0), ("string.T", -1.0),
                        ("numerics.probe_position", 0.8), ("bad_input", "ignore"),
                        ("body.table", "/nonexistent/modes.csv")]:
        result = sim.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, name
        reasons[name] = result.reason
    assert "friction.mu_d" in reasons["friction.mu_d"] and "0.9" in reasons["friction.mu_d"]
    assert "modal_3d" in reasons["features.body"]
    assert "read-only" in reasons["numerics.fs"]
    assert "out of range" in reasons["string.T"]  # descriptor range
    assert "probe_position" in reasons["numerics.probe_position"]
    assert reasons["bad_input"] == "bad_input = 'ignore' is not one of clamp, reject"
    assert "modes.csv" in reasons["body.table"]
    # a valid model change is applied and restarts the run from the sawtooth
    assert spin(executor, lambda: sim.sim_time_s > 0.05, 10.0)
    assert sim.counters["control_underruns"] == 1  # the probe's publisher never sends
    ok = sim.set_parameters([Parameter("friction.v0", value=0.05)])[0]
    assert ok.successful, ok.reason
    assert sim.params.friction.v0 == 0.05 and sim.counters["restarts.parameters"] == 1
    assert sim.n < 0.05 * sim.fs
    # every model field (hair_transverse follows dual_polarization) is a ROS parameter
    from bowsim_core.model.params import ModelParams

    fields = {f"{s}.{k}" for s, d in ModelParams().to_dict().items() for k in d}
    assert fields - set(MODEL_PARAMS) == {"features.hair_transverse"}
    descriptor = sim.describe_parameter("string.T")
    assert "[N]" in descriptor.description and descriptor.floating_point_range


def test_every_run_gets_a_new_run_id(executor, ros_context, spin):
    """A restart from the sawtooth (a model parameter change, a reset) begins a new run: its
    /sim/config and its diagnostics carry a new run_id."""
    n = graph(executor, ros_context, classifier=False, sim={"gesture_timeout_s": 0.0})
    sim, configs = n["simulator"], n["probe"].configs
    assert spin(executor, lambda: len(configs) >= 1, 5.0)
    assert configs[-1].run_id == sim.run_id == sim.status_values()["run_id"]
    ids = [sim.run_id]
    for change in (Parameter("friction.v0", value=0.05), Parameter("reset", value=True)):
        assert sim.set_parameters([change])[0].successful
        assert spin(executor, lambda: len(configs) > len(ids), 5.0), change.name
        assert configs[-1].run_id == sim.run_id == sim.status_values()["run_id"]
        ids.append(sim.run_id)
    assert len(set(ids)) == 3, ids


def test_bad_startup_config_fails_fast(ros_context):
    with pytest.raises(InvalidParameterValueException):
        SimulatorNode(context=ros_context, parameter_overrides=p(**{"string.Q": -5.0}))
    with pytest.raises(ValueError, match="friction.mu_d"):
        SimulatorNode(context=ros_context, parameter_overrides=p(**{"friction.mu_d": 0.95}))


def test_initial_rest_from_the_parameter_and_a_gesture_script(ros_context, tmp_path):
    """``initial`` = rest: every run of the node starts from a string at rest (issue 18); a
    script's ``initial:`` reaches the simulator through the bringup; a bad value is refused."""
    sim = SimulatorNode(context=ros_context, parameter_overrides=p(initial="rest"))
    try:
        assert sim.live.sim.initial == "rest"
        assert sim._run_config().initial_condition == "rest"  # in /sim/config and recordings
        sim.live.sim.reset()
        assert not np.any(sim.live.sim.step(200, v_b=0.0, F=0.5).bridge_force_x)
    finally:
        sim.destroy_node()
    with pytest.raises(ValueError, match="^initial = 'still' is not one of sawtooth, rest$"):
        SimulatorNode(context=ros_context, parameter_overrides=p(initial="still"))
    script = tmp_path / "attack.yaml"
    script.write_text("start: {force: 0.5, velocity: 0.0, beta: 0.1}\ninitial: rest\n"
                      "segments:\n  - attack: {duration: 0.1, acceleration: 2, velocity: 0.1}\n")
    args = bringup.build_parser().parse_args(["--gesture", str(script)])
    assert bringup.node_parameters(args)["simulator"]["initial"] == "rest"
    args = bringup.build_parser().parse_args(["--gesture", "crescendo_wedge.yaml"])
    assert "initial" not in bringup.node_parameters(args)["simulator"]


def test_gesture_script_parameter_refuses_bad_file_with_line(executor, ros_context, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("start: {force: 0.5, velocity: 0.05, beta: 0.1}\nsegments:\n"
                   "  - ramp: {duration: 1.0, beta: 0.7}\n")
    node = GestureNode(context=ros_context)
    executor.add_node(node)
    result = node.set_parameters([Parameter("script", value=str(bad))])[0]
    assert not result.successful and "bad.yaml:3:" in result.reason and "0.7" in result.reason
    good = node.set_parameters([Parameter("script", value="crescendo_wedge.yaml")])[0]
    assert good.successful, good.reason
    assert node.track.source == "script:crescendo_wedge.yaml"


def test_bad_control_input_clamped_or_rejected(executor, ros_context, spin):
    n = graph(executor, ros_context, classifier=False,
              sim={"default_force": 0.3, "default_beta": 0.1, "gesture_timeout_s": 0.2})
    probe, sim = n["probe"], n["simulator"]
    assert spin(executor, lambda: len(probe.contact) >= 2, 10.0)
    t_ns = probe.clock[-1]
    probe.controls.publish(messages.bow_control(
        t_ns, 0, 1000.0, [math.nan, -1.0, 0.3, 0.3], [0.05] * 4, [0.1, 0.1, 0.7, 0.1], "test"))
    probe.controls.publish(messages.bow_control(t_ns, 0, 1000.0, [0.3, 0.3], [0.05], [0.1],
                                                "test"))  # malformed: unequal lengths
    assert spin(executor, lambda: sim.counters["controls_received"] >= 2, 5.0)
    counts = sim.sanitizer.counts
    assert counts["non_finite"] == 1 and counts["negative_force"] == 1
    assert counts["beta_range"] == 1 and sim.counters["controls_malformed"] == 1
    start = len(probe.contact)
    assert spin(executor, lambda: len(probe.contact) >= start + 5, 10.0)
    for m in probe.contact:
        for name in ("nominal_force", "beta", "friction_force", "effective_force"):
            x = messages.view(getattr(m, name))
            assert np.isfinite(x).all()
        assert (messages.view(m.nominal_force) >= 0).all()
        assert ((messages.view(m.beta) > 0) & (messages.view(m.beta) < 0.5)).all()
    # reject: the block is dropped and counted
    assert sim.set_parameters([Parameter("bad_input", value="reject")])[0].successful
    received = sim.counters["controls_received"]
    probe.controls.publish(messages.bow_control(probe.clock[-1], 0, 1000.0, [-1.0], [0.05],
                                                [0.1], "test"))
    assert spin(executor, lambda: sim.counters["controls_received"] > received, 5.0)
    assert sim.sanitizer.rejected_blocks == 1


def test_non_finite_state_is_reported_and_reset(executor, ros_context, spin, monkeypatch):
    n = graph(executor, ros_context, classifier=False, sim={"gesture_timeout_s": 0.1})
    sim, probe = n["simulator"], n["probe"]
    assert spin(executor, lambda: len(probe.contact) >= 3, 10.0)
    real_step = sim.live.sim.step

    def poisoned(*args, **kwargs):
        blk = real_step(*args, **kwargs)
        blk.bridge_force_x[100] = math.nan
        monkeypatch.setattr(sim.live.sim, "step", real_step)
        return blk

    monkeypatch.setattr(sim.live.sim, "step", poisoned)
    block = sim.block_size

    def restarted_twice() -> bool:
        """Two blocks of the restarted run are in: the blocks in flight before the poisoned
        one (published first, in order) do not count."""
        firsts = [m.first_sample for m in probe.contact]
        return 0 in firsts[1:] and len(firsts) >= firsts.index(0, 1) + 2

    assert spin(executor, restarted_twice, 10.0)
    assert sim.counters["non_finite_resets"] == 1
    for m in probe.contact:
        assert np.isfinite(messages.view(m.friction_force)).all()
    firsts = [m.first_sample for m in probe.contact]
    restart = firsts.index(0, 1)  # the poisoned block was not published; the run restarted
    assert firsts[:restart] == list(range(0, block * restart, block))
    assert firsts[restart:restart + 2] == [0, block]
    assert len(probe.configs) >= 2  # config republished on reset


def test_sim_time_follows_the_simulator(executor, ros_context, spin):
    n = graph(executor, ros_context, sim={"duration_s": 0.3},
              gesture={"force": 0.4, "velocity": 0.05, "beta": 0.1, "use_sim_time": True})
    watcher = Node("watcher", context=ros_context, parameter_overrides=p(use_sim_time=True))
    executor.add_node(watcher)
    sim, probe = n["simulator"], n["probe"]
    run_until(executor, spin, sim, 0.3)
    assert spin(executor, lambda: probe.clock and probe.clock[-1] == round(0.3 * 1e9), 5.0)
    spin(executor, lambda: watcher.get_clock().now().nanoseconds == probe.clock[-1], 2.0)
    assert watcher.get_clock().ros_time_is_active
    assert watcher.get_clock().now().nanoseconds == probe.clock[-1]  # on /clock, not the wall
    # /clock: 0 at the start (repeated while the simulator waits for its first controls),
    # then the end of every block
    start = probe.clock.index(next(t for t in probe.clock if t > 0))
    assert start >= 1 and not any(probe.clock[:start])
    assert probe.clock[start:] == [messages.sample_time_ns(m.first_sample + sim.block_size,
                                                           FS_OUT) for m in probe.contact]
    for m in probe.labels:
        assert messages.time_ns(m.header.stamp) == messages.sample_time_ns(
            m.window_end_sample, FS_OUT)
    # a reset restarts sim time, the run and the gesture
    client = watcher.create_client(Trigger, qos.RESET_SERVICE)
    assert client.wait_for_service(timeout_sec=2.0)
    sim.set_parameters([Parameter("duration_s", value=0.6)])
    before = len(probe.contact)
    future = client.call_async(Trigger.Request())
    assert spin(executor, future.done, 5.0) and future.result().success
    assert spin(executor, lambda: n["gesture"].restarts == 1, 5.0)
    assert spin(executor, lambda: probe.contact[-1].first_sample > 0
                and any(m.first_sample == 0 for m in probe.contact[before:]), 5.0)


def test_classifier_reports_gaps_as_unknown(executor, ros_context, spin):
    classifier = ClassifierNode(context=ros_context)
    probe = Probe(context=ros_context)
    source = Node("source", context=ros_context)
    for node in (classifier, probe, source):
        executor.add_node(node)
    config_pub = source.create_publisher(RunConfig, qos.CONFIG_TOPIC, qos.CONFIG_QOS)
    bridge_pub = source.create_publisher(BridgeBlock, qos.BRIDGE_TOPIC, qos.SIGNAL_QOS)
    contact_pub = source.create_publisher(ContactBlock, qos.CONTACT_TOPIC, qos.SIGNAL_QOS)
    config_pub.publish(RunConfig(output_sample_rate=FS_OUT, lowpass_cutoff_hz=13230.0,
                                 parameters_yaml="string: {f0: 146.8, Z0: 0.55}\n"))
    assert spin(executor, lambda: classifier.sc is not None, 5.0)
    # ideal Helmholtz sawtooth-like bridge force and a stick/slip pattern, beta = 0.1
    n_period = FS_OUT / 146.8
    idx = np.arange(441 * 40)
    phase = (idx / n_period) % 1.0
    force = phase - 0.5
    state = (phase > 0.9).astype(np.uint8)

    class Blk:
        sample_rate = FS_OUT

    def send(first):
        blk = Blk()
        blk.first_sample = first
        sl = slice(first, first + 441)
        for name in ("bridge_force_x", "bridge_force_y", "bridge_velocity_x",
                     "bridge_velocity_y"):
            setattr(blk, name, force[sl] if name == "bridge_force_x" else 0 * force[sl])
        for name in messages.CONTACT_FIELDS:
            setattr(blk, name, np.full(441, 0.1 if name == "beta" else 0.05))
        blk.state = state[sl]
        bridge_pub.publish(messages.bridge_block(blk))
        contact_pub.publish(messages.contact_block(blk))

    for k in range(15):
        send(441 * k)
    for k in range(17, 40):  # blocks 15 and 16 are lost
        send(441 * k)
    assert spin(executor, lambda: classifier.counters["blocks"] == 38, 5.0)
    assert spin(executor, lambda: len(probe.labels) >= 20, 5.0)
    unknown = [m for m in probe.labels if m.regime == RegimeLabel.UNKNOWN]
    assert [(m.window_start_sample, m.window_end_sample) for m in unknown] == \
        [(441 * 15, 441 * 17)]
    assert classifier.counters["gaps"] == 1 and classifier.counters["gap_samples"] == 882
    for m in probe.labels:  # no window spans the gap
        if m.regime != RegimeLabel.UNKNOWN:
            assert m.window_end_sample <= 441 * 15 or m.window_start_sample >= 441 * 17


def test_bringup_and_launch_share_arguments():
    parser = bringup.build_parser()
    dests = {a.dest for a in parser._actions} - {"help"}
    tree = ast.parse((ROOT / "bowsim_nodes/launch/experiment.launch.py").read_text())
    compile(tree, "experiment.launch.py", "exec")
    arguments = next(node for node in ast.walk(tree) if isinstance(node, ast.Assign)
                     and getattr(node.targets[0], "id", "") == "ARGUMENTS")
    assert set(ast.literal_eval(arguments.value)) == dests
    args = parser.parse_args(["--mode", "fast", "--features", "body=rigid,torsion=off",
                              "--record", "on"])
    params = bringup.node_parameters(args)
    assert params["simulator"]["features.body"] == "rigid"
    assert params["simulator"]["features.torsion"] is False
    assert params["gesture"]["use_sim_time"] and params["classifier"]["use_sim_time"]
    # --wait-for: nodes of other processes (a recorder of its own), each named once
    params = bringup.node_parameters(parser.parse_args(["--wait-for", "recorder, viewer"]))
    assert params["simulator"]["wait_for"] == "classifier,gesture,recorder,viewer"
    assert params["gesture"]["wait_for"] == "simulator,recorder,viewer"
    assert params["classifier"]["wait_for"] == "recorder,viewer"
    params = bringup.node_parameters(parser.parse_args(["--record", "on", "--wait-for",
                                                        "recorder"]))
    assert params["simulator"]["wait_for"] == "classifier,gesture,recorder"
    with pytest.raises(ValueError, match="warp"):
        bringup.parse_features("warp=9")
    with pytest.raises(ValueError, match="maybe"):
        bringup.parse_features("torsion=maybe")


def _not_started(*_args, **_kwargs):
    raise AssertionError("the graph was started")


@pytest.mark.parametrize(("text", "message"), [
    (None, "--gesture nosuch.yaml: no such file; looked in {cwd}, "),
    ("start: {force: 0.5, velocity: 0.05, beta: 0.1}\nsegments:\n"
     "  - ramp: {duration: 1.0, beta: 0.7}\n",
     "--gesture nosuch.yaml:3: segments[0].ramp.beta = 0.7 is outside the allowed range "
     "(0, 0.5)"),
])
def test_bringup_refuses_a_bad_gesture_before_starting(tmp_path, monkeypatch, capsys, text,
                                                       message):
    """A missing gesture file (naming the folders searched) or a malformed one is refused
    with one line and exit code 2, before any node is created."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(bringup, "factories", _not_started)
    if text is not None:
        (tmp_path / "nosuch.yaml").write_text(text)
    assert bringup.main(["--gesture", "nosuch.yaml", "--mode", "fast"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("bowsim bringup: "
                                               + message.format(cwd=tmp_path))
    if text is None:  # and the package's config folder, where the shipped gestures are
        assert err[0].endswith(str(Path(bringup.__file__).resolve().parents[1] / "config"))


def test_bringup_refuses_parameters_it_sets_itself(monkeypatch, capsys):
    monkeypatch.setattr(bringup, "factories", _not_started)
    argv = ["--gesture", "", "--", "--ros-args", "-p", "gesture:script:=beta_sweep.yaml"]
    assert bringup.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("bowsim bringup: -p gesture:script:=beta_sweep.yaml: the bringup "
                          "sets gesture:script itself") and err.count("\n") == 1


@pytest.mark.parametrize("value", ["-1", "nan"])
def test_bringup_refuses_a_bad_duration_before_starting(monkeypatch, capsys, value):
    """A negative or NaN --duration is one line and exit code 2 (a node refused it, exit 1)."""
    monkeypatch.setattr(bringup, "factories", _not_started)
    assert bringup.main(["--gesture", "", "--duration", value]) == 2
    err = capsys.readouterr().err
    assert err == (f"bowsim bringup: --duration = {value} is outside the allowed range "
                   "[0, inf) s: 0 runs until Ctrl-C\n")


def test_bringup_refuses_ros_args_that_rcl_cannot_parse(monkeypatch, capsys):
    """A malformed -p rule is one line naming it and the form, exit code 2 (rclpy.init's
    RCLError was a traceback); rcl's own log line goes to the C stderr, not through Python."""
    monkeypatch.setattr(bringup, "factories", lambda *_a, **_k: [_not_started])  # no node
    argv = ["--gesture", "", "--", "--ros-args", "-p", "/x:y:=1"]
    assert bringup.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("bowsim: --ros-args: failed to initialize rcl: Couldn't parse "
                          "parameter override rule: '-p /x:y:=1'") and err.count("\n") == 1
    assert err.endswith("(the form is -p [NODE:]NAME:=VALUE)\n") and "lexer" not in err


class Declares(Node):
    """A node with the given parameters (for the -p checks)."""

    def __init__(self, name, *params):
        super().__init__(name)
        self.values = {p: self.declare_parameter(p, "").value for p in params}


@pytest.mark.parametrize(("rule", "message"), [
    ("recorder.output:=x.mcap", "no node has a parameter 'recorder.output'; for node "
                                "'recorder' write -p recorder:output:=x.mcap"),
    ("recorder:outptu:=x.mcap", "node 'recorder' has no parameter 'outptu'; its parameters: "
                                "output, start_type_description_service, use_sim_time"),
    ("replay:rate:=2.0", "no node 'replay' here; nodes: gesture, recorder"),
    ("scrip:=x.yaml", "no node has a parameter 'scrip'; parameters: output, script, "
                      "start_type_description_service, use_sim_time"),
    ("recorder:output:=x.mcap", None),
    ("script:=x.yaml", None),
])
def test_unknown_command_line_parameters_are_refused(monkeypatch, capsys, rule, message):
    """``-p`` rules that set no parameter of any node (rclpy ignores them) are refused with
    the known names and exit code 2, before the graph spins; known ones are taken."""
    from bowsim_nodes import spin as spin_mod

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    made = []

    def make(name, *params):
        return lambda: made.append(Declares(name, *params)) or made[-1]

    code = spin_mod.run([make("recorder", "output"), make("gesture", "script")],
                        ["prog", "--ros-args", "-p", rule], until=lambda: True)
    err = capsys.readouterr().err
    if message is None:
        assert code == 0 and err == ""
        assert [n.values for n in made] == [
            {"output": "x.mcap" if rule.startswith("recorder") else ""},
            {"script": "" if rule.startswith("recorder") else "x.yaml"}]
    else:
        assert code == 2 and err == f"bowsim: -p {rule}: {message}\n"


def test_bringup_fast_mode_delivers_every_label_in_process(ros_context, spin):
    """The bringup's fast-mode composition: 100 ms blocks on an EventsExecutor, so an
    in-process subscriber (depth 50) gets all ten labels of every block; on a
    SingleThreadedExecutor it would take one per turn, one block per turn, and lose them."""
    from rclpy.executors import SingleThreadedExecutor

    args = bringup.build_parser().parse_args(["--mode", "fast", "--gesture", "",
                                              "--duration", "1.0"])
    ex = spin_module.make_executor("fast", context=ros_context)
    assert not isinstance(ex, SingleThreadedExecutor)  # rclpy here has the EventsExecutor
    made = bringup.factories(args, {"simulator": {"features.body": "rigid"},
                                    "gesture": {"force": 0.4, "beta": 0.1}})
    sys.setswitchinterval(0.005)  # Python's default, which the fast-mode simulator changes
    nodes = [Probe(context=ros_context)] + [make(context=ros_context) for make in made]
    probe, sim = nodes[0], next(n for n in nodes if n.get_name() == "simulator")
    # the fast-mode node shortens the process's thread switch interval (its worker takes the
    # GIL back after every kernel call), when main() asks it to, not in its constructor
    assert sys.getswitchinterval() == 0.005
    sim.apply_process_settings()
    assert sys.getswitchinterval() == pytest.approx(FAST_SWITCH_INTERVAL_S)
    try:
        for node in nodes:
            ex.add_node(node)
        assert spin(ex, lambda: probe.labels
                    and probe.labels[-1].window_end_sample >= 1.0 * FS_OUT, 20.0)
        assert sim.block_size == 4410 and sim.mode == "fast"
        ends = [m.window_end_sample for m in probe.labels]
        assert ends == list(range(4410, 44101, 441))  # every window, in order
        assert [m.first_sample for m in probe.contact] == list(range(0, 44100, 4410))
    finally:
        ex.shutdown()
        for node in reversed(nodes):
            node.destroy_node()


def test_bringup_falls_back_to_10ms_blocks_without_events_executor(ros_context, monkeypatch):
    from rclpy.executors import SingleThreadedExecutor

    args = bringup.build_parser().parse_args(["--mode", "fast"])
    fast = {f.func.__name__: dict((q.name, q.value) for q in f.keywords["parameter_overrides"])
            for f in bringup.factories(args)}
    assert "block_size" not in fast["SimulatorNode"]  # the node's fast default, 4410
    monkeypatch.setattr(spin_module, "events_executor", lambda: None)
    fallback = {f.func.__name__: dict((q.name, q.value) for q in f.keywords["parameter_overrides"])
                for f in bringup.factories(args)}
    assert fallback["SimulatorNode"]["block_size"] == 441
    for mode in ("fast", "realtime"):
        ex = spin_module.make_executor(mode, context=ros_context)
        assert isinstance(ex, SingleThreadedExecutor)
        ex.shutdown()


def test_params_files_are_read_by_the_nodes(tmp_path):
    import rclpy
    from rclpy.context import Context

    own = tmp_path / "p.yaml"
    own.write_text("/**/simulator:\n  ros__parameters:\n    numerics: {probe_position: 0.2}\n"
                   "    features: {body: rigid}\n/**/gesture:\n  ros__parameters:\n"
                   "    lead_s: 0.05\n")
    shipped = ROOT / "bowsim_nodes/config/experiment_params.yaml"
    for path in (own, shipped):
        ctx = Context()
        rclpy.init(context=ctx, args=["--ros-args", "--params-file", str(path)])
        try:
            gesture = GestureNode(context=ctx)
            sim = SimulatorNode(context=ctx, namespace="/exp1",
                                parameter_overrides=p(mode="fast"))
            if path == own:  # /**/ keys match in any namespace
                assert gesture.lead_s == 0.05
                assert sim.params.numerics.probe_position == 0.2
                assert sim.params.features.body == "rigid"
            sim.destroy_node()
            gesture.destroy_node()
        finally:
            rclpy.try_shutdown(context=ctx)


class ControlsProbe(Node):
    def __init__(self, **kwargs):
        super().__init__("controls_probe", **kwargs)
        self.msgs: list[BowControl] = []
        self.create_subscription(BowControl, qos.CONTROLS_TOPIC, self.msgs.append,
                                 qos.CONTROLS_QOS)
        self.clock = self.create_publisher(ClockMsg, qos.CLOCK_TOPIC, qos.CLOCK_QOS)


def test_gesture_publishes_script_ahead_of_sim_time_and_knobs_at_once(executor, ros_context,
                                                                      spin, tmp_path):
    script = tmp_path / "g.yaml"
    script.write_text("start: {force: 0.2, velocity: 0.05, beta: 0.1}\nsegments:\n"
                      "  - ramp: {duration: 0.05, force: 0.7}\n")
    gesture = GestureNode(context=ros_context, parameter_overrides=p(script=str(script),
                                                                      lead_s=0.02))
    probe = ControlsProbe(context=ros_context)
    executor.add_node(gesture)
    executor.add_node(probe)
    spin(executor, lambda: False, 0.2)
    assert probe.msgs == []  # nothing before the first /clock
    probe.clock.publish(messages.clock_msg(0))
    assert spin(executor, lambda: len(probe.msgs) >= 3, 5.0)
    spin(executor, lambda: False, 0.1)
    assert len(probe.msgs) == 3  # sim time 0 + lead 20 ms: samples 0..29, no further
    probe.clock.publish(messages.clock_msg(40_000_000))  # the simulator advanced to 40 ms
    assert spin(executor, lambda: len(probe.msgs) >= 7, 5.0)
    firsts = [m.first_sample for m in probe.msgs]
    assert firsts[:7] == list(range(0, 70, 10))
    force = np.concatenate([messages.view(m.force) for m in probe.msgs[:5]])
    np.testing.assert_allclose(force, 0.2 + 0.5 * np.arange(1, 51) / 50)
    for m in probe.msgs:
        assert messages.time_ns(m.header.stamp) == m.first_sample * 1_000_000
        assert m.header.frame_id == "script:g.yaml" and m.control_rate == 1000.0
    # knobs: a change goes out at once, stamped at the simulator's current sim time
    assert gesture.set_parameters([Parameter("script", value="")])[0].successful
    assert gesture.set_parameters([Parameter("force", value=0.9)])[0].successful

    def changed():
        return [m for m in probe.msgs if messages.view(m.force)[0] == 0.9]

    assert spin(executor, lambda: bool(changed()), 2.0)
    first = changed()[0]
    assert messages.time_ns(first.header.stamp) == 40_000_000
    np.testing.assert_allclose(messages.view(first.force), 0.9)
    assert first.header.frame_id == "live:knobs"


def test_gesture_joining_a_running_simulator_starts_at_its_sim_time(executor, ros_context,
                                                                    spin):
    gesture = GestureNode(context=ros_context, parameter_overrides=p(lead_s=0.02))
    probe = ControlsProbe(context=ros_context)
    executor.add_node(gesture)
    executor.add_node(probe)
    spin(executor, lambda: False, 0.2)  # its wall timer has fired: still nothing sent
    probe.clock.publish(messages.clock_msg(5_000_000_000))  # the simulator is at 5 s
    assert spin(executor, lambda: len(probe.msgs) >= 3, 5.0)
    spin(executor, lambda: False, 0.1)
    assert len(probe.msgs) == 3  # 5 s + lead 20 ms, not the 5 s already simulated
    assert [messages.time_ns(m.header.stamp) for m in probe.msgs] == [
        5_000_000_000 + 10_000_000 * k for k in range(3)]
    assert [m.first_sample for m in probe.msgs] == [0, 10, 20]


def run_script_fast(executor, ctx, spin, script: Path) -> np.ndarray:
    n = graph(executor, ctx, classifier=False, sim={"duration_s": 0.3},
              gesture={"script": str(script), "use_sim_time": True})
    run_until(executor, spin, n["simulator"], 0.3)
    spin(executor, lambda: len(n["probe"].bridge) >= 3, 2.0)
    return np.concatenate([messages.view(m.force_x) for m in n["probe"].bridge])


def test_fast_mode_is_deterministic(spin, tmp_path, monkeypatch):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    script = tmp_path / "g.yaml"
    script.write_text("start: {force: 0.2, velocity: 0.05, beta: 0.1}\nsegments:\n"
                      "  - crescendo: {duration: 0.2, force: 0.6}\n  - bow_change: {}\n")
    runs = []
    for _ in range(2):
        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        try:
            runs.append(run_script_fast(ex, ctx, spin, script))
        finally:
            for node in list(ex.get_nodes()):
                node.destroy_node()
            ex.shutdown()
            rclpy.try_shutdown(context=ctx)
    assert runs[0].size == round(0.3 * FS_OUT)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_fast_mode_parameter_changes_keep_the_block_in_flight(spin, monkeypatch):
    """A parameter set while the fast-mode simulator computes the next block on its worker
    (here ``beta_tolerance``, after every published block; no gesture, so the next block is
    always under way) publishes that block, in order: the stream equals an undisturbed
    run's."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF")
    runs = []
    for knob in (False, True):
        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        try:
            n = graph(ex, ctx, classifier=False, sim={"duration_s": 0.5,
                                                      "gesture_timeout_s": 0.0})
            sim, seen, in_flight = n["simulator"], [0], [0]

            def done(sim=sim, seen=seen, in_flight=in_flight, knob=knob):
                if knob and sim.counters["blocks"] > seen[0]:
                    seen[0] = sim.counters["blocks"]
                    in_flight[0] += sim.unpublished_s > 0
                    sim.set_parameters([Parameter("beta_tolerance", value=1e-3)])
                return sim.sim_time_s >= 0.5

            assert spin(ex, done, 30.0)
            spin(ex, lambda n=n: len(n["probe"].bridge) >= 5, 2.0)
            assert not knob or in_flight[0] >= 1  # the race was there to lose a block
            firsts = [m.first_sample for m in n["probe"].bridge]
            assert firsts == list(range(0, 5 * sim.block_size, sim.block_size))
            runs.append(np.concatenate([messages.view(m.force_x) for m in n["probe"].bridge]))
        finally:
            for node in list(ex.get_nodes()):
                node.destroy_node()
            ex.shutdown()
            rclpy.try_shutdown(context=ctx)
    np.testing.assert_array_equal(runs[0], runs[1])


def test_fast_mode_blocks_carry_the_realtime_stream(executor, ros_context, spin, tmp_path):
    """Fast mode's 100 ms blocks give the samples and labels of 10 ms blocks exactly; the
    bringup's 100-sample control messages give the same control samples as 10-sample ones
    (their times, first_sample / control_rate summed per message, agree to an ulp)."""
    script = tmp_path / "g.yaml"
    script.write_text("start: {force: 0.3, velocity: 0.05, beta: 0.1}\nsegments:\n"
                      "  - crescendo: {duration: 0.3, force: 0.5}\n")
    args = bringup.build_parser().parse_args(["--mode", "fast", "--gesture", str(script)])
    fast = bringup.node_parameters(args)["gesture"]
    assert fast["samples_per_message"] == bringup.FAST_CONTROL_SAMPLES == 100
    runs = []
    for block, per_message in ((441, 10), (None, 10), (None, 100)):
        sim = {"duration_s": 0.4, **({"block_size": block} if block else {})}
        n = graph(executor, ros_context, sim=sim,
                  gesture={**fast, "samples_per_message": per_message})
        run_until(executor, spin, n["simulator"], 0.4)
        assert spin(executor, lambda n=n: n["probe"].labels
                    and n["probe"].labels[-1].window_end_sample >= 0.4 * FS_OUT, 5.0)
        probe = n["probe"]
        signals = {name: np.concatenate([messages.view(getattr(m, name)) for m in probe.contact])
                   for name in messages.CONTACT_FIELDS}
        signals["bridge_force_x"] = np.concatenate([messages.view(m.force_x)
                                                    for m in probe.bridge])
        labels = [(m.window_start_sample, m.window_end_sample, m.regime) for m in probe.labels]
        runs.append((n["simulator"].block_size, signals, labels,
                     np.array([m.confidence for m in probe.labels])))
        for node in list(executor.get_nodes()):
            executor.remove_node(node)
            node.destroy_node()
    assert [r[0] for r in runs] == [441, 4410, 4410]
    (_, ref, labels, conf), (_, big, big_labels, big_conf), (_, msg100, labels100, conf100) = runs
    assert ref["bridge_force_x"].size == round(0.4 * FS_OUT)
    assert len(labels) == 31  # windows ending at 0.1, 0.11, ..., 0.4 s
    assert big_labels == labels and np.array_equal(big_conf, conf)
    assert labels100 == labels
    np.testing.assert_allclose(conf100, conf, rtol=1e-9)
    for name, x in ref.items():
        np.testing.assert_array_equal(big[name], x, err_msg=name)
        np.testing.assert_allclose(msg100[name], x, rtol=1e-9, atol=1e-12, err_msg=name)


def test_realtime_paces_and_applies_live_controls_in_the_next_block(executor, ros_context,
                                                                     spin, monkeypatch):
    n = graph(executor, ros_context, classifier=False,
              sim={"mode": "realtime", "default_force": 0.5, "default_beta": 0.1})
    sim, probe = n["simulator"], n["probe"]
    assert spin(executor, lambda: len(probe.contact) >= 5, 10.0)
    wall0, sim0 = time.monotonic(), sim.sim_time_s
    spin(executor, lambda: False, 0.3)
    rate = (sim.sim_time_s - sim0) / (time.monotonic() - wall0)
    # paced by the wall clock, not free-running; slower only where it had to skip ahead
    assert rate < 1.5 and (rate > 0.5 or sim.counters["skipped_ticks"]), (rate, sim.counters)
    received_at: list[int] = []  # the internal sample the simulator is at when it takes it
    computed: list[tuple[int, float]] = []  # (first internal sample, largest force) per block
    take, compute = sim._on_controls, sim._compute

    def on_controls(msg):
        received_at.append(sim.n)
        take(msg)

    def on_compute(n0, controls, *rest):
        computed.append((n0, float(controls.F.max())))
        return compute(n0, controls, *rest)

    monkeypatch.setattr(sim, "_on_controls", on_controls)
    monkeypatch.setattr(sim, "_compute", on_compute)
    t_ns = probe.clock[-1]  # stamped at the latest /clock the probe has seen
    probe.controls.publish(messages.bow_control(t_ns, 0, 1000.0, [0.45], [0.05], [0.1], "live"))
    first = round(t_ns * FS_OUT / 1e9)

    def changed():
        return [m for m in probe.contact if (messages.view(m.nominal_force) < 0.5).any()]

    assert spin(executor, lambda: bool(changed()), 5.0)
    m = changed()[0]
    # applied from the next block computed after it arrived (under load the simulator may be
    # some blocks past the /clock the probe has taken), never in the past
    after = [(n0, f) for n0, f in computed if n0 >= received_at[0]]
    assert after[0] == (received_at[0], 0.45), (received_at, computed[-8:])
    assert first <= m.first_sample == received_at[0] // sim.decimation
    f = messages.view(m.nominal_force)  # 13.5 output samples of half-band delay, then 2 ms
    assert f[13] == 0.5 and f[14] < 0.5 and abs(f[-1] - 0.45) < 1e-3  # smoothing to 0.45
    for earlier in probe.contact:
        if earlier.first_sample < m.first_sample:
            np.testing.assert_allclose(messages.view(earlier.nominal_force), 0.5)
