"""Same inputs give identical outputs in every process, including one that meets a cold cache.

Without `bowsim_core.model.warmup` a process that compiled the kernels itself differed from later
processes (which load them from numba's cache) by ~1e-15 N from the first samples on.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

RUN = """
import sys, dataclasses, numpy as np
from bowsim_core.model.params import ModelParams
from bowsim_core.model.simulator import simulate
p = ModelParams()
p = dataclasses.replace(p, features=dataclasses.replace(p.features, body="rigid"))
beta = 0.05 if sys.argv[2] == "fixed" else np.linspace(0.05, 0.06, 4410)  # 0.05 s at f_s
np.save(sys.argv[1], simulate(p, 0.05, v_b=0.05, F=0.2, beta=beta).internal.bridge_force_x)
"""


def _cold_then_warm(tmp_path, env, kind):
    """Bridge force of a cold-cache and a warm-cache process, and their stderr."""
    outs, logs = [], []
    for name in ("cold", "warm"):
        out = tmp_path / f"{kind}_{name}.npy"
        logs.append(subprocess.run([sys.executable, "-c", RUN, str(out), kind], env=env,
                                   check=True, capture_output=True, text=True,
                                   timeout=600).stderr)
        outs.append(np.load(out))
    return outs, logs


def test_cold_and_warm_cache_processes_agree_bit_for_bit(tmp_path):
    cache = tmp_path / "numba"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))  # an empty cache
    outs, logs = _cold_then_warm(tmp_path, env, "fixed")
    assert (cache / ".bowsim-compiled-base").exists()
    for group in ("moving", "full"):  # only what the run needs: a fixed bow, no core II
        assert not (cache / f".bowsim-compiled-{group}").exists()
    assert np.array_equal(outs[0], outs[1])
    # the first run says what it does and how far it got; a warm one says nothing
    assert "compiling the simulation kernels, base model (" in logs[0]
    assert "[2/2] regime classifier" in logs[0]
    assert "compiling" not in logs[1]
    # a moving bow then compiles its own group, once, and is as reproducible
    outs, logs = _cold_then_warm(tmp_path, env, "moving")
    assert "compiling the simulation kernels, base model's moving bow (" in logs[0]
    assert "base model (" not in logs[0] and "compiling" not in logs[1]
    assert (cache / ".bowsim-compiled-moving").exists()
    assert not (cache / ".bowsim-compiled-full").exists()
    assert np.array_equal(outs[0], outs[1])


def test_kernel_cache_lives_in_the_checkout():
    """Without NUMBA_CACHE_DIR the kernel cache is inside this checkout (README: everything a
    checkout makes stays in it), so a second clone warms up its own."""
    probe = ("import os, bowsim_core.model.kernel; "  # the first kernel module keys it
             "print(os.environ['NUMBA_CACHE_DIR'])")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    cache = subprocess.run([sys.executable, "-c", probe], env=env, check=True, text=True,
                           capture_output=True, cwd=root).stdout.splitlines()[0]
    assert os.path.dirname(cache) == os.path.join(root, ".cache", "numba")
