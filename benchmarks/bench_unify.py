"""The one step-loop source against the previous kernels, and the moving bow against the fixed.

Prints one flat JSON object as its last line (benchmarks/README.md):

* ``base_unify_ratio``, ``full_unify_ratio``: speed of this tree's fixed-beta step loop over
  the speed of the three hand-kept loops of commit ``UNIFY_BASE`` (the last one before
  `bowsim_core.model.kernel.step_loop`), same parameters, measured in interleaved rounds in one
  run. The old tree is checked out into a temporary `git worktree` and runs in a child
  process of its own, so no copy of the old kernels stays in this tree.
* ``moving_fraction_base``, ``moving_fraction_full``: the moving-bow path's rate over the
  fixed path's at constant beta = 0.1 with the same features (this tree, interleaved).
* ``moving_sweep_fraction_base``, ``moving_sweep_fraction_full``: the same for a triangle
  sweep 0.08 -> 0.12 -> 0.08 (the control-rate redesigns and cross-fades run inside the
  loop, interpolated from the design tables), and ``moving_design_share_*``: the share of the
  sweep's time spent designing end filters (`bowsim_core.model.moving.end_filter`), with ``_cold``
  the first sweep of the process and the plain key the median of the later ones; the tables
  are built with the model, before the run, so both should be 0.
* ``moving_table_build_s_*``: CPU seconds to build the design tables of one parameter set
  (`bowsim_core.model.moving.EndTables`, every entry designed), the cost that moved off the run.

Each figure is the median over ``ROUNDS`` interleaved rounds; ``*_spread`` is max/min.
Times are the child's CPU time (single-threaded), which a busy machine disturbs less than
wall time. Timings exclude imports, JIT loading and model construction: a child builds the
simulator, runs one warm-up block, resets, then times ``SIM_S`` simulated seconds in 882-step
blocks (10 ms of 44.1 kHz output, as the ROS node steps).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
UNIFY_BASE = "c09da96"
"""The commit before the one step-loop source (issue 13)."""
SIM_S = 1.0
ROUNDS = 7
BLOCK = 882
OLD_DEPS = ("rocket-fft==0.4.1",)
"""What the previous commits of these A/Bs import that this tree no longer requires: their
kernels called np.fft through rocket-fft (until `bowsim_core.model.rfft`). Installed once into
``OLD_DEPS_DIR`` and put on the old children's path only (`old_deps`), never into the venv:
numba would load it in every process."""
OLD_DEPS_DIR = ROOT / ".cache" / "bench-old-deps"

LAYOUT = r'''
import importlib, os

def core(name):
    """The model module ``name`` of the tree being timed (the child runs in it):
    bowsim_core.model.<name>, or bowsim_core.<name> in a tree from before the wings."""
    wing = "bowsim_core.model." if os.path.isdir("bowsim_core/model") else "bowsim_core."
    return importlib.import_module(wing + name)
'''
"""Prepended to every child's program: old trees (UNIFY_BASE, OUTPUT_BASE) keep the flat
layout of before issue 16."""

CHILD = r'''
import dataclasses, json, sys, time
import numpy as np
ModelParams, Simulator = core("params").ModelParams, core("simulator").Simulator

def params(kind):
    p = ModelParams()
    if kind == "full":
        p = dataclasses.replace(p, features=dataclasses.replace(
            p.features, body="modal_2d", dual_polarization=True, hair_longitudinal=True,
            stick_modes=True))
    return p

def beta_of(path, n, fs):
    if path == "sweep":
        t = np.arange(n) / fs
        return 0.08 + 0.04 * (1.0 - np.abs(1.0 - t / t[-1] * 2.0))
    return np.full(n, 0.1)

def run(kind, path, sim_s, block):
    p = params(kind)
    fs = p.numerics.fs
    n = int(sim_s * fs)
    moving = path != "fixed"
    beta = beta_of(path, n, fs)
    sim = Simulator(p, 0.1, moving_beta=moving) if moving else Simulator(p, 0.1)
    sim.step(block, v_b=0.05, F=0.5, **({"beta": beta[:block]} if moving else {}))
    sim.reset()
    design = [0.0]
    if moving:  # time any end-filter design during the run (the tables are built before it)
        mv = core("moving")
        orig = mv.end_filter
        def timed(*a):
            t = time.process_time()
            out = orig(*a)
            design[0] += time.process_time() - t
            return out
        mv.end_filter = timed
    t0 = time.process_time()
    for a in range(0, n, block):
        b = min(block, n - a)
        if moving:
            sim.step(b, v_b=0.05, F=0.5, beta=beta[a:a + b])
        else:
            sim.step(b, v_b=0.05, F=0.5)
    cpu = time.process_time() - t0
    if moving:
        mv.end_filter = orig
    return {"ns": cpu / n * 1e9, "design_share": design[0] / cpu}

def build(kind):
    EndTables = core("moving").EndTables
    t = time.process_time()
    EndTables(params(kind))
    return {"s": time.process_time() - t}

for line in sys.stdin:
    kind, path, sim_s, block = line.split()
    out = build(kind) if path == "build" else run(kind, path, float(sim_s), int(block))
    print(json.dumps(out), flush=True)
'''


class Child:
    """A child process of one source tree that answers one JSON line per request line.

    :param tree: the source tree (its ``bowsim_core`` is imported).
    :param code: the child's program (``CHILD`` by default: timings of this script).
    :param deps: a directory of further packages for its path (`old_deps`).
    """

    def __init__(self, tree: Path, code: str = CHILD, deps: Path | None = None) -> None:
        path = os.pathsep.join([str(tree)] + ([str(deps)] if deps is not None else []))
        env = dict(os.environ, PYTHONPATH=path, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
        self.proc = subprocess.Popen([sys.executable, "-c", LAYOUT + code], cwd=tree, env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def ask(self, request: str) -> dict:
        self.proc.stdin.write(request + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"benchmark child failed on {request!r}")
        return json.loads(line)

    def time(self, kind: str, path: str) -> dict:
        return self.ask(f"{kind} {path} {SIM_S} {BLOCK}")

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def old_deps() -> Path:
    """``OLD_DEPS_DIR`` with ``OLD_DEPS`` installed in it (pip, once per list of pins)."""
    marker = OLD_DEPS_DIR / ".installed"
    if not marker.is_file() or marker.read_text() != repr(OLD_DEPS):
        subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--upgrade",
                        "--target", str(OLD_DEPS_DIR), *OLD_DEPS], check=True)
        marker.write_text(repr(OLD_DEPS))
    return OLD_DEPS_DIR


@contextmanager
def checkout(commit: str) -> Iterator[Path]:
    """A temporary `git worktree` of ``commit`` (removed afterwards): the previous code of an
    A/B comparison, so that no copy of it stays in this tree."""
    with tempfile.TemporaryDirectory(prefix="bowsim-ab-") as tmp:
        tree = Path(tmp) / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q",
                        str(tree), commit], check=True)
        try:
            yield tree
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(tree)], check=False)


def _median(xs: list[float]) -> float:
    s = sorted(xs)
    return s[len(s) // 2] if len(s) % 2 else 0.5 * (s[len(s) // 2 - 1] + s[len(s) // 2])


def summarise(rounds: dict[str, list[float]]) -> dict[str, float]:
    """Each figure's median over its rounds, and ``<key>_spread`` = max/min over them."""
    out = {}
    for key, vals in rounds.items():
        out[key] = round(_median(vals), 3)
        out[f"{key}_spread"] = round(max(vals) / min(vals), 3)
    return out


def main() -> int:
    figures: dict[str, float] = {"unify_load_avg_1min": round(os.getloadavg()[0], 2)}
    with checkout(UNIFY_BASE) as old_tree:
        new, old = Child(ROOT), Child(old_tree, deps=old_deps())
        ratios: dict[str, list[float]] = {}
        for kind in ("base", "full"):
            old.time(kind, "fixed")  # first use: compile / load, designs
            new.time(kind, "fixed")
            new.time(kind, "moving")
            figures[f"moving_design_share_cold_{kind}"] = round(
                new.time(kind, "sweep")["design_share"], 3)
        for _ in range(ROUNDS):
            for kind in ("base", "full"):
                t_old = old.time(kind, "fixed")["ns"]
                t_new = new.time(kind, "fixed")["ns"]
                t_mov = new.time(kind, "moving")["ns"]
                sweep = new.time(kind, "sweep")
                t_build = new.time(kind, "build")["s"]
                for key, val in ((f"{kind}_unify_ratio", t_old / t_new),
                                 (f"moving_fraction_{kind}", t_new / t_mov),
                                 (f"moving_sweep_fraction_{kind}", t_new / sweep["ns"]),
                                 (f"moving_design_share_{kind}", sweep["design_share"]),
                                 (f"moving_table_build_s_{kind}", t_build),
                                 (f"{kind}_ns_per_sample", t_new)):
                    ratios.setdefault(key, []).append(val)
        new.close()
        old.close()
    for key, vals in ratios.items():
        figures[key] = round(_median(vals), 3)
        if "ratio" in key or "fraction" in key:
            figures[f"{key}_spread"] = round(max(vals) / min(vals), 3)
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
