"""In-process bringup: the experiment graph composed on one executor.

For environments without ``ros2 launch`` (this one): the same nodes, parameters and topics as
``launch/experiment.launch.py``, in one process (ros-integration.md §2.8)::

    python -m bowsim_nodes.bringup --gesture seed_beta0037_F0544.yaml --mode realtime
    python -m bowsim_nodes.bringup --gesture crescendo_wedge.yaml --mode fast --duration 6.3 \
        --features body=rigid,torsion=false --record on -- --ros-args -p recorder:output:=x.mcap

At exit it prints one line: blocks simulated, published, recorded and lost, overruns and
control messages lost (``bowsim_nodes.summary``); ``--strict`` makes any loss exit 1.

Design notes: docs/modules.md (`bowsim_nodes/bowsim_nodes/bringup.py`).
"""

from __future__ import annotations

import argparse
import functools
import sys
import time

from bowsim_nodes import entry

FEATURE_NAMES = ("body", "dual_polarization", "hair_longitudinal", "stick_modes", "torsion",
                 "bending_stiffness", "forward_slip")


def parse_features(text: str) -> dict[str, object]:
    """``"body=rigid,torsion=false"`` -> ``{"features.body": "rigid", "features.torsion": False}``.

    :raises ValueError: unknown feature name or a boolean feature with a non-boolean value.
    """
    out: dict[str, object] = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, sep, value = item.partition("=")
        name, value = name.strip(), value.strip()
        if not sep or name not in FEATURE_NAMES:
            raise ValueError(f"feature {item!r}: expected name=value with name one of "
                             + ", ".join(FEATURE_NAMES))
        if name == "body":
            out["features.body"] = value
        elif value.lower() in ("true", "on", "1", "false", "off", "0"):
            out[f"features.{name}"] = value.lower() in ("true", "on", "1")
        else:
            raise ValueError(f"feature {name} = {value!r} is not one of true, false")
    return out


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """Build the bringup's arguments (the launch file declares the same names)."""
    from bowsim_core.cli import ArgumentParser  # numpy: under the entry point's Ctrl-C guard

    parser = parser or ArgumentParser(
        prog="python -m bowsim_nodes.bringup",
        description="Run the bowsim experiment graph (simulator, gesture, classifier and "
                    "optionally the recorder) in one process.")
    parser.add_argument("--gesture", default="seed_beta0037_F0544.yaml",
                        help="gesture YAML file (script or player_data), a path or a name in "
                             "bowsim_nodes/config; empty = live knobs")
    parser.add_argument("--mode", choices=("realtime", "fast"), default="realtime",
                        help="simulator pacing: wall clock, or as fast as possible with /clock")
    parser.add_argument("--features", default="",
                        help="model features, e.g. body=rigid,dual_polarization=true")
    parser.add_argument("--record", choices=("on", "off"), default="off",
                        help="also run the MCAP recorder node")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="stop after this much sim time [s] (0 = until Ctrl-C)")
    parser.add_argument("--params-file", dest="params_file", default="",
                        help="ROS params file for every node (keys /**/simulator: etc.)")
    parser.add_argument("--output", default="",
                        help="with --record on: the recording's path (default: the recorder's "
                             "bowsim_run_<UTC time>.mcap)")
    parser.add_argument("--wait-for", dest="wait_for", default="",
                        help="further nodes, e.g. a recorder in a process of its own, whose "
                             "subscriptions the graph's first data waits for (comma-separated "
                             "names; the nodes started here are waited for anyway)")
    parser.add_argument("--strict", action="store_true",
                        help="exit 1 if any block or control message was lost (the summary "
                             "line printed at exit counts them)")
    return parser


FAST_CONTROL_SAMPLES = 100
"""Fast mode: gesture ``samples_per_message`` (100 ms at 1 kHz, one message per simulator
block instead of ten; the samples are the same)."""


def node_parameters(args: argparse.Namespace) -> dict[str, dict[str, object]]:
    """Parameters per node name, from the bringup/launch arguments.

    The simulator, the gesture and the classifier wait for the nodes started with them that
    take their topics, and for the ``--wait-for`` nodes of other processes (``wait_for``,
    bowsim_nodes.handshake); the controls' history is sized from the gesture's lead.
    """
    from bowsim_core.gesture.controls import CONTROL_RATE_DEFAULT
    from bowsim_nodes import qos
    from bowsim_nodes.handshake import parse_wait_for

    fast = args.mode == "fast"
    # the recorder started here, then the --wait-for nodes of other processes
    waited = list(dict.fromkeys((["recorder"] if args.record == "on" else [])
                                + list(parse_wait_for(args.wait_for))))
    per_message = FAST_CONTROL_SAMPLES if fast else qos.SAMPLES_PER_MESSAGE_DEFAULT
    sim = {"mode": args.mode, "duration_s": float(args.duration), **parse_features(args.features),
           "wait_for": ",".join(["classifier", "gesture", *waited]),
           "controls_depth": qos.controls_depth(qos.LEAD_S_DEFAULT, CONTROL_RATE_DEFAULT,
                                                per_message)}
    initial = gesture_initial(args.gesture)
    if initial is not None:  # the script's ``initial`` (bowsim_core.gesture.script)
        sim["initial"] = initial
    gesture = {"script": args.gesture, "use_sim_time": fast,
               "wait_for": ",".join(["simulator", *waited])}
    if fast:
        gesture["samples_per_message"] = FAST_CONTROL_SAMPLES
    return {"simulator": sim,
            "gesture": gesture,
            "classifier": {"use_sim_time": fast, "wait_for": ",".join(waited)},
            "recorder": {"use_sim_time": fast, "gesture": args.gesture,
                         **({"output": args.output} if args.output else {})}}


def set_by_bringup(rules: list[str], params: dict[str, dict[str, object]]) -> str:
    """Return the first ``-p`` rule among ``rules`` that sets a parameter the bringup sets itself.

    The bringup's parameters are ``params``, from `node_parameters` (the node's own value would
    win). The rule is returned as one line; or "".
    """
    for rule in rules:
        node, sep, name = rule.split(":=", 1)[0].rpartition(":")
        for n in [node] if sep else sorted(params):
            if name in params.get(n, {}):
                return (f"-p {rule}: the bringup sets {n}:{name} itself from its arguments "
                        "(--gesture, --mode, --features, --record, --duration, --output, "
                        "--wait-for); "
                        "give it there")
    return ""


def gesture_initial(script: str) -> str | None:
    """Load the ``--gesture`` file as the gesture node will; return the script's ``initial``.

    It is loaded with the gesture node's default control rate and bad-input policy, so that a
    missing or malformed file is refused before the simulator's start-up. The ``initial`` is
    None when not given, or when there is no script.

    :raises DataFileError: naming the file (and the folders searched) or its bad line.
    """
    from bowsim_core.gesture.controls import CONTROL_RATE_DEFAULT
    from bowsim_core.gesture.script import load_gesture
    from bowsim_nodes.common import find_config

    return load_gesture(find_config(script), CONTROL_RATE_DEFAULT).initial if script else None


def factories(args: argparse.Namespace,
              overrides: dict[str, dict[str, object]] | None = None,
              params: dict[str, dict[str, object]] | None = None) -> list:
    """Node constructors with their parameter overrides, in start order.

    :param overrides: further parameters per node name, on top (benchmarks, tests).
    :param params: ``node_parameters(args)`` when the caller has them (it loads the gesture).
    """
    from rclpy.parameter import Parameter

    from bowsim_nodes import spin
    from bowsim_nodes.classifier_node import ClassifierNode
    from bowsim_nodes.gesture_node import GestureNode
    from bowsim_nodes.simulator_node import BLOCK_SIZE, SimulatorNode

    params = node_parameters(args) if params is None else params
    if args.mode == "fast" and spin.events_executor() is None:  # one block per turn, see above
        params["simulator"]["block_size"] = BLOCK_SIZE["realtime"]
    for name, extra in (overrides or {}).items():
        params[name].update(extra)
    classes = [("classifier", ClassifierNode), ("simulator", SimulatorNode),
               ("gesture", GestureNode)]
    if args.record == "on":
        from bowsim_nodes.recorder_node import RecorderNode  # only when recording

        classes.insert(0, ("recorder", RecorderNode))
    return [functools.partial(cls, parameter_overrides=[
        Parameter(k, value=v) for k, v in params[name].items()]) for name, cls in classes]


DRAIN_S = 0.5
"""Wall time the graph keeps spinning after the simulator stopped at --duration [s], at least
(classifier labels)."""
DRAIN_MAX_S = 10.0
"""... and at most, while the recorder has not yet taken the last published block [s]."""


def recorded_to(recorder, end_sample: int) -> bool:
    """Whether ``recorder`` (None: nothing records) has every signal topic up to ``end_sample``."""
    from bowsim_nodes import qos

    if recorder is None:
        return True
    stats = recorder.writer.topics
    return all(t in stats and (stats[t].next_sample or 0) >= end_sample
               for t in qos.SIGNAL_TOPICS)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m bowsim_nodes.bringup`` and ``ros2 run bowsim_nodes bringup``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    if "--" in argv:
        i = argv.index("--")
        argv, ros_args = argv[:i], argv[i + 1:] + ros_args
    args = build_parser().parse_args(argv)
    if not args.duration >= 0.0:  # NaN too: one line, before any node starts
        from bowsim_core.errors import ParameterError, interval

        bad = ParameterError("--duration", args.duration, interval(0.0, None, False, unit="s"),
                             "0 runs until Ctrl-C")
        print(f"bowsim bringup: {bad}", file=sys.stderr)
        return 2
    if args.params_file:
        ros_args = ["--ros-args", "--params-file", args.params_file] + \
            (ros_args[1:] if ros_args[:1] == ["--ros-args"] else ros_args)
    from bowsim_core.errors import DataFileError
    from bowsim_nodes import spin, summary

    try:  # loads the --gesture file once: a bad one is refused before any node starts
        params = node_parameters(args)
    except DataFileError as exc:  # "<file>[:<line>]: what"
        print(f"bowsim bringup: --gesture {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # --features
        print(f"bowsim bringup: {exc}", file=sys.stderr)
        return 2
    clash = set_by_bringup(spin.parameter_rules(ros_args), params)
    if clash:
        print(f"bowsim bringup: {clash}", file=sys.stderr)
        return 2
    made = factories(args, params=params)
    nodes: dict = {}
    finished_at: list[float] = []

    def done() -> bool:
        """Return True once the simulator's run at --duration is done and the graph has drained.

        That is, the simulator has finished its run at --duration and the rest of the graph has
        taken the last blocks: DRAIN_S of wall time, and the recorder has them all (or
        DRAIN_MAX_S has passed; the summary line then counts what it lacks).
        """
        sim = nodes.get("simulator")
        if not (sim and sim.run_finished):
            return False
        if not finished_at:
            finished_at.append(time.monotonic())
        waited = time.monotonic() - finished_at[0]
        return waited > DRAIN_MAX_S or (
            waited > DRAIN_S and recorded_to(nodes.get("recorder"), sim.published_end_sample))

    def track(factory):
        def make():
            node = factory()
            nodes[node.get_name()] = node
            if node.get_name() == "simulator":
                node.apply_process_settings()
            return node
        return make

    code = spin.run([track(f) for f in made], [sys.argv[0], *ros_args], until=done,
                    executor_for=lambda nodes: spin.make_executor(args.mode))
    if code or "simulator" not in nodes:
        return code
    recorder = nodes.get("recorder")
    run = summary.from_status(nodes["simulator"].status_values(),
                              recorder.writer.topics if recorder else None)
    print(run.line(), flush=True)
    return run.exit_code(args.strict)


if __name__ == "__main__":
    raise SystemExit(entry.start("bowsim_nodes.bringup"))
