"""The audio output stage against the kernel, and both against the previous code (issue 17).

Prints one flat JSON object as its last line (benchmarks/README.md):

* ``output_stage_fraction`` (``_full``): CPU time of `Run.write_wav` (decimating what it
  writes, the X bridge force, and the file) over that of `Simulator.step` for the run;
* ``output_stage_ab``, ``kernel_step_ab`` (``_full``): the previous code's time over this
  tree's, for the same two operations, measured in one run. The previous code is commit
  ``OUTPUT_BASE`` (before the per-field decimation and the per-block probe filter), checked
  out into a temporary `git worktree` and run in a child process (`bench_unify.Child`);
* ``probe_max_rel_diff`` (``_full``): the largest |this - previous| / max |previous| over the
  probe rows of the run (the probe filter moved out of the step loop).

Each figure is the median over ``ROUNDS`` interleaved rounds, ``*_spread`` = max/min; CPU
time of single-threaded children; ``SIM_S`` simulated seconds of `Simulator.step` from the
§11 start after a warm-up block (JIT and construction excluded), base model and all toggles on.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
from bench_unify import Child, checkout, old_deps, summarise  # noqa: E402

OUTPUT_BASE = "3477ae7"
"""The last commit before issue 17's output stage."""
SIM_S = 1.0
ROUNDS = 5

CHILD = r'''
import dataclasses, json, os, sys, time
import numpy as np
ModelParams = core("params").ModelParams
Run, Simulator = core("simulator").Run, core("simulator").Simulator

ROWS = ("probe_velocity_x", "probe_displacement_x", "probe_velocity_y", "probe_displacement_y")
sims = {}
for line in sys.stdin:
    kind, sim_s, wav, probe = line.split()
    if kind not in sims:
        p = ModelParams()
        if kind == "full":
            p = dataclasses.replace(p, features=dataclasses.replace(
                p.features, body="modal_2d", dual_polarization=True, hair_longitudinal=True,
                stick_modes=True))
        sims[kind] = (p, Simulator(p, 0.1))
        warm = sims[kind][1].step(882, v_b=0.05, F=0.5)  # JIT load / compile, untimed
        Run(params=p, internal=warm, diagnostics={}).write_wav(wav)
    p, sim = sims[kind]
    n = int(float(sim_s) * sim.fs)
    sim.reset()
    t0 = time.process_time()
    blk = sim.step(n, v_b=0.05, F=0.5)
    t1 = time.process_time()
    Run(params=p, internal=blk, diagnostics={}).write_wav(wav)
    t2 = time.process_time()
    os.unlink(wav)
    np.save(probe, np.array([getattr(blk, f) for f in ROWS]))
    print(json.dumps({"step_ns": (t1 - t0) / n * 1e9, "wav_ns": (t2 - t1) / n * 1e9}),
          flush=True)
'''


def main() -> int:
    figures: dict[str, float] = {"output_load_avg_1min": round(os.getloadavg()[0], 2)}
    rounds: dict[str, list[float]] = {}
    with checkout(OUTPUT_BASE) as old_tree, tempfile.TemporaryDirectory() as tmp:
        new, old = Child(ROOT, CHILD), Child(old_tree, CHILD, old_deps())

        def ask(child, kind, tag):
            probe = Path(tmp) / f"{tag}.npy"
            r = child.ask(f"{kind} {SIM_S} {Path(tmp) / 'run.wav'} {probe}")
            return r, np.load(probe)

        for kind in ("base", "full"):
            sfx = "" if kind == "base" else "_full"
            for _ in range(ROUNDS):
                r_old, p_old = ask(old, kind, "old")
                r_new, p_new = ask(new, kind, "new")
                scale = np.max(np.abs(p_old), axis=1, keepdims=True)
                diff = np.abs(p_new - p_old) / np.where(scale > 0, scale, 1.0)
                wav, step = r_new["wav_ns"], r_new["step_ns"]
                for key, val in ((f"output_stage_fraction{sfx}", wav / step),
                                 (f"output_stage_ab{sfx}", r_old["wav_ns"] / wav),
                                 (f"kernel_step_ab{sfx}", r_old["step_ns"] / step),
                                 (f"output_stage_ns{sfx}", wav),
                                 (f"kernel_step_ns{sfx}", step)):
                    rounds.setdefault(key, []).append(val)
                figures[f"probe_max_rel_diff{sfx}"] = max(
                    figures.get(f"probe_max_rel_diff{sfx}", 0.0), float(diff.max()))
        new.close()
        old.close()
    figures.update(summarise(rounds))
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
