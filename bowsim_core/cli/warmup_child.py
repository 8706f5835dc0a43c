"""The warm-up child (`bowsim_core.model.warmup`): compile and cache one group's kernels.

``python -m bowsim_core.cli.warmup_child GROUP`` runs short simulations that compile every
kernel of ``GROUP`` (`bowsim_core.model.warmup.GROUPS`) into numba's cache, prints one line
per finished stage, and writes the group's marker.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from bowsim_core.model.warmup import GROUPS, MARKER


def main(group: str) -> int:
    """Compile and cache the kernels of ``group`` by short runs, then write its marker."""
    import dataclasses

    import numpy as np

    from bowsim_core.model.base import non_finite_fields
    from bowsim_core.model.decimate import Decimator
    from bowsim_core.model.params import ModelParams
    from bowsim_core.model.simulator import simulate

    def decimated(run):  # the streaming decimator of every field (the ROS node's)
        return Decimator(run.internal.sample_rate)(run.internal)

    base = ModelParams()
    n = int(0.01 * base.numerics.fs)
    stages = iter(GROUPS[group][1])
    if group == "base":
        rigid = dataclasses.replace(base, features=dataclasses.replace(base.features,
                                                                       body="rigid"))
        for params in (base, rigid):
            non_finite_fields(decimated(simulate(params, 0.01, v_b=0.05, F=0.4, beta=0.1)))
        print(next(stages), flush=True)
        from bowsim_core.analysis import classifier

        classifier.warm_up()
    elif group == "moving":
        simulate(base, 0.01, v_b=0.05, F=0.4, beta=np.linspace(0.1, 0.11, n))  # moving bow (§4.5)
    else:
        full = dataclasses.replace(base, features=dataclasses.replace(
            base.features, body="modal_2d", dual_polarization=True, hair_longitudinal=True,
            stick_modes=True))
        non_finite_fields(decimated(simulate(full, 0.01, v_b=0.05, F=0.4, beta=0.1)))
        print(next(stages), flush=True)
        simulate(full, 0.01, v_b=0.05, F=0.4, beta=np.linspace(0.1, 0.11, n))
    print(next(stages), flush=True)
    (Path(os.environ["NUMBA_CACHE_DIR"]) / f"{MARKER}-{group}").write_text("kernels compiled\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "base"))
