"""Helpers the nodes share: the bad-input policy parameters and config-file lookup.

The gesture and simulator nodes both declare the bad-input policy
(``bowsim_core.gesture.controls.BadInputPolicy``); the gesture node, the recorder and the
bringup find gesture files in the working directory or the package's ``config/``.
"""

from __future__ import annotations

from pathlib import Path

from rclpy.node import Node

from bowsim_core.errors import DataFileError
from bowsim_core.gesture.controls import POLICY_MODES, SLEW_DEFAULTS, BadInputPolicy
from bowsim_nodes import descriptors

POLICY_PARAMS = ("bad_input", "max_force_slew", "max_velocity_slew", "max_beta_slew")


def declare_policy(node: Node) -> None:
    """Declare the bad-input policy parameters (shared with the simulator node)."""
    descriptors.declare(node, "bad_input", "clamp", "what to do with bad control input",
                        choices=POLICY_MODES)
    for q, unit in (("force", "N/s"), ("velocity", "m/s^2"), ("beta", "1/s")):
        descriptors.declare(node, f"max_{q}_slew", SLEW_DEFAULTS[q],
                            f"largest accepted |d{q}/dt| between control samples", unit,
                            1e-6, 1e9)


def policy_from(values: dict) -> BadInputPolicy:
    """BadInputPolicy from parameter values (raises ValueError with the reason)."""
    return BadInputPolicy(values["bad_input"], values["max_force_slew"],
                          values["max_velocity_slew"], values["max_beta_slew"])


def find_config(path: str) -> Path:
    """Resolve a config file: as given, else in the installed, then the source ``config/``.

    A path as given is relative to the working directory; the installed and the source
    ``config/`` are searched where they exist.

    :raises DataFileError: if there is no such file, naming the folders searched.
    """
    p = Path(path).expanduser()
    if p.is_file():
        return p
    folders = []
    if not p.is_absolute():
        try:
            from ament_index_python.packages import get_package_share_directory

            folders.append(Path(get_package_share_directory("bowsim_nodes")) / "config")
        except (ImportError, LookupError, ValueError):  # no ament index: source tree only
            pass
        folders.append(Path(__file__).resolve().parents[1] / "config")
        folders = [f for f in dict.fromkeys(folders) if f.is_dir()]
    found = next((f / p for f in folders if (f / p).is_file()), None)
    if found is None:
        searched = [p.parent if p.is_absolute() else Path.cwd(), *folders]
        raise DataFileError(str(path), None, "no such file; looked in "
                            + ", ".join(str(f) for f in searched))
    return found
