"""Simulator node: a streaming ``bowsim_core.model.simulator.Simulator`` on the ROS graph.

It consumes ``/gesture/controls`` (BowControl blocks stamped in sim time, interpolated per
sample; before the first block the ``default_*`` controls apply), steps the model one block
at a time (``block_size`` output samples; by default 441 = 10 ms at 44.1 kHz in realtime
mode and 4410 = 100 ms in fast mode, ``BLOCK_SIZE``) and publishes ``/sim/string``,
``/sim/bridge`` and ``/sim/contact`` at the output rate, ``/clock`` (the sim time at the end of
each block), the latched ``/sim/config`` and ``/diagnostics`` (1 Hz).

Design notes: docs/modules.md (`bowsim_nodes/bowsim_nodes/simulator_node.py`).
"""

from __future__ import annotations

import collections
import concurrent.futures
import subprocess
import sys
import time
import uuid
from importlib import metadata
from pathlib import Path

import numpy as np
from bowsim_msgs.msg import BowControl, BridgeBlock, ContactBlock, RunConfig, StringBlock
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from bowsim_core.errors import DataFileError, ParameterError, plural
from bowsim_core.gesture.controls import ControlBuffer, ControlSanitizer
from bowsim_core.io.data import load_body_table, load_stick_table
from bowsim_core.model.initial import INITIAL_CONDITIONS, SAWTOOTH, check_initial
from bowsim_core.model.live import LiveModel
from bowsim_core.model.params import ModelParams, parameter_table
from bowsim_core.model.simulator import KEEP
from bowsim_nodes import descriptors, handshake, messages, qos, spin, summary
from bowsim_nodes.common import POLICY_PARAMS, declare_policy, policy_from

# ModelParams field -> (unit, description, low, high), from the fields' metadata. Ranges are
# the node's accepted ranges (closed); ModelParams validation (open ends, cross-field rules)
# runs on top in on-set.
MODEL_PARAMS = parameter_table()
READ_ONLY = ("numerics.fs", "numerics.output_rate")
# ROS parameters cannot be null: these ModelParams fields map None <-> the given value.
NULLS = {"stick.Q": 0.0, "stick.table": "", "body.table": "", "numerics.lowpass_cutoff_hz": 0.0}
BLOCK_SIZE = {"realtime": 441, "fast": 4410}
"""Default ``block_size`` per mode [output samples]: 10 ms at 44.1 kHz in real time (the
latency of a live control change), 100 ms in fast mode, where every published block costs the
same executor turns, message handling and callbacks whatever its length. Nothing downstream
depends on the block length (classifier windows, gap detection on ``first_sample``, recorder,
replay)."""
MAX_CATCHUP = 5
"""Realtime mode: blocks computed in one timer tick at most before skipping ahead."""
FAST_SWITCH_INTERVAL_S = 1e-4
"""Fast mode: Python's thread switch interval for the process (``gil_switch_interval_s``).
The worker takes the GIL back after each GIL-free kernel call (about 12 times per block);
with Python's default 5 ms it waits until the executor thread's Python work lets go of it
(docs/modules.md, measured figures)."""
FAST_PIPELINE_DEPTH = 2
"""Fast mode: blocks queued or being computed on the worker thread at most. With two, the
worker starts the next block the moment one is done, without waiting for the executor thread
(busy with the subscribers' callbacks of the block before)."""
WATCHDOG_S = 0.02
"""Period of the timer that wakes a sleeping step timer (timeouts, new duration_s) [s]."""
ACK_WAIT_S = 1.0
"""At shutdown: longest wait per publisher for its subscribers to acknowledge [s]."""


def _ros_value(name: str, value):
    return NULLS[name] if value is None else value


def _model_value(name: str, value):
    return None if name in NULLS and value == NULLS[name] else value


def model_from(values: dict) -> ModelParams:
    """ModelParams from flat ROS parameter values (``section.key`` -> value)."""
    nested: dict[str, dict] = collections.defaultdict(dict)
    for name, value in values.items():
        section, key = name.split(".", 1)
        nested[section][key] = _model_value(name, value)
    return ModelParams.from_dict(dict(nested))


def _git_revision() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=2, check=True)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


class SimulatorNode(Node):
    """Streams the bowed-string model as string, bridge and contact blocks."""

    def __init__(self, **kwargs):
        super().__init__("simulator", **kwargs)
        d = descriptors.declare
        self.mode = d(self, "mode", "realtime", "pacing", choices=("realtime", "fast"),
                      read_only=True)
        if self.mode not in BLOCK_SIZE:
            raise ValueError(f"mode = {self.mode!r} is not one of 'realtime', 'fast'")
        self.block_size = d(self, "block_size", BLOCK_SIZE[self.mode], "output samples per "
                            "published block (default 441 in realtime mode, 4410 in fast mode)",
                            "", 1, 1_000_000, read_only=True)
        self.publish_clock = d(self, "publish_clock", True, "publish /clock (sim time) after "
                               "every block", read_only=True)
        self.duration_s = d(self, "duration_s", 0.0, "stop stepping at this sim time "
                            "(0 = run until shut down)", "s", 0.0, 1e7)
        self.defaults = [
            d(self, "default_force", 0.5, "nominal bow force before any gesture", "N",
              0.0, 10.0),
            d(self, "default_velocity", 0.05, "bow speed before any gesture", "m/s", -5.0, 5.0),
            d(self, "default_beta", 0.1, "bow position before any gesture", "1", 1e-3, 0.499)]
        self.realtime_lead = d(self, "realtime_lead_blocks", 2, "realtime mode: blocks "
                               "computed ahead of the wall clock (absorbs timer jitter)", "",
                               0, 100, read_only=True)
        self.gesture_timeout_s = d(self, "gesture_timeout_s", 2.0, "longest wait for controls "
                                   "covering the next block (realtime mode: the first block of "
                                   "a run)", "s", 0.0, 3600.0)
        controls_depth = d(self, "controls_depth", qos.CONTROLS_QOS.depth, "history depth of "
                           "the controls subscription (qos.controls_depth of the gesture's "
                           "lead_s, control_rate and samples_per_message)", "", 1, 100_000,
                           read_only=True)
        self.beta_tolerance = d(self, "beta_tolerance", 1e-3, "relative change of beta that "
                                "moves the bow (switches to the moving-bow model)", "1",
                                0.0, 1.0)
        switch_s = d(self, "gil_switch_interval_s", FAST_SWITCH_INTERVAL_S, "fast mode: the "
                     "process's Python thread switch interval (0 keeps Python's)", "s", 0.0,
                     0.1, read_only=True)
        d(self, "reset", False, "set to true to restart from the sawtooth at sample 0")
        self.initial = check_initial(d(
            self, "initial", SAWTOOTH, "the string's state at each run's start: the §11 "
            "sawtooth or at rest (an attack)", choices=INITIAL_CONDITIONS, read_only=True))
        self.print_summary, self.strict = summary.declare(self)
        self.exit_code = 0  # of the process (spin.run), set at destroy_node
        declare_policy(self)
        defaults = ModelParams().to_dict()
        for name, (unit, text, lo, hi) in MODEL_PARAMS.items():
            section, key = name.split(".", 1)
            choices = ("rigid", "modal_1d", "modal_2d") if name == "features.body" else ()
            d(self, name, _ros_value(name, defaults[section][key]), text, unit, lo, hi,
              read_only=name in READ_ONLY, choices=choices)
        self._values = {n: self.get_parameter(n).value for n in MODEL_PARAMS}
        self.params = model_from(self._values)  # raises ParameterError on a bad start config
        self.sanitizer = ControlSanitizer(policy_from(
            {n: self.get_parameter(n).value for n in POLICY_PARAMS}))
        self.fs = self.params.numerics.fs
        self.decimation = self.params.numerics.decimation
        self.n_step = self.block_size * self.decimation  # internal samples per block
        self._pending: LiveModel | None = None
        self.switch_interval_s = switch_s if self.mode == "fast" else 0.0
        # fast mode: the blocks queued or being computed on the worker thread, oldest first
        # (module docstring)
        self._worker = (concurrent.futures.ThreadPoolExecutor(1, "bowsim-model")
                        if self.mode == "fast" else None)
        self._inflight: collections.deque[concurrent.futures.Future] = collections.deque()
        self.live = self._live_model(self.params)  # kernels compiled and tables built now
        self.git = _git_revision()
        try:
            self.version = metadata.version("bowsim")
        except metadata.PackageNotFoundError:
            self.version = "unknown"
        self.counters = collections.Counter()
        self.step_ms: collections.deque[float] = collections.deque(maxlen=200)
        self.buffer = ControlBuffer(tuple(self.defaults))
        self.pub_string = self.create_publisher(StringBlock, qos.STRING_TOPIC, qos.SIGNAL_QOS)
        self.pub_bridge = self.create_publisher(BridgeBlock, qos.BRIDGE_TOPIC, qos.SIGNAL_QOS)
        self.pub_contact = self.create_publisher(ContactBlock, qos.CONTACT_TOPIC,
                                                 qos.SIGNAL_QOS)
        self.pub_config = self.create_publisher(RunConfig, qos.CONFIG_TOPIC, qos.CONFIG_QOS)
        self.pub_clock = self.create_publisher(ClockMsg, qos.CLOCK_TOPIC, qos.CLOCK_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, qos.DIAGNOSTICS_TOPIC,
                                              qos.DIAGNOSTICS_QOS)
        self._controls_sub = self.create_subscription(
            BowControl, qos.CONTROLS_TOPIC, self._take_controls, qos.controls_qos(controls_depth))
        self.handshake = handshake.Handshake(self, {
            qos.STRING_TOPIC: self.pub_string, qos.BRIDGE_TOPIC: self.pub_bridge,
            qos.CONTACT_TOPIC: self.pub_contact, qos.CONFIG_TOPIC: self.pub_config,
            qos.CLOCK_TOPIC: self.pub_clock, qos.DIAGNOSTICS_TOPIC: self.pub_diag})
        self._next_sequence: int | None = None  # of the controls stream
        self.create_service(Trigger, "~/reset", self._on_reset_service)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self._restart("start")
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.block_s = self.block_size / self.params.numerics.output_rate
        period = self.block_s if self.mode == "realtime" else 0.0
        self.timer = self.create_timer(period, self._tick, clock=steady)
        self.wake_timer = self.create_timer(WATCHDOG_S, self._wake, clock=steady)
        self.diag_timer = self.create_timer(1.0, self._diagnostics, clock=steady)
        self._wall0 = time.monotonic()
        self._ready_at: float | None = None  # when the handshake was done
        self.get_logger().info(
            f"{self.mode} mode, {self.block_size} samples per block at "
            f"{self.params.numerics.output_rate:g} Hz (f_s = {self.fs:g} Hz), run {self.run_id}")

    def apply_process_settings(self) -> None:
        """Set what the node needs of its process, from ``main()``.

        In fast mode: Python's thread switch interval (``gil_switch_interval_s``, see
        FAST_SWITCH_INTERVAL_S).
        """
        if self.switch_interval_s > 0:
            sys.setswitchinterval(self.switch_interval_s)
            self.get_logger().info(f"thread switch interval {self.switch_interval_s * 1e3:g} ms")

    # -- models ------------------------------------------------------------------------------

    def _live_model(self, params: ModelParams) -> LiveModel:
        """Return the model of a run with ``params``, at the current (or default) bow position."""
        beta = self.live.beta if hasattr(self, "live") else self.defaults[2]
        return LiveModel(params, beta, initial=self.initial, beta_tolerance=self.beta_tolerance,
                         warm=(self.defaults[0], self.defaults[1]))

    def _join(self) -> None:
        """Wait for the blocks on the worker thread and drop them (a restart follows)."""
        while self._inflight:
            self._inflight.popleft().result()
            self.counters["dropped_in_flight"] += 1

    def _flush(self) -> None:
        """Wait for the blocks on the worker thread and publish them (the run goes on)."""
        while self._inflight:
            self._publish_block(self._inflight.popleft().result())

    def destroy_node(self) -> None:
        """Drop the blocks in flight, send the final counts and wait for the subscribers.

        The wait (up to ``ACK_WAIT_S`` each) lasts until the subscribers have what was published.
        """
        self._join()
        if self._worker is not None:
            self._worker.shutdown(wait=True)
        self._diagnostics()
        for pub in (self.pub_string, self.pub_bridge, self.pub_contact, self.pub_diag):
            pub.wait_for_all_acked(Duration(seconds=ACK_WAIT_S))
        if self.print_summary:  # nothing records: the line has no recorded blocks
            run = summary.from_status(self.status_values(), None)
            print(run.line(), flush=True)
            self.exit_code = run.exit_code(self.strict)
        super().destroy_node()

    def _restart(self, why: str) -> None:
        """Go back to the sawtooth start at sample 0 and republish the configuration.

        The restart is a new run with a new ``run_id``.
        """
        self._join()
        self.run_id = uuid.uuid4().hex
        self.live.reset()
        self.n = 0  # internal samples since the start
        self.buffer.clear()
        self.sanitizer.reset()
        self._anchor: float | None = None  # realtime: wall time of block 0
        self._blocks = 0
        self._wait_since: float | None = None
        self._seen_controls = False
        self._starved = False  # gave up waiting for the gesture
        self._final_sent = False  # the diagnostics at the end of the run (duration_s)
        self.published_end_sample = 0  # output sample after the run's last published block
        self.counters["restarts." + why] += 1
        self.pub_config.publish(self._run_config())
        if self.publish_clock:  # sim time back to 0: gestures following /clock restart now
            self.pub_clock.publish(messages.clock_msg(0))

    def _run_config(self) -> RunConfig:
        p, f = self.params, self.params.features
        tables = []
        if f.body != "rigid":
            tables.append(load_body_table(p.body.table))
        if f.stick_modes:
            tables.append(load_stick_table(p.stick.table))
        msg = RunConfig(
            run_id=self.run_id, software_version=self.version, git_revision=self.git,
            body=f.body, dual_polarization=f.dual_polarization,
            hair_transverse=f.hair_transverse_on, hair_longitudinal=f.hair_longitudinal,
            stick_modes=f.stick_modes, torsion=f.torsion, bending_stiffness=f.bending_stiffness,
            forward_slip=f.forward_slip, sample_rate=float(self.fs),
            output_sample_rate=float(p.numerics.output_rate), block_size=self.block_size,
            lowpass_cutoff_hz=float(p.numerics.f_c), parameters_yaml=p.to_yaml(),
            data_files=[t.path for t in tables], data_file_sha256=[t.sha256 for t in tables],
            gesture_source=f"topic:{qos.CONTROLS_TOPIC}", initial_condition=self.initial)
        msg.header.stamp = messages.time_msg(messages.sample_time_ns(self.n, self.fs))
        msg.header.frame_id = "simulator"
        return msg

    # -- controls ----------------------------------------------------------------------------

    def _take_controls(self, msg: BowControl) -> None:
        """Take this message and every one waiting behind it (the subscription's callback)."""
        self._on_controls(msg)
        self._drain_controls()

    def _drain_controls(self) -> None:
        """Handle every control message waiting in the subscription.

        rclpy's SingleThreadedExecutor takes one message per subscription per turn, and in
        realtime mode under load the step timer takes the turns and a deep history overflows
        (docs/modules.md, measured figures). So the callback and every
        realtime tick take all that is there (as the executor takes one: ``take_message``).
        """
        sub = self._controls_sub
        with sub.handle:
            while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                self._on_controls(taken[0])

    def _on_controls(self, msg: BowControl) -> None:
        self.counters["controls_received"] += 1
        self._count_sequence(msg.sequence)
        force, velocity, beta = (messages.view(msg.force), messages.view(msg.velocity),
                                 messages.view(msg.beta))
        if not (force.size == velocity.size == beta.size >= 1) or not (msg.control_rate > 0):
            self.counters["controls_malformed"] += 1
            self.get_logger().warning(
                f"BowControl from {msg.header.frame_id!r} dropped: array lengths "
                f"{force.size}/{velocity.size}/{beta.size}, control_rate {msg.control_rate}",
                throttle_duration_sec=1.0)
            return
        result = self.sanitizer.apply(force, velocity, beta, msg.control_rate)
        if result.log_message:
            self.get_logger().warning(f"{result.log_message} (from {msg.header.frame_id!r})")
        if result.accepted:
            self._seen_controls = True
            self._starved = False
            t0 = messages.time_ns(msg.header.stamp) / 1e9
            committed = self.n + len(self._inflight) * self.n_step  # computed or under way
            if messages.time_ns(msg.header.stamp) < messages.sample_time_ns(committed, self.fs):
                self.counters["controls_late"] += 1
            self.buffer.insert(t0, msg.control_rate, *result.controls)
            self._wake()
            if self.mode == "realtime" and t0 <= self.sim_time_s and self._anchor is not None:
                # a live change for the next block: compute it now rather than at the next
                # tick (at most one block beyond the usual lead), to cut the latency
                due = int((time.monotonic() - self._anchor) / self.block_s) + 2 \
                    + self.realtime_lead
                if self._blocks < due and not self._finished():
                    self._step_block()

    def _count_sequence(self, sequence: int) -> None:
        """Count the BowControl messages lost before this one (``sequence`` jumped).

        A first message with sequence k > 0: k sent before the subscription was matched. A step
        back is a new stream: another publisher, or the same one restarted.
        """
        expected = self._next_sequence if self._next_sequence is not None else 0
        if sequence > expected:
            self.counters["controls_lost"] += sequence - expected
            self.get_logger().warning(
                f"{plural(sequence - expected, 'control message')} lost before sequence "
                f"{sequence}",
                throttle_duration_sec=1.0)
        elif sequence < expected:
            self.counters["control_streams"] += 1
        self._next_sequence = sequence + 1

    # -- stepping ----------------------------------------------------------------------------

    def _finished(self, n0: int | None = None) -> bool:
        """Whether the run is over at sample ``n0`` (default: the next one to publish)."""
        n0 = self.n if n0 is None else n0
        return self.duration_s > 0 and n0 >= self.duration_s * self.fs

    def _tick(self) -> None:
        if self._blocks == 0 and not self._may_start():
            self._sleep()  # the watchdog looks again
            return
        if self.mode == "fast":
            self._fast_turn()
            return
        if self._finished():
            self._sleep()
            return
        self._drain_controls()
        now = time.monotonic()
        if self._anchor is None:  # (re)start the pacing at the current block
            self._anchor = now - self._blocks * self.block_s
        # block k belongs to the wall slot [k T, (k+1) T) and is computed lead blocks early
        due = int((now - self._anchor) / self.block_s) + 1 + self.realtime_lead
        done = 0
        while self._blocks < due and done < MAX_CATCHUP:
            t0 = time.monotonic()
            self._step_block()
            done += 1
            t1 = time.monotonic()
            if t1 - t0 > self.block_s:
                self.counters["overruns"] += 1  # the model is slower than real time
            if t1 > self._anchor + self._blocks * self.block_s:
                self.counters["late_blocks"] += 1  # out after the end of its slot
        if self._blocks < due:  # hopelessly behind: skip ahead in wall time, not in sim time
            self.counters["skipped_ticks"] += due - self._blocks
            self._anchor += (due - self._blocks) * self.block_s

    def _fast_turn(self) -> None:
        """Fast mode: publish the oldest finished block, keep the worker's queue filled.

        At most one block goes out per turn: an executor takes one message per subscription
        per turn, so a burst of blocks would overflow the in-process subscribers. The timer
        sleeps while the worker computes, so the executor serves the other callbacks
        meanwhile; a finished block wakes it (cancelled first, looked at last: no wake-up is
        lost). The worker starts a queued block as soon as the one before is done, without
        waiting for this thread; the finished block is serialised and published after the
        queue is topped up.
        """
        self._sleep()
        out = None
        if self._inflight and self._inflight[0].done():
            out = self._advance(self._inflight.popleft().result())
        while len(self._inflight) < FAST_PIPELINE_DEPTH:
            n0 = self.n + len(self._inflight) * self.n_step
            if self._finished(n0) or not self._controls_ready(n0):
                break  # the timer sleeps until the next control block or the watchdog
            block = self._worker.submit(self._compute, *self._next_controls(n0))
            block.add_done_callback(lambda _: self.timer.reset())
            self._inflight.append(block)
        if out is not None:
            self._send(out)
        if self._inflight and self._inflight[0].done():
            self.timer.reset()  # its wake-up may have come before the cancel above

    def _may_start(self) -> bool:
        """Whether the first block of a run may be computed.

        It may once the start-up handshake is done (``wait_for``) and, in realtime mode, the
        gesture's first controls cover it (fast mode waits for controls before every block).
        """
        if not self.handshake.ready():
            return False
        if self._ready_at is None:
            self._ready_at = time.monotonic()
        return self.mode == "fast" or self._controls_ready(self.n)

    def _sleep(self) -> None:
        """Stop the step timer (no busy loop while waiting or finished)."""
        self.timer.cancel()
        self._anchor = None

    def _wake(self) -> None:
        """Restart the step timer if it sleeps and there may be work (also the watchdog)."""
        if self.timer.is_canceled() and not self._finished():
            self.timer.reset()

    def _controls_ready(self, n0: int) -> bool:
        """Wait for controls covering the block at sample ``n0`` while a gesture is there.

        In fast mode this is done for every block; in realtime mode for the first of a run.

        A gesture that stops sending for ``gesture_timeout_s`` is given up on (counted as a
        control underrun): the run goes on holding the last controls until a block arrives.
        """
        t_last = (n0 + self.n_step - 1) / self.fs
        if self.buffer.last_time >= t_last or self._starved:
            self._wait_since = None
            return True
        now = time.monotonic()
        if not self._seen_controls and self.count_publishers(qos.CONTROLS_TOPIC) == 0:
            if now - self._ready_at > self.gesture_timeout_s:
                self._starved = True  # no gesture at all: run on the defaults
            return self._starved
        if self._wait_since is None:
            self._wait_since = now
        if not self._seen_controls and self.publish_clock:
            # a gesture starts at the first /clock it hears, and the one sent at the start may
            # have gone out before it was matched: say where the run is (every watchdog turn)
            self.pub_clock.publish(messages.clock_msg(messages.sample_time_ns(self.n, self.fs)))
        if now - self._wait_since > self.gesture_timeout_s:
            self.counters["control_underruns"] += 1
            self._starved = True
            self.get_logger().warning(
                f"no controls for the block at t = {n0 / self.fs:.3f} s within "
                f"gesture_timeout_s = {self.gesture_timeout_s:g} s (controls end at t = "
                f"{self.buffer.last_time:.3f} s): holding the last ones (control underrun)",
                throttle_duration_sec=1.0)
            return True
        return False

    def _step_block(self) -> None:
        """Compute and publish the next block (realtime mode)."""
        self._publish_block(self._compute(*self._next_controls(self.n)))

    def _next_controls(self, n0: int) -> tuple:
        """Return the block at sample ``n0``: n0, its controls per internal sample, its β range.

        The range of its β is taken here, on the executor thread, to spare the worker two GIL
        round trips.
        """
        c = self.buffer.sample((n0 + np.arange(self.n_step)) / self.fs)
        return n0, c, (float(c.beta.min()), float(c.beta.max()))

    def _compute(self, n0: int, controls, beta_range):
        """Step the model by one block (on the worker thread in fast mode).

        It touches only the model, the decimator and the counters.

        Returns (output block or None, the reason it failed, compute time in ms).
        """
        res = self.live.step(n0, controls, beta_range)
        if res.placement != KEEP:
            self.counters["beta_changes"] += 1
        if res.replaced:
            self.counters["beta_replaced"] += 1
            if n0 > 0:
                lo, hi = self.live.moving_range
                self.get_logger().warning(
                    f"cannot slide the bow to beta = {beta_range[0]:.4g} .. "
                    f"{beta_range[1]:.4g} (the moving path takes [{lo:.4g}, {hi:.4g})); "
                    f"re-placing it at {controls.beta[0]:.4g}", throttle_duration_sec=1.0)
        if res.refused:
            self.counters["beta_refused"] += 1
            self.get_logger().error(res.refused, throttle_duration_sec=1.0)
        return res.out, res.error, res.ms

    def _publish_block(self, result) -> None:
        """Publish a computed block and advance, or report its failure and restart."""
        out = self._advance(result)
        if out is not None:
            self._send(out)

    def _advance(self, result):
        """Count a computed block into the run and return it for `_send`, or handle its failure.

        Counted, its samples are the run's from now on; a failed block is reported, the run
        restarted and None returned.
        """
        out, why, ms = result
        if out is None:
            self._fail(why)
            return None
        self.n += self.n_step
        self._blocks += 1
        self.buffer.prune(self.n / self.fs)
        self.counters["blocks"] += 1
        self.step_ms.append(ms)
        return out

    def _send(self, out) -> None:
        """Publish a block counted in by `_advance`: string, bridge, contact, then /clock."""
        self.pub_string.publish(messages.string_block(out, self.params.numerics.probe_position))
        self.pub_bridge.publish(messages.bridge_block(out))
        self.pub_contact.publish(messages.contact_block(out))
        if self.publish_clock:
            self.pub_clock.publish(messages.clock_msg(
                messages.sample_time_ns(out.first_sample + len(out), out.sample_rate)))
        self.counters["published"] += 1
        self.published_end_sample = out.first_sample + len(out)
        if self._finished() and not self._inflight and not self._final_sent:
            self._final_sent = True  # the end of the run (duration_s): counts at once
            self.get_logger().info(f"run finished at t = {self.sim_time_s:.3f} s")
            self._diagnostics()

    def _fail(self, why: str) -> None:
        self.counters["non_finite_resets"] += 1
        self.get_logger().error(f"{why}; nothing published, restarting from the sawtooth",
                                throttle_duration_sec=1.0)
        self._restart("non_finite")

    # -- reset and parameters ----------------------------------------------------------------

    def _on_reset_service(self, request, response):
        self._restart("service")
        response.success = True
        response.message = f"restarted from the sawtooth at sample 0 (run {self.run_id})"
        return response

    # on-set: validation only; a model change is built here so that its reason can be returned
    def _validate(self, params) -> SetParametersResult:
        changed = {p.name: p.value for p in params}
        if "bad_input" in changed or changed.keys() & set(POLICY_PARAMS):
            values = {n: changed.get(n, self.get_parameter(n).value) for n in POLICY_PARAMS}
            try:
                policy_from(values)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        model = {n: v for n, v in changed.items() if n in MODEL_PARAMS}
        self._pending = None
        if model:
            try:
                new = model_from({**self._values, **model})
                for name, load in (("body.table", load_body_table),
                                   ("stick.table", load_stick_table)):
                    if model.get(name):  # a data file is checked even while unused
                        load(model[name])
                self._pending = self._live_model(new)
            except (ParameterError, DataFileError, ValueError, OSError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    # post-set: apply accepted values to the running state
    def _apply(self, params) -> None:
        # the blocks in flight belong to the run as it was; from here the worker is idle, so
        # the model and its cache may change
        self._flush()
        names = {p.name for p in params}
        for p in params:
            if p.name in MODEL_PARAMS:
                self._values[p.name] = p.value
            elif p.name == "duration_s":
                self.duration_s = p.value
                self._final_sent = self._final_sent and self._finished()
            elif p.name == "beta_tolerance":
                self.beta_tolerance = self.live.beta_tolerance = p.value
            elif p.name == "gesture_timeout_s":
                self.gesture_timeout_s = p.value
            elif p.name.startswith("default_"):
                i = ("default_force", "default_velocity", "default_beta").index(p.name)
                self.defaults[i] = p.value
                self.buffer.default = tuple(self.defaults)
        if names & set(POLICY_PARAMS):
            self.sanitizer.policy = policy_from(
                {n: self.get_parameter(n).value for n in POLICY_PARAMS})
        if self._pending is not None:
            self.live, self._pending = self._pending, None
            self.params = self.live.params
            self._restart("parameters")
        elif any(p.name == "reset" and p.value for p in params):
            self._restart("parameter")

    def status_values(self) -> dict[str, object]:
        """Return the counters and state that ``/diagnostics`` reports (key -> value)."""
        c = self.counters
        wall = time.monotonic() - self._wall0
        sim_s = self.n / self.fs
        steps = np.array(self.step_ms) if self.step_ms else np.zeros(1)
        values = {"mode": self.mode, "run_id": self.run_id, "sim_time_s": f"{sim_s:.6f}",
                  "block_size": self.block_size, "blocks": c["blocks"],
                  "blocks_simulated": self.blocks_simulated,
                  "blocks_published": c["published"],
                  "published_end_sample": self.published_end_sample,
                  "run_finished": self._final_sent,
                  "overruns": c["overruns"],
                  "late_blocks": c["late_blocks"],
                  "skipped_ticks": c["skipped_ticks"],
                  "control_underruns": c["control_underruns"],
                  "controls_received": c["controls_received"],
                  "controls_malformed": c["controls_malformed"],
                  "controls_lost": c["controls_lost"], "controls_late": c["controls_late"],
                  "control_streams": c["control_streams"],
                  "wait_for_missing": ", ".join(self.handshake.missing_at_start) or "none",
                  "rejected_blocks": self.sanitizer.rejected_blocks,
                  "clamped_blocks": self.sanitizer.clamped_blocks,
                  "beta": f"{self.live.beta:.6g}", "beta_changes": c["beta_changes"],
                  "beta_replaced": c["beta_replaced"], "beta_refused": c["beta_refused"],
                  "non_finite_resets": c["non_finite_resets"],
                  "step_ms_mean": f"{steps.mean():.3f}", "step_ms_max": f"{steps.max():.3f}",
                  "wall_s": f"{wall:.3f}"}
        values.update({f"bad_input.{k}": v for k, v in self.sanitizer.counts.items()})
        values.update({k: v for k, v in c.items() if k.startswith("restarts.")})
        return values

    def _diagnostics(self) -> None:
        c = self.counters
        values = self.status_values()
        problems = (c["overruns"] + c["non_finite_resets"] + sum(self.sanitizer.counts.values())
                    + c["controls_lost"] + len(self.handshake.missing_at_start))
        level = DiagnosticStatus.ERROR if c["non_finite_resets"] else (
            DiagnosticStatus.WARN if problems else DiagnosticStatus.OK)
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [messages.diagnostic_status(
            summary.SIMULATOR_STATUS, level, "ok" if level == DiagnosticStatus.OK else
            "see overruns / bad_input / non_finite_resets / controls_lost / wait_for_missing",
            values)]
        self.pub_diag.publish(msg)

    @property
    def blocks_simulated(self) -> int:
        """Blocks the model computed, whether counted, refused or dropped.

        That is, counted into the run, refused as non-finite, or dropped from the worker's queue
        at a restart or shutdown.
        """
        c = self.counters
        return c["blocks"] + c["non_finite_resets"] + c["dropped_in_flight"]

    @property
    def run_finished(self) -> bool:
        """Whether the run reached ``duration_s`` and its last block went out."""
        return self._final_sent

    @property
    def sim_time_s(self) -> float:
        """Sim time at the end of the last published block [s]."""
        return self.n / self.fs

    @property
    def computing(self) -> bool:
        """Fast mode: whether a block is queued or being computed on the worker thread."""
        return any(not block.done() for block in self._inflight)

    @property
    def unpublished_s(self) -> float:
        """Fast mode: sim time computed or being computed but not yet published [s]."""
        return len(self._inflight) * self.n_step / self.fs


def main(args=None) -> int:
    """Entry point of ``ros2 run bowsim_nodes simulator``."""
    made: list[SimulatorNode] = []

    def make() -> SimulatorNode:
        made.append(SimulatorNode())
        made[0].apply_process_settings()
        return made[0]

    # with duration_s > 0 the process exits once the run is over (the launch file's lifecycle)
    return spin.run([make], args, until=lambda: bool(made) and made[0].run_finished,
                    executor_for=lambda nodes: spin.make_executor(nodes[0].mode))


if __name__ == "__main__":
    raise SystemExit(main())

