"""Compile the numba kernels (simulator, classifier) in a child process for cached runs.

The kernels are compiled in a child process so that every run uses cached code.

Design notes: docs/modules.md (`bowsim_core/model/warmup.py`).
"""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

MARKER = ".bowsim-compiled"
_CHILD = "BOWSIM_WARMUP_CHILD"

GROUPS = {"base": ("base model", ("fixed bow position", "regime classifier")),
          "moving": ("base model's moving bow", ("moving bow",)),
          "full": ("core II model", ("fixed bow position", "moving bow"))}
"""Per group, its title and warm-up stages in order; "moving" and "full" need "base" first (the
shared decimator and classifier)."""
ESTIMATE_S = {"base": 15, "moving": 15, "full": 25}
"""Cold compile time of each group on the idle 2-core development VM (s; `benchmarks/bench_core.py`
measures ``jit_cold_s``, the first fixed-beta run, ``jit_cold_moving_s`` and
``jit_cold_full_s``), for the first-run message."""


def ensure_compiled(*groups: str) -> None:
    """Run the warm-up child of each of ``groups`` once per kernel cache.

    ``groups`` default and first: "base". A no-op when the cache is warm.
    """
    cache = os.environ.get("NUMBA_CACHE_DIR")
    if not cache or os.environ.get(_CHILD) or os.environ.get("NUMBA_DISABLE_JIT", "0") != "0":
        return
    for g in dict.fromkeys(("base", *groups)):  # "base" first, once
        marker = Path(cache) / f"{MARKER}-{g}"
        if marker.exists():
            continue
        with open(Path(cache) / ".bowsim-warmup.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # concurrent first users wait for one warm-up
            if not marker.exists():
                _run_child(g)


def _run_child(group: str) -> None:
    """Compile ``group`` in a child, relaying its progress to stderr."""
    title, stages = GROUPS[group]
    print(f"bowsim: compiling the simulation kernels, {title} (first run of this "
          f"checkout and Python, about {ESTIMATE_S[group]} s on 2 cores; later runs load them)",
          file=sys.stderr, flush=True)
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "bowsim_core.cli.warmup_child", group],
                            env=dict(os.environ, **{_CHILD: "1"}), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    for k, line in enumerate(proc.stdout, 1):  # one line per finished stage
        print(f"bowsim:   [{k}/{len(stages)}] {line.strip()}, {time.monotonic() - t0:.0f} s",
              file=sys.stderr, flush=True)
    err = proc.stderr.read()
    code = proc.wait()
    # Ctrl-C (the next first user compiles): a child interrupted while its interpreter starts
    # exits 1 with a fatal start-up error that ends in KeyboardInterrupt, not by SIGINT
    if code == -signal.SIGINT or (code != 0 and err.rstrip().endswith("KeyboardInterrupt")):
        raise KeyboardInterrupt("interrupted while compiling the numba kernels")
    if code != 0:  # compile in-process instead; only bit-reproducibility is lost
        print(f"bowsim: kernel warm-up failed:\n{err}", file=sys.stderr)
