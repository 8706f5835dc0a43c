"""Speed of the moving-bow path (spec §4.5 recommended method, bowsim_core.model.moving).

Base model (X string + torsion + stiffness + modal_1d), v_b = 0.05 m/s, F = 0.5 N, streamed
in 441-sample blocks (10 ms at 44.1 kHz output, as the ROS node does). Prints one flat JSON
object as its last line (keys documented in benchmarks/README.md): moving_beta_rtf,
moving_beta_rtf_cpu, moving_beta_rtf_constant, moving_beta_rtf_lumped,
moving_beta_design_ms_<end filter>, moving_beta_load_avg_1min.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SIM_S = 2.0  # simulated seconds per timing
REPEATS = 3  # best of REPEATS (the machine is shared)
BLOCK = 882  # internal steps per Simulator.step (441 output samples)


def _time(params, beta):
    """Best (wall, cpu) seconds of a SIM_S run streamed in BLOCK steps with beta per step."""
    import numpy as np

    from bowsim_core.model.simulator import Simulator

    best = best_cpu = np.inf
    for _ in range(REPEATS):
        sim = Simulator(params, beta=float(beta[0]), moving_beta=True)
        sim.step(BLOCK, v_b=0.05, F=0.5, beta=beta[:BLOCK])  # compile / warm up, first designs
        sim.reset()
        t, c = time.perf_counter(), time.process_time()
        for a in range(0, beta.size, BLOCK):
            sim.step(min(BLOCK, beta.size - a), v_b=0.05, F=0.5, beta=beta[a:a + BLOCK])
        best = min(best, time.perf_counter() - t)
        best_cpu = min(best_cpu, time.process_time() - c)
    return best, best_cpu


def main() -> int:
    import numpy as np

    from bowsim_core.model.moving import END_NAMES, end_filter
    from bowsim_core.model.params import ModelParams

    params = ModelParams()
    fs = params.numerics.fs
    n = int(SIM_S * fs)
    t = np.arange(n) / fs
    # triangle 0.08 -> 0.12 -> 0.08 over 2 s: the end filters are redesigned every period
    sweep = 0.08 + 0.04 * (1.0 - np.abs(1.0 - t))
    figures = {"moving_beta_load_avg_1min": round(os.getloadavg()[0], 2)}
    wall, cpu = _time(params, sweep)
    figures["moving_beta_rtf"] = round(SIM_S / wall, 2)
    figures["moving_beta_rtf_cpu"] = round(SIM_S / cpu, 2)
    wall, _ = _time(params, np.full(n, 0.1))
    figures["moving_beta_rtf_constant"] = round(SIM_S / wall, 2)
    # triangle 0.02 -> 0.05 -> 0.02: the X bridge side lumped (bowsim_core.model.moving)
    wall, _ = _time(params, 0.02 + 0.03 * (1.0 - np.abs(1.0 - t)))
    figures["moving_beta_rtf_lumped"] = round(SIM_S / wall, 2)
    for slot, name in enumerate(END_NAMES):
        end_filter(params, 0.1, slot)
        t0 = time.perf_counter()
        for k in range(50):
            end_filter(params, 0.1 + 1e-4 * k, slot)
        figures[f"moving_beta_design_ms_{name}"] = round((time.perf_counter() - t0) / 50 * 1e3,
                                                         3)
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
