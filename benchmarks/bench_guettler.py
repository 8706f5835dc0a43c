"""Guettler-diagram throughput (issue 18): wall time of the default 20 x 20 diagram.

Prints one flat JSON object as its last line (keys in benchmarks/README.md, section
"bench_guettler"). ``--quick`` runs a 4 x 3 grid instead (a smoke test of the script; its
figures are not comparable).
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from bowsim_core.analysis.guettler_map import GuettlerConfig, run_cells, run_diagram
from bowsim_core.gesture.script import attack_speed
from bowsim_core.model.simulator import Simulator


def _single_core_rtf(cfg: GuettlerConfig) -> float:
    """Simulated s per wall s of one attack run (the slowest attack, from rest), here."""
    sim = Simulator(cfg.params, cfg.beta, initial="rest")
    t = np.arange(int(round(cfg.duration * sim.fs))) / sim.fs
    v = attack_speed(t, cfg.accels[0], cfg.v_final)
    best = np.inf
    for _ in range(3):
        sim.reset()
        t0 = time.perf_counter()
        sim.step(t.size, v_b=v, F=cfg.forces[len(cfg.forces) // 2])
        best = min(best, time.perf_counter() - t0)
    return cfg.duration / best


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    n_a, n_force = (4, 3) if quick else (20, 20)
    cores = len(os.sched_getaffinity(0))
    cfg = GuettlerConfig.from_preset("M2", 0.1, n_a=n_a, n_force=n_force)
    run_cells(GuettlerConfig.from_preset("M2", 0.1, n_a=1, n_force=1, a=(6.0, 6.0)),
              [(0, 0)])  # compile or load the kernels before timing
    rtf = _single_core_rtf(cfg)
    t0 = time.perf_counter()
    d = run_diagram(cfg, None, workers=cores, progress=False)
    wall = time.perf_counter() - t0
    sim_s = len(cfg.cells) * cfg.duration
    out = {"guettler_wall_s": round(wall, 2), "guettler_cells": len(cfg.cells),
           "guettler_cores": cores, "guettler_run_s": round(cfg.duration, 3),
           "guettler_perfect_cells": int(d.perfect.sum()),
           "guettler_sim_s_per_wall_s": round(sim_s / wall, 2),
           "guettler_parallel_efficiency": round(sim_s / wall / (cores * rtf), 3),
           "guettler_load_avg_1min": round(os.getloadavg()[0], 2)}
    print(f"guettler M2 beta = 0.1, {n_a}x{n_force} x {cfg.duration:.2f} s on {cores} "
          f"workers: {wall:.1f} s", file=sys.stderr)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
