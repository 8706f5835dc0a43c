"""Launch the bowsim experiment graph on a ROS 2 Jazzy install (one process per node).

    ros2 launch bowsim_nodes experiment.launch.py gesture:=crescendo_wedge.yaml mode:=fast \
        features:=body=rigid record:=on duration:=6.3

The arguments and the parameters they set are those of ``python -m bowsim_nodes.bringup``
(the in-process composition for machines without ``launch``): both use
``bowsim_nodes.bringup.node_parameters``.
"""

import argparse

from bowsim_nodes.bringup import build_parser, node_parameters
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = ("gesture", "mode", "features", "record", "duration", "params_file")


def _nodes(context):
    values = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    args = argparse.Namespace(**{**values, "duration": float(values["duration"])})
    params = node_parameters(args)
    names = ["classifier", "simulator", "gesture"] + (["recorder"] if args.record == "on" else [])
    extra = [args.params_file] if args.params_file else []
    return [Node(package="bowsim_nodes", executable=name, name=name, output="screen",
                 parameters=extra + [params[name]]) for name in names]


def generate_launch_description():
    defaults = {a.dest: a for a in build_parser()._actions if a.dest in ARGUMENTS}
    declared = [DeclareLaunchArgument(name, default_value=str(defaults[name].default),
                                      description=defaults[name].help)
                for name in ARGUMENTS]
    return LaunchDescription(declared + [OpaqueFunction(function=_nodes)])
