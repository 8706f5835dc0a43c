"""bowsim_core: ROS-free numerics of the bowsim bowed-string simulator.

The McIntyre-Schumacher-Woodhouse waveguide model of the seed paper (Mansour, Woodhouse &
Scavone 2013) as specified in shared/design/physics-model.md ("the spec"), in four wings:
`model` (the physics), `analysis` (classifier, maps, diagrams, fits, comparisons), `io` (MCAP,
data tables, Rerun) and `cli` (the ``bowsim`` command); docs/architecture.md draws them. This
package never imports rclpy. The names below are importable from ``bowsim_core`` itself and
are loaded on first use, so ``import bowsim_core`` is cheap and has no side effects.
"""

import importlib

__version__ = "0.1.0"

_PUBLIC = {
    "ModelParams": "bowsim_core.model.params", "Features": "bowsim_core.model.params",
    "simulate": "bowsim_core.model.simulator", "Simulator": "bowsim_core.model.simulator",
    "Run": "bowsim_core.model.simulator", "SignalBlock": "bowsim_core.model.base",
    "Decimator": "bowsim_core.model.decimate",
    "classify_run": "bowsim_core.analysis.classifier",
    "classify_window": "bowsim_core.analysis.classifier",
    "StreamingClassifier": "bowsim_core.analysis.classifier",
    "Label": "bowsim_core.analysis.classifier",
    "ParameterError": "bowsim_core.errors", "DataFileError": "bowsim_core.errors",
}
__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str):
    """Import the public names of ``_PUBLIC`` from their modules on first use."""
    if name not in _PUBLIC:
        raise AttributeError(f"module 'bowsim_core' has no attribute {name!r}")
    value = getattr(importlib.import_module(_PUBLIC[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
