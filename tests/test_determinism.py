"""Same inputs give identical outputs in every process, including one that meets a cold cache.

Without `bowsim_core.warmup` a process that compiled the kernels itself differed from later
processes (which load them from numba's cache) by ~1e-15 N from the first samples on.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

RUN = """
import sys, dataclasses, numpy as np
from bowsim_core.params import ModelParams
from bowsim_core.simulator import simulate
p = ModelParams()
p = dataclasses.replace(p, features=dataclasses.replace(p.features, body="rigid"))
np.save(sys.argv[1], simulate(p, 0.05, 0.05, 0.2, 0.05).internal.bridge_force_x)
"""


def test_cold_and_warm_cache_processes_agree_bit_for_bit(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))  # an empty cache
    outs = []
    for name in ("cold", "warm"):
        out = tmp_path / f"{name}.npy"
        subprocess.run([sys.executable, "-c", RUN, str(out)], env=env, check=True,
                       capture_output=True, timeout=600)
        outs.append(np.load(out))
    assert (tmp_path / "numba" / ".bowsim-compiled").exists()
    assert np.array_equal(outs[0], outs[1])
