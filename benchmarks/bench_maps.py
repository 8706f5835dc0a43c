"""Schelleng-map throughput (spec §15.1): wall time of full 20 x 20 maps and cells/s per worker.

Prints one flat JSON object as its last line (keys in benchmarks/README.md, section
"bench_maps"). ``--quick`` runs 5 x 4 grids instead of 20 x 20 (a smoke test of the script;
its figures are not comparable).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

from bowsim_core.analysis.schelleng import MapConfig, run_cells, run_map
from bowsim_core.errors import ParameterError

_KERNEL_JOB = """
import json, sys, time
from bowsim_core.model.params import ModelParams
from bowsim_core.model.simulator import Simulator
sim = Simulator(ModelParams(), 0.1, probe=False)
sim.step(100, v_b=0.05, F=0.5)
t = time.perf_counter()
for _ in range(int(sys.argv[1])):
    sim.reset()
    sim.step(88200, v_b=0.05, F=0.5)
print(json.dumps(time.perf_counter() - t))
"""
"""A fixed kernel workload (M2 map cells without the classifier) timed in its own process."""


def _warm(cfg: MapConfig) -> None:
    """Compile (or load from cache) every kernel the map uses before timing."""
    run_cells(MapConfig(cfg.params, cfg.betas[:1], cfg.forces[:1], cfg.v_b, 0.1), [(0, 0)])


def _map_wall(cfg: MapConfig, workers: int) -> tuple[float, float, int]:
    """Wall seconds of a map on ``workers``, to its first row, and its Helmholtz cells."""
    first: list[float] = []
    t0 = time.perf_counter()
    smap = run_map(cfg, None, workers=workers, progress=False,
                   on_row=lambda _: first or first.append(time.perf_counter() - t0))
    return time.perf_counter() - t0, first[0], smap.count("helmholtz")


def _process_scaling(cells: int, rounds: int) -> float:
    """Throughput of two kernel processes side by side over one alone (median of rounds)."""
    def start():
        return subprocess.Popen([sys.executable, "-c", _KERNEL_JOB, str(cells)],
                                stdout=subprocess.PIPE, text=True)

    ratios = []
    for _ in range(rounds):
        alone = float(start().communicate()[0])
        pair = [start(), start()]
        both = max(float(p.communicate()[0]) for p in pair)
        ratios.append(2.0 * alone / both)
    ratios.sort()
    return ratios[len(ratios) // 2]


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    n_beta, n_force = (5, 4) if quick else (20, 20)
    cores = len(os.sched_getaffinity(0))
    out: dict = {"map_cores": cores, "map_cells": n_beta * n_force,
                 "map_load_avg_1min": round(os.getloadavg()[0], 2)}
    m2 = MapConfig.from_preset("M2", n_beta=n_beta, n_force=n_force, duration=1.0)
    _warm(m2)
    wall, first, n_h = _map_wall(m2, cores)
    out["map_base_wall_s"] = round(wall, 2)
    out["map_base_first_row_s"] = round(first, 2)
    out["map_base_helmholtz_cells"] = n_h
    print(f"M2 (base model) {n_beta}x{n_force} x 1 s on {cores} workers: {wall:.1f} s",
          file=sys.stderr)
    if cores > 1:  # the same map on one worker (in this process, no pool), in this run
        wall1, first1, _ = _map_wall(m2, 1)
        out["map_base_wall_s_w1"] = round(wall1, 2)
        out["map_base_first_row_s_w1"] = round(first1, 2)
        out["map_second_worker_gain"] = round(wall1 / wall, 3)
        out["map_two_process_scaling"] = round(_process_scaling(2 if quick else 20,
                                                                1 if quick else 3), 3)
    try:
        m5 = MapConfig.from_preset("M5", n_beta=n_beta, n_force=n_force, duration=1.0)
        _warm(m5)
        wall, _, n_h = _map_wall(m5, cores)
        out["map_full_wall_s"] = round(wall, 2)
        out["map_full_helmholtz_cells"] = n_h
        print(f"M5 (all toggles) {n_beta}x{n_force}: {wall:.1f} s", file=sys.stderr)
    except (ImportError, NotImplementedError, ParameterError) as exc:
        out["map_full_wall_s"] = None
        out["map_full_null_reason"] = f"{type(exc).__name__}: {exc}"
    # throughput against worker count on a 4-column strip of the base map (1 s runs)
    strip = MapConfig.from_preset("M2", n_beta=20, n_force=20, duration=1.0)
    strip = MapConfig(strip.params, strip.betas[8:12], strip.forces[:: 5 if quick else 1],
                      strip.v_b, 1.0, preset="M2")
    for w in range(1, cores + 1):
        t0 = time.perf_counter()
        run_map(strip, None, workers=w, progress=False)
        out[f"map_cells_per_s_w{w}"] = round(len(strip.cells) / (time.perf_counter() - t0), 3)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
