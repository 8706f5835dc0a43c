"""Schelleng-map throughput (spec §15.1): wall time of full 20 x 20 maps and cells/s per worker.

Prints one flat JSON object as its last line (keys in benchmarks/README.md, section
"bench_maps"). ``--quick`` runs 5 x 4 grids instead of 20 x 20 (a smoke test of the script;
its figures are not comparable).
"""

from __future__ import annotations

import json
import os
import sys
import time

from bowsim_core.analysis.schelleng import MapConfig, run_cells, run_map
from bowsim_core.errors import ParameterError


def _warm(cfg: MapConfig) -> None:
    """Compile (or load from cache) every kernel the map uses before timing."""
    run_cells(MapConfig(cfg.params, cfg.betas[:1], cfg.forces[:1], cfg.v_b, 0.1), [(0, 0)])


def _map_wall(preset: str, n_beta: int, n_force: int, workers: int) -> tuple[float, int]:
    cfg = MapConfig.from_preset(preset, n_beta=n_beta, n_force=n_force, duration=1.0)
    _warm(cfg)
    t0 = time.perf_counter()
    smap = run_map(cfg, None, workers=workers, progress=False)
    return time.perf_counter() - t0, smap.count("helmholtz")


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    n_beta, n_force = (5, 4) if quick else (20, 20)
    cores = len(os.sched_getaffinity(0))
    out: dict = {"map_cores": cores, "map_cells": n_beta * n_force}
    wall, n_h = _map_wall("M2", n_beta, n_force, cores)
    out["map_base_wall_s"] = round(wall, 2)
    out["map_base_helmholtz_cells"] = n_h
    print(f"M2 (base model) {n_beta}x{n_force} x 1 s on {cores} workers: {wall:.1f} s",
          file=sys.stderr)
    try:
        wall, n_h = _map_wall("M5", n_beta, n_force, cores)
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
