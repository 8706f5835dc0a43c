"""Entry points of the executables (``ros2 run bowsim_nodes <name>``, setup.py).

Each one imports its module only when it runs, under a guard: the imports (numpy, numba,
rclpy) take seconds, and a Ctrl-C meanwhile ends with one line and exit code 0 instead of a
KeyboardInterrupt traceback. Once the nodes spin, :func:`bowsim_nodes.spin.run` turns Ctrl-C
into an orderly shutdown (also exit code 0). This module imports nothing heavy.
"""

from __future__ import annotations

import functools
import importlib
import sys
from pathlib import Path


def start(module: str) -> int:
    """Import ``module`` and return what its ``main()`` returns (the exit code).

    :param module: e.g. ``"bowsim_nodes.simulator_node"``.
    """
    try:
        return importlib.import_module(module).main()
    except KeyboardInterrupt:
        print(f"{Path(sys.argv[0]).stem}: interrupted (Ctrl-C) while starting", file=sys.stderr)
        return 0


recorder = functools.partial(start, "bowsim_nodes.recorder_node")
replay = functools.partial(start, "bowsim_nodes.replay_node")
rerun_bridge = functools.partial(start, "bowsim_nodes.rerun_bridge_node")
simulator = functools.partial(start, "bowsim_nodes.simulator_node")
gesture = functools.partial(start, "bowsim_nodes.gesture_node")
classifier = functools.partial(start, "bowsim_nodes.classifier_node")
bringup = functools.partial(start, "bowsim_nodes.bringup")
