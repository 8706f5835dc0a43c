"""Speed of the full model (physics core II, spec §7-9) and the cost of each core II feature.

Prints one flat JSON object as its last line (keys documented in benchmarks/README.md):
full_rtf, full_rtf_cpu, full_ns_per_sample, full_rtf_beta_<beta>,
cost_ns_per_sample_<feature>, core2_load_avg_1min.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BETAS = (0.02, 0.1, 0.2)
SIM_S = 2.0  # simulated seconds per full_rtf timing
REPEATS = 3  # best of REPEATS (the machine is shared)
COST_S = 0.5  # simulated seconds per cost timing
COST_REPEATS = 5
COST_BETA = 0.1

ALL_ON = dict(body="modal_2d", dual_polarization=True, hair_longitudinal=True,
              stick_modes=True, torsion=True, bending_stiffness=True, forward_slip=True)
# configurations for the per-feature breakdown; each feature's cost is the difference of two
COST_CONFIGS = {
    "base": dict(body="modal_1d"),
    "dual": dict(body="modal_1d", dual_polarization=True),
    "dual_2d": dict(body="modal_2d", dual_polarization=True),
    "hair_l": dict(body="modal_1d", hair_longitudinal=True),
    "no_stick": dict(ALL_ON, stick_modes=False),
    "all": ALL_ON,
}
COSTS = {  # feature: (configuration with it, configuration without it)
    "dual_polarization": ("dual", "base"),
    "modal_2d": ("dual_2d", "dual"),
    "hair_longitudinal": ("hair_l", "base"),
    "stick_modes": ("all", "no_stick"),
}


def _sim(features: dict, beta: float):
    from bowsim_core.model.params import ModelParams
    from bowsim_core.model.simulator import Simulator

    p = ModelParams()
    p = dataclasses.replace(p, features=dataclasses.replace(p.features, **features))
    sim = Simulator(p, beta=beta)
    sim.step(1000, v_b=0.05, F=0.5)  # compile / warm up
    return sim


def _time(sim, n: int, clock=time.perf_counter) -> float:
    sim.reset()
    t = clock()
    sim.step(n, v_b=0.05, F=0.5)
    return clock() - t


def main() -> int:
    import numpy as np

    fs = 88200.0
    figures = {}
    ns, cpu = {}, {}
    n = int(SIM_S * fs)
    for beta in BETAS:
        sim = _sim(ALL_ON, beta)
        best = min(_time(sim, n) for _ in range(REPEATS))
        cpu[beta] = min(_time(sim, n, time.process_time) for _ in range(REPEATS))
        ns[beta] = best / n * 1e9
        figures[f"full_rtf_beta_{beta}"] = round(SIM_S / best, 2)
    worst = max(ns, key=ns.get)
    figures["full_rtf"] = figures[f"full_rtf_beta_{worst}"]
    figures["full_rtf_cpu"] = round(SIM_S / max(cpu.values()), 2)
    figures["full_ns_per_sample"] = round(ns[worst], 1)
    # per-feature breakdown: interleaved timings, best of COST_REPEATS each
    sims = {k: _sim(v, COST_BETA) for k, v in COST_CONFIGS.items()}
    m = int(COST_S * fs)
    best = {k: np.inf for k in sims}
    for _ in range(COST_REPEATS):
        for k, sim in sims.items():
            best[k] = min(best[k], _time(sim, m))
    per = {k: v / m * 1e9 for k, v in best.items()}
    figures["cost_ns_per_sample_base"] = round(per["base"], 1)
    for feature, (with_, without) in COSTS.items():
        figures[f"cost_ns_per_sample_{feature}"] = round(per[with_] - per[without], 1)
    figures["core2_load_avg_1min"] = round(os.getloadavg()[0], 2)
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
