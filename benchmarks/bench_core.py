"""Speed of the physics-core kernel (base model: X string + torsion + stiffness + modal_1d).

Prints one flat JSON object as its last line (keys documented in benchmarks/README.md):
base_rtf, base_ns_per_sample, base_rtf_beta_<beta>, base_rtf_cpu, base_cpu_ns_per_sample,
jit_cold_s, jit_cold_moving_s, jit_cold_full_s, jit_warm_s, base_speedup_vs_naive,
naive_ns_per_sample, load_average_1min.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BETAS = (0.02, 0.1, 0.2)
SIM_S = 2.0  # simulated seconds per timing
REPEATS = 5  # best of REPEATS per beta (the machine is shared)

_JIT_SNIPPET = """
import dataclasses, sys, time
t = time.perf_counter()
from bowsim_core.model.params import ModelParams
from bowsim_core.model.simulator import simulate
import numpy as np
p = ModelParams()
if sys.argv[1] == "full":  # one core II feature: the full model's kernels too
    p = dataclasses.replace(p, features=dataclasses.replace(p.features, dual_polarization=True))
beta = np.linspace(0.1, 0.11, 882) if sys.argv[1] == "moving" else 0.1  # 10 ms at f_s
simulate(p, 0.01, v_b=0.05, F=0.5, beta=beta)
print(time.perf_counter() - t)
"""


def _jit_time(cache_dir: str, model: str = "base") -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", _JIT_SNIPPET, model], env=env, check=True,
                         stdout=subprocess.PIPE, text=True, cwd=str(ROOT))
    return float(out.stdout.strip().splitlines()[-1])


def main() -> int:
    import numpy as np

    from bowsim_core.model.params import ModelParams
    from bowsim_core.model.simulator import Simulator

    with tempfile.TemporaryDirectory() as cache:
        jit_cold = _jit_time(cache)  # empty cache: compile the base model's kernels
        jit_warm = _jit_time(cache)  # same cache: load the compiled kernels
        jit_cold_moving = _jit_time(cache, "moving")  # then a moving bow: its group only
    with tempfile.TemporaryDirectory() as cache:
        jit_cold_full = _jit_time(cache, "full")  # empty cache: base and core II kernels
    params = ModelParams()  # base model: modal_1d, torsion, stiffness, forward slip
    fs = params.numerics.fs
    n = int(SIM_S * fs)
    figures = {"load_average_1min": round(os.getloadavg()[0], 2)}
    ns, cpu_ns = {}, {}
    for beta in BETAS:
        sim = Simulator(params, beta=beta)
        sim.step(1000, v_b=0.05, F=0.5)  # compile / warm up
        best = best_cpu = np.inf
        for _ in range(REPEATS):
            sim.reset()
            t, c = time.perf_counter(), time.process_time()
            sim.step(n, v_b=0.05, F=0.5)
            best = min(best, time.perf_counter() - t)
            best_cpu = min(best_cpu, time.process_time() - c)
        ns[beta], cpu_ns[beta] = best / n * 1e9, best_cpu / n * 1e9
        figures[f"base_rtf_beta_{beta}"] = round(SIM_S / best, 2)
    worst = max(ns, key=ns.get)
    figures["base_rtf"] = figures[f"base_rtf_beta_{worst}"]
    figures["base_ns_per_sample"] = round(ns[worst], 1)
    worst_cpu = max(cpu_ns, key=cpu_ns.get)
    figures["base_rtf_cpu"] = round(1e9 / cpu_ns[worst_cpu] / fs, 2)
    figures["base_cpu_ns_per_sample"] = round(cpu_ns[worst_cpu], 1)

    from tests.naive import kernel_naive

    n_naive = 400
    v = np.full(n_naive, 0.05)
    t = time.perf_counter()
    kernel_naive(params, 0.1, v, np.full(n_naive, 0.5))
    naive_ns = (time.perf_counter() - t) / n_naive * 1e9
    figures["naive_ns_per_sample"] = round(naive_ns, 0)
    figures["base_speedup_vs_naive"] = round(naive_ns / ns[0.1], 0)
    figures["jit_cold_s"] = round(jit_cold, 2)
    figures["jit_cold_moving_s"] = round(jit_cold_moving, 2)
    figures["jit_cold_full_s"] = round(jit_cold_full, 2)
    figures["jit_warm_s"] = round(jit_warm, 2)
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
