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
    outs, logs = [], []
    for name in ("cold", "warm"):
        out = tmp_path / f"{name}.npy"
        logs.append(subprocess.run([sys.executable, "-c", RUN, str(out)], env=env, check=True,
                                   capture_output=True, text=True, timeout=600).stderr)
        outs.append(np.load(out))
    assert (tmp_path / "numba" / ".bowsim-compiled-base").exists()
    assert not (tmp_path / "numba" / ".bowsim-compiled-full").exists()  # only what runs needs
    assert np.array_equal(outs[0], outs[1])
    # the first run says what it does and how far it got; a warm one says nothing
    assert "compiling the simulation kernels, base model" in logs[0]
    assert "[3/3] regime classifier" in logs[0]
    assert "compiling" not in logs[1]


def test_kernel_cache_lives_in_the_checkout():
    """Without NUMBA_CACHE_DIR the kernel cache is inside this checkout (README: everything a
    checkout makes stays in it), so a second clone warms up its own."""
    probe = "import os, bowsim_core; print(os.environ['NUMBA_CACHE_DIR'])"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    cache = subprocess.run([sys.executable, "-c", probe], env=env, check=True, text=True,
                           capture_output=True, cwd=root).stdout.splitlines()[0]
    assert os.path.dirname(cache) == os.path.join(root, ".cache", "numba")
