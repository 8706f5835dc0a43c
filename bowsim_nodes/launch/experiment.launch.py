"""Launch the bowsim experiment graph on a ROS 2 Jazzy install (one process per node).

    ros2 launch bowsim_nodes experiment.launch.py gesture:=crescendo_wedge.yaml mode:=fast \
        features:=body=rigid record:=on duration:=6.3 output:=run.mcap strict:=true

The arguments and the parameters they set are those of ``python -m bowsim_nodes.bringup``
(the in-process composition for machines without ``launch``): both use
``bowsim_nodes.bringup.node_parameters``. Lifecycle: every node is required. With
``duration`` the simulator exits at the end of its run and the launch shuts down (exit 0);
any other exit of a required node (a crash, a refused configuration, the simulator without
``duration``) ends the launch with a non-zero code. At exit the recorder (or, with
``record:=off``, the simulator) prints the run's summary line; with ``strict:=true`` a lost
block or control message makes it exit 1, and so the launch. At the shutdown each node gets
``sigterm_timeout`` seconds (default 30, launch's own is 5) to finish after its SIGINT: the
recorder closes its file then, and on a loaded machine that took longer than 5 s, so launch's
SIGTERM (and its SIGKILL 5 s later) cut a complete run short with a non-zero exit.
"""

import argparse

from bowsim_nodes.bringup import build_parser, node_parameters
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

SIGTERM_TIMEOUT_S = 30
ARGUMENTS = ("gesture", "mode", "features", "record", "duration", "params_file", "output",
             "wait_for", "strict")


class RequiredNodeExited(RuntimeError):
    """A required node exited; raised in an event handler, it makes the launch exit 1."""


def _on_exit(name: str, duration: float):
    def handle(event, context):
        code = event.returncode
        if name == "simulator" and code == 0 and duration > 0 and not context.is_shutdown:
            return [EmitEvent(event=Shutdown(reason=f"the run reached duration {duration:g} s"))]
        if code == 0 and context.is_shutdown:
            return None  # stopped by the shutdown
        raise RequiredNodeExited(f"required node {name} exited with code {code}")
    return handle


def _nodes(context):
    values = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    args = argparse.Namespace(**{**values, "duration": float(values["duration"]),
                                 "strict": values["strict"].lower() in ("true", "1", "on")})
    params = node_parameters(args)
    names = ["classifier", "simulator", "gesture"] + (["recorder"] if args.record == "on" else [])
    reporter = "recorder" if args.record == "on" else "simulator"
    params[reporter].update({"summary": True, "strict": args.strict})
    extra = [args.params_file] if args.params_file else []
    actions = []
    for name in names:
        node = Node(package="bowsim_nodes", executable=name, name=name, output="screen",
                    parameters=extra + [params[name]])
        actions += [node, RegisterEventHandler(OnProcessExit(
            target_action=node, on_exit=_on_exit(name, args.duration)))]
    return actions


def generate_launch_description():
    """Return the launch description: the declared arguments and the graph's nodes."""
    defaults = {a.dest: a for a in build_parser()._actions if a.dest in ARGUMENTS}
    declared = [DeclareLaunchArgument(name, default_value=str(defaults[name].default).lower()
                                      if name == "strict" else str(defaults[name].default),
                                      description=defaults[name].help)
                for name in ARGUMENTS]
    declared.append(DeclareLaunchArgument(  # read by every ExecuteProcess (launch's default: 5)
        "sigterm_timeout", default_value=str(SIGTERM_TIMEOUT_S),
        description="seconds a node has to finish after the shutdown's SIGINT before SIGTERM"))
    return LaunchDescription(declared + [OpaqueFunction(function=_nodes)])
